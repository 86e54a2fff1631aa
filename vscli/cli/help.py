"""Help texts that read right: per-command ``--set`` examples, unwrapped paragraphs, no type
placeholder on flags.

Typer keeps the single line breaks of a docstring's later paragraphs (so a sentence wrapped in the
source breaks mid-phrase in ``--help``) and shows ``<bool>`` beside every flag; :func:`tidy` and
:func:`install` correct both for every command of an app.
"""

from __future__ import annotations

import inspect
import re
from pathlib import Path
from typing import Annotated, Any

import typer

__all__ = [
    "SET_EXAMPLES",
    "ConfigByName",
    "SetBatch",
    "SetEstimate",
    "SetInfo",
    "SetSimulate",
    "SetSynth",
    "SetTrack",
    "install",
    "tidy",
    "unwrap",
]

# A valid --set example for each command (the config kind it overrides).
SET_EXAMPLES: dict[str, str] = {
    "simulate": "controller.t_f=6",
    "track": "pyramid_levels=3",
    "estimate": "model=euler",
    "batch": "seeds=[1,2,3]",
    "dataset synth": "duration_s=2",
    "dataset info": "tolerance_s=0.05",
}


def _set_option(command: str) -> Any:
    example = SET_EXAMPLES[command]
    return typer.Option(
        "--set",
        help=f"Override a config key, e.g. --set {example} (repeatable; values are YAML).",
        metavar="KEY=VALUE",
    )


# A config argument that also takes the name of a shipped config.
ConfigByName = Annotated[
    Path | None,
    typer.Argument(
        help="YAML config file, or the name of a shipped config (see `vscli config list`); "
        "the built-in defaults when omitted.",
        show_default=False,
    ),
]

# The --set option of each command, with an example valid for its config kind.
SetSimulate = Annotated[list[str] | None, _set_option("simulate")]
SetTrack = Annotated[list[str] | None, _set_option("track")]
SetEstimate = Annotated[list[str] | None, _set_option("estimate")]
SetBatch = Annotated[list[str] | None, _set_option("batch")]
SetSynth = Annotated[list[str] | None, _set_option("dataset synth")]
SetInfo = Annotated[list[str] | None, _set_option("dataset info")]


def unwrap(doc: str | None) -> str | None:
    """A docstring with each paragraph on one line (paragraphs stay apart)."""
    if not doc:
        return doc
    paragraphs = inspect.cleandoc(doc).split("\n\n")
    return "\n\n".join(re.sub(r"\s*\n\s*", " ", p.strip()) for p in paragraphs)


def tidy(app: typer.Typer) -> None:
    """Give every command of ``app`` (and of its groups) its docstring with unwrapped paragraphs."""
    for command in app.registered_commands:
        if command.help is None and command.callback is not None:
            command.help = unwrap(command.callback.__doc__)
    for group in app.registered_groups:
        if group.typer_instance is not None:
            tidy(group.typer_instance)


_installed = False


def install() -> None:
    """Show no type placeholder (``<bool>``) beside flags in ``--help``."""
    global _installed
    if _installed:
        return
    from typer.core import TyperOption

    original = TyperOption.display_type_rich

    def display_type_rich(self: TyperOption, ctx: Any) -> str | None:
        if self.is_flag and self.metavar is None:
            return None
        return original(self, ctx)

    TyperOption.display_type_rich = display_type_rich  # type: ignore[method-assign]
    _installed = True
