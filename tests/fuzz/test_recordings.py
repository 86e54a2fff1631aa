"""Numbers read from a recording can be trusted: damage is reported, never read as data (issue 13)."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from vscli.errors import RecordingError
from vscli.recordings import open_sequence

from .helpers import assert_one_error, invoke, tree_hash


def _silently_damaged_copy(mcap: Path, out: Path) -> Path:
    """A copy of ``mcap`` with one byte of a chunk changed so that LZ4 still decompresses it (to
    different bytes): only the chunk's CRC can tell."""
    import lz4.frame
    from mcap.data_stream import ReadDataStream
    from mcap.reader import make_reader
    from mcap.records import Chunk

    data = bytearray(mcap.read_bytes())
    with open(mcap, "rb") as handle:
        index = make_reader(handle).get_summary().chunk_indexes[0]  # type: ignore[union-attr]
        handle.seek(index.chunk_start_offset + 9)
        chunk = Chunk.read(ReadDataStream(handle))
    body = bytes(chunk.data)
    start = index.chunk_start_offset + index.chunk_length - index.compressed_size
    original = lz4.frame.decompress(body)
    for offset in range(len(body) // 2, len(body)):
        trial = bytearray(body)
        trial[offset] ^= 0x55
        try:
            changed = lz4.frame.decompress(bytes(trial))
        except RuntimeError:
            continue
        if len(changed) == len(original) and changed != original:
            data[start + offset] ^= 0x55
            out.write_bytes(bytes(data))
            return out
    pytest.fail("no byte of the chunk could be changed without breaking the LZ4 frame")


def test_mcap_chunk_crc_mismatch_is_reported(tiny_mcap: Path, tmp_path: Path) -> None:
    damaged = _silently_damaged_copy(tiny_mcap, tmp_path / "damaged.mcap")
    with pytest.raises(RecordingError, match="CRC mismatch"):
        seq = open_sequence(damaged)
        for i in range(len(seq)):
            seq.frame(i)
    before = tree_hash(damaged)
    code, _, err = invoke("track", damaged, "--out", tmp_path / "run")
    assert_one_error(code, err, str(damaged))
    assert tree_hash(damaged) == before and not (tmp_path / "run").exists()


def test_an_intact_mcap_reads_every_frame(tiny_mcap: Path) -> None:
    seq = open_sequence(tiny_mcap)
    assert all(seq.frame(i).rgb.shape == (120, 160, 3) for i in range(len(seq)))


@pytest.mark.parametrize("stamp", ["1e300", "99999999999.0", "inf", "nan"])
@pytest.mark.parametrize("table", ["rgb.txt", "groundtruth.txt"])
def test_stamps_that_do_not_fit_int64_ns_are_refused(tiny: Path, table: str, stamp: str) -> None:
    path = tiny / "seq" / table
    lines = path.read_text().splitlines()
    first = next(i for i, line in enumerate(lines) if line and not line.startswith("#"))
    lines[first] = " ".join([stamp, *lines[first].split()[1:]])
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(RecordingError, match="int64 nanoseconds"):
        open_sequence(tiny / "seq")


def test_nan_in_a_pose_table_is_refused(tiny: Path) -> None:
    path = tiny / "seq" / "groundtruth.txt"
    lines = path.read_text().splitlines()
    first = next(i for i, line in enumerate(lines) if line and not line.startswith("#"))
    parts = lines[first].split()
    parts[2] = "nan"
    lines[first] = " ".join(parts)
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(RecordingError, match="finite"):
        open_sequence(tiny / "seq")
    shutil.rmtree(tiny)


def test_nan_in_a_replayed_trajectory_is_refused(tmp_path: Path) -> None:
    from vscli.errors import ConfigError
    from vscli.scene.motion import read_tum_poses

    path = tmp_path / "traj.txt"
    path.write_text("0 0 0 0 0 0 0 1\n0.1 nan 0 0 0 0 0 1\n0.2 0 0 0 0 0 0 1\n")
    with pytest.raises(ConfigError, match="row 2: expected finite numbers"):
        read_tum_poses(path)
    path.write_text("0 0 0 0 0 0 0 1\n1e300 0 0 0 0 0 0 1\n")
    with pytest.raises(ConfigError, match="row 2"):
        read_tum_poses(path)


@pytest.mark.parametrize(
    ("template", "why"),
    [
        ([[10, 10], [100, 100], [100, 10], [10, 100]], "edges 0 and 2 intersect"),  # a bow tie
        ([[10, 10], [50, 10], [90, 10]], "non-zero area"),
        ([[10, 10], [90, 10], [50, 50], [90, 90], [10, 90], [50, 50]], "intersect"),  # touches itself
    ],
)
def test_self_intersecting_templates_are_refused(tiny: Path, template: list, why: str) -> None:
    import yaml

    from vscli.config import load_config
    from vscli.errors import ConfigError, TargetError
    from vscli.recordings import load_target
    from vscli.scene.config import SceneConfig

    path = tiny / "seq" / "target.yaml"
    data = yaml.safe_load(path.read_text())
    data["template"] = template
    data.pop("features", None)
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(TargetError, match=why):
        load_target(path)
    if "area" not in why:  # a zero-area scene template is refused when the target is built
        with pytest.raises(ConfigError, match=why):
            load_config(SceneConfig, data={"target": {"template": template}})
