"""`vscli dataset info` on recordings without what tracking needs: every topic is listed, exit 0."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
from typer.testing import CliRunner

from vscli.cli.main import app
from vscli.recordings import Sequence, detect_format, write_sequence
from vscli.recordings.topics import list_topics

from .conftest import DATA, need

runner = CliRunner()

# (recording, a topic, its type, its message count), read with `rosbags-info` / `mcap info`
REAL = [
    ("ROS_example.bag", "groundtruth", "geometry_msgs/msg/PoseStamped", 12765),
    ("tf_example", "/tf", "tf2_msgs/msg/TFMessage", 517),
    ("nav2_turtlebot.mcap", "/odom", "nav_msgs/msg/Odometry", 2639),
]


@pytest.mark.parametrize(("name", "topic", "msgtype", "count"), REAL, ids=[r[0] for r in REAL])
def test_real_recordings_list_every_topic(name: str, topic: str, msgtype: str, count: int) -> None:
    path = need(DATA / "bags" / name)
    result = runner.invoke(app, ["dataset", "info", str(path)])
    assert result.exit_code == 0, result.output
    row = next(line for line in result.output.splitlines() if line.split()[:1] == [topic])
    assert msgtype in row and f" {count} " in row and "Hz" in row and row.rstrip().endswith(" s")
    assert "missing for tracking" in result.output and "colour images" in result.output
    info = json.loads(runner.invoke(app, ["dataset", "info", str(path), "--json"]).output)
    assert info["topics"][topic]["count"] == count
    assert info["topics"][topic]["span_s"] > 0 and info["topics"][topic]["rate_hz"] > 0


def test_rate_and_span_match_the_written_stamps(tmp_path: Path, small_sequence: Sequence) -> None:
    write_sequence(small_sequence, tmp_path / "seq", "mcap")
    kind, inner = detect_format(tmp_path / "seq")
    topics = {t.topic: t for t in list_topics(kind, inner)}
    rgb = topics["/camera/rgb/image_color"]
    stamps = small_sequence.stamps_ns
    assert rgb.count == len(stamps)
    assert rgb.span_s == pytest.approx((stamps[-1] - stamps[0]) * 1e-9)
    assert rgb.rate_hz == pytest.approx((len(stamps) - 1) / rgb.span_s)


def test_topic_table_columns_are_aligned(tmp_path: Path, small_sequence: Sequence) -> None:
    write_sequence(small_sequence, tmp_path / "seq", "rosbag1")
    result = runner.invoke(app, ["dataset", "info", str(tmp_path / "seq")])
    assert result.exit_code == 0, result.output
    lines = result.output.splitlines()
    start = lines.index("topics") + 1
    table = []
    for line in lines[start:]:
        if not line.startswith("  "):
            break
        table.append(line)
    assert len(table) >= 3
    # every row ends its count column at the same place, and its rate column too
    ends = {tuple(m.end() for m in re.finditer(r"\S+(?= {2}|$)", row))[-3:] for row in table[1:]}
    assert len(ends) == 1, table


def test_stream_table_is_aligned(tmp_path: Path, small_sequence: Sequence) -> None:
    write_sequence(small_sequence, tmp_path / "seq", "tum")
    lines = runner.invoke(app, ["dataset", "info", str(tmp_path / "seq")]).output.splitlines()
    start = lines.index("streams") + 1
    rows = [line for line in lines[start:] if line.startswith("  ")]
    header = rows[0]
    for row in rows[1:]:
        assert row.index(" Hz") + 3 == header.index("rate") + len("rate"), (header, row)
