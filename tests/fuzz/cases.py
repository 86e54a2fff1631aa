"""The fuzz cases: bad or hostile inputs a careless or hostile user gives vscli (issue 13).

Each case builds its inputs under a folder and returns the command line. Every case must end with
exit code 1 and exactly one ``error:`` line on stderr (no traceback, no library chatter), within
30 s of CPU and 1 GB of memory, and leave every file under the folder byte-identical. ``BOUNDED``
cases run as subprocesses under those resource limits; the others in-process.
"""

from __future__ import annotations

import shutil
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import yaml

from vscli.runs import run_folder

Build = Callable[[Path, Path], list[str]]  # (work folder, tiny sequence root) -> argv


@dataclass(frozen=True)
class Case:
    """One bad input: its id, how to build it, what the error line must contain."""

    name: str
    build: Build
    needle: str = ""
    bounded: bool = False  # run as a subprocess under RLIMIT_AS / RLIMIT_CPU


def _w(path: Path, text: str) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return path


def _seq(work: Path, tiny: Path) -> Path:
    dest = work / "seq"
    if not dest.exists():
        shutil.copytree(tiny / "seq", dest)
    return dest


def _edit_table(seq: Path, name: str, column: int, value: str) -> None:
    path = seq / name
    lines = path.read_text().splitlines()
    first = next(i for i, line in enumerate(lines) if line and not line.startswith("#"))
    parts = lines[first].split()
    parts[column] = value
    lines[first] = " ".join(parts)
    path.write_text("\n".join(lines) + "\n")


def _run(work: Path, kind: str, files: dict[str, str | bytes]) -> Path:
    out = work / f"{kind}-run"
    with run_folder(out, command=kind, config={}) as stage:
        for name, content in files.items():
            target = stage.file(name)
            if isinstance(content, bytes):
                target.write_bytes(content)
            else:
                target.write_text(content)
    return out


ALIAS_BOMB = "a: &a [x, x, x, x, x, x, x, x, x]\n" + "".join(
    f"{chr(98 + i)}: &{chr(98 + i)} [{', '.join([f'*{chr(97 + i)}'] * 9)}]\n" for i in range(8)
)
BIG_GRID = "grid:\n" + "".join(
    f"  {key}: [{', '.join(str(v) for v in range(1, 11))}]\n"
    for key in (
        "seed",
        "duration_s",
        "fps",
        "controller.t_f",
        "robot.velocity_lag_s",
        "robot.control_rate_hz",
        "object.start_s",
        "hidden_oscillation_tol_m",
        "features.max_lost_frames",
    )
)
_TRACK_HEAD = "stamp_ns,h00,h01,h02,h10,h11,h12,h20,h21,h22,ok,zncc,iterations,time_ms\n"
_TRACK_ROW = "1000,1,0,0,0,1,0,0,0,1,1,0.99,3,1.0\n"
_TWIST = ("vx", "vy", "vz", "wx", "wy", "wz")
_PNG_HEAD = b"\x89PNG\r\n\x1a\n\0\0\0\rIHDR"  # a PNG cut after its first chunk header


def _set(*pairs: str) -> Build:
    def build(work: Path, tiny: Path) -> list[str]:
        return ["simulate", "--out", str(work / "out"), *[a for p in pairs for a in ("--set", p)]]

    return build


def _synth_set(*pairs: str) -> Build:
    def build(work: Path, tiny: Path) -> list[str]:
        return ["dataset", "synth", "--out", str(work / "out"), *[a for p in pairs for a in ("--set", p)]]

    return build


def _track_set(*pairs: str) -> Build:
    def build(work: Path, tiny: Path) -> list[str]:
        seq = _seq(work, tiny)
        return ["track", str(seq), "--out", str(work / "out"), *[a for p in pairs for a in ("--set", p)]]

    return build


def _track_table(name: str, column: int, value: str) -> Build:
    def build(work: Path, tiny: Path) -> list[str]:
        seq = _seq(work, tiny)
        _edit_table(seq, name, column, value)
        return ["track", str(seq), "--out", str(work / "out")]

    return build


def _config(kind: str, text: str) -> Build:
    def build(work: Path, tiny: Path) -> list[str]:
        cfg = _w(work / "cfg.yaml", text)
        if kind == "batch":
            return ["batch", str(cfg), "--out", str(work / "out")]
        if kind == "synth":
            return ["dataset", "synth", str(cfg), "--out", str(work / "out")]
        return [kind, str(cfg), "--out", str(work / "out")]

    return build


def _report(kind: str, files: dict[str, str | bytes]) -> Build:
    def build(work: Path, tiny: Path) -> list[str]:
        return ["report", str(_run(work, kind, files)), "--out", str(work / "rep")]

    return build


def _out_dangling(work: Path, tiny: Path) -> list[str]:
    (work / "link").symlink_to(work / "nowhere")
    return ["simulate", "--out", str(work / "link")]


def _out_fake_run(work: Path, tiny: Path) -> list[str]:
    _w(work / "f" / "data.txt", "x\n")
    _w(work / "f" / "meta.json", "{}\n")
    return ["simulate", "--out", str(work / "f")]


def _out_dataset(work: Path, tiny: Path) -> list[str]:
    return ["simulate", "--out", str(_seq(work, tiny))]


def _out_track_run(work: Path, tiny: Path) -> list[str]:
    return ["simulate", "--out", str(_run(work, "track", {"tracking.csv": _TRACK_HEAD + _TRACK_ROW}))]


def _track_into_seq(work: Path, tiny: Path) -> list[str]:
    seq = _seq(work, tiny)
    return ["track", str(seq), "--out", str(seq)]


def _track_inside_seq(work: Path, tiny: Path) -> list[str]:
    seq = _seq(work, tiny)
    return ["track", str(seq), "--out", str(seq / "track")]


def _estimate_into_run(work: Path, tiny: Path) -> list[str]:
    run = _run(work, "track", {"tracking.csv": _TRACK_HEAD + _TRACK_ROW})
    return ["estimate", str(run), "--out", str(run)]


def _synth_into_config(work: Path, tiny: Path) -> list[str]:
    cfg = _w(work / "cfgs" / "scene.yaml", "duration_s: 1\n")
    return ["dataset", "synth", str(cfg), "--out", str(work / "cfgs")]


def _report_into_run(work: Path, tiny: Path) -> list[str]:
    run = _run(work, "track", {"tracking.csv": _TRACK_HEAD + _TRACK_ROW})
    return ["report", str(run), "--out", str(run)]


def _bad_template(work: Path, tiny: Path) -> list[str]:
    seq = _seq(work, tiny)
    data = yaml.safe_load((seq / "target.yaml").read_text())
    data["template"] = [[10, 10], [100, 100], [100, 10], [10, 100]]
    data.pop("features", None)
    image = str((seq / data["image"]).resolve())
    _w(work / "target" / "target.yaml", yaml.safe_dump({**data, "image": image}))
    return ["track", str(seq), "--target", str(work / "target" / "target.yaml"), "--out", str(work / "out")]


def _corrupt_target_png(work: Path, tiny: Path) -> list[str]:
    seq = _seq(work, tiny)
    data = yaml.safe_load((seq / "target.yaml").read_text())
    image = bytearray((seq / data["image"]).read_bytes())
    image[20:24] = b"\xff\xff\xff\x00"  # the IHDR CRC: libpng prints "libpng error: IHDR: CRC error"
    (work / "target").mkdir()
    (work / "target" / "bad.png").write_bytes(bytes(image))
    _w(work / "target" / "target.yaml", yaml.safe_dump({**data, "image": "bad.png"}))
    return ["track", str(seq), "--target", str(work / "target" / "target.yaml"), "--out", str(work / "out")]


def _nan_trajectory(work: Path, tiny: Path) -> list[str]:
    traj = _w(work / "traj.txt", "0 0 0 0 0 0 0 1\n0.1 nan 0 0 0 0 0 1\n0.2 0 0 0 0 0 0 1\n")
    cfg = _w(
        work / "scene.yaml",
        yaml.safe_dump({"duration_s": 0.1, "camera_motion": {"kind": "replay", "trajectory": str(traj)}}),
    )
    return ["dataset", "synth", str(cfg), "--out", str(work / "out")]


def _urdf_without_limits(work: Path, tiny: Path) -> list[str]:
    # urdfdom prints "Error: Joint [j] is of type REVOLUTE but it does not specify limits" on fd 2
    urdf = _w(
        work / "robot.urdf",
        '<robot name="x"><link name="a"/><joint name="j" type="revolute">'
        '<parent link="a"/><child link="b"/></joint></robot>\n',
    )
    return ["simulate", "--out", str(work / "out"), "--set", f"robot.urdf={urdf}", "--set", "duration_s=0.5"]


def _binary_config(work: Path, tiny: Path) -> list[str]:
    cfg = work / "cfg.yaml"
    cfg.write_bytes(bytes(range(256)) * 4)
    return ["simulate", str(cfg), "--out", str(work / "out")]


CASES: list[Case] = [
    # numbers: non-finite, huge, out of int64
    Case("set-duration-inf", _set("duration_s=.inf"), "finite"),
    Case("set-duration-1e12", _set("duration_s=1e12"), "magnitude"),
    Case("set-fps-inf", _set("fps=.inf"), "finite"),
    Case("set-object-velocity-nan", _set("object.velocity_mps=[.nan, 0, 0]"), "finite"),
    Case("set-hand-eye-nan", _set("robot.hand_eye=[[.nan,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]"), "robot"),
    Case("set-seed-1e30", _set("seed=1000000000000000000000000000000"), "64 bits"),
    Case("set-velocity-lag-1e400", _set("robot.velocity_lag_s=1e400"), "velocity_lag_s"),
    Case("track-tolerance-1e300", _track_set("tolerance_s=1e300"), "tolerance_s"),
    Case("track-search-radius-1e9", _track_set("search_radius_px=1e9"), "search_radius_px"),
    Case("track-search-radius-99999", _track_set("search_radius_px=99999"), "VSCLI_MAX_PIXELS", bounded=True),
    # workload caps
    Case("set-control-rate-1e9", _set("robot.control_rate_hz=1e9"), "VSCLI_MAX_STEPS", bounded=True),
    Case("set-duration-1e5", _set("duration_s=1e5"), "VSCLI_MAX_FRAMES", bounded=True),
    Case("synth-fps-1e9", _synth_set("fps=1e9"), "VSCLI_MAX_FRAMES", bounded=True),
    Case(
        "synth-camera-100000x100000",
        _synth_set("camera.width=100000", "camera.height=100000"),
        "VSCLI_MAX_PIXELS",
        bounded=True,
    ),
    Case("batch-grid-1e9-runs", _config("batch", BIG_GRID), "VSCLI_MAX_RUNS", bounded=True),
    # YAML
    Case("simulate-alias-bomb", _config("simulate", ALIAS_BOMB), "aliases", bounded=True),
    Case("batch-alias-bomb", _config("batch", ALIAS_BOMB), "aliases", bounded=True),
    Case("simulate-duplicate-key", _config("simulate", "duration_s: 1\nduration_s: 2\n"), "duplicate key"),
    Case("batch-duplicate-key", _config("batch", "seeds: [1]\nseeds: [2]\n"), "duplicate key"),
    Case("simulate-python-tag", _config("simulate", "seed: !!python/object/apply:os.getpid []\n"), "YAML"),
    Case("simulate-top-level-list", _config("simulate", "- 1\n- 2\n"), "mapping"),
    Case("simulate-binary-config", _binary_config, "cfg.yaml"),
    Case("synth-nan-trajectory", _nan_trajectory, "finite"),
    # recordings
    Case("rgb-stamp-1e300", _track_table("rgb.txt", 0, "1e300"), "int64"),
    Case("rgb-stamp-99999999999", _track_table("rgb.txt", 0, "99999999999.0"), "int64"),
    Case("groundtruth-stamp-1e300", _track_table("groundtruth.txt", 0, "1e300"), "int64"),
    Case("groundtruth-nan", _track_table("groundtruth.txt", 1, "nan"), "groundtruth.txt"),
    Case("template-self-intersecting", _bad_template, "simple polygon"),
    Case("target-png-crc-chatter", _corrupt_target_png, "bad.png", bounded=True),
    Case("urdf-chatter", _urdf_without_limits, "robot.urdf", bounded=True),
    # report inputs
    Case("report-header-only-tracking", _report("track", {"tracking.csv": _TRACK_HEAD}), "one row"),
    Case("report-header-only-timeseries", _report("simulate", {"timeseries.csv": "t,rmse\n"}), "one row"),
    Case(
        "report-header-only-estimate",
        _report("estimate", {"estimate.csv": "stamp_ns," + ",".join(f"vd_hat_{c}" for c in _TWIST) + "\n"}),
        "one row",
    ),
    Case("report-banana", _report("simulate", {"timeseries.csv": "t,rmse\n0,0.1\n0.1,banana\n"}), "banana"),
    Case("report-truncated-csv", _report("simulate", {"timeseries.csv": "t,rmse\n0,0.1\n1,0"}), "truncated"),
    Case(
        "report-truncated-png",
        _report("track", {"tracking.csv": _TRACK_HEAD + _TRACK_ROW, "strip.png": _PNG_HEAD}),
        "strip.png",
    ),
    # --out
    Case("out-dangling-symlink", _out_dangling, "symbolic link"),
    Case("out-folder-with-meta-json", _out_fake_run, "expected an empty folder"),
    Case("out-synthesised-dataset", _out_dataset, "dataset synth run"),
    Case("out-tracking-run-for-simulate", _out_track_run, "track run"),
    Case("track-out-is-sequence", _track_into_seq, "is the input"),
    Case("track-out-inside-sequence", _track_inside_seq, "inside the input"),
    Case("estimate-out-is-input", _estimate_into_run, "is the input"),
    Case("synth-out-holds-config", _synth_into_config, "contains the input"),
    Case("report-out-is-run", _report_into_run, "run folders"),
]
