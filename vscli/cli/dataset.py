"""``vscli dataset``: inspect and synthesise sequences."""

from __future__ import annotations

import typer

from vscli.cli.dataset_info import info
from vscli.cli.dataset_synth import synth

app = typer.Typer(
    help="Sequences: print what a recording holds, or synthesise one with ground truth.",
    no_args_is_help=True,
)
app.command("info")(info)
app.command("synth")(synth)
