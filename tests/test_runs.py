"""Run folders: staged, atomic, nothing half-written on failure."""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
import pytest
import yaml

from vscli.errors import VscliError
from vscli.runs import atomic_write_text, run_folder, sha256_path, write_csv, write_json


def test_successful_run_lands_with_meta_and_config(tmp_path: Path) -> None:
    src = tmp_path / "input.txt"
    src.write_text("data")
    out = tmp_path / "run"
    with run_folder(out, command="test", config={"a": 1}, inputs=[src], seed=3) as run:
        write_csv(run.file("table.csv"), pd.DataFrame({"x": [1.0, 2.0]}))
        write_json(run.file("summary.json"), {"value": float("nan"), "n": 2})
        assert not out.exists(), "nothing appears at --out before the run succeeds"
    assert sorted(p.name for p in out.iterdir()) == [
        "config.resolved.yaml",
        "meta.json",
        "summary.json",
        "table.csv",
    ]
    meta = json.loads((out / "meta.json").read_text())
    assert meta["seed"] == 3 and meta["command"] == "test"
    assert meta["inputs"][str(src)] == sha256_path(src)
    assert "numpy" in meta["versions"]
    assert yaml.safe_load((out / "config.resolved.yaml").read_text()) == {"a": 1}
    assert json.loads((out / "summary.json").read_text()) == {"value": None, "n": 2}
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []


def test_failed_run_leaves_nothing_and_keeps_the_earlier_run(tmp_path: Path) -> None:
    out = tmp_path / "run"
    with run_folder(out, command="first", config={}) as run:
        write_json(run.file("summary.json"), {"v": 1})
    with pytest.raises(RuntimeError), run_folder(out, command="first", config={}) as run:
        write_json(run.file("summary.json"), {"v": 2})
        raise RuntimeError("interrupted")
    assert json.loads((out / "summary.json").read_text()) == {"v": 1}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


def test_out_with_foreign_files_is_refused(tmp_path: Path) -> None:
    (tmp_path / "notes.txt").write_text("mine")
    with pytest.raises(VscliError, match="found other files"), run_folder(tmp_path, command="x", config={}):
        pass
    assert (tmp_path / "notes.txt").read_text() == "mine"


def test_atomic_write_replaces_whole_file(tmp_path: Path) -> None:
    path = tmp_path / "a.txt"
    atomic_write_text(path, "old")
    atomic_write_text(path, "new")
    assert path.read_text() == "new"
    assert [p.name for p in tmp_path.iterdir()] == ["a.txt"]


def test_folder_hash_depends_on_names_and_contents(tmp_path: Path) -> None:
    (tmp_path / "d").mkdir()
    (tmp_path / "d" / "a").write_text("1")
    h1 = sha256_path(tmp_path / "d")
    (tmp_path / "d" / "a").write_text("2")
    assert sha256_path(tmp_path / "d") != h1
