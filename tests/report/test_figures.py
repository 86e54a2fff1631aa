"""Figures that read at a glance: no legend over data, no overlapping tick labels, axes ranged to
the data, and a visual regression check against committed reference images."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import Collection
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Rectangle
from matplotlib.transforms import Bbox

from vscli.report import load_run, tracking_errors
from vscli.report.figures import (
    FigureItem,
    camera_path,
    comparison_section,
    estimate_section,
    simulate_section,
    sweep_section,
    tracking_section,
)

sys.path.insert(0, str(Path(__file__).resolve().parent))
from report_fixtures import write_estimate_run, write_sim_run, write_sweep_folder, write_tracking_run

# one worker builds the module fixture (pyproject: --dist loadgroup)
pytestmark = pytest.mark.xdist_group("report_figures")

REFERENCE = Path(__file__).resolve().parent / "reference"
CHECK_DPI = 50  # extents scale with the dpi; a low one keeps the checks fast
REFERENCE_DPI = 30  # small, deterministic reference images
# Figures compared pixel by pixel with the committed references (one per kind of layout).
REFERENCE_FIGURES = (
    "simulate__sim_ekf__stability",
    "simulate__sim_ekf__errors",
    "compare__simulate",
    "tracking__track__precision",
    "sweep__sweep__bars",
    "estimate__estimate__components",
)


@pytest.fixture(scope="module")
def items(tmp_path_factory: pytest.TempPathFactory) -> dict[str, FigureItem]:
    root = tmp_path_factory.mktemp("figure-runs")
    ekf = load_run(write_sim_run(root / "sim_ekf", use_ekf=True))
    no_ekf = load_run(write_sim_run(root / "sim_no_ekf", use_ekf=False))
    sections = [
        comparison_section([ekf, no_ekf]),
        simulate_section(ekf),
        estimate_section(load_run(write_estimate_run(root / "estimate"))),
        tracking_section(load_run(write_tracking_run(root / "track", root / "sequence"))),
        sweep_section(load_run(write_sweep_folder(root / "sweep"))),
    ]
    return {i.name: i for s in sections for i in s.items if isinstance(i, FigureItem)}


def _drawn(fig: Figure, dpi: float = CHECK_DPI) -> Figure:
    fig.set_dpi(dpi)
    FigureCanvasAgg(fig).draw()
    return fig


def _densify(points: np.ndarray, step_px: float = 2.0) -> np.ndarray:
    """Points every ``step_px`` along a polyline (display coordinates), so segments count too."""
    points = points[np.isfinite(points).all(axis=1)]
    if len(points) < 2:
        return points
    d = np.diff(points, axis=0)
    n = np.clip((np.hypot(d[:, 0], d[:, 1]) / step_px).astype(int), 1, 50)
    seg = np.repeat(np.arange(len(d)), n)
    frac = (np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n) + 1) / np.repeat(n, n)
    return np.vstack([points[:1], points[seg] + d[seg] * frac[:, None]])


def data_points(fig: Figure) -> np.ndarray:
    """Every plotted datum of every axes (lines, markers, bands, bars) in display coordinates,
    clipped to its axes (what is outside the axes is not drawn)."""
    chunks = []
    for ax in fig.axes:
        if ax.name == "3d":
            continue
        box = ax.bbox
        for artist in ax.get_children():
            if not artist.get_visible():
                continue
            if isinstance(artist, Line2D):
                xy = artist.get_xydata()
                if len(xy) == 0:
                    continue
                pts = artist.get_transform().transform(np.asarray(xy, dtype=float))
                pts = _densify(pts) if artist.get_linestyle() not in ("None", "", " ") else pts
            elif isinstance(artist, Rectangle) and artist is not ax.patch:
                corners = artist.get_window_extent().get_points()
                (x0, y0), (x1, y1) = corners
                pts = _densify(np.array([[x0, y0], [x0, y1], [x1, y1], [x1, y0], [x0, y0]]))
            elif isinstance(artist, Collection):
                paths = [artist.get_transform().transform(p.vertices) for p in artist.get_paths()]
                offsets = artist.get_offset_transform().transform(artist.get_offsets())
                pts = np.vstack([*paths, offsets]) if paths else offsets
            else:
                continue
            pts = pts[np.isfinite(pts).all(axis=1)]
            inside = (
                (pts[:, 0] >= box.x0) & (pts[:, 0] <= box.x1) & (pts[:, 1] >= box.y0) & (pts[:, 1] <= box.y1)
            )
            chunks.append(pts[inside])
    return np.vstack(chunks) if chunks else np.zeros((0, 2))


def legend_overlaps(fig: Figure) -> list[str]:
    """Legends (of axes and of the figure) whose box covers plotted data; [] when none does."""
    renderer = fig.canvas.get_renderer()  # type: ignore[attr-defined]
    points = data_points(fig)
    legends = [ax.get_legend() for ax in fig.axes if ax.get_legend() is not None] + list(fig.legends)
    found = []
    for legend in legends:
        box = legend.get_window_extent(renderer)
        inside = (
            (points[:, 0] > box.x0)
            & (points[:, 0] < box.x1)
            & (points[:, 1] > box.y0)
            & (points[:, 1] < box.y1)
        )
        if inside.any():
            found.append(f"legend at {box.bounds} covers {int(inside.sum())} data points")
    return found


def tick_label_overlaps(fig: Figure) -> list[str]:
    """Pairs of tick labels of one axis whose boxes intersect; [] when none do."""
    renderer = fig.canvas.get_renderer()  # type: ignore[attr-defined]
    found = []
    for ax in fig.axes:
        axes = [ax.xaxis, ax.yaxis] + ([ax.zaxis] if hasattr(ax, "zaxis") else [])
        for axis in axes:
            boxes: list[tuple[str, Bbox]] = []
            for label in axis.get_ticklabels(which="both"):
                if label.get_visible() and label.get_text().strip():
                    box = label.get_window_extent(renderer).shrunk(0.95, 0.9)
                    if ax.bbox.expanded(1.5, 1.5).overlaps(box):  # drawn ticks only
                        boxes.append((label.get_text(), box))
            for i, (text_a, a) in enumerate(boxes):
                for text_b, b in boxes[i + 1 :]:
                    if a.overlaps(b):
                        found.append(f"{ax.get_title()!r}: tick labels {text_a!r} and {text_b!r} overlap")
    return found


# ---------------------------------------------------------------- the checks fail when they should


def test_legend_check_catches_a_legend_over_the_data() -> None:
    fig = Figure(figsize=(6, 3))
    ax = fig.subplots()
    t = np.linspace(0, 10, 200)
    ax.plot(t, np.sin(t), label="a curve")
    ax.plot(t, np.cos(t), label="another one")
    ax.legend(loc="center")
    assert legend_overlaps(_drawn(fig)), "a legend in the middle of two sine waves covers them"
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0))
    assert legend_overlaps(_drawn(fig)) == [], "the same legend outside the axes covers nothing"


def test_tick_check_catches_the_old_symlog_labels() -> None:
    fig = Figure(figsize=(10, 2.3))
    ax = fig.subplots()
    t = np.linspace(0, 12, 360)
    dv = 1e-6 * np.sin(t) * np.exp(-t)
    ax.plot(t, dv)
    ax.set_yscale("symlog", linthresh=max(np.abs(dv).max() * 1e-3, 1e-12))  # the old choice
    assert tick_label_overlaps(_drawn(fig)), "10⁻⁹, 0 and −10⁻⁹ overlap"


def test_tick_check_catches_crowded_minor_labels_of_a_log_axis() -> None:
    fig = Figure(figsize=(5.25, 3))
    ax = fig.subplots()
    fig.subplots_adjust(left=0.1, right=0.9)
    x = np.geomspace(0.1, 8.0, 50)  # the precision range of the old report
    ax.plot(x, np.linspace(0, 1, 50))
    ax.set_xscale("log")
    ax.set_xlim(0.1, 8.0)  # matplotlib then labels the minor ticks: 2, 3, 4, 6 × 10^k
    assert tick_label_overlaps(_drawn(fig, dpi=100))


# ---------------------------------------------------------------- every report figure passes them


@pytest.mark.slow
def test_every_kind_of_figure_is_checked(items: dict[str, FigureItem]) -> None:
    expected = {
        "compare__simulate",
        "simulate__sim_ekf__stability",
        "simulate__sim_ekf__errors",
        "simulate__sim_ekf__trajectory3d",
        "simulate__sim_ekf__twist",
        "simulate__sim_ekf__joints",
        "simulate__sim_ekf__image",
        "simulate__sim_ekf__vd",
        "simulate__sim_ekf__velocity_limits",
        "estimate__estimate__components",
        "estimate__estimate__consistency",
        "tracking__track__error",
        "tracking__track__precision",
        "tracking__track__error3d",
        "sweep__sweep__bars",
    }
    assert expected <= set(items)


FIGURES = (
    "compare__simulate",
    "simulate__sim_ekf__stability",
    "simulate__sim_ekf__errors",
    "simulate__sim_ekf__trajectory3d",
    "simulate__sim_ekf__twist",
    "simulate__sim_ekf__joints",
    "simulate__sim_ekf__image",
    "simulate__sim_ekf__vd",
    "simulate__sim_ekf__velocity_limits",
    "estimate__estimate__components",
    "estimate__estimate__consistency",
    "tracking__track__error",
    "tracking__track__precision",
    "tracking__track__error3d",
    "sweep__sweep__bars",
)


@pytest.mark.slow
@pytest.mark.parametrize("name", FIGURES)
def test_no_legend_over_data_and_no_overlapping_tick_labels(items: dict[str, FigureItem], name: str) -> None:
    fig = items[name].figure
    assert fig is not None
    _drawn(fig)
    assert legend_overlaps(fig) == []
    assert tick_label_overlaps(fig) == []
    for ax in fig.axes:
        if ax.get_visible() and ax.name != "3d":
            assert ax.get_ylabel().strip(), f"{name}: {ax.get_title()!r} has no y label"
            if ax.get_ylabel().endswith(")") is False:
                pytest.fail(f"{name}: y label {ax.get_ylabel()!r} has no unit in parentheses")


@pytest.mark.slow
def test_precision_curve_is_ranged_to_the_errors(items: dict[str, FigureItem], tmp_path: Path) -> None:
    fig = items["tracking__track__precision"].figure
    assert fig is not None
    (ax,) = fig.axes
    run = load_run(write_tracking_run(tmp_path / "track", tmp_path / "sequence"))
    errors = tracking_errors(run)
    assert errors is not None
    smallest, largest = float(np.nanmin(errors)), float(np.nanmax(errors))
    lo, hi = ax.get_xlim()
    assert ax.get_xscale() == "log"
    assert smallest / 1.5 <= lo <= smallest and largest <= hi <= largest * 1.5


def test_camera_path_is_the_product_of_exact_steps() -> None:
    """exp of each held twist (closed form) against SciPy's matrix exponential."""
    import pandas as pd
    from scipy.linalg import expm

    rng = np.random.default_rng(4)
    n = 40
    twist = rng.normal(0, [0.05, 0.05, 0.05, 0.4, 0.4, 0.4], size=(n, 6))
    twist[5] = 0.0  # a zero rotation takes the series branch
    t = np.cumsum(rng.uniform(0.02, 0.05, n)) - 0.02
    table = pd.DataFrame(
        {"t": t, **{f"vcam_{c}": twist[:, k] for k, c in enumerate(("vx", "vy", "vz", "wx", "wy", "wz"))}}
    )
    poses = camera_path(table)
    assert poses is not None
    expected = np.eye(4)
    for k in range(n - 1):
        hat = np.zeros((4, 4))
        w = twist[k, 3:]
        hat[:3, :3] = [[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]]
        hat[:3, 3] = twist[k, :3]
        expected = expected @ expm(hat * (t[k + 1] - t[k]))
        np.testing.assert_allclose(poses[k + 1], expected, atol=1e-12)


# ---------------------------------------------------------------- visual regression


@pytest.mark.slow
@pytest.mark.parametrize("name", REFERENCE_FIGURES)
def test_figure_matches_its_reference_image(items: dict[str, FigureItem], name: str, tmp_path: Path) -> None:
    """Layout regressions fail here. After an intended change, regenerate the references with
    ``VSCLI_UPDATE_REFERENCE=1 python -m pytest tests/report/test_figures.py`` and look at them."""
    from matplotlib.testing.compare import compare_images

    fig = items[name].figure
    assert fig is not None
    actual = tmp_path / f"{name}.png"
    fig.savefig(actual, dpi=REFERENCE_DPI, metadata={"Software": None})
    expected = REFERENCE / f"{name}.png"
    if os.environ.get("VSCLI_UPDATE_REFERENCE"):
        expected.write_bytes(actual.read_bytes())
    assert expected.is_file(), f"no reference image {expected}; run with VSCLI_UPDATE_REFERENCE=1"
    result = compare_images(str(expected), str(actual), tol=3.0)
    assert result is None, result


@pytest.mark.slow
@pytest.mark.parametrize("name", ["estimate__estimate__consistency"])
def test_log_axes_label_without_mathtext(items: dict[str, FigureItem], name: str) -> None:
    """Log axes label their ticks in plain text (mathtext parsing was half of such a figure's
    drawing time, docs/performance.md) and still carry at least two labels."""
    fig = items[name].figure
    assert fig is not None
    _drawn(fig)
    log_axes = [ax for ax in fig.axes if ax.get_yscale() == "log"]
    assert log_axes, f"{name}: expected a log axis in the fixture"
    for ax in log_axes:
        lo, hi = ax.get_ylim()
        ticks = ax.get_yticklabels(which="both")
        labels = [t.get_text() for t in ticks if t.get_text() and lo <= t.get_position()[1] <= hi]
        assert len(labels) >= 2, labels
        assert not any("$" in label for label in labels), labels
