"""``vscli dataset info``."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Any

import typer

from vscli.cli.common import SetOption, user_errors


def _rate(value: float | None) -> str:
    return f"{value:.2f} Hz" if value else "-"


def _render(info: dict[str, Any]) -> list[str]:
    w, h = info["resolution"]
    intr = info["intrinsics"]
    lines = [
        f"{info['path']}  ({info['format']})",
        f"frames        {info['frames']} at {_rate(info['rate_hz'])} over {info['duration_s']:.3f} s, "
        f"{w}x{h}, depth {'yes' if info['depth'] else 'no'}",
        f"intrinsics    fx {intr['fx']:g}  fy {intr['fy']:g}  cx {intr['cx']:g}  cy {intr['cy']:g}  "
        f"distortion {' '.join(f'{d:g}' for d in intr['distortion'])}",
        "streams",
    ]
    for name, s in info["streams"].items():
        lines.append(
            f"  {name:14s} {s['count']:7d}  {_rate(s['rate_hz']):>11s}  "
            f"{s['duration_s']:9.3f} s  {s['source']}"
        )
    assoc = info["association"]
    if assoc:
        lines.append(
            f"association   depth to colour within {assoc['tolerance_s']:g} s: {assoc['matched']} matched, "
            f"{assoc['unmatched_rgb']} colour frames without depth (left out), "
            f"{assoc['unused_depth']} depth images unused, max |dt| {assoc['max_dt_ms']:.3f} ms"
        )
    gt = info["ground_truth"]
    for key, label in (("camera_poses", "camera poses"), ("object_poses", "object poses")):
        g = gt[key]
        text = (
            "none"
            if g is None
            else (
                f"{g['count']} at {_rate(g['rate_hz'])}, "
                f"covers {g['frames_covered']}/{info['frames']} frames "
                f"({100 * g['coverage']:.1f}%)"
            )
        )
        lines.append(f"{label:14s}{text}")
    lines.append(f"camera twist  {'none' if gt['camera_twist'] is None else gt['camera_twist']['count']}")
    lines.append(f"homographies  {'none' if gt['homographies'] is None else gt['homographies']}")
    lines.append(f"v_d truth     {'none' if gt['vd_true'] is None else gt['vd_true']['count']}")
    tgt = info["target"]
    if tgt is None:
        lines.append("target        none")
    else:
        tw, th = tgt["size_px"]
        lines.append(
            f"target        {tgt['image']} {tw}x{th}, template of {tgt['template_vertices']} vertices, "
            f"{tgt['features']} features"
        )
    if "topics" in info:
        lines.append("topics")
        for topic, t in info["topics"].items():
            lines.append(f"  {topic}  {t['type']}  {t['count']}")
    return lines


def info(
    path: Annotated[Path, typer.Argument(help="A TUM folder, ROS 1 bag, ROS 2 bag or MCAP file.")],
    as_json: Annotated[bool, typer.Option("--json", help="Print the information as JSON.")] = False,
    config: Annotated[
        Path | None, typer.Option("--config", help="Recording config YAML (topics, frames, tolerance_s).")
    ] = None,
    overrides: SetOption = None,
) -> None:
    """Print the streams, rates, durations, resolution and ground-truth coverage of a sequence."""
    from vscli.config import load_config
    from vscli.recordings import RecordingConfig, sequence_info

    with user_errors():
        cfg = load_config(RecordingConfig, config, overrides or [])
        result = sequence_info(path, cfg)
    if as_json:
        typer.echo(json.dumps(result, indent=2))
    else:
        typer.echo("\n".join(_render(result)))
