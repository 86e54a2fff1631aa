"""``vscli dataset info`` through typer's CliRunner."""

from __future__ import annotations

import json
from pathlib import Path

from typer.testing import CliRunner

from vscli.cli.main import app
from vscli.recordings import Sequence, write_sequence

from .conftest import DATA, need

runner = CliRunner()


def test_info_on_tum_folder(tmp_path: Path, small_sequence: Sequence) -> None:
    write_sequence(small_sequence, tmp_path / "seq", "tum")
    result = runner.invoke(app, ["dataset", "info", str(tmp_path / "seq")])
    assert result.exit_code == 0, result.output
    assert "frames        5 at" in result.output
    assert "64x48, depth yes" in result.output
    assert "5 matched, 0 colour frames without depth" in result.output
    assert "camera poses  15 at" in result.output


def test_info_on_bag_as_json(tmp_path: Path, small_sequence: Sequence) -> None:
    write_sequence(small_sequence, tmp_path / "seq", "rosbag1")
    result = runner.invoke(app, ["dataset", "info", str(tmp_path / "seq"), "--json"])
    assert result.exit_code == 0, result.output
    info = json.loads(result.output)
    assert info["format"] == "rosbag1" and info["frames"] == 5
    topic = info["topics"]["/camera/rgb/image_color"]
    assert topic["type"] == "sensor_msgs/msg/Image" and topic["count"] == 5
    assert info["usage"]["uses"]["colour images"] == "/camera/rgb/image_color"
    assert info["usage"]["missing"] == []
    assert info["ground_truth"]["homographies"] == 5
    assert info["target"]["features"] == 5


def test_info_tolerance_override_counts_unmatched(tmp_path: Path, small_sequence: Sequence) -> None:
    write_sequence(small_sequence, tmp_path / "seq", "tum")
    depth_txt = tmp_path / "seq" / "depth.txt"
    lines = depth_txt.read_text().splitlines()
    # move the last depth image 30 ms later: outside the 20 ms window, inside a 50 ms one
    stamp, name = lines[-1].split()
    sec, frac = stamp.split(".")
    lines[-1] = f"{sec}.{int(frac) + 30_000_000:09d} {name}"
    depth_txt.write_text("\n".join(lines) + "\n")
    result = runner.invoke(app, ["dataset", "info", str(tmp_path / "seq")])
    assert result.exit_code == 0 and "4 matched, 1 colour frames without depth" in result.output
    wide = runner.invoke(app, ["dataset", "info", str(tmp_path / "seq"), "--set", "tolerance_s=0.05"])
    assert wide.exit_code == 0 and "5 matched, 0 colour frames" in wide.output


def test_info_on_real_bag_without_images_lists_its_topics() -> None:
    result = runner.invoke(app, ["dataset", "info", str(need(DATA / "bags" / "tf_example.bag"))])
    assert result.exit_code == 0, result.output
    assert "/tf" in result.output and "tf2_msgs/msg/TFMessage" in result.output
    assert "missing for tracking" in result.output and "colour images" in result.output


def test_info_on_missing_path(tmp_path: Path) -> None:
    result = runner.invoke(app, ["dataset", "info", str(tmp_path / "nope")])
    assert result.exit_code == 1
    assert result.stderr.count("\n") == 1 and "nope: not found" in result.stderr


def test_info_on_sequence_without_depth_and_log_stamps(tmp_path: Path) -> None:
    from .conftest import make_sequence

    write_sequence(make_sequence(n=3, depth=False), tmp_path / "seq", "rosbag2")
    result = runner.invoke(app, ["dataset", "info", str(tmp_path / "seq"), "--set", "stamps=log", "--json"])
    assert result.exit_code == 0, result.output
    info = json.loads(result.output)
    assert info["frames"] == 3 and info["depth"] is False and info["association"] is None
    assert info["format"] == "rosbag2-sqlite3"
    bad = runner.invoke(app, ["dataset", "info", str(tmp_path / "seq"), "--set", "stamps=sensor"])
    assert bad.exit_code == 1 and "stamps: expected" in bad.stderr
