"""``vscli config``: config kinds and the configs shipped with vscli."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from vscli.cli.common import user_errors
from vscli.config.kinds import KINDS

app = typer.Typer(
    help="Config files: list the shipped configs, dump one of them or the commented defaults of a kind.",
    no_args_is_help=True,
)

_KIND_LIST = ", ".join(KINDS)


@app.command("dump")
def dump(
    name: Annotated[
        str,
        typer.Argument(
            metavar="KIND|NAME",
            help=f"A config kind ({_KIND_LIST}) for its commented defaults, or the name of a shipped "
            "config (see `vscli config list`) for a copy of it to edit.",
        ),
    ],
    out: Annotated[
        Path | None,
        typer.Option("--out", "-o", help="Write to this file instead of stdout (a new file, see --force)."),
    ] = None,
    force: Annotated[
        bool, typer.Option("--force", help="Replace the --out file if it exists (else it is refused).")
    ] = False,
) -> None:
    """Print the commented defaults of a config kind, or a shipped config (YAML that loads back).

    Examples: `vscli config dump simulate`, `vscli config dump paper_exp2 -o my_exp2.yaml`.
    """
    from vscli.config import config_kind, dump_defaults
    from vscli.config.shipped import shipped_configs
    from vscli.errors import ConfigError
    from vscli.runs import atomic_write_text

    with user_errors():
        shipped = shipped_configs()
        stem = name.removesuffix(".yaml").removesuffix(".yml")
        if name in KINDS:
            text = dump_defaults(config_kind(name), name)
        elif stem in shipped:
            text = shipped[stem].path.read_text(encoding="utf-8")
        else:
            import difflib

            close = difflib.get_close_matches(name, [*KINDS, *shipped], n=1, cutoff=0.6)
            hint = f"; did you mean {close[0]}?" if close else ""
            raise ConfigError(
                f"config dump {name}: expected a kind ({_KIND_LIST}) or a shipped config "
                f"({', '.join(shipped) or 'none'}){hint}"
            )
        if out is None:
            typer.echo(text, nl=False)
        else:
            if out.is_dir():
                raise ConfigError(f"{out}: --out: is a folder, expected a file name")
            if out.exists() and not force:
                # an edited copy is easily lost to a re-run of the same command
                raise ConfigError(f"{out}: --out: exists; pass --force to replace it")
            atomic_write_text(out, text)
            typer.echo(f"wrote {out}", err=True)


@app.command("list")
def list_() -> None:
    """List the configs shipped with vscli: name, kind and purpose; use them by name from any folder.

    Example: `vscli simulate paper_exp2 --out reports/exp2`.
    """
    from vscli.config.shipped import SHIPPED_DIR, shipped_configs

    configs = shipped_configs()
    if not configs:
        typer.echo(f"no shipped configs in {SHIPPED_DIR}")
        return
    width = max(len(n) for n in configs)
    kind_width = max(len(c.kind or "?") for c in configs.values())
    typer.echo(f"{'name':{width}s}  {'kind':{kind_width}s}  purpose")
    for config in configs.values():
        typer.echo(f"{config.name:{width}s}  {config.kind or '?':{kind_width}s}  {config.purpose}")
    typer.echo(f"(in {SHIPPED_DIR}; `vscli config dump NAME` prints one to edit)")
