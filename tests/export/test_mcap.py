"""``vscli export … --out run.mcap`` read back with the ``mcap`` reader (protobuf decoded from the
schemas embedded in the file, not from vscli's or Foxglove's Python classes)."""

from __future__ import annotations

import json
import re
import shutil
from collections import defaultdict
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pandas as pd
import pytest
from mcap.reader import make_reader
from scipy.spatial.transform import Rotation

from vscli.export import ExportError, export_mcap
from vscli.recordings import read_pose_file
from vscli.recordings.tum import read_rgb

from .conftest import Runs

# one worker builds the module fixture (pyproject: --dist loadgroup)
pytestmark = pytest.mark.xdist_group("export_mcap")

mcap_protobuf = pytest.importorskip("mcap_protobuf.decoder", reason="mcap-protobuf-support is not installed")

DOCS = Path(__file__).resolve().parents[2] / "docs" / "export.md"


def _documented_schemas() -> dict[str, str]:
    """Topic suffix -> schema name, from the table in docs/export.md."""
    rows = re.findall(r"^\| `/<run>/([^`]+)` \| `([^`]+)` \|", DOCS.read_text(encoding="utf-8"), re.M)
    assert rows, "docs/export.md has no topic table"
    return dict(rows)


def _read(path: Path) -> dict[str, list[tuple[Any, Any, Any]]]:
    """Topic -> [(schema, channel, message)] in file order, chunk CRCs checked."""
    out: dict[str, list[tuple[Any, Any, Any]]] = defaultdict(list)
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f, validate_crcs=True).iter_messages():
            out[channel.topic].append((schema, channel, message))
    return out


def _decoded(path: Path, topic: str) -> list[Any]:
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[mcap_protobuf.DecoderFactory()])
        return [m for _, _, _, m in reader.iter_decoded_messages(topics=[topic])]


def _pose(t: Any) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3] = Rotation.from_quat([t.rotation.x, t.rotation.y, t.rotation.z, t.rotation.w]).as_matrix()
    out[:3, 3] = [t.translation.x, t.translation.y, t.translation.z]
    return out


@pytest.fixture(scope="module")
def exported(runs: Runs, simulate_run: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("mcap") / "runs.mcap"
    export_mcap([runs.track, runs.estimate, simulate_run], out)
    return out


def test_every_channel_has_the_schema_named_in_the_docs(exported: Path) -> None:
    documented = _documented_schemas()
    messages = _read(exported)
    assert {t.split("/")[1] for t in messages} == {"track", "estimate", "simulate"}
    for topic, items in messages.items():
        suffix = topic.split("/", 2)[2]
        schema, channel, _ = items[0]
        assert schema.name == documented[suffix], topic
        if schema.name.startswith("foxglove."):
            assert (schema.encoding, channel.message_encoding) == ("protobuf", "protobuf")
        else:
            assert (schema.encoding, channel.message_encoding) == ("jsonschema", "json")
    for suffix in ("camera/image", "camera/annotations", "tf", "scene", "tracking", "summary"):
        assert f"/track/{suffix}" in messages


def test_message_counts_and_stamps_are_the_runs(exported: Path, runs: Runs, simulate_run: Path) -> None:
    messages = _read(exported)
    track_ns = pd.read_csv(runs.track / "tracking.csv")["stamp_ns"].to_numpy()
    est_ns = pd.read_csv(runs.estimate / "estimate.csv")["stamp_ns"].to_numpy()
    sim = pd.read_csv(simulate_run / "timeseries.csv")
    sim_ns = np.round(np.arange(len(sim)) / 30.0 * 1e9).astype(np.int64)
    assert np.allclose(sim["t"].to_numpy() * 1e9, sim_ns, atol=10)
    expected = {"track": track_ns, "estimate": est_ns, "simulate": sim_ns}
    for topic, items in messages.items():
        run = topic.split("/")[1]
        stamps = np.array([m.log_time for _, _, m in items])
        if topic.endswith("/summary"):
            assert len(items) == 1 and stamps[0] == expected[run][0]
            continue
        assert np.array_equal(stamps, expected[run]), topic
        assert all(m.publish_time == m.log_time for _, _, m in items)
    # the stamps inside the messages are the log times too
    images = _decoded(exported, "/track/camera/image")
    assert [im.timestamp.seconds * 10**9 + im.timestamp.nanos for im in images] == track_ns.tolist()
    transforms = _decoded(exported, "/simulate/tf")
    assert [
        tf.transforms[0].timestamp.seconds * 10**9 + tf.transforms[0].timestamp.nanos for tf in transforms
    ] == sim_ns.tolist()


def test_an_image_decodes_to_the_source_frame(exported: Path, runs: Runs) -> None:
    images = _decoded(exported, "/track/camera/image")
    rgb_txt = [
        ln.split() for ln in (runs.sequence / "rgb.txt").read_text().splitlines() if not ln.startswith("#")
    ]
    for k in (0, len(images) - 1):
        decoded = cv2.cvtColor(
            cv2.imdecode(np.frombuffer(images[k].data, np.uint8), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB
        )
        # the stored file's bytes: JPEG for the default synthetic colour frames
        stored = {".png": "png", ".jpg": "jpeg"}[Path(rgb_txt[k][1]).suffix]
        assert stored == "jpeg" and images[k].format == stored and images[k].frame_id == "track/camera"
        assert np.array_equal(decoded, read_rgb(runs.sequence / rgb_txt[k][1]))
    rendered = _decoded(exported, "/simulate/camera/image")
    assert len(rendered) == 30 and rendered[0].format == "jpeg"
    frame = cv2.imdecode(np.frombuffer(rendered[0].data, np.uint8), cv2.IMREAD_COLOR)
    assert frame.shape == (480, 640, 3) and frame.std() > 5  # a textured frame, not a blank canvas


def test_transform_chain_gives_back_the_ground_truth_poses(exported: Path, runs: Runs) -> None:
    stamps = pd.read_csv(runs.track / "tracking.csv")["stamp_ns"].to_numpy()
    cam_truth, _ = read_pose_file(runs.sequence / "groundtruth.txt").interpolate(stamps)
    obj_truth, _ = read_pose_file(runs.sequence / "object_groundtruth.txt").interpolate(stamps)
    for k, msg in enumerate(_decoded(exported, "/track/tf")):
        tf = {(t.parent_frame_id, t.child_frame_id): _pose(t) for t in msg.transforms}
        world_cam = tf[("track/world", "track/camera")]
        world_obj = tf[("track/world", "track/object")]
        assert np.allclose(world_cam, cam_truth[k], atol=1e-9)
        # the chain camera -> world -> object is the true camera_from_object
        chain = np.linalg.inv(world_cam) @ world_obj
        assert np.allclose(chain, np.linalg.inv(cam_truth[k]) @ obj_truth[k], atol=1e-9)
        # the plane + H estimate is within a millimetre and a few tenths of a degree of it
        est = tf[("track/camera", "track/object_estimated")]
        assert np.linalg.norm(est[:3, 3] - chain[:3, 3]) < 1e-3
        angle = Rotation.from_matrix(est[:3, :3].T @ chain[:3, :3]).magnitude()
        assert np.degrees(angle) < 0.5


def test_simulated_camera_pose_matches_the_robot_kinematics(exported: Path, simulate_run: Path) -> None:
    """The camera pose rebuilt from the true features and the object motion equals forward
    kinematics of the logged joints (an independent path: pinocchio on q). Row k's ``q{j}`` are
    the joints at the end of period k, i.e. at the stamp of row k + 1."""
    from vscli.config import load_config
    from vscli.simulation import SimulationConfig
    from vscli.simulation.scenario import build_scenario

    cfg = load_config(SimulationConfig, simulate_run / "config.resolved.yaml")
    robot = build_scenario(cfg).robot
    assert robot is not None
    table = pd.read_csv(simulate_run / "timeseries.csv")
    q = table[[f"q{j}" for j in range(1, 8)]].to_numpy()
    messages = _decoded(exported, "/simulate/tf")
    assert len(messages) == len(table)
    for k, msg in enumerate(messages):
        tf = {(t.parent_frame_id, t.child_frame_id): _pose(t) for t in msg.transforms}
        truth = robot.base_from_camera(q[k - 1]) if k > 0 else robot.base_from_camera(cfg.robot.q0)
        assert np.allclose(tf[("simulate/world", "simulate/camera")], truth, atol=1e-7), k


def test_tables_are_exported_by_column_name(runs: Runs, tmp_path: Path) -> None:
    """A column another command adds later (here vexec_vx) is exported without a change."""
    track = tmp_path / "track_extra"
    shutil.copytree(runs.track, track)
    table = pd.read_csv(track / "tracking.csv")
    table["vexec_vx"] = np.arange(len(table)) * 0.5
    table.loc[1, "zncc"] = np.nan
    table.to_csv(track / "tracking.csv", index=False)
    out = tmp_path / "x.mcap"
    export_mcap([track], out, images=False)
    messages = _read(out)
    assert "/track_extra/camera/image" not in messages
    rows = [json.loads(m.data) for _, _, m in messages["/track_extra/tracking"]]
    assert [r["vexec_vx"] for r in rows] == (np.arange(len(table)) * 0.5).tolist()
    assert "zncc" not in rows[1] and rows[0]["zncc"] == pytest.approx(table["zncc"][0])
    schema = json.loads(messages["/track_extra/tracking"][0][0].data)
    assert set(schema["properties"]) == set(table.columns)


def test_two_runs_with_one_name_get_separate_prefixes(runs: Runs, tmp_path: Path) -> None:
    other = tmp_path / "b" / "track"
    shutil.copytree(runs.track, other)
    out = tmp_path / "two.mcap"
    result = export_mcap([runs.track, other], out, images=False)
    assert result.runs == ["track", "track_2"]
    topics = set(_read(out))
    assert "/track/tf" in topics and "/track_2/tf" in topics
    layout = json.loads(result.layout.read_text())
    assert layout["version"] == 1
    text = json.dumps(layout)
    for path in re.findall(r'"(/track[^"]*)"', text):
        assert path.split(".")[0] in topics, path


def test_layout_opens_image_3d_and_plot_panels_on_exported_topics(exported: Path) -> None:
    layout = json.loads(exported.with_name("runs.layout.json").read_text())
    text = json.dumps(layout)
    kinds = set(re.findall(r'"panelType": "([^"]+)"', text))
    assert {"Image", "ThreeDee", "Plot"} <= kinds  # ThreeDee: the 3D panel
    topics = set(_read(exported))
    for path in re.findall(r'"(/(?:track|estimate|simulate)/[^"]*)"', text):
        assert path.split(".")[0] in topics, path


def test_output_inside_an_input_is_refused_and_nothing_is_left(runs: Runs, tmp_path: Path) -> None:
    before = sorted(p.name for p in runs.track.iterdir())
    with pytest.raises(ExportError, match="equal to or inside the input run folder"):
        export_mcap([runs.track], runs.track / "x.mcap")
    with pytest.raises(ExportError, match="equal to or inside the input run folder"):
        export_mcap([runs.track], runs.track)
    assert sorted(p.name for p in runs.track.iterdir()) == before


def test_a_failed_export_leaves_no_file(runs: Runs, tmp_path: Path) -> None:
    broken = tmp_path / "broken"
    shutil.copytree(runs.track, broken)
    (broken / "tracking.csv").write_text("stamp_ns,ok\n5,1\n3,1\n")
    out = tmp_path / "out" / "x.mcap"
    with pytest.raises(ExportError, match=r"tracking\.csv: stamp_ns: expected strictly increasing"):
        export_mcap([runs.track, broken], out)
    assert not out.parent.exists() or list(out.parent.iterdir()) == []


def test_lost_frames_are_marked(runs: Runs, tmp_path: Path) -> None:
    """A lost frame keeps its image but shows a LOST label, no outline, no features, no estimate."""
    track = tmp_path / "lost"
    shutil.copytree(runs.track, track)
    table = pd.read_csv(track / "tracking.csv")
    table.loc[2, "ok"] = 0
    table.to_csv(track / "tracking.csv", index=False)
    out = tmp_path / "lost.mcap"
    export_mcap([track], out)
    notes = _decoded(out, "/lost/camera/annotations")
    line_loop = 2  # foxglove.PointsAnnotation.Type.LINE_LOOP
    assert [t.text for t in notes[2].texts] == ["LOST"]
    assert not any(p.type == line_loop for p in notes[2].points)
    assert len(notes[2].points) == 1  # only the reference (ground-truth) features remain
    assert notes[1].texts[0].text.startswith("zncc ") and any(p.type == line_loop for p in notes[1].points)
    assert len(_decoded(out, "/lost/camera/image")) == len(table)
    frames = [{t.child_frame_id for t in m.transforms} for m in _decoded(out, "/lost/tf")]
    assert "lost/object_estimated" not in frames[2] and "lost/object_estimated" in frames[1]


def test_epoch_stamps_stay_exact(runs: Runs, tmp_path: Path) -> None:
    """Nanosecond stamps of an epoch-time recording (~1.7e18, beyond float64's 15-16 digits) are
    exported exactly, as log times and as the table's stamp_ns field."""
    track = tmp_path / "epoch"
    shutil.copytree(runs.track, track)
    table = pd.read_csv(track / "tracking.csv")
    table["stamp_ns"] = table["stamp_ns"] + 1_700_000_000_123_456_789
    table.to_csv(track / "tracking.csv", index=False)
    out = tmp_path / "epoch.mcap"
    export_mcap([track], out, images=False)
    items = _read(out)["/epoch/tracking"]
    assert [m.log_time for _, _, m in items] == table["stamp_ns"].tolist()
    assert [json.loads(m.data)["stamp_ns"] for _, _, m in items] == table["stamp_ns"].tolist()


def test_estimate_table_carries_sigma_beside_the_variance(exported: Path, runs: Runs) -> None:
    table = pd.read_csv(runs.estimate / "estimate.csv")
    rows = [json.loads(m.data) for _, _, m in _read(exported)["/estimate/estimate"]]
    assert len(rows) == len(table)
    for row, var in zip(rows, table["var_vx"], strict=True):
        assert row["sigma_vx"] == pytest.approx(np.sqrt(var), rel=1e-12)
        assert row["var_vx"] == pytest.approx(var, rel=1e-12)


def test_a_track_run_whose_sequence_is_gone_exports_its_table(runs: Runs, tmp_path: Path) -> None:
    track = tmp_path / "moved"
    shutil.copytree(runs.track, track)
    config = (track / "config.resolved.yaml").read_text()
    (track / "config.resolved.yaml").write_text(config.replace(str(runs.sequence), str(tmp_path / "gone")))
    result = export_mcap([track], tmp_path / "m.mcap")
    assert set(result.topics) == {"/moved/tracking", "/moved/scene", "/moved/summary"}
    assert result.topics["/moved/tracking"][1] == len(pd.read_csv(track / "tracking.csv"))
    assert any("sequence" in note and "not found" in note for note in result.notes)


@pytest.mark.slow  # a closed loop with the tracker in it, then the tracker again: ~3 s
def test_re_rendered_frames_are_the_frames_the_loop_tracked(tmp_path: Path) -> None:
    """With ``features.source: tracker``, the tracker run again on the re-rendered frames gives the
    features the loop logged: the export re-renders the frames the loop saw."""
    from vscli.config import load_config
    from vscli.export.runs import RenderedImages, load_run
    from vscli.recordings.sequence import Frame
    from vscli.simulation import SimulationConfig, run_simulation
    from vscli.simulation.scenario import build_scenario
    from vscli.tracking.tracker import Tracker

    repo = Path(__file__).resolve().parents[2]
    out = tmp_path / "tracked_loop"
    cfg = load_config(SimulationConfig, repo / "configs" / "paper_exp2.yaml", ["duration_s=0.3"])
    run_simulation(cfg, out)
    run = load_run(out)
    assert isinstance(run.images, RenderedImages)
    scenario = build_scenario(cfg)
    tracker = Tracker(scenario.target, scenario.intrinsics, cfg.features.tracking)
    table = pd.read_csv(out / "timeseries.csv")
    n = len(scenario.points_object)
    for k in range(len(table)):
        frame = run.images.render(k)
        track = tracker.step(Frame(int(run.stamps_ns[k]), frame.rgb, frame.depth_m))
        logged = np.array([[table[f"s{i + 1}_{a}"][k] for a in "xyz"] for i in range(n)])
        assert track.ok
        assert np.allclose(track.points, logged, atol=1e-6), k


@pytest.mark.slow  # another sequence and tracking run: ~2 s
def test_frames_of_an_mcap_recording_are_encoded_as_jpeg(tmp_path: Path) -> None:
    """A sequence stored as MCAP has no image files: its decoded frames are exported as JPEG,
    close to the source frame."""
    from vscli.recordings import open_sequence
    from vscli.scene.config import DefectsConfig, SceneConfig
    from vscli.scene.synth import synthesise_to
    from vscli.tracking.config import TrackConfig
    from vscli.tracking.run import run_tracking

    seq = tmp_path / "seq.mcap"
    synthesise_to(SceneConfig(duration_s=0.2, defects=DefectsConfig()), seq, "mcap")
    track = tmp_path / "track_mcap"
    run_tracking(TrackConfig(sequence=seq, strip_frames=0), track)
    out = tmp_path / "x.mcap"
    export_mcap([track], out)
    images = _decoded(out, "/track_mcap/camera/image")
    source = open_sequence(seq)
    assert len(images) == len(source)
    decoded = cv2.cvtColor(
        cv2.imdecode(np.frombuffer(images[0].data, np.uint8), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB
    )
    assert images[0].format == "jpeg"
    assert np.abs(decoded.astype(float) - source.frame(0).rgb).mean() < 3.0


def test_a_batch_folder_stands_for_its_runs(simulate_run: Path, tmp_path: Path) -> None:
    batch = tmp_path / "sweep"
    for name in ("run-001", "run-000"):
        shutil.copytree(simulate_run, batch / name)
    (batch / "run-002").mkdir()  # a failed run: error.txt only
    (batch / "run-002" / "error.txt").write_text("Traceback …\n")
    (batch / "summary.csv").write_text("run,status\nrun-000,completed\nrun-001,completed\nrun-002,failed\n")
    result = export_mcap([batch], tmp_path / "sweep.mcap", images=False)
    assert result.runs == ["run-000", "run-001"]
    assert {"/run-000/timeseries", "/run-001/timeseries"} <= set(result.topics)
