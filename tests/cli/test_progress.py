"""The CLI's progress bar (vscli.cli.common.progress_bar): on stderr."""

from __future__ import annotations

import pytest

from vscli.cli.common import progress_bar


def test_the_progress_bar_writes_to_stderr_only(capsys: pytest.CaptureFixture[str]) -> None:
    """The bar goes to stderr: stdout carries the command's results, often redirected to a file
    (rich's default console, stdout, put the bar's last line there)."""
    with progress_bar("working", enabled=True) as progress:
        for done in range(1, 101):
            progress(done, 100)
    captured = capsys.readouterr()
    assert captured.out == ""
    assert "working" in captured.err or not captured.err.strip()  # (a non-terminal shows no bar)


def test_a_disabled_progress_bar_writes_nothing(capsys: pytest.CaptureFixture[str]) -> None:
    with progress_bar("working", enabled=False) as progress:
        progress(1, 2)
    assert capsys.readouterr() == ("", "")
