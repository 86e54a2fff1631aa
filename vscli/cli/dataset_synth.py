"""``vscli dataset synth``."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from vscli.cli.common import ConfigArg, OutOption, progress_bar, user_errors
from vscli.cli.help import SetSynth


def synth(
    config: ConfigArg = None,
    out: OutOption = Path("datasets/synth"),
    fmt: Annotated[
        str,
        typer.Option("--format", "-f", help="Output format: tum, mcap, rosbag2 or rosbag1."),
    ] = "tum",
    set_: SetSynth = None,
) -> None:
    """Render a synthetic RGB-D sequence with ground truth (camera and object poses, homographies, v_d).

    Without CONFIG: the built-in scene (10 s at 30 fps, hand-held camera, mild defects; see `vscli
    config dump scene`).
    """
    from vscli.config import load_config
    from vscli.errors import ConfigError
    from vscli.scene.config import SceneConfig
    from vscli.scene.synth import synthesise_to

    with user_errors(inputs=[config]):
        if fmt not in ("tum", "mcap", "rosbag2", "rosbag1"):
            raise ConfigError(f"--format {fmt}: expected one of tum, mcap, rosbag2, rosbag1")
        cfg = load_config(SceneConfig, config, set_ or [])
        with progress_bar("rendering") as progress:
            summary = synthesise_to(cfg, out, fmt, progress=progress, inputs=[config] if config else [])  # type: ignore[arg-type]
    typer.echo(
        f"wrote {summary['frames']} frames ({summary['duration_s']:.2f} s, {summary['format']}) to {out}"
    )
