"""Sequences for the tracking tests: real photographs rendered by vscli's own renderer along
camera paths chosen here (exact ground truth: homographies and 3D points from the poses)."""

from __future__ import annotations

from collections.abc import Sequence as Seq

import numpy as np
from numpy.typing import NDArray

from vscli.geometry import invert_pose, tq_from_pose
from vscli.recordings.sequence import Frame, PoseTrack, Sequence, Target
from vscli.scene.config import DefectsConfig, SceneConfig, TargetConfig
from vscli.scene.synth import build_scene

FloatArray = NDArray[np.float64]


def camera_path(offsets_m: Seq[tuple[float, float, float]], distance_m: float = 0.5) -> FloatArray:
    """world_from_camera (N, 4, 4): the camera at ``(0, 0, -distance) + offset``, looking along +z
    (the target, at the world origin, faces it)."""
    poses = []
    for dx, dy, dz in offsets_m:
        pose = np.eye(4)
        pose[:3, 3] = (dx, dy, -distance_m + dz)
        poses.append(pose)
    return np.stack(poses)


def rendered_sequence(
    world_from_camera: FloatArray,
    *,
    defects: DefectsConfig | None = None,
    texture: str = "builtin",
    width_m: float = 0.2,
    fps: float = 30.0,
    seed: int = 0,
    depth: bool = True,
) -> Sequence:
    """A Sequence rendered frame by frame (lazily) with the object static at the world origin."""
    cfg = SceneConfig(
        seed=seed,
        target=TargetConfig(texture=texture, width_m=width_m),
        defects=defects if defects is not None else DefectsConfig.off(),
    )
    scene = build_scene(cfg)
    renderer = scene.renderer
    n = len(world_from_camera)
    stamps = np.round(np.arange(n) / fps * 1e9).astype(np.int64)
    obj = np.eye(4)
    homographies = np.stack([renderer.homography(world_from_camera[k], obj) for k in range(n)])

    def load(k: int) -> Frame:
        out = renderer.render(world_from_camera[k], obj, k / fps, rng=np.random.default_rng([seed, k]))
        return Frame(stamp_ns=int(stamps[k]), rgb=out.rgb, depth_m=out.depth_m if depth else None)

    t, q = tq_from_pose(world_from_camera)
    t_obj, q_obj = tq_from_pose(np.repeat(obj[None], n, axis=0))
    return Sequence(
        name="test",
        intrinsics=cfg.camera.intrinsics(),
        stamps_ns=stamps,
        load_frame=load,
        camera_poses=PoseTrack(stamps, t, q),
        object_poses=PoseTrack(stamps.copy(), t_obj, q_obj),
        target=scene.target,
        homographies=homographies,
        has_depth=depth,
    )


def true_points(sequence: Sequence, target: Target, k: int) -> FloatArray:
    """Exact 3D features (n, 3), camera frame, m, of frame k."""
    from vscli.tracking.metrics import target_points_object

    assert sequence.camera_poses is not None
    cam_from_obj = invert_pose(sequence.camera_poses.matrices()[k])
    pts = target_points_object(target, target.features_px)
    return pts @ cam_from_obj[:3, :3].T + cam_from_obj[:3, 3]
