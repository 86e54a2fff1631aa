"""The public names the closed loop, the batch runner and users rely on."""

from __future__ import annotations

import inspect

import vscli.tracking as tracking
from vscli.config.kinds import config_kind


def test_public_names_exist() -> None:
    for name in tracking.__all__:
        assert getattr(tracking, name) is not None, name


def test_tracker_and_run_signatures() -> None:
    assert list(inspect.signature(tracking.Tracker).parameters) == ["target", "intrinsics", "config"]
    assert list(inspect.signature(tracking.Tracker.step).parameters) == ["self", "frame"]
    assert list(inspect.signature(tracking.run_tracking).parameters) == ["config", "out", "progress"]
    assert list(inspect.signature(tracking.lift_features).parameters)[:4] == [
        "pixels",
        "depth_m",
        "intrinsics",
        "region_polygon_px",
    ]
    fields = set(tracking.FrameTrack.__dataclass_fields__)
    assert {
        "stamp_ns",
        "H",
        "ok",
        "zncc",
        "iterations",
        "time_ms",
        "reinitialised",
        "pixels",
        "points",
        "valid",
    } <= fields


def test_track_kind_is_registered_and_every_field_documented() -> None:
    cls = config_kind("track")
    assert cls is tracking.TrackConfig
    for model in (cls, tracking.KeypointConfig, tracking.LiftConfig):
        for name, info in model.model_fields.items():
            assert info.description, f"{model.__name__}.{name} has no description"
