"""Synthesise a whole RGB-D sequence with ground truth from a :class:`SceneConfig`.

Ground truth per frame k (time ``t_k = k T``, ``T = 1/fps``): camera pose ``world_from_camera``,
object pose ``world_from_object``, the homography target -> frame, and the true relative twist
``v_d`` of MODEL.md section 4: the constant body twist that moves ``object_from_camera`` from
``t_k`` to ``t_{k+1}`` (exact under zero-order hold), minus the commanded camera twist when
``camera_motion.commanded`` is on (then ``v_c`` is the camera's own per-period body twist in the
world). Frames are rendered lazily and deterministically per index.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import cv2
import numpy as np
from numpy.typing import NDArray

from vscli.errors import ConfigError
from vscli.geometry import body_twist_between, invert_pose, tq_from_pose
from vscli.recordings.sequence import Frame, PoseTrack, Sequence, Target, TwistTrack
from vscli.scene.config import SceneConfig
from vscli.scene.motion import CameraMotion, ObjectMotion, make_camera_motion, make_object_motion, poses_at
from vscli.scene.render import Renderer
from vscli.scene.target import build_target

__all__ = ["Scene", "build_scene", "make_renderer", "synthesise", "synthesise_to"]

ProgressCallback = Callable[[int, int], None]

# independent random streams drawn from the scene seed
_STREAM_CAMERA, _STREAM_OBJECT, _STREAM_FRAME = 1, 2, 3


@dataclass(frozen=True)
class Scene:
    """A built scene: its target, renderer and motions (what the closed-loop simulation reuses)."""

    config: SceneConfig
    target: Target
    renderer: Renderer
    camera_motion: CameraMotion
    object_motion: ObjectMotion


def _background(config: SceneConfig) -> NDArray[np.uint8] | str | None:
    spec = config.background.texture
    if spec == "noise":
        return "noise"
    if spec == "none":
        return None
    path = Path(spec)
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR) if path.is_file() else None
    if bgr is None:
        raise ConfigError(f"{path}: background.texture: expected 'noise', 'none' or a readable image file")
    return np.ascontiguousarray(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))


def make_renderer(config: SceneConfig, target: Target | None = None) -> Renderer:
    """The :class:`Renderer` of a scene (its target built from the config unless given)."""
    target = build_target(config.target) if target is None else target
    wall = np.eye(4)
    wall[2, 3] = config.background.distance_m
    return Renderer(
        config.camera.intrinsics(),
        target,
        config.defects,
        _background(config),
        seed=config.seed,
        world_from_background=wall,
        background_size_m=config.background.size_m,
    )


def build_scene(config: SceneConfig) -> Scene:
    """Target, renderer and seeded motions of a scene. The object starts at the world origin."""
    target = build_target(config.target)
    return Scene(
        config=config,
        target=target,
        renderer=make_renderer(config, target),
        camera_motion=make_camera_motion(
            config.camera_motion, np.random.default_rng([config.seed, _STREAM_CAMERA])
        ),
        object_motion=make_object_motion(
            config.object_motion, np.random.default_rng([config.seed, _STREAM_OBJECT])
        ),
    )


def _pose_track(stamps_ns: NDArray[np.int64], poses: NDArray[np.float64]) -> PoseTrack:
    t, q = tq_from_pose(poses)
    return PoseTrack(stamps_ns.copy(), t, q)


def synthesise(config: SceneConfig, *, progress: ProgressCallback | None = None) -> Sequence:
    """An in-memory :class:`Sequence` of the scene; frame ``i`` is rendered when loaded.

    ``progress(done, total)`` is called while the ground truth is computed.
    """
    scene = build_scene(config)
    n = config.n_frames
    period = 1.0 / config.fps
    times = np.arange(n + 1) * period  # one extra sample closes the last period
    stamps_ns = round(config.start_time_s * 1e9) + np.round(times[:n] * 1e9).astype(np.int64)
    world_from_camera = poses_at(scene.camera_motion, times)
    world_from_object = poses_at(scene.object_motion, times)
    if progress is not None:
        progress(0, n)
    object_from_camera = invert_pose(world_from_object) @ world_from_camera
    relative = np.zeros((n, 6))
    commanded = np.zeros((n, 6))
    for k in range(n):
        relative[k] = body_twist_between(object_from_camera[k], object_from_camera[k + 1], period)
        if config.camera_motion.commanded:
            commanded[k] = body_twist_between(world_from_camera[k], world_from_camera[k + 1], period)
        if progress is not None and (k + 1) % 50 == 0:
            progress(k + 1, n)
    homographies = np.stack(
        [scene.renderer.homography(world_from_camera[k], world_from_object[k]) for k in range(n)]
    )
    if progress is not None:
        progress(n, n)
    renderer = scene.renderer
    cam, obj = world_from_camera[:n], world_from_object[:n]
    lens = None
    if config.camera.intrinsics().distorted:
        from vscli.scene.lens import Lens

        lens = Lens(config.camera.intrinsics())

    def load_frame(index: int) -> Frame:
        if not 0 <= index < n:
            raise IndexError(f"frame {index}: expected 0 <= index < {n}")
        rng = np.random.default_rng([config.seed, _STREAM_FRAME, index])
        out = renderer.render(cam[index], obj[index], float(times[index]), relative[index], rng=rng)
        if lens is not None:  # ground-truth homographies stay those of the ideal pinhole
            depth = None if out.depth_m is None else lens.depth(out.depth_m)
            return Frame(stamp_ns=int(stamps_ns[index]), rgb=lens.rgb(out.rgb), depth_m=depth)
        return Frame(stamp_ns=int(stamps_ns[index]), rgb=out.rgb, depth_m=out.depth_m)

    return Sequence(
        name=config.name,
        intrinsics=config.camera.intrinsics(),
        stamps_ns=stamps_ns,
        load_frame=load_frame,
        camera_poses=_pose_track(stamps_ns, cam),
        object_poses=_pose_track(stamps_ns, obj),
        camera_twist=TwistTrack(stamps_ns.copy(), commanded) if config.camera_motion.commanded else None,
        target=scene.target,
        homographies=homographies,
        vd_true=TwistTrack(stamps_ns.copy(), relative - commanded),
        source=None,
        has_depth=True,
    )


def synthesise_to(
    config: SceneConfig,
    out: Path,
    fmt: Literal["tum", "mcap", "rosbag2", "rosbag1"] = "tum",
    *,
    progress: ProgressCallback | None = None,
    inputs: Iterable[Path] = (),
) -> dict[str, Any]:
    """Render the scene into the run folder ``out`` as ``fmt`` (with config.resolved.yaml, meta.json,
    summary.json), atomically: a failure leaves ``out`` as it was. Returns the summary."""
    from vscli.recordings import write_sequence
    from vscli.recordings.io import check_write_format
    from vscli.runs import run_folder, write_json

    # JPEG colour is a TUM folder's (the default); bags and MCAP files store raw images, so their
    # resolved config says null, and a quality asked for them is refused before any frame is made
    if fmt != "tum" and "jpeg_quality" not in config.model_fields_set:
        config = config.model_copy(update={"jpeg_quality": None})
    jpeg_quality = config.jpeg_quality
    check_write_format(fmt, jpeg_quality)
    seq = synthesise(config)
    vd = seq.vd_true.twists if seq.vd_true is not None else np.zeros((0, 6))
    summary: dict[str, Any] = {
        "name": config.name,
        "format": fmt,
        "frames": len(seq),
        "fps": config.fps,
        "duration_s": len(seq) / config.fps,
        "width": config.camera.width,
        "height": config.camera.height,
        "camera_motion": config.camera_motion.kind,
        "object_motion": config.object_motion.kind,
        "commanded": config.camera_motion.commanded,
        "vd_true_rms": {
            "linear_mps": float(np.sqrt(np.mean(np.sum(vd[:, :3] ** 2, axis=1)))) if len(vd) else 0.0,
            "angular_radps": float(np.sqrt(np.mean(np.sum(vd[:, 3:] ** 2, axis=1)))) if len(vd) else 0.0,
        },
    }
    with run_folder(
        Path(out), command="dataset synth", config=config, inputs=inputs, seed=config.seed
    ) as run:
        write_sequence(
            seq,
            run.path,
            fmt,
            progress=progress,
            png_compression=config.png_compression,
            jpeg_quality=jpeg_quality,
        )
        write_json(run.file("summary.json"), summary)
    return summary
