"""Workload caps: how much work one config may ask for, checked before anything is allocated.

A config that asks for more than a cap is refused with one line naming the keys, the numbers and
the environment variable that raises the cap. The caps are generous for the paper's experiments
(30 Hz vision, 1 kHz joint loop, 640x480 frames, tens of seconds) and stop a typo such as
``duration_s=1e5`` or ``control_rate_hz=1e9`` from filling the memory or running for days.

| cap | default | raised by |
|---|---|---|
| pixels per frame (``width`` x ``height``; a search window) | 16,777,216 | ``VSCLI_MAX_PIXELS`` |
| frames or vision periods (``duration_s`` x ``fps``) | 100,000 | ``VSCLI_MAX_FRAMES`` |
| low-level steps (``duration_s`` x ``robot.control_rate_hz``) | 20,000,000 | ``VSCLI_MAX_STEPS`` |
| runs per sweep (grid x zip x seeds) | 10,000 | ``VSCLI_MAX_RUNS`` |
"""

from __future__ import annotations

import math
import os
from typing import Any

from vscli.errors import ConfigError

__all__ = ["CAPS", "cap", "check_count", "workload_problem"]

CAPS: dict[str, tuple[str, int]] = {
    "pixels": ("VSCLI_MAX_PIXELS", 4096 * 4096),
    "frames": ("VSCLI_MAX_FRAMES", 100_000),
    "steps": ("VSCLI_MAX_STEPS", 20_000_000),
    "runs": ("VSCLI_MAX_RUNS", 10_000),
}


def cap(name: str) -> int:
    """The cap called ``name`` (a key of :data:`CAPS`), raised by its environment variable."""
    env, default = CAPS[name]
    raw = os.environ.get(env, "").strip()
    if not raw:
        return default
    try:
        value = int(float(raw))
    except (ValueError, OverflowError) as err:
        raise ConfigError(f"{env}={raw}: expected a whole number") from err
    if value < 1:
        raise ConfigError(f"{env}={raw}: expected a whole number >= 1")
    return value


def _too_many(what: str, count: float, formula: str, name: str) -> str:
    env, _ = CAPS[name]
    shown = f"{count:,.0f}" if count < 1e15 else f"{count:.3g}"
    return f"expected at most {cap(name):,} {what}, got {formula} = {shown} (set {env} to raise the cap)"


def check_count(what: str, count: int, formula: str, name: str, origin: str) -> None:
    """Raise :class:`ConfigError` when ``count`` exceeds the cap ``name``."""
    if count > cap(name):
        raise ConfigError(f"{origin}: {_too_many(what, count, formula, name)}")


def workload_problem(config: Any) -> str | None:
    """What is wrong with the workload of one config section, or None.

    Read by key names, so every kind gets the same caps: ``width`` and ``height`` (pixels per
    frame), ``search_radius_px`` (the pixels of an exhaustive search window), ``duration_s`` and
    ``fps`` (frames or vision periods), ``duration_s`` and
    ``robot.control_rate_hz`` (low-level steps).
    """
    width, height = getattr(config, "width", None), getattr(config, "height", None)
    if isinstance(width, int) and isinstance(height, int) and width * height > cap("pixels"):
        return _too_many("pixels per frame", width * height, f"width {width} x height {height}", "pixels")
    radius = getattr(config, "search_radius_px", None)
    if isinstance(radius, (int, float)) and (2 * radius + 1) ** 2 > cap("pixels"):
        side = 2 * radius + 1
        return _too_many(
            "pixels searched per frame", side**2, f"(2 x search_radius_px {radius:g} + 1)^2", "pixels"
        )
    duration = getattr(config, "duration_s", None)
    if not isinstance(duration, (int, float)) or not math.isfinite(duration):
        return None
    fps = getattr(config, "fps", None)
    if isinstance(fps, (int, float)) and duration * fps > cap("frames"):
        return _too_many(
            "frames (vision periods)", duration * fps, f"duration_s {duration:g} x fps {fps:g}", "frames"
        )
    rate = getattr(getattr(config, "robot", None), "control_rate_hz", None)
    if isinstance(rate, (int, float)) and duration * rate > cap("steps"):
        return _too_many(
            "low-level control steps",
            duration * rate,
            f"duration_s {duration:g} x robot.control_rate_hz {rate:g}",
            "steps",
        )
    return None
