"""``vscli config``: inspect config kinds."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from vscli.cli.common import user_errors

app = typer.Typer(help="Config files: dump the commented defaults of a config kind.", no_args_is_help=True)


@app.command("dump")
def dump(
    kind: Annotated[str, typer.Argument(help="Config kind: scene, track, estimate, simulate or sweep.")],
    out: Annotated[
        Path | None, typer.Option("--out", "-o", help="Write to this file instead of stdout.")
    ] = None,
) -> None:
    """Write the fully commented defaults of config KIND (YAML that loads back unchanged)."""
    from vscli.config import config_kind, dump_defaults
    from vscli.runs import atomic_write_text

    with user_errors():
        text = dump_defaults(config_kind(kind), kind)
        if out is None:
            typer.echo(text, nl=False)
        else:
            atomic_write_text(out, text)
            typer.echo(f"wrote {out}", err=True)
