"""No command destroys a user's data through ``--out`` (issue 13, "Data loss").

Each case hashes every input before and after: refused runs exit 1 with one ``error:`` line and
leave the inputs byte-identical.
"""

from __future__ import annotations

import json
import os
import stat
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from vscli.runs import run_folder, write_json

from .helpers import assert_one_error, invoke, tree_hash


def _guarded(inputs: list[Path], *args: str | Path, needles: tuple[str, ...] = ()) -> str:
    before = {p: tree_hash(p) for p in inputs}
    code, _, err = invoke(*args)
    line = assert_one_error(code, err, "--out", *needles)
    assert {p: tree_hash(p) for p in inputs} == before, "an input changed"
    return line


def test_track_out_equal_to_or_inside_the_sequence_is_refused(tiny: Path) -> None:
    seq = tiny / "seq"
    _guarded([tiny], "track", seq, "--out", seq, needles=("is the input",))
    _guarded([tiny], "track", seq, "--out", seq / "rgb", needles=("inside the input",))
    _guarded([tiny], "track", seq, "--out", seq / "new", needles=("inside the input",))
    _guarded([tiny], "track", seq, "--out", tiny, needles=("contains the input",))


def test_estimate_out_equal_to_its_input_is_refused(tiny: Path, tmp_path: Path) -> None:
    run = tmp_path / "trackrun"
    with run_folder(run, command="track", config={}) as stage:
        (stage.file("tracking.csv")).write_text("stamp_ns,ok\n1,1\n")
    _guarded([run, tiny], "estimate", run, "--out", run, needles=("is the input",))
    _guarded([run, tiny], "estimate", run, "--out", run / "est", needles=("inside the input",))
    _guarded([run, tiny], "estimate", tiny / "seq", "--out", tiny / "seq", needles=("is the input",))
    _guarded([run, tiny], "estimate", tiny / "seq", "--out", tiny / "seq" / "e", needles=("inside",))


def test_simulate_out_holding_its_config_or_foreign_files_is_refused(tiny: Path, tmp_path: Path) -> None:
    cfgdir = tmp_path / "cfg"
    cfgdir.mkdir()
    (cfgdir / "task.yaml").write_text("duration_s: 1\n")
    _guarded([cfgdir], "simulate", cfgdir / "task.yaml", "--out", cfgdir, needles=("contains the input",))
    _guarded([cfgdir], "simulate", cfgdir / "task.yaml", "--out", cfgdir / "task.yaml", needles=("file",))
    # the case: a folder with a meta.json is not a run folder
    folder = tmp_path / "f"
    folder.mkdir()
    (folder / "data.txt").write_text("x\n")
    (folder / "meta.json").write_text("{}\n")
    _guarded([folder], "simulate", "--out", folder, needles=("expected an empty folder",))
    # a synthesised dataset is a run folder of another kind
    _guarded([tiny], "simulate", "--out", tiny / "seq", needles=("dataset synth run, not a simulate",))


def test_dataset_synth_out_holding_its_config_is_refused(tiny: Path) -> None:
    scene = tiny / "scene.yaml"
    _guarded([tiny], "dataset", "synth", scene, "--out", tiny, needles=("contains the input",))
    _guarded([tiny], "dataset", "synth", scene, "--out", scene, needles=("found a file",))


def test_report_and_batch_out_overlapping_inputs_are_refused(tiny: Path, tmp_path: Path) -> None:
    run = tmp_path / "trackrun"
    with run_folder(run, command="track", config={}) as stage:
        (stage.file("tracking.csv")).write_text("stamp_ns,ok\n1,1\n")
    _guarded([run], "report", run, "--out", run / "rep", needles=("inside the input",))
    _guarded([run], "report", run, "--out", tmp_path, needles=("contains the input",))
    sweep_dir = tmp_path / "sw"
    sweep_dir.mkdir()
    (sweep_dir / "sweep.yaml").write_text(yaml.safe_dump({"seeds": [1]}))
    _guarded([sweep_dir], "batch", sweep_dir / "sweep.yaml", "--out", sweep_dir, needles=("contains",))


def test_an_earlier_run_of_another_kind_or_with_foreign_files_is_kept(tmp_path: Path) -> None:
    out = tmp_path / "run"
    with run_folder(out, command="track", config={}) as stage:
        write_json(stage.file("summary.json"), {"v": 1})
    before = tree_hash(out)
    from vscli.errors import VscliError

    with (
        pytest.raises(VscliError, match="holds a vscli track run, not a simulate run"),
        run_folder(out, command="simulate", config={}),
    ):
        pass
    (out / "notes.txt").write_text("mine")
    with (
        pytest.raises(VscliError, match=r"holds notes\.txt, which vscli did not write"),
        run_folder(out, command="track", config={}),
    ):
        pass
    assert (out / "notes.txt").read_text() == "mine"
    (out / "notes.txt").unlink()
    assert tree_hash(out) == before
    meta = json.loads((out / "meta.json").read_text())
    assert meta["kind"] == "track" and "summary.json" in meta["files"]
    with run_folder(out, command="track", config={}) as stage:  # same kind: replaced atomically
        write_json(stage.file("summary.json"), {"v": 2})
    assert json.loads((out / "summary.json").read_text()) == {"v": 2}


def test_stale_partials_of_a_killed_run_are_removed_by_the_next_run(tmp_path: Path) -> None:
    out = tmp_path / "run"
    code = (
        "import os, sys\n"
        "from vscli.runs import run_folder\n"
        f"with run_folder({str(out)!r}, command='simulate', config={{}}) as run:\n"
        "    (run.path / 'big.bin').write_bytes(b'x' * 1000)\n"
        "    os.kill(os.getpid(), 9)\n"
    )
    subprocess.run([sys.executable, "-c", code], check=False, timeout=60)
    stale = [p.name for p in tmp_path.iterdir() if ".partial-" in p.name]
    assert stale, "a killed run leaves its staging folder"
    old_style = tmp_path / ".run.partial-0123abcd"  # the name vscli gave staging folders before
    old_style.mkdir()
    os.utime(old_style, (1, 1))
    with run_folder(out, command="simulate", config={}):
        pass
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


def test_a_live_concurrent_stage_is_not_removed(tmp_path: Path) -> None:
    out = tmp_path / "run"
    with run_folder(out, command="simulate", config={}) as first:
        with run_folder(out, command="simulate", config={}):
            pass
        assert first.path.is_dir(), "another run's staging folder (its process alive) is kept"
        write_json(first.file("summary.json"), {})
    assert (out / "summary.json").is_file()


def test_a_symlinked_out_is_followed_and_a_dangling_one_refused(tmp_path: Path) -> None:
    real = tmp_path / "real"
    link = tmp_path / "link"
    link.symlink_to(real, target_is_directory=True)
    for value in (1, 2):
        real.mkdir(exist_ok=True) if value == 1 else None
        with run_folder(link, command="simulate", config={}) as stage:
            write_json(stage.file("summary.json"), {"v": value})
        assert link.is_symlink() and json.loads((real / "summary.json").read_text()) == {"v": value}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["link", "real"]
    dangling = tmp_path / "dangling"
    dangling.symlink_to(tmp_path / "nowhere")
    code, _, err = invoke("simulate", "--out", dangling)
    assert_one_error(code, err, "symbolic link", "does not exist")
    assert dangling.is_symlink() and not (tmp_path / "nowhere").exists()


def test_run_files_follow_the_umask(tmp_path: Path) -> None:
    old = os.umask(0o022)
    try:
        with run_folder(tmp_path / "run", command="simulate", config={}) as stage:
            write_json(stage.file("summary.json"), {})
    finally:
        os.umask(old)
    for name in ("summary.json", "meta.json", "config.resolved.yaml"):
        assert stat.S_IMODE((tmp_path / "run" / name).stat().st_mode) == 0o644, name


def test_full_disk_in_a_run_folder_is_a_user_error(tmp_path: Path) -> None:
    import resource

    from vscli.errors import VscliError

    soft, hard = resource.getrlimit(resource.RLIMIT_FSIZE)
    with pytest.raises(VscliError) as err:
        resource.setrlimit(resource.RLIMIT_FSIZE, (4096, hard))
        try:
            with run_folder(tmp_path / "run", command="simulate", config={}) as stage:
                (stage.file("big.bin")).write_bytes(b"x" * 10_000)
        finally:
            resource.setrlimit(resource.RLIMIT_FSIZE, (soft, hard))
    assert "cannot write the run folder: file too large" in str(err.value)
    assert ".partial-" not in str(err.value) and list(tmp_path.iterdir()) == []


@pytest.mark.slow
def test_full_disk_is_one_line_without_internal_paths(tmp_path: Path) -> None:
    code = (
        "import resource\n"
        "resource.setrlimit(resource.RLIMIT_FSIZE, (4096, 4096))\n"
        "from vscli.cli.main import app\n"
        f"app(['simulate', '--out', {str(tmp_path / 'run')!r}, '--set', 'duration_s=0.5'])\n"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=False
    )
    line = assert_one_error(proc.returncode, proc.stderr, "cannot write the run folder", "file too large")
    assert ".partial-" not in line
    assert list(tmp_path.iterdir()) == []


def test_full_disk_outside_a_run_folder_is_one_line(tmp_path: Path) -> None:
    import resource

    soft, hard = resource.getrlimit(resource.RLIMIT_FSIZE)
    resource.setrlimit(resource.RLIMIT_FSIZE, (512, hard))
    try:
        code, _, err = invoke("config", "dump", "simulate", "--out", tmp_path / "dump.yaml")
    finally:
        resource.setrlimit(resource.RLIMIT_FSIZE, (soft, hard))
    line = assert_one_error(code, err, "cannot write: file too large")
    assert ".tmp" not in line and list(tmp_path.iterdir()) == []
