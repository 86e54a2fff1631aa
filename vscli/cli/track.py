"""``vscli track``: homography tracking and 3D features."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from vscli.cli.common import OutOption, progress_bar, user_errors
from vscli.cli.help import SetTrack

_METHODS = ("zncc-ic", "ssd-ic", "ecc", "keypoints")


def track(
    sequence: Annotated[
        Path, typer.Argument(help="A sequence (TUM folder, bag, MCAP file or video: mp4, avi, mkv).")
    ],
    target: Annotated[
        Path | None,
        typer.Option("--target", "-t", help="target.yaml; the sequence's own target.yaml when omitted."),
    ] = None,
    camera: Annotated[
        Path | None,
        typer.Option("--camera", help="camera.yaml replacing the sequence's intrinsics (e.g. for a video)."),
    ] = None,
    out: OutOption = Path("reports/track"),
    method: Annotated[
        str | None,
        typer.Option("--method", "-m", help="zncc-ic (default), ssd-ic, ecc or keypoints."),
    ] = None,
    config: Annotated[
        Path | None,
        typer.Option("--config", "-c", help="YAML track config (see `vscli config dump track`)."),
    ] = None,
    set_: SetTrack = None,
) -> None:
    """Track the target template through SEQUENCE; writes tracking.csv, metrics.json and a picture strip."""
    from vscli.config import load_config
    from vscli.errors import ConfigError
    from vscli.tracking.config import TrackConfig
    from vscli.tracking.run import run_tracking

    with user_errors(inputs=[sequence, target, config]):
        if method is not None and method not in _METHODS:
            raise ConfigError(f"--method {method}: expected one of {', '.join(_METHODS)}")
        if not sequence.exists():
            raise ConfigError(f"{sequence}: SEQUENCE: no such file or folder")
        cfg = load_config(TrackConfig, config, set_ or [])
        update: dict[str, object] = {"sequence": sequence}
        if target is not None:
            update["target"] = target
        if camera is not None:
            update["camera"] = camera
        if method is not None:
            update["method"] = method
        cfg = TrackConfig.model_validate({**cfg.model_dump(), **update})
        with progress_bar("tracking") as progress:
            summary = run_tracking(cfg, out, progress=progress)
    e_al = summary.get("e_al_rmse_px")
    gt = f", e_AL rmse {e_al:.3f} px" if isinstance(e_al, float) else ""
    typer.echo(
        f"tracked {summary['tracked_fraction'] * 100:.1f}% of {summary['frames']} frames "
        f"({summary['method']}, {summary['fps']:.0f} frames/s, {summary['losses']} losses, "
        f"{summary['reinitialisations']} re-initialisations{gt}) -> {out}"
    )
    if summary.get("warning"):
        typer.echo(f"warning: {summary['warning']}", err=True)
