"""The command line as a user meets it: help texts, version, one-line errors."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

import vscli
from vscli.cli.main import THREAD_VARIABLES, app

runner = CliRunner()

COMMANDS = ["track", "estimate", "simulate", "report", "batch", "dataset", "config", "demo"]


def test_version() -> None:
    result = runner.invoke(app, ["--version"])
    assert result.exit_code == 0
    assert result.output.strip() == f"vscli {vscli.__version__}"


def test_help_lists_every_command() -> None:
    result = runner.invoke(app, ["--help"])
    assert result.exit_code == 0
    for name in COMMANDS:
        assert name in result.output


@pytest.mark.parametrize(
    ("args", "reads_writes"),
    [
        (["track", "--help"], ["tracking.csv", "metrics.json"]),
        (["estimate", "--help"], ["estimate.csv", "metrics.json"]),
        (["simulate", "--help"], ["timeseries.csv", "summary.json"]),
        (["report", "--help"], ["report.html"]),
        (["batch", "--help"], ["summary.csv"]),
        (["dataset", "synth", "--help"], ["ground truth"]),
        (["dataset", "info", "--help"], ["streams"]),
        (["config", "dump", "--help"], ["commented defaults"]),
        (["demo", "--help"], ["report"]),
    ],
)
def test_each_help_says_what_it_reads_and_writes(args: list[str], reads_writes: list[str]) -> None:
    result = runner.invoke(app, args, terminal_width=200)
    assert result.exit_code == 0, result.output
    text = " ".join(result.output.split())
    for word in reads_writes:
        assert word in text


def test_unknown_config_kind_is_one_line_exit_1() -> None:
    result = runner.invoke(app, ["config", "dump", "nope"])
    assert result.exit_code == 1
    lines = [line for line in result.output.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: config dump nope: expected a kind")


def test_config_dump_to_file(tmp_path: Path) -> None:
    out = tmp_path / "scene.yaml"
    result = runner.invoke(app, ["config", "dump", "scene", "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert out.read_text().startswith("# vscli scene config")


def test_config_dump_does_not_replace_an_existing_file_without_force(tmp_path: Path) -> None:
    """A copy the user has edited survives a re-run of the same `config dump -o` command."""
    out = tmp_path / "mine.yaml"
    out.write_text("duration_s: 3.0  # my edit\n")
    result = runner.invoke(app, ["config", "dump", "paper_exp2", "-o", str(out)])
    assert result.exit_code == 1
    lines = [line for line in result.output.splitlines() if line.strip()]
    assert lines == [f"error: {out}: --out: exists; pass --force to replace it"]
    assert out.read_text() == "duration_s: 3.0  # my edit\n"
    result = runner.invoke(app, ["config", "dump", "paper_exp2", "-o", str(out), "--force"])
    assert result.exit_code == 0, result.output
    assert "my edit" not in out.read_text()
    result = runner.invoke(app, ["config", "dump", "scene", "-o", str(tmp_path)])
    assert result.exit_code == 1 and "is a folder" in result.output


def test_library_does_not_import_typer_or_rich() -> None:
    root = Path(vscli.__file__).parent
    offenders = [
        str(path.relative_to(root))
        for path in root.rglob("*.py")
        if "cli" not in path.relative_to(root).parts
        and any(
            line.strip().startswith(("import typer", "from typer", "import rich", "from rich"))
            for line in path.read_text().splitlines()
        )
    ]
    assert offenders == []


_THREADS_PROBE = """
import json, multiprocessing
from vscli.cli.main import one_thread_per_process

def threads(_=None):
    import cv2, numpy, threadpoolctl
    blas = [lib["num_threads"] for lib in threadpoolctl.threadpool_info() if lib["user_api"] == "blas"]
    return cv2.getNumThreads(), blas

if __name__ == "__main__":
    one_thread_per_process()
    with multiprocessing.get_context("spawn").Pool(1) as pool:  # as batch --jobs starts its jobs
        child = pool.apply(threads)
    print(json.dumps([threads(), child]))
"""


@pytest.mark.parametrize(("user_env", "expected"), [({}, 1), ({"OPENCV_FOR_THREADS_NUM": "2"}, 2)])
def test_commands_run_on_one_thread_unless_the_user_says_otherwise(
    tmp_path: Path, user_env: dict[str, str], expected: int
) -> None:
    probe = tmp_path / "probe.py"
    probe.write_text(_THREADS_PROBE, encoding="utf-8")
    env = {k: v for k, v in os.environ.items() if k not in THREAD_VARIABLES} | user_env
    out = subprocess.run([sys.executable, str(probe)], env=env, capture_output=True, text=True, check=True)
    for cv_threads, blas in json.loads(out.stdout):  # this process, then its spawned child
        assert cv_threads == expected
        assert blas and all(n == 1 for n in blas)


HELP_COMMANDS = [
    ["track"],
    ["estimate"],
    ["simulate"],
    ["report"],
    ["batch"],
    ["demo"],
    ["dataset", "synth"],
    ["dataset", "info"],
    ["config", "dump"],
    ["config", "list"],
]


@pytest.mark.parametrize("command", HELP_COMMANDS, ids=" ".join)
def test_help_has_no_type_placeholder_on_flags(command: list[str]) -> None:
    result = runner.invoke(app, [*command, "--help"], env={"COLUMNS": "120"})
    assert result.exit_code == 0, result.output
    assert "<bool>" not in result.output


def test_help_paragraphs_are_not_broken_mid_phrase() -> None:
    result = runner.invoke(app, ["simulate", "--help"], env={"COLUMNS": "200"})
    assert "proposed controller with the EKF, t_f = 6 s); see `vscli config dump simulate`." in result.output
    result = runner.invoke(app, ["dataset", "synth", "--help"], env={"COLUMNS": "200"})
    assert "see `vscli config dump scene`" in result.output


@pytest.mark.parametrize(
    ("command", "kind"),
    [
        ("simulate", "simulate"),
        ("track", "track"),
        ("estimate", "estimate"),
        ("batch", "sweep"),
        ("dataset synth", "scene"),
        ("dataset info", "recording"),
    ],
)
def test_every_set_example_is_valid_for_its_command(command: str, kind: str) -> None:
    from vscli.cli.help import SET_EXAMPLES
    from vscli.config import config_kind, load_config

    example = SET_EXAMPLES[command]
    load_config(config_kind(kind), None, [example])  # raises on a key the kind does not have
    result = runner.invoke(app, [*command.split(), "--help"], env={"COLUMNS": "200"})
    assert f"--set {example}" in result.output


def test_a_misspelt_command_gets_a_suggestion() -> None:
    result = runner.invoke(app, ["simulat"])
    assert result.exit_code != 0
    assert "Did you mean 'simulate'" in result.output


def test_a_run_shorter_than_the_approach_prints_no_nan(tmp_path: Path) -> None:
    result = runner.invoke(app, ["simulate", "--set", "duration_s=0.1", "--out", str(tmp_path / "short")])
    assert result.exit_code == 0, result.output
    assert "nan" not in result.output.lower()
    assert "no time after the approach" in result.output


_IMPORTS_PROBE = """
import json, sys
import vscli.cli.main
cli = sorted(m for m in ("pydantic", "scipy", "numpy", "pandas", "matplotlib") if m in sys.modules)
from vscli.report import make_report
report = sorted(m for m in ("pydantic", "scipy.spatial", "scipy.stats", "filterpy") if m in sys.modules)
print(json.dumps([cli, report]))
"""


def test_start_up_imports_only_what_the_command_needs() -> None:
    """The CLI's own start-up (help, dispatch) loads no numerical library and no pydantic; the
    report loads no pydantic, scipy.spatial, scipy.stats or filterpy (docs/performance.md: these
    are seconds of imports a report never uses)."""
    out = subprocess.run([sys.executable, "-c", _IMPORTS_PROBE], capture_output=True, text=True, check=True)
    cli, report = json.loads(out.stdout)
    assert cli == []
    assert report == []
