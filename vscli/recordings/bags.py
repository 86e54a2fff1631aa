"""ROS 1 bags, ROS 2 bags (sqlite3 or mcap storage) and plain MCAP files.

Reading goes through ``rosbags.highlevel.AnyReader`` (ROS 1, ROS 2) or ``mcap.reader.make_reader``
with ``mcap_ros2.decoder.DecoderFactory`` (plain MCAP). Opening indexes the image topics once
(log time and header stamp of every message, read from the raw bytes without decoding the
image; plain MCAP from its message indexes) and reads the small topics in one pass; frames are
then decoded lazily, each message fetched by its key (log time, or MCAP chunk and offset).

Topics read: ``sensor_msgs/Image`` (rgb8, bgr8, rgba8, bgra8, mono8, 8UC1/3/4, bayer_*8; depth
16UC1 mm, 32FC1 m), ``sensor_msgs/CompressedImage`` (``cv2.imdecode``), ``CameraInfo``,
``tf2_msgs/TFMessage`` and ROS 1 ``tf/tfMessage``, ``PoseStamped`` (also
``PoseWithCovarianceStamped``, ``Odometry``, ``TransformStamped``), ``TwistStamped``, and
``std_msgs/Float64MultiArray`` for homographies.
"""

from __future__ import annotations

import contextlib
import struct
import weakref
import zlib
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import Any, Protocol

import cv2
import numpy as np
from numpy.typing import NDArray

from vscli.errors import RecordingError, VscliError
from vscli.geometry import matrix_to_quat
from vscli.recordings.camera import check_distortion, check_intrinsics
from vscli.recordings.config import RecordingConfig
from vscli.recordings.sequence import CameraIntrinsics, Frame, PoseTrack, Sequence, TwistTrack
from vscli.recordings.timing import associate, check_increasing, format_stamp, no_depth_paired
from vscli.recordings.tum import PRESETS

__all__ = [
    "DEPTH_ENCODINGS",
    "RGB_ENCODINGS",
    "decode_depth",
    "decode_rgb",
    "read_bag",
    "read_poses",
    "write_bag",
]

FloatArray = NDArray[np.float64]

RGB_ENCODINGS = (
    "rgb8",
    "bgr8",
    "rgba8",
    "bgra8",
    "mono8",
    "8UC1",
    "8UC3",
    "8UC4",
    "bayer_rggb8",
    "bayer_bggr8",
    "bayer_gbrg8",
    "bayer_grbg8",
)
# ROS Bayer encodings name the 2x2 pattern from the top-left pixel; OpenCV names it from the
# second row's second pixel (as cv_bridge maps them; checked by mosaicking a photograph)
_BAYER = {
    "bayer_rggb8": cv2.COLOR_BayerBG2RGB,
    "bayer_bggr8": cv2.COLOR_BayerRG2RGB,
    "bayer_gbrg8": cv2.COLOR_BayerGR2RGB,
    "bayer_grbg8": cv2.COLOR_BayerGB2RGB,
}
DEPTH_ENCODINGS = ("16UC1", "mono16", "32FC1")

# camera_info distortion models whose D is OpenCV's vector (others are refused unless D is zero)
DISTORTION_MODELS = ("plumb_bob", "rational_polynomial")

IMAGE = "sensor_msgs/msg/Image"
COMPRESSED = "sensor_msgs/msg/CompressedImage"
CAMERA_INFO = "sensor_msgs/msg/CameraInfo"
TF_TYPES = ("tf2_msgs/msg/TFMessage", "tf/msg/tfMessage")
POSE_TYPES = (
    "geometry_msgs/msg/PoseStamped",
    "geometry_msgs/msg/PoseWithCovarianceStamped",
    "nav_msgs/msg/Odometry",
    "geometry_msgs/msg/TransformStamped",
)
TWIST_TYPES = (
    "geometry_msgs/msg/TwistStamped",
    "geometry_msgs/msg/TwistWithCovarianceStamped",
    "nav_msgs/msg/Odometry",
)
HOMOGRAPHY_TYPE = "std_msgs/msg/Float64MultiArray"
# MCAP metadata record vscli writes: its log times equal the header stamps (no scan on open)
VSCLI_METADATA = "vscli"
# Largest decompressed MCAP chunk read (bytes): writers use a few MiB; a larger claim is damage.
MAX_CHUNK_BYTES = 1 << 30


# --- sources: one protocol, two implementations ------------------------------------------------


class _Source(Protocol):
    path: Path
    kind: str
    cdr: bool  # raw messages are CDR (ROS 2) rather than ROS 1 serialised
    log_is_header: bool  # vscli wrote it: log time = header stamp
    topics: dict[str, tuple[str, int]]  # topic -> (ROS 2 style type name, message count)

    def messages(self, topics: Iterable[str]) -> Iterator[tuple[str, int, bytes]]: ...

    def index(self, topics: list[str], header: bool) -> dict[str, tuple[NDArray[np.int64], list[Any]]]:
        """Per topic: stamps (header or log time, ns) of every message in log-time order, and one
        opaque key per message for :meth:`read`. One pass over the file for all ``topics``."""
        ...

    def read(self, topic: str, key: Any) -> bytes: ...

    def decode(self, topic: str, raw: bytes) -> Any: ...

    def close(self) -> None: ...


@contextlib.contextmanager
def _errors(path: Path, what: str) -> Iterator[None]:
    """Turn any library failure on a damaged file into one RecordingError line."""
    try:
        yield
    except VscliError:
        raise
    except Exception as err:
        text = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        raise RecordingError(f"{path}: {what}: {text} (truncated or corrupt recording?)") from err


class _RosbagsSource:
    """ROS 1 bags and ROS 2 bag folders through rosbags' AnyReader."""

    def __init__(self, path: Path, kind: str) -> None:
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore

        self.path = path
        self.cdr = kind != "rosbag1"
        self.log_is_header = False
        store = Stores.ROS1_NOETIC if kind == "rosbag1" else Stores.ROS2_HUMBLE
        with _errors(path, "cannot open"):
            self.reader = AnyReader([path], default_typestore=get_typestore(store))
            self.reader.open()
        self._finalizer = weakref.finalize(self, _close_quietly, self.reader)
        self.kind = kind
        if kind == "rosbag2":
            # file-compressed bags store name.db3.zstd / name.mcap.zstd
            storage = "mcap" if any(path.glob("*.mcap*")) else "sqlite3" if any(path.glob("*.db3*")) else ""
            self.kind = f"rosbag2-{storage}" if storage else "rosbag2"
        self.connections: dict[str, list[Any]] = {}
        for conn in self.reader.connections:
            self.connections.setdefault(conn.topic, []).append(conn)
        self.topics = {
            topic: (conns[0].msgtype, sum(c.msgcount for c in conns))
            for topic, conns in self.connections.items()
        }

    def messages(self, topics: Iterable[str]) -> Iterator[tuple[str, int, bytes]]:
        conns = [c for t in topics for c in self.connections.get(t, [])]
        if not conns:
            return
        with _errors(self.path, "cannot read messages"):
            for conn, log_ns, raw in self.reader.messages(connections=conns):
                yield conn.topic, int(log_ns), bytes(raw) if not isinstance(raw, bytes) else raw

    def index(self, topics: list[str], header: bool) -> dict[str, tuple[NDArray[np.int64], list[Any]]]:
        return _index_by_scan(self, topics, header)

    def read(self, topic: str, key: Any) -> bytes:
        log_ns, ordinal = key
        with _errors(self.path, f"cannot read {topic} at {format_stamp(log_ns)} s"):
            for k, (_, _, raw) in enumerate(
                self.reader.messages(connections=self.connections[topic], start=log_ns, stop=log_ns + 1)
            ):
                if k == ordinal:
                    return bytes(raw)
        raise RecordingError(f"{self.path}: {topic}: message at {format_stamp(log_ns)} s vanished")

    def decode(self, topic: str, raw: bytes) -> Any:
        with _errors(self.path, f"cannot decode a message of {topic}"):
            return self.reader.deserialize(raw, self.connections[topic][0].msgtype)

    def close(self) -> None:
        self._finalizer()


class _McapSource:
    """Plain MCAP files (ROS 2 CDR messages) through mcap's reader and mcap_ros2's decoder."""

    def __init__(self, path: Path) -> None:
        from mcap.reader import make_reader
        from mcap_ros2.decoder import DecoderFactory

        self.path = path
        self.kind = "mcap"
        self.cdr = True
        self._file = open(path, "rb")  # noqa: SIM115 - kept open for lazy frame reads
        self._finalizer = weakref.finalize(self, self._file.close)
        with _errors(path, "cannot open"):
            self.reader = make_reader(self._file, validate_crcs=True, decoder_factories=[DecoderFactory()])
            summary = self.reader.get_summary()
        if summary is None:
            raise RecordingError(f"{path}: no MCAP summary section (truncated or unindexed file?)")
        self._factory = DecoderFactory()
        self._schemas = summary.schemas
        self._channels = {ch.topic: ch for ch in summary.channels.values()}
        counts = summary.statistics.channel_message_counts if summary.statistics else {}
        self.topics = {}
        for topic, ch in self._channels.items():
            schema = self._schemas.get(ch.schema_id)
            self.topics[topic] = (schema.name if schema else "(no schema)", int(counts.get(ch.id, 0)))
        self._decoders: dict[str, Callable[[bytes], Any]] = {}
        self._chunks = sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)
        self._cache: dict[int, bytes] = {}
        self.log_is_header = False
        with _errors(path, "cannot read the metadata"):
            for record in self.reader.iter_metadata():
                if record.name == VSCLI_METADATA and record.metadata.get("stamps") == "log_time=header":
                    self.log_is_header = True

    def messages(self, topics: Iterable[str]) -> Iterator[tuple[str, int, bytes]]:
        wanted = [t for t in topics if t in self._channels]
        if not wanted:
            return
        if self._chunks:
            # through the message indexes: only the chunks that hold these topics are read
            # (mcap's own filter cannot skip a chunk: writers index every known channel in it)
            entries: list[tuple[int, Any, str]] = []
            for topic in wanted:
                logs, keys = self._log_index(topic)
                entries.extend((int(t), k, topic) for t, k in zip(logs.tolist(), keys, strict=True))
            entries.sort(key=lambda e: (e[0], e[1]))
            for log_ns, key, topic in entries:
                yield topic, log_ns, self.read(topic, key)
            return
        with _errors(self.path, "cannot read messages"):
            for _, channel, message in self.reader.iter_messages(topics=wanted, log_time_order=True):
                yield channel.topic, int(message.log_time), message.data

    def index(self, topics: list[str], header: bool) -> dict[str, tuple[NDArray[np.int64], list[Any]]]:
        """From the MCAP message indexes (no chunk is decompressed) when the file has them; the
        header stamps then need one pass over the chunks holding ``topics``, unless vscli wrote
        the file (log time = header stamp)."""
        wanted = [t for t in topics if t in self._channels]
        if not self._chunks:
            return _index_by_scan(self, wanted, header)
        out = {t: self._log_index(t) for t in wanted}
        if not header or self.log_is_header:
            return out
        work = sorted((key, topic, i) for topic in wanted for i, key in enumerate(out[topic][1]))
        stamps = {t: np.zeros(len(out[t][1]), dtype=np.int64) for t in wanted}
        for key, topic, i in work:  # in file order: every chunk decompressed once
            stamps[topic][i] = _header_stamp_raw(self.read(topic, key), True)
        return {t: (stamps[t], out[t][1]) for t in wanted}

    def _log_index(self, topic: str) -> tuple[NDArray[np.int64], list[Any]]:
        cid = self._channels[topic].id
        logs, chunk_no, offsets = [], [], []
        with _errors(self.path, f"cannot read the message index of {topic}"):
            for k, chunk in enumerate(self._chunks):
                where = chunk.message_index_offsets.get(cid)
                if where is None:
                    continue
                self._file.seek(where)
                head = self._file.read(9)
                if len(head) < 9 or head[0] != 0x07:
                    raise RecordingError(f"{self.path}: {topic}: damaged message index (truncated file?)")
                body = self._file.read(struct.unpack_from("<Q", head, 1)[0])
                count = struct.unpack_from("<I", body, 2)[0] // 16
                entries = np.frombuffer(body, dtype="<u8", count=2 * count, offset=6).reshape(-1, 2)
                logs.append(entries[:, 0].astype(np.int64))
                offsets.append(entries[:, 1].astype(np.int64))
                chunk_no.append(np.full(len(entries), k, dtype=np.int64))
        if not logs:
            return np.zeros(0, np.int64), []
        log_arr, chunk_arr, off_arr = np.concatenate(logs), np.concatenate(chunk_no), np.concatenate(offsets)
        order = np.lexsort((off_arr, chunk_arr, log_arr))
        log_arr, chunk_arr, off_arr = log_arr[order], chunk_arr[order], off_arr[order]
        return log_arr, list(zip(chunk_arr.tolist(), off_arr.tolist(), strict=True))

    def read(self, topic: str, key: Any) -> bytes:
        if not self._chunks:
            return self._read_by_time(topic, key)
        chunk_no, offset = key
        buf = self._chunk_data(chunk_no)
        if buf[offset] != 0x05:
            raise RecordingError(f"{self.path}: {topic}: damaged chunk (expected a message record)")
        length = struct.unpack_from("<Q", buf, offset + 1)[0]
        return buf[offset + 9 + 22 : offset + 9 + length]

    def _chunk_data(self, chunk_no: int) -> bytes:
        if chunk_no in self._cache:
            return self._cache[chunk_no]
        from mcap.data_stream import ReadDataStream
        from mcap.records import Chunk

        index = self._chunks[chunk_no]
        with _errors(self.path, f"cannot read chunk {chunk_no}"):
            self._file.seek(index.chunk_start_offset + 1 + 8)
            chunk = Chunk.read(ReadDataStream(self._file))
            if chunk.uncompressed_size > MAX_CHUNK_BYTES:
                raise RecordingError(
                    f"{self.path}: chunk {chunk_no}: claims {chunk.uncompressed_size:,} bytes, expected at "
                    f"most {MAX_CHUNK_BYTES:,} (corrupt recording?)"
                )
            if chunk.compression == "zstd":
                import zstandard

                data = zstandard.decompress(chunk.data, chunk.uncompressed_size)
            elif chunk.compression == "lz4":
                import lz4.frame

                data = lz4.frame.decompress(chunk.data)
            elif chunk.compression == "":
                data = bytes(chunk.data)
            else:
                raise RecordingError(f"{self.path}: unsupported MCAP chunk compression {chunk.compression!r}")
            # 0 = the writer computed no CRC (allowed by the MCAP spec)
            if chunk.uncompressed_crc != 0 and zlib.crc32(data) != chunk.uncompressed_crc:
                raise RecordingError(
                    f"{self.path}: chunk {chunk_no} at byte {index.chunk_start_offset}: CRC mismatch, the "
                    "recording is corrupt"
                )
        if len(self._cache) >= 2:  # colour and depth of one frame may sit in two chunks
            self._cache.pop(next(iter(self._cache)))
        self._cache[chunk_no] = data
        return data

    def _read_by_time(self, topic: str, key: Any) -> bytes:
        log_ns, ordinal = key
        with _errors(self.path, f"cannot read {topic} at {format_stamp(log_ns)} s"):
            found = self.reader.iter_messages([topic], **_time_range(log_ns))  # type: ignore[arg-type]
            for k, (_, _, message) in enumerate(found):
                if k == ordinal:
                    return bytes(message.data)
        raise RecordingError(f"{self.path}: {topic}: message at {format_stamp(log_ns)} s vanished")

    def decode(self, topic: str, raw: bytes) -> Any:
        decoder = self._decoders.get(topic)
        if decoder is None:
            channel = self._channels[topic]
            schema = self._schemas.get(channel.schema_id)
            with _errors(self.path, f"cannot read the schema of {topic}"):
                found = self._factory.decoder_for(channel.message_encoding, schema)
            if found is None:
                enc = schema.encoding if schema else "none"
                raise RecordingError(
                    f"{self.path}: {topic}: unsupported message encoding {channel.message_encoding!r} "
                    f"(schema {enc!r}); expected ROS 2 CDR with a ros2msg schema"
                )
            decoder = self._decoders[topic] = found
        with _errors(self.path, f"cannot decode a message of {topic}"):
            return decoder(raw)

    def close(self) -> None:
        self._finalizer()


def _time_range(log_ns: int) -> dict[str, int]:
    import inspect

    from mcap.reader import SeekingReader

    if "starting_at" in inspect.signature(SeekingReader.iter_messages).parameters:
        return {"starting_at": log_ns, "ending_before": log_ns + 1}
    return {"start_time": log_ns, "end_time": log_ns + 1}  # mcap < 1.3


def _close_quietly(reader: Any) -> None:
    with contextlib.suppress(Exception):
        reader.close()


class _Prefetched:
    """A source whose small topics (camera_info, TF, poses, twists, homographies) were read in one
    pass: in a file from another tool they are interleaved with the images, and reading each
    topic on its own would decompress every chunk once per topic."""

    def __init__(self, source: _Source, topics: Iterable[str]) -> None:
        self.source = source
        self.path, self.kind, self.cdr = source.path, source.kind, source.cdr
        self.log_is_header, self.topics = source.log_is_header, source.topics
        self.cache: dict[str, list[tuple[str, int, bytes]]] = {t: [] for t in topics if t in source.topics}
        for message in source.messages(list(self.cache)):
            self.cache[message[0]].append(message)

    def messages(self, topics: Iterable[str]) -> Iterator[tuple[str, int, bytes]]:
        wanted = [t for t in topics if t in self.topics]
        if any(t not in self.cache for t in wanted):
            yield from self.source.messages(wanted)
            return
        yield from sorted((m for t in wanted for m in self.cache[t]), key=lambda m: m[1])

    def index(self, topics: list[str], header: bool) -> dict[str, tuple[NDArray[np.int64], list[Any]]]:
        return self.source.index(topics, header)

    def read(self, topic: str, key: Any) -> bytes:
        return self.source.read(topic, key)

    def decode(self, topic: str, raw: bytes) -> Any:
        return self.source.decode(topic, raw)

    def close(self) -> None:
        self.source.close()


def _open_source(path: Path, kind: str) -> _Source:
    if kind == "mcap":
        return _McapSource(path)
    return _RosbagsSource(path, kind)


# --- helpers ----------------------------------------------------------------------------------


def _topic_list(source: _Source) -> str:
    return ", ".join(f"{t} ({ty})" for t, (ty, _) in sorted(source.topics.items())) or "(none)"


def _pick(source: _Source, candidates: Iterable[str]) -> str | None:
    for topic in candidates:
        if topic in source.topics and source.topics[topic][1] != 0:
            return topic
    for topic in candidates:
        if topic in source.topics:
            return topic
    return None


def _require(source: _Source, candidates: tuple[str, ...], what: str, key: str) -> str:
    topic = _pick(source, candidates)
    if topic is None:
        raise RecordingError(
            f"{source.path}: no {what} topic: expected one of {', '.join(candidates)}; "
            f"the recording has {_topic_list(source)}; name yours in the recording config's {key} "
            f"(vscli track/estimate: --set recording.{key}=[TOPIC] / tracking.recording.{key}=[TOPIC])"
        )
    return topic


def _stamp_ns(stamp: Any) -> int:
    sec = getattr(stamp, "sec", None)
    if sec is None:  # ROS 1 style field names in some decoders
        sec, nsec = stamp.secs, stamp.nsecs
    else:
        nsec = stamp.nanosec
    return int(sec) * 1_000_000_000 + int(nsec)


def _header_stamp_raw(raw: bytes, cdr: bool) -> int:
    # ROS 1: seq(u32) sec(u32) nsec(u32), little-endian; CDR: 4-byte encapsulation (byte 1 = 1
    # for little-endian), sec(i32) nanosec(u32). Both put the header stamp at bytes 4..12, so
    # images need no decoding to be indexed.
    little = raw[1] == 1 if cdr else True
    sec, nsec = struct.unpack_from("<iI" if little else ">iI", raw, 4)
    return sec * 1_000_000_000 + nsec


def _bytes(data: Any) -> NDArray[np.uint8]:
    if isinstance(data, np.ndarray):
        return data.view(np.uint8).reshape(-1)
    return np.frombuffer(data, dtype=np.uint8)


def _image_array(msg: Any, topic: str, channels: int, dtype: type) -> NDArray[Any]:
    height, width, step = int(msg.height), int(msg.width), int(msg.step)
    itemsize = np.dtype(dtype).itemsize
    buf = _bytes(msg.data)
    if step < width * channels * itemsize or len(buf) < step * height:
        raise RecordingError(
            f"{topic}: image data of {len(buf)} bytes does not fit "
            f"{width}x{height} {msg.encoding} (step {step})"
        )
    rows = buf[: step * height].reshape(height, step)[:, : width * channels * itemsize]
    wire = np.dtype(dtype).newbyteorder(">" if int(msg.is_bigendian) else "<")
    arr = np.ascontiguousarray(rows).view(wire if itemsize > 1 else dtype)
    arr = arr.reshape(height, width, channels) if channels > 1 else arr.reshape(height, width)
    return arr.astype(dtype, copy=False)


def decode_rgb(msg: Any, msgtype: str, topic: str) -> NDArray[np.uint8]:
    """A colour Image (rgb8, bgr8, rgba8, bgra8, mono8, 8UC1/3/4 as OpenCV's grey/BGR/BGRA, Bayer
    8-bit, demosaicked) or CompressedImage as (H, W, 3) uint8 RGB."""
    if msgtype == COMPRESSED:
        img = cv2.imdecode(_bytes(msg.data), cv2.IMREAD_COLOR)
        if img is None:
            raise RecordingError(f"{topic}: cannot decode the compressed image (format {msg.format!r})")
        return np.asarray(cv2.cvtColor(img, cv2.COLOR_BGR2RGB), dtype=np.uint8)
    enc = str(msg.encoding)
    codes = {
        "rgb8": None,
        "bgr8": cv2.COLOR_BGR2RGB,
        "rgba8": cv2.COLOR_RGBA2RGB,
        "bgra8": cv2.COLOR_BGRA2RGB,
        # cv_bridge's "passthrough" of an OpenCV image: BGR / BGRA channel order
        "8UC3": cv2.COLOR_BGR2RGB,
        "8UC4": cv2.COLOR_BGRA2RGB,
    }
    if enc in codes:
        arr = _image_array(msg, topic, 4 if enc.endswith(("a8", "C4")) else 3, np.uint8)
        code = codes[enc]
        # copy: decoded message buffers are read-only
        return (
            np.array(arr, dtype=np.uint8) if code is None else np.asarray(cv2.cvtColor(arr, code), np.uint8)
        )
    if enc in _BAYER:
        return np.asarray(cv2.cvtColor(_image_array(msg, topic, 1, np.uint8), _BAYER[enc]), dtype=np.uint8)
    if enc in ("mono8", "8UC1"):
        return np.asarray(
            cv2.cvtColor(_image_array(msg, topic, 1, np.uint8), cv2.COLOR_GRAY2RGB), dtype=np.uint8
        )
    raise RecordingError(
        f"{topic}: unsupported colour encoding {enc!r}; expected one of {', '.join(RGB_ENCODINGS)}"
    )


def decode_depth(msg: Any, msgtype: str, topic: str) -> NDArray[np.float32]:
    """A depth Image (16UC1/mono16 in mm, 32FC1 in m) or compressed depth (16UC1 PNG in mm, 32FC1
    compressedDepth as quantised inverse depth) as (H, W) float32 m, NaN = none."""
    if msgtype == COMPRESSED:
        data = _bytes(msg.data)
        fmt = str(msg.format)
        quant: tuple[float, float] | None = None
        if "compresseddepth" in fmt.lower():
            # compressed_depth_image_transport's 12-byte config header: int32 format, float32
            # depthParam[2]; a 32FC1 image is stored as the inverse depth q = A / z + B in uint16
            if len(data) < 12:
                raise RecordingError(f"{topic}: compressedDepth message shorter than its 12-byte header")
            if fmt.split(";")[0].strip().upper() == "32FC1":
                quant_a, quant_b = struct.unpack("<ff", bytes(data[4:12]))
                quant = (float(quant_a), float(quant_b))
            data = data[12:]
        img = cv2.imdecode(data, cv2.IMREAD_UNCHANGED)
        if img is None or img.ndim != 2:
            raise RecordingError(f"{topic}: cannot decode the compressed depth image (format {msg.format!r})")
        raw = img
        if quant is not None:
            inv = raw.astype(np.float32)
            out = np.full(raw.shape, np.nan, dtype=np.float32)
            good = (raw > 0) & (inv > np.float32(quant[1]))
            out[good] = np.float32(quant[0]) / (inv[good] - np.float32(quant[1]))
            return out
    else:
        enc = str(msg.encoding)
        if enc in ("16UC1", "mono16"):
            raw = _image_array(msg, topic, 1, np.uint16)
        elif enc == "32FC1":
            depth = np.array(_image_array(msg, topic, 1, np.float32), dtype=np.float32)
            bad = ~(depth > 0)  # NaN, 0 and negative
            bad |= depth == np.inf
            depth[bad] = np.nan
            return depth
        else:
            raise RecordingError(
                f"{topic}: unsupported depth encoding {enc!r}; expected one of {', '.join(DEPTH_ENCODINGS)}"
            )
    if raw.dtype == np.float32:
        out = np.asarray(raw, dtype=np.float32).copy()
        out[~np.isfinite(out) | (out <= 0)] = np.nan
        return out
    depth = raw.astype(np.float32) * np.float32(0.001)
    depth[raw == 0] = np.nan
    return depth


def _pose_of(msg: Any, msgtype: str) -> tuple[int, list[float], list[float]]:
    if msgtype == "geometry_msgs/msg/TransformStamped":
        tr, rot = msg.transform.translation, msg.transform.rotation
        p, q = [tr.x, tr.y, tr.z], [rot.x, rot.y, rot.z, rot.w]
    else:
        pose = msg.pose if msgtype == "geometry_msgs/msg/PoseStamped" else msg.pose.pose
        p = [pose.position.x, pose.position.y, pose.position.z]
        q = [pose.orientation.x, pose.orientation.y, pose.orientation.z, pose.orientation.w]
    return _stamp_ns(msg.header.stamp), p, q


def _track(samples: list[tuple[int, list[float], list[float]]], where: str) -> PoseTrack:
    """A PoseTrack from samples in any order; for equal stamps the last sample wins."""
    by_stamp: dict[int, tuple[list[float], list[float]]] = {}
    for stamp, p, q in samples:
        by_stamp[stamp] = (p, q)
    stamps = np.array(sorted(by_stamp), dtype=np.int64)
    pos = np.array([by_stamp[int(t)][0] for t in stamps], dtype=np.float64).reshape(-1, 3)
    quat = np.array([by_stamp[int(t)][1] for t in stamps], dtype=np.float64).reshape(-1, 4)
    norms = np.linalg.norm(quat, axis=1)
    if np.any(norms < 1e-9):
        raise RecordingError(f"{where}: expected non-zero orientation quaternions")
    return PoseTrack(stamps_ns=stamps, positions=pos, quats_xyzw=quat / norms[:, None])


def _read_pose_topic(source: _Source, topic: str) -> PoseTrack:
    msgtype = source.topics[topic][0]
    if msgtype not in POSE_TYPES:
        raise RecordingError(
            f"{source.path}: {topic}: expected one of {', '.join(POSE_TYPES)}, got {msgtype}"
        )
    samples = [_pose_of(source.decode(topic, raw), msgtype) for _, _, raw in source.messages([topic])]
    if not samples:
        raise RecordingError(f"{source.path}: {topic}: no pose messages")
    return _track(samples, f"{source.path}: {topic}")


def _read_twist_topic(source: _Source, topic: str) -> TwistTrack:
    msgtype = source.topics[topic][0]
    if msgtype not in TWIST_TYPES:
        raise RecordingError(
            f"{source.path}: {topic}: expected one of {', '.join(TWIST_TYPES)}, got {msgtype}"
        )
    by_stamp: dict[int, list[float]] = {}
    for _, _, raw in source.messages([topic]):
        msg = source.decode(topic, raw)
        tw = msg.twist if msgtype == "geometry_msgs/msg/TwistStamped" else msg.twist.twist
        v = [tw.linear.x, tw.linear.y, tw.linear.z, tw.angular.x, tw.angular.y, tw.angular.z]
        by_stamp[_stamp_ns(msg.header.stamp)] = v
    stamps = np.array(sorted(by_stamp), dtype=np.int64)
    twists = np.array([by_stamp[int(t)] for t in stamps], dtype=np.float64).reshape(-1, 6)
    return TwistTrack(stamps_ns=stamps, twists=twists)


# --- TF ---------------------------------------------------------------------------------------


class _TfTree:
    """Every TF edge parent -> child: static edges as one pose, dynamic edges as a PoseTrack."""

    def __init__(self, source: _Source, topics: Iterable[str]) -> None:
        samples: dict[tuple[str, str], list[tuple[int, list[float], list[float]]]] = {}
        self.static: set[tuple[str, str]] = set()
        for topic in topics:
            if topic not in source.topics:
                continue
            msgtype = source.topics[topic][0]
            if msgtype not in TF_TYPES:
                raise RecordingError(f"{source.path}: {topic}: expected a TF message type, got {msgtype}")
            is_static = topic.endswith("_static")
            for _, _, raw in source.messages([topic]):
                for tf in source.decode(topic, raw).transforms:
                    edge = (_frame(tf.header.frame_id), _frame(tf.child_frame_id))
                    tr, rot = tf.transform.translation, tf.transform.rotation
                    samples.setdefault(edge, []).append(
                        (_stamp_ns(tf.header.stamp), [tr.x, tr.y, tr.z], [rot.x, rot.y, rot.z, rot.w])
                    )
                    if is_static:
                        self.static.add(edge)
        self.edges = {
            edge: _track(s, f"{source.path}: TF {edge[0]} -> {edge[1]}") for edge, s in samples.items()
        }
        self.frames = sorted({f for edge in self.edges for f in edge})

    def path(self, start: str, goal: str) -> list[tuple[str, str, bool]] | None:
        """Edges (parent, child, forward) from ``start`` to ``goal``, or None when not connected."""
        neighbours: dict[str, list[tuple[str, tuple[str, str, bool]]]] = {}
        for parent, child in self.edges:
            neighbours.setdefault(parent, []).append((child, (parent, child, True)))
            neighbours.setdefault(child, []).append((parent, (parent, child, False)))
        previous: dict[str, tuple[str, tuple[str, str, bool]] | None] = {start: None}
        queue = [start]
        while queue:
            node = queue.pop(0)
            if node == goal:
                steps = []
                while previous[node] is not None:
                    prev = previous[node]
                    assert prev is not None
                    steps.append(prev[1])
                    node = prev[0]
                return steps[::-1]
            for nxt, step in neighbours.get(node, []):
                if nxt not in previous:
                    previous[nxt] = (node, step)
                    queue.append(nxt)
        return None

    def lookup(self, parent: str, child: str, where: str) -> PoseTrack:
        """``parent_from_child`` at the stamps of the dynamic edges between them (statics composed)."""
        steps = self.path(parent, child)
        if steps is None:
            raise RecordingError(
                f"{where}: no TF chain from {parent!r} to {child!r}; "
                f"frames present: {', '.join(self.frames) or '(none)'}"
            )
        if len(steps) == 1 and steps[0][2]:
            return self.edges[(steps[0][0], steps[0][1])]  # the recorded samples, unchanged
        dynamic = [s for s in steps if (s[0], s[1]) not in self.static and len(self.edges[(s[0], s[1])]) > 1]
        if dynamic:
            first = [self.edges[(s[0], s[1])] for s in dynamic]
            lo = max(int(t.stamps_ns[0]) for t in first)
            hi = min(int(t.stamps_ns[-1]) for t in first)
            stamps = np.unique(np.concatenate([t.stamps_ns for t in first]))
            stamps = stamps[(stamps >= lo) & (stamps <= hi)]
        else:
            stamps = np.array(
                [max(int(self.edges[(s[0], s[1])].stamps_ns[-1]) for s in steps)], dtype=np.int64
            )
        total = np.repeat(np.eye(4)[None], len(stamps), axis=0)
        for p, c, forward in steps:
            track = self.edges[(p, c)]
            if (p, c) in self.static or len(track) == 1:
                mats = np.repeat(track.matrices()[-1:], len(stamps), axis=0)
            else:
                mats, _ = track.interpolate(stamps)
            total = total @ (mats if forward else np.linalg.inv(mats))
        quat = matrix_to_quat(total[:, :3, :3])
        return PoseTrack(stamps_ns=stamps.astype(np.int64), positions=total[:, :3, 3].copy(), quats_xyzw=quat)


def _frame(name: str) -> str:
    return str(name).lstrip("/")


# --- the reader --------------------------------------------------------------------------------


def _index_by_scan(
    source: _Source, topics: list[str], header: bool
) -> dict[str, tuple[NDArray[np.int64], list[Any]]]:
    """One pass over ``topics``: per topic, stamps (header or log) and keys ``(log_ns, ordinal)``,
    where the ordinal tells apart messages of one topic with equal log times."""
    stamps: dict[str, list[int]] = {t: [] for t in topics}
    keys: dict[str, list[Any]] = {t: [] for t in topics}
    previous: dict[str, tuple[int, int]] = {}
    for topic, log_ns, raw in source.messages(topics):
        last = previous.get(topic)
        ordinal = last[1] + 1 if last is not None and last[0] == log_ns else 0
        previous[topic] = (log_ns, ordinal)
        keys[topic].append((log_ns, ordinal))
        stamps[topic].append(_header_stamp_raw(raw, source.cdr) if header else log_ns)
    return {t: (np.asarray(stamps[t], dtype=np.int64), keys[t]) for t in topics}


def _intrinsics(source: _Source, config: RecordingConfig, width: int, height: int) -> CameraIntrinsics:
    if config.camera is not None:
        from vscli.recordings.tum import read_intrinsics

        return read_intrinsics(Path(config.camera))
    topic = _pick(source, config.camera_info_topics)
    if topic is None:
        if config.intrinsics_preset is not None:
            return PRESETS[config.intrinsics_preset]
        raise RecordingError(
            f"{source.path}: no camera_info topic: expected one of {', '.join(config.camera_info_topics)} "
            f"(or set intrinsics_preset); the recording has {_topic_list(source)}"
        )
    for _, _, raw in source.messages([topic]):
        msg = source.decode(topic, raw)
        k = np.asarray(getattr(msg, "k", None) if hasattr(msg, "k") else msg.K, dtype=np.float64).reshape(-1)
        d = np.asarray(getattr(msg, "d", None) if hasattr(msg, "d") else msg.D, dtype=np.float64).reshape(-1)
        where = f"{source.path}: {topic}"
        if len(k) != 9 or not np.all(np.isfinite(k)):
            raise RecordingError(f"{where}: expected a camera matrix K of 9 finite numbers")
        if k[0] == 0 or k[4] == 0:  # what drivers publish for a camera nobody calibrated
            raise RecordingError(
                f"{where}: K: expected a calibrated camera, got fx {k[0]:g}, fy {k[4]:g} (an uncalibrated "
                "driver's camera_info); give a camera.yaml instead (vscli track --camera FILE, or the "
                "recording key camera)"
            )
        model = str(getattr(msg, "distortion_model", "") or "")
        if model not in DISTORTION_MODELS and np.any(d != 0):
            # e.g. equidistant (fisheye, Kannala-Brandt): its 4 numbers are not OpenCV's k1 k2 p1 p2
            raise RecordingError(
                f"{where}: distortion_model: expected {' or '.join(DISTORTION_MODELS)} (OpenCV's model), "
                f"got {model!r}; give a camera.yaml of the rectified images instead (--camera)"
            )
        distortion = check_distortion(d.tolist(), where)
        w, h = int(msg.width) or width, int(msg.height) or height
        return check_intrinsics(
            CameraIntrinsics(
                fx=float(k[0]),
                fy=float(k[4]),
                cx=float(k[2]),
                cy=float(k[5]),
                width=w,
                height=h,
                distortion=distortion,
            ),
            where,
        )
    raise RecordingError(f"{source.path}: {topic}: no camera_info message")


@contextlib.contextmanager
def _frame_named(path: Path, index: int, stamp_ns: int) -> Iterator[None]:
    """A decoding error of one frame names the recording, the frame's index and stamp."""
    try:
        yield
    except RecordingError as err:
        text = str(err)
        if not text.startswith(str(path)):
            raise RecordingError(f"{path}: frame {index} ({format_stamp(stamp_ns)} s): {text}") from err
        raise


def _check_image_type(path: Path, topic: str, msgtype: str) -> None:
    """An image topic must hold sensor_msgs Image or CompressedImage; Foxglove's protobuf images
    (a `vscli export` or Foxglove SDK file) are named as such."""
    if msgtype in (IMAGE, COMPRESSED):
        return
    hint = (
        " (Foxglove's protobuf schemas, as the Foxglove SDK and `vscli export` write them, are for "
        "viewing; vscli reads ROS 1 / ROS 2 messages: track the sequence the file was made from)"
        if msgtype.startswith("foxglove.")
        else ""
    )
    raise RecordingError(f"{path}: {topic}: expected {IMAGE} or {COMPRESSED}, got {msgtype}{hint}")


def _check_image_stamps(stamps: NDArray[np.int64], where: str, header: bool) -> None:
    """check_increasing; for header stamps the error says how many are unset (0) and that the
    log times (``stamps: log``) can stand in for them."""
    try:
        check_increasing(stamps, where)
    except RecordingError as err:
        if not header:
            raise
        zero = int(np.count_nonzero(stamps == 0))
        unset = f"{zero} of {len(stamps)} header stamps are 0 (never set by the publisher); " if zero else ""
        raise RecordingError(
            f"{err}: {unset}header stamps are taken in the order the messages were logged; "
            "--set recording.stamps=log (dataset info: stamps=log) uses the log times instead"
        ) from err


def _stream(topic: str, msgtype: str, stamps: NDArray[np.int64]) -> dict[str, Any]:
    n = len(stamps)
    duration = float(stamps[-1] - stamps[0]) * 1e-9 if n > 1 else 0.0
    return {
        "source": f"{topic} ({msgtype})",
        "count": n,
        "start_s": float(stamps[0]) * 1e-9 if n else None,
        "duration_s": duration,
        "rate_hz": (n - 1) / duration if duration > 0 else None,
    }


def read_bag(path: Path, kind: str, config: RecordingConfig | None = None) -> Sequence:
    """Open a bag or MCAP file (``kind``: rosbag1, rosbag2, mcap) as a lazily loaded Sequence."""
    config = config or RecordingConfig()
    path = Path(path)
    source = _open_source(path, kind)
    rgb_topic = _require(source, config.rgb_topics, "colour image", "rgb_topics")
    rgb_type = source.topics[rgb_topic][0]
    _check_image_type(path, rgb_topic, rgb_type)
    depth_topic = _pick(source, config.depth_topics)
    indexes = source.index(
        [rgb_topic] if depth_topic is None else [rgb_topic, depth_topic], config.stamps == "header"
    )
    rgb_stamps, rgb_keys = indexes[rgb_topic]
    if len(rgb_stamps) == 0:
        raise RecordingError(f"{path}: {rgb_topic}: no messages")
    _check_image_stamps(rgb_stamps, f"{path}: {rgb_topic}", config.stamps == "header")
    metadata: dict[str, Any] = {
        "format": source.kind,
        "topics": {t: {"type": ty, "count": n} for t, (ty, n) in sorted(source.topics.items())},
        "streams": {"rgb": _stream(rgb_topic, rgb_type, rgb_stamps)},
    }
    stamps = rgb_stamps
    keep = np.arange(len(rgb_stamps))
    depth_keys: list[Any] | None = None
    depth_type = ""
    unmatched = 0
    if depth_topic is not None:
        depth_type = source.topics[depth_topic][0]
        _check_image_type(path, depth_topic, depth_type)
        d_stamps, d_keys = indexes[depth_topic]
        _check_image_stamps(d_stamps, f"{path}: {depth_topic}", config.stamps == "header")
        metadata["streams"]["depth"] = _stream(depth_topic, depth_type, d_stamps)
        ia, ib, missing = associate(rgb_stamps, d_stamps, config.tolerance_ns)
        dt = np.abs(rgb_stamps[ia] - d_stamps[ib]).astype(float) * 1e-6
        metadata["association"] = {
            "tolerance_s": config.tolerance_s,
            "matched": len(ia),
            "unmatched_rgb": len(missing),
            "unused_depth": len(d_stamps) - len(ib),
            "mean_dt_ms": float(dt.mean()) if len(dt) else None,
            "max_dt_ms": float(dt.max()) if len(dt) else None,
        }
        if len(ia) == 0:
            raise no_depth_paired(f"{path}: {depth_topic}", config.tolerance_s, rgb_stamps, d_stamps)
        unmatched = len(missing)
        keep = ia
        stamps = rgb_stamps[ia]
        depth_keys = [d_keys[j] for j in ib]
    sel_keys = [rgb_keys[j] for j in keep]

    expected: list[tuple[int, int]] = []  # the camera's size, once known

    def read_raw(i: int) -> tuple[bytes, bytes | None]:
        """Frame i's colour and depth messages as stored (on the thread that opened the file)."""
        raw = source.read(rgb_topic, sel_keys[i])
        if depth_keys is None:
            return raw, None
        assert depth_topic is not None  # (depth_keys are depth_topic's)
        return raw, source.read(depth_topic, depth_keys[i])

    def decode(i: int, raws: tuple[bytes, bytes | None]) -> Frame:
        """Frame i from its messages (:func:`read_raw`), on any thread."""
        raw, raw_d = raws
        with _frame_named(path, i, int(stamps[i])):
            rgb = decode_rgb(source.decode(rgb_topic, raw), rgb_type, rgb_topic)
        if expected and (rgb.shape[1], rgb.shape[0]) != expected[0]:
            raise RecordingError(
                f"{path}: {rgb_topic}: frame {i} ({int(stamps[i]) * 1e-9:.6f} s) is {rgb.shape[1]}x"
                f"{rgb.shape[0]}, expected {expected[0][0]}x{expected[0][1]} (camera_info)"
            )
        depth = None
        if raw_d is not None:
            assert depth_topic is not None
            with _frame_named(path, i, int(stamps[i])):
                depth = decode_depth(source.decode(depth_topic, raw_d), depth_type, depth_topic)
            if depth.shape != rgb.shape[:2]:
                raise RecordingError(
                    f"{path}: {depth_topic}: depth image is {depth.shape[1]}x{depth.shape[0]}, "
                    f"expected the colour image size {rgb.shape[1]}x{rgb.shape[0]} ({rgb_topic}): depth "
                    "must be registered to the colour camera (RealSense aligned_depth_to_color, "
                    "depth_registered)"
                )
        return Frame(stamp_ns=int(stamps[i]), rgb=rgb, depth_m=depth)

    def load(i: int) -> Frame:
        return decode(i, read_raw(i))

    first = load(0)  # (also makes the decoders the workers then share)
    compressed = COMPRESSED in (rgb_type, depth_type)
    h, w = first.rgb.shape[:2]
    small = [
        *config.camera_info_topics,
        *config.tf_topics,
        *([config.camera_pose_topic] if config.camera_pose_topic else []),
        config.object_pose_topic,
        config.camera_twist_topic,
        config.vd_true_topic,
        config.homography_topic,
    ]
    gt: _Source = _Prefetched(source, small)
    intrinsics = _intrinsics(gt, config, w, h)
    if (intrinsics.width, intrinsics.height) != (w, h):
        raise RecordingError(
            f"{path}: {rgb_topic}: image is {w}x{h}, "
            f"expected {intrinsics.width}x{intrinsics.height} ({config.camera or 'camera_info'})"
        )
    expected.append((w, h))
    camera_poses, object_poses, labels = _ground_truth(gt, config)
    if "camera_poses_missing" in labels:
        metadata["ground_truth_notes"] = {"camera_poses": labels.pop("camera_poses_missing")}
    for name, track in (("camera_poses", camera_poses), ("object_poses", object_poses)):
        if track is not None:
            metadata["streams"][name] = _stream(labels[name], "poses", track.stamps_ns)
    camera_twist = vd_true = None
    if config.camera_twist_topic in source.topics:
        camera_twist = _read_twist_topic(gt, config.camera_twist_topic)
        metadata["streams"]["camera_twist"] = _stream(
            config.camera_twist_topic, "twist", camera_twist.stamps_ns
        )
    if config.vd_true_topic in source.topics:
        vd_true = _read_twist_topic(gt, config.vd_true_topic)
        metadata["streams"]["vd_true"] = _stream(config.vd_true_topic, "twist", vd_true.stamps_ns)
    homographies = None
    if config.homography_topic in source.topics:
        homographies = _read_homographies(gt, config.homography_topic, stamps, config.tolerance_ns)
    return Sequence(
        name=path.stem if path.is_file() else path.name,
        intrinsics=intrinsics,
        stamps_ns=stamps,
        load_frame=load,
        # compressed images are decoded ahead on the workers (OpenCV's decoders release the
        # interpreter's lock); raw ones are mostly the interpreter's work, faster on one thread
        read_raw=read_raw if compressed else None,
        decode_raw=decode if compressed else None,
        camera_poses=camera_poses,
        object_poses=object_poses,
        camera_twist=camera_twist,
        homographies=homographies,
        vd_true=vd_true,
        source=path,
        unmatched_frames=unmatched,
        has_depth=depth_keys is not None,
        metadata=metadata,
    )


def _read_homographies(
    source: _Source, topic: str, stamps: NDArray[np.int64], tolerance_ns: int
) -> FloatArray:
    if source.topics[topic][0] != HOMOGRAPHY_TYPE:
        raise RecordingError(
            f"{source.path}: {topic}: expected {HOMOGRAPHY_TYPE}, got {source.topics[topic][0]}"
        )
    h_stamps, values = [], []
    for _, log_ns, raw in source.messages([topic]):
        data = np.asarray(source.decode(topic, raw).data, dtype=np.float64).reshape(-1)
        if len(data) != 9:
            raise RecordingError(f"{source.path}: {topic}: expected 9 values h00..h22, got {len(data)}")
        h_stamps.append(log_ns)
        values.append(data.reshape(3, 3))
    out = np.full((len(stamps), 3, 3), np.nan)
    if h_stamps:
        ia, ib, _ = associate(stamps, np.asarray(h_stamps, dtype=np.int64), tolerance_ns)
        out[ia] = np.asarray(values)[ib]
    return out


def _ground_truth(
    source: _Source, config: RecordingConfig
) -> tuple[PoseTrack | None, PoseTrack | None, dict[str, str]]:
    """Camera and object ground truth, and where each came from (a topic or a TF chain)."""
    labels: dict[str, str] = {}
    tree: _TfTree | None = None

    def tf() -> _TfTree:
        nonlocal tree
        if tree is None:
            tree = _TfTree(source, config.tf_topics)
        return tree

    camera: PoseTrack | None = None
    if config.camera_pose_topic is not None:
        if config.camera_pose_topic not in source.topics:
            raise RecordingError(
                f"{source.path}: camera_pose_topic {config.camera_pose_topic}: not in the recording; "
                f"it has {_topic_list(source)}"
            )
        camera = _read_pose_topic(source, config.camera_pose_topic)
        labels["camera_poses"] = config.camera_pose_topic
    elif any(t in source.topics for t in config.tf_topics):
        world = _frame(config.world_frame)
        for name in config.camera_frames:
            if tf().path(world, _frame(name)) is not None:
                camera = tf().lookup(world, _frame(name), str(source.path))
                labels["camera_poses"] = f"TF {world} -> {_frame(name)}"
                break
        else:  # TF is there but does not give the camera: say what it has instead of nothing
            children = {child for _, child in tf().edges}
            roots = sorted({parent for parent, _ in tf().edges} - children)
            labels["camera_poses_missing"] = (
                f"TF connects none of camera_frames ({', '.join(config.camera_frames)}) to world_frame "
                f"{world!r}; its frames: {', '.join(tf().frames) or '(none)'}, roots: "
                f"{', '.join(roots) or '(none)'} (--set world_frame=… camera_frames=[…])"
            )
    obj: PoseTrack | None = None
    if config.object_pose_topic in source.topics:
        obj = _read_pose_topic(source, config.object_pose_topic)
        labels["object_poses"] = config.object_pose_topic
    elif any(t in source.topics for t in config.tf_topics):
        world, name = _frame(config.world_frame), _frame(config.object_frame)
        if tf().path(world, name) is not None:
            obj = tf().lookup(world, name, str(source.path))
            labels["object_poses"] = f"TF {world} -> {name}"
    return camera, obj, labels


def read_poses(path: Path, source: str | tuple[str, str], config: RecordingConfig | None = None) -> PoseTrack:
    """Poses from a recording: ``source`` is a pose topic (PoseStamped, PoseWithCovarianceStamped,
    Odometry, TransformStamped) or a ``(parent, child)`` frame pair looked up in TF
    (``parent_from_child``, static transforms composed, dynamic ones interpolated). A TUM text
    file is read with :func:`vscli.recordings.read_pose_file`."""
    from vscli.recordings.io import detect_format

    config = config or RecordingConfig()
    kind, inner = detect_format(Path(path))
    if kind == "tum":
        from vscli.recordings.tum import read_pose_file

        if isinstance(source, tuple):
            raise RecordingError(f"{path}: a TUM folder has no TF; give a file name such as groundtruth.txt")
        return read_pose_file(inner / source)
    src = _open_source(inner, kind)
    try:
        if isinstance(source, tuple):
            return _TfTree(src, config.tf_topics).lookup(_frame(source[0]), _frame(source[1]), str(inner))
        if source not in src.topics:
            raise RecordingError(
                f"{inner}: pose topic {source}: not in the recording; it has {_topic_list(src)}"
            )
        return _read_pose_topic(src, source)
    finally:
        src.close()


# --- writing -----------------------------------------------------------------------------------


class _Writer(Protocol):
    ros1: bool

    def add(self, topic: str, msgtype: str) -> Any: ...

    def make(self, msgtype: str, **fields: Any) -> Any: ...

    def u8(self, data: NDArray[Any]) -> Any: ...

    def f64(self, data: Iterable[float]) -> Any: ...

    def write(self, handle: Any, log_ns: int, msg: Any, msgtype: str) -> None: ...

    def close(self) -> None: ...


class _RosbagsWriter:
    def __init__(self, path: Path, fmt: str, storage: str) -> None:
        from rosbags.typesys import Stores, get_typestore

        self.ros1 = fmt == "rosbag1"
        self.ts = get_typestore(Stores.ROS1_NOETIC if self.ros1 else Stores.ROS2_HUMBLE)
        if self.ros1:
            from rosbags.typesys import get_types_from_msg

            # the Noetic store lacks tf2_msgs; its definition is this one line
            self.ts.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms", TF_TYPES[0]))
            from rosbags.rosbag1 import Writer as Writer1

            self.writer: Any = Writer1(path)
        else:
            from rosbags.rosbag2 import StoragePlugin
            from rosbags.rosbag2 import Writer as Writer2

            plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
            self.writer = Writer2(path, version=9, storage_plugin=plugin)
        self.writer.open()

    def add(self, topic: str, msgtype: str) -> Any:
        return self.writer.add_connection(topic, msgtype, typestore=self.ts)

    def make(self, msgtype: str, **fields: Any) -> Any:
        return self.ts.types[msgtype](**fields)

    def u8(self, data: NDArray[Any]) -> Any:
        return np.ascontiguousarray(data).view(np.uint8).reshape(-1)

    def f64(self, data: Iterable[float]) -> Any:
        return np.asarray(list(data), dtype=np.float64)

    def write(self, handle: Any, log_ns: int, msg: Any, msgtype: str) -> None:
        raw = self.ts.serialize_ros1(msg, msgtype) if self.ros1 else self.ts.serialize_cdr(msg, msgtype)
        self.writer.write(handle, log_ns, raw)

    def close(self) -> None:
        self.writer.close()


class _McapWriter:
    def __init__(self, path: Path) -> None:
        from mcap.writer import CompressionType
        from mcap_ros2.writer import Writer
        from rosbags.typesys import Stores, get_typestore

        self.ros1 = False
        self.ts = get_typestore(Stores.ROS2_HUMBLE)
        self.file = open(path, "wb")  # noqa: SIM115 - closed in close()
        # LZ4: 3-4x faster to decompress than zstd at a similar ratio on images
        self.writer = Writer(self.file, compression=CompressionType.LZ4)
        # the ros2 writer keeps its mcap writer as _writer; metadata has no other way in
        self.writer._writer.add_metadata(VSCLI_METADATA, {"stamps": "log_time=header", "writer": "vscli"})
        self.schemas: dict[str, Any] = {}

    def add(self, topic: str, msgtype: str) -> Any:
        if msgtype not in self.schemas:
            text = self.ts.generate_msgdef(msgtype, ros_version=2)[0]
            self.schemas[msgtype] = self.writer.register_msgdef(msgtype, text)
        return (topic, self.schemas[msgtype])

    def make(self, msgtype: str, **fields: Any) -> Any:
        return fields

    def u8(self, data: NDArray[Any]) -> Any:
        return np.ascontiguousarray(data).tobytes()

    def f64(self, data: Iterable[float]) -> Any:
        return [float(x) for x in data]

    def write(self, handle: Any, log_ns: int, msg: Any, msgtype: str) -> None:
        topic, schema = handle
        self.writer.write_message(topic, schema, msg, log_time=log_ns, publish_time=log_ns)

    def close(self) -> None:
        self.writer.finish()
        self.file.close()


def _header(w: _Writer, stamp_ns: int, frame_id: str) -> Any:
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    stamp = w.make("builtin_interfaces/msg/Time", sec=sec, nanosec=nsec)
    if w.ros1:
        return w.make("std_msgs/msg/Header", seq=0, stamp=stamp, frame_id=frame_id)
    return w.make("std_msgs/msg/Header", stamp=stamp, frame_id=frame_id)


def _image(w: _Writer, stamp_ns: int, frame_id: str, arr: NDArray[Any], encoding: str) -> Any:
    h, width = arr.shape[:2]
    step = (
        int(arr.strides[0])
        if arr.flags.c_contiguous
        else width * arr.itemsize * (arr.shape[2] if arr.ndim == 3 else 1)
    )
    return w.make(
        IMAGE,
        header=_header(w, stamp_ns, frame_id),
        height=h,
        width=width,
        encoding=encoding,
        is_bigendian=0,
        step=step,
        data=w.u8(arr),
    )


def _camera_info(w: _Writer, stamp_ns: int, frame_id: str, intr: CameraIntrinsics) -> Any:
    k = [intr.fx, 0.0, intr.cx, 0.0, intr.fy, intr.cy, 0.0, 0.0, 1.0]
    r = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
    p = [intr.fx, 0.0, intr.cx, 0.0, 0.0, intr.fy, intr.cy, 0.0, 0.0, 0.0, 1.0, 0.0]
    roi = w.make(
        "sensor_msgs/msg/RegionOfInterest", x_offset=0, y_offset=0, height=0, width=0, do_rectify=False
    )
    names = ("D", "K", "R", "P") if w.ros1 else ("d", "k", "r", "p")
    arrays = dict(zip(names, (w.f64(intr.distortion), w.f64(k), w.f64(r), w.f64(p)), strict=True))
    return w.make(
        CAMERA_INFO,
        header=_header(w, stamp_ns, frame_id),
        height=intr.height,
        width=intr.width,
        distortion_model="plumb_bob",
        binning_x=0,
        binning_y=0,
        roi=roi,
        **arrays,
    )


def _vec3(w: _Writer, v: Iterable[float]) -> Any:
    x, y, z = (float(c) for c in v)
    return w.make("geometry_msgs/msg/Vector3", x=x, y=y, z=z)


def _quat(w: _Writer, q: Iterable[float]) -> Any:
    x, y, z, qw = (float(c) for c in q)
    return w.make("geometry_msgs/msg/Quaternion", x=x, y=y, z=z, w=qw)


def _pose_stamped(w: _Writer, stamp_ns: int, frame_id: str, p: FloatArray, q: FloatArray) -> Any:
    x, y, z = (float(c) for c in p)
    pose = w.make(
        "geometry_msgs/msg/Pose",
        position=w.make("geometry_msgs/msg/Point", x=x, y=y, z=z),
        orientation=_quat(w, q),
    )
    return w.make("geometry_msgs/msg/PoseStamped", header=_header(w, stamp_ns, frame_id), pose=pose)


def _tf(w: _Writer, stamp_ns: int, parent: str, child: str, p: FloatArray, q: FloatArray) -> Any:
    transform = w.make("geometry_msgs/msg/Transform", translation=_vec3(w, p), rotation=_quat(w, q))
    stamped = w.make(
        "geometry_msgs/msg/TransformStamped",
        header=_header(w, stamp_ns, parent),
        child_frame_id=child,
        transform=transform,
    )
    return w.make("tf2_msgs/msg/TFMessage", transforms=[stamped])


def _twist(w: _Writer, stamp_ns: int, frame_id: str, v: FloatArray) -> Any:
    twist = w.make("geometry_msgs/msg/Twist", linear=_vec3(w, v[:3]), angular=_vec3(w, v[3:]))
    return w.make("geometry_msgs/msg/TwistStamped", header=_header(w, stamp_ns, frame_id), twist=twist)


def _homography(w: _Writer, h: FloatArray) -> Any:
    dims = [
        w.make("std_msgs/msg/MultiArrayDimension", label="row", size=3, stride=9),
        w.make("std_msgs/msg/MultiArrayDimension", label="col", size=3, stride=3),
    ]
    layout = w.make("std_msgs/msg/MultiArrayLayout", dim=dims, data_offset=0)
    return w.make(HOMOGRAPHY_TYPE, layout=layout, data=w.f64(np.asarray(h, dtype=np.float64).reshape(-1)))


def write_bag(
    seq: Sequence,
    path: Path,
    fmt: str,
    *,
    progress: Callable[[int, int], None] | None = None,
    storage: str = "sqlite3",
) -> None:
    """Write ``seq`` as a bag at ``path`` (``fmt``: mcap, rosbag2, rosbag1), topics named by the
    first entries of :class:`RecordingConfig`'s defaults; log time = header stamp everywhere.

    Colour rgb8, depth 32FC1 metres (NaN = none), camera_info per frame, camera poses on ``/tf``
    (world -> camera frame), object poses PoseStamped, twists TwistStamped, homographies
    Float64MultiArray (9 values, row-major, stamped by log time).
    """
    cfg = RecordingConfig()
    cam_frame, world = cfg.camera_frames[0], cfg.world_frame
    writer: _Writer = _McapWriter(path) if fmt == "mcap" else _RosbagsWriter(path, fmt, storage)
    try:
        h_rgb = writer.add(cfg.rgb_topics[0], IMAGE)
        h_depth = writer.add(cfg.depth_topics[0], IMAGE) if seq.has_depth else None
        h_info = writer.add(cfg.camera_info_topics[0], CAMERA_INFO)
        events: list[tuple[int, int, int]] = [(int(t), 0, i) for i, t in enumerate(seq.stamps_ns)]
        tracks: dict[int, Any] = {}
        if seq.camera_poses is not None:
            tracks[1] = (writer.add(cfg.tf_topics[0], "tf2_msgs/msg/TFMessage"), seq.camera_poses)
        if seq.object_poses is not None:
            tracks[2] = (writer.add(cfg.object_pose_topic, "geometry_msgs/msg/PoseStamped"), seq.object_poses)
        if seq.camera_twist is not None:
            tracks[3] = (
                writer.add(cfg.camera_twist_topic, "geometry_msgs/msg/TwistStamped"),
                seq.camera_twist,
            )
        if seq.vd_true is not None:
            tracks[4] = (writer.add(cfg.vd_true_topic, "geometry_msgs/msg/TwistStamped"), seq.vd_true)
        if seq.homographies is not None:
            tracks[5] = (writer.add(cfg.homography_topic, HOMOGRAPHY_TYPE), seq.homographies)
        for kind, (_, track) in tracks.items():
            if kind == 5:
                events.extend((int(seq.stamps_ns[i]), 5, i) for i in range(len(seq)))
            else:
                events.extend((int(t), kind, i) for i, t in enumerate(track.stamps_ns))
        events.extend((int(t), 6, i) for i, t in enumerate(seq.stamps_ns))
        # the small messages first, then the images: the ground truth then sits in the first
        # chunks of MCAP and ROS 1 files, so reading it does not decompress the image chunks
        events.sort(key=lambda e: (e[1] == 0, e))
        n, done = len(seq), 0
        for stamp, kind, i in events:
            if kind == 6:
                info = _camera_info(writer, stamp, cam_frame, seq.intrinsics)
                writer.write(h_info, stamp, info, CAMERA_INFO)
                continue
            if kind == 0:
                frame = seq.frame(i)
                writer.write(
                    h_rgb,
                    stamp,
                    _image(writer, stamp, cam_frame, np.ascontiguousarray(frame.rgb), "rgb8"),
                    IMAGE,
                )
                if h_depth is not None:
                    if frame.depth_m is None:
                        raise RecordingError(f"{seq.name}: frame {i}: expected a depth image (has_depth)")
                    depth = np.ascontiguousarray(frame.depth_m, dtype=np.float32)
                    writer.write(h_depth, stamp, _image(writer, stamp, cam_frame, depth, "32FC1"), IMAGE)
                done += 1
                if progress is not None:
                    progress(done, n)
                continue
            handle, track = tracks[kind]
            if kind == 1:
                msg = _tf(writer, stamp, world, cam_frame, track.positions[i], track.quats_xyzw[i])
                writer.write(handle, stamp, msg, "tf2_msgs/msg/TFMessage")
            elif kind == 2:
                msg = _pose_stamped(writer, stamp, world, track.positions[i], track.quats_xyzw[i])
                writer.write(handle, stamp, msg, "geometry_msgs/msg/PoseStamped")
            elif kind in (3, 4):
                writer.write(
                    handle,
                    stamp,
                    _twist(writer, stamp, cam_frame, track.twists[i]),
                    "geometry_msgs/msg/TwistStamped",
                )
            elif np.all(np.isfinite(track[i])):
                writer.write(handle, stamp, _homography(writer, track[i]), HOMOGRAPHY_TYPE)
    finally:
        writer.close()
