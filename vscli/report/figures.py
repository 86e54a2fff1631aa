"""The report's figures and tables, one builder per section, from the tables the runs wrote.

Figures are :class:`matplotlib.figure.Figure` objects made without pyplot (no global state, no
display: rendered by the Agg and SVG canvases when saved). Every builder returns a
:class:`Section` of figures, tables and images; a quantity a run did not record is left out.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from numpy.typing import NDArray

from vscli.evaluation.stats import stats_block
from vscli.geometry import TWIST_COMPONENTS
from vscli.report.runs import Run, config_differences, flatten, get_path

__all__ = [
    "FigureItem",
    "ImageItem",
    "Section",
    "TableItem",
    "comparison_section",
    "estimate_section",
    "precision_curve",
    "simulate_section",
    "sweep_section",
    "tracking_errors",
    "tracking_section",
]

FloatArray = NDArray[np.float64]
TWIST = TWIST_COMPONENTS
TWIST_UNITS = ("m/s", "m/s", "m/s", "rad/s", "rad/s", "rad/s")
PRECISION_THRESHOLDS_PX = np.linspace(0.0, 20.0, 81)


@dataclass
class FigureItem:
    """A figure to save as PNG and SVG and embed."""

    name: str
    figure: Figure
    caption: str


@dataclass
class TableItem:
    """A table to save as CSV and Markdown and embed."""

    name: str
    table: pd.DataFrame
    caption: str
    collapsed: bool = False


@dataclass
class ImageItem:
    """An image a run already wrote (e.g. ``strip.png``), copied and embedded."""

    name: str
    path: Path
    caption: str


@dataclass
class Section:
    """A titled part of the report."""

    title: str
    anchor: str
    intro: str = ""
    items: list[FigureItem | TableItem | ImageItem] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)


def _figure(rows: int = 1, cols: int = 1, *, width: float = 10.0, height: float | None = None) -> Figure:
    fig = Figure(figsize=(width, height if height is not None else 2.9 * rows + 0.6), layout="constrained")
    fig.subplots(rows, cols, squeeze=False)
    return fig


def _axes(fig: Figure) -> list[Axes]:
    return list(fig.axes)


def _col(table: pd.DataFrame, name: str) -> FloatArray | None:
    if name not in table.columns:
        return None
    values = pd.to_numeric(table[name], errors="coerce").to_numpy(dtype=float)
    return values if np.isfinite(values).any() else None


def _time_s(table: pd.DataFrame) -> FloatArray:
    if "t" in table.columns:
        return pd.to_numeric(table["t"], errors="coerce").to_numpy(dtype=float)
    if "stamp_ns" in table.columns:
        stamps = table["stamp_ns"].to_numpy(dtype=np.int64)
        return (stamps - stamps[0]).astype(float) * 1e-9
    return np.arange(len(table), dtype=float)


def _indices(table: pd.DataFrame, prefix: str, suffix: str) -> list[int]:
    found = []
    for col in table.columns:
        if col.startswith(prefix) and col.endswith(suffix):
            middle = col[len(prefix) : len(col) - len(suffix)]
            if middle.isdigit():
                found.append(int(middle))
    return sorted(found)


def _slug(text: str) -> str:
    keep = "".join(c if c.isalnum() or c in "-_." else "-" for c in text)
    return "-".join(part for part in keep.split("-") if part)[:80] or "run"


def _finish(ax: Axes, ylabel: str, *, xlabel: str = "time (s)", legend: bool = True) -> None:
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(True, alpha=0.3)
    if legend and ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize="small", loc="best")


def _round_table(table: pd.DataFrame) -> pd.DataFrame:
    out = table.copy()
    for col in out.columns:
        if pd.api.types.is_float_dtype(out[col]):
            out[col] = out[col].map(lambda v: float(f"{v:.4g}") if np.isfinite(v) else v)
    return out


def _scalars_table(data: dict[str, Any], *, skip: Sequence[str] = ()) -> pd.DataFrame:
    """Scalar entries of nested ``data`` as (quantity, value) rows; statistics blocks left out."""
    blocks = {name for name, _ in _walk_blocks(data)}
    rows = [
        {"quantity": key, "value": value}
        for key, value in flatten(data).items()
        if not any(key.startswith(s) for s in skip)
        and isinstance(value, (int, float, str, bool))
        and not any(key.startswith(f"{b}.") for b in blocks)
    ]
    return pd.DataFrame(rows, columns=["quantity", "value"])


def _blocks_table(data: dict[str, Any]) -> pd.DataFrame | None:
    """Statistics blocks (rmse, mean, median, std, min, max, count) of ``data``, one row each."""
    rows = [{"quantity": name, **block} for name, block in _walk_blocks(data)]
    return pd.DataFrame(rows) if rows else None


def _metrics_items(prefix: str, data: dict[str, Any], what: str) -> list[TableItem]:
    items = []
    blocks = _blocks_table(data)
    if blocks is not None:
        items.append(TableItem(f"{prefix}__stats", blocks, f"Statistics blocks of {what}."))
    scalars = _scalars_table(data)
    if len(scalars):
        items.append(TableItem(f"{prefix}__values", scalars, f"Other values of {what}.", collapsed=True))
    return items


def _chi2_bounds(dof: FloatArray, probability: float = 0.95) -> tuple[FloatArray, FloatArray]:
    from scipy.stats import chi2

    tail = (1.0 - probability) / 2.0
    return chi2.ppf(tail, dof), chi2.ppf(1.0 - tail, dof)


def _shade(ax: Axes, t: FloatArray, mask: FloatArray | NDArray[np.bool_], color: str, label: str) -> None:
    mask = np.asarray(mask, dtype=bool)
    if not mask.any():
        return
    step = float(np.median(np.diff(t))) if t.size > 1 else 1.0
    edges = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(int), [0]])))
    for i, (start, stop) in enumerate(zip(edges[::2], edges[1::2], strict=True)):
        ax.axvspan(
            t[start], t[stop - 1] + step, color=color, alpha=0.15, lw=0, label=label if i == 0 else None
        )


# ---------------------------------------------------------------- tracking


def _read_timed_rows(path: Path, width: int) -> tuple[NDArray[np.int64], FloatArray] | None:
    if not path.is_file():
        return None
    rows = [
        line.split()
        for line in path.read_text(encoding="utf-8").splitlines()
        if line.strip() and not line.lstrip().startswith("#")
    ]
    rows = [r for r in rows if len(r) == width + 1]
    if not rows:
        return None
    stamps = np.array([round(float(r[0]) * 1e9) for r in rows], dtype=np.int64)
    values = np.array([[float(v) for v in r[1:]] for r in rows], dtype=float)
    return stamps, values


def _template_corners(run: Run) -> FloatArray | None:
    import yaml

    sequence = run.config.get("sequence")
    candidates = [run.config.get("target")]
    if sequence:
        candidates.append(str(Path(sequence) / "target.yaml"))
    for candidate in candidates:
        if not candidate or not Path(candidate).is_file():
            continue
        data = yaml.safe_load(Path(candidate).read_text(encoding="utf-8")) or {}
        template = data.get("template") if isinstance(data, dict) else None
        if template:
            return np.asarray(template, dtype=float).reshape(-1, 2)
    return None


def tracking_errors(run: Run) -> FloatArray | None:
    """Per-frame alignment error ``e_AL`` (px) of a tracking run, NaN where the frame was lost.

    Taken from an ``e_al_px`` column when the tracker wrote one; otherwise computed from the
    sequence's ground-truth ``homography.txt`` on the template polygon's corners,
    ``e_AL = sqrt(1/m Σ ‖H c_i − H* c_i‖²)``. None when no ground truth is available.
    """
    table = run.table
    for name in ("e_al_px", "e_al"):
        values = _col(table, name)
        if values is not None:
            return values
    sequence = run.config.get("sequence")
    corners = _template_corners(run)
    if not sequence or corners is None or "stamp_ns" not in table.columns:
        return None
    truth = _read_timed_rows(Path(sequence) / "homography.txt", 9)
    names = [f"h{r}{c}" for r in range(3) for c in range(3)]
    if truth is None or not set(names) <= set(table.columns):
        return None
    gt_stamps, gt_values = truth
    stamps = table["stamp_ns"].to_numpy(dtype=np.int64)
    index = np.clip(np.searchsorted(gt_stamps, stamps), 0, len(gt_stamps) - 1)
    prev = np.clip(index - 1, 0, len(gt_stamps) - 1)
    nearest = np.where(np.abs(gt_stamps[prev] - stamps) < np.abs(gt_stamps[index] - stamps), prev, index)
    matched = np.abs(gt_stamps[nearest] - stamps) <= 5_000_000  # 5 ms
    est = table[names].to_numpy(dtype=float).reshape(-1, 3, 3)
    gt = gt_values[nearest].reshape(-1, 3, 3)
    homog = np.concatenate([corners, np.ones((len(corners), 1))], axis=1)  # (m, 3)

    def project(h: FloatArray) -> FloatArray:
        p = np.einsum("kij,mj->kmi", h, homog)
        return p[..., :2] / p[..., 2:3]

    err = np.sqrt(np.mean(np.sum((project(est) - project(gt)) ** 2, axis=-1), axis=-1))
    ok = _col(table, "ok")
    if ok is not None:
        err = np.where(ok > 0.5, err, np.nan)
    return np.where(matched, err, np.nan)


def precision_curve(errors_px: FloatArray, thresholds_px: FloatArray = PRECISION_THRESHOLDS_PX) -> FloatArray:
    """Fraction of frames with ``e_AL ≤ t`` for each threshold ``t`` (lost frames count as misses)."""
    errors = np.where(np.isfinite(errors_px), errors_px, np.inf)
    return np.mean(errors[None, :] <= thresholds_px[:, None], axis=1)


def _walk_blocks(data: Any, prefix: str = "") -> list[tuple[str, dict[str, float]]]:
    found: list[tuple[str, dict[str, float]]] = []
    if isinstance(data, dict):
        if {"rmse", "mean", "max"} <= set(data):
            return [(prefix.rstrip("."), data)]
        for key, value in data.items():
            found.extend(_walk_blocks(value, f"{prefix}{key}."))
    return found


def tracking_section(run: Run) -> Section:
    """e_AL over time, precision curve, success rate, strip, 3D feature errors."""
    slug = _slug(run.label)
    section = Section(f"Tracking: {run.label}", f"tracking-{slug}", intro=f"Run folder `{run.path}`.")
    table = run.table
    t = _time_s(table)
    errors = tracking_errors(run)
    ok = _col(table, "ok")
    threshold = float(run.config.get("success_threshold_px", 5.0) or 5.0)
    fig = _figure(2, 1, height=5.6)
    ax_err, ax_z = _axes(fig)
    if errors is not None:
        ax_err.plot(t, errors, color="C0", lw=1.2, label="e_AL")
        peak = float(np.nanmax(errors, initial=0.0))
        if peak > 0.2 * threshold:
            ax_err.axhline(threshold, color="C3", ls="--", lw=1, label=f"success threshold {threshold:g} px")
        else:
            ax_err.set_ylim(0, 1.3 * peak if peak > 0 else 1.0)
        if peak > 50 * max(threshold, 1.0):
            ax_err.set_yscale("log")
    else:
        section.notes.append("No ground-truth homography for this sequence: e_AL is not available.")
    if ok is not None:
        _shade(ax_err, t, ok < 0.5, "C3", "lost")
    _finish(ax_err, "e_AL (px)")
    ax_err.set_title("Alignment error of the template corners")
    zncc = _col(table, "zncc")
    if zncc is not None:
        ax_z.plot(t, zncc, color="C2", lw=1.2, label="ZNCC")
    time_ms = _col(table, "time_ms")
    if time_ms is not None:
        twin = ax_z.twinx()
        twin.plot(t, time_ms, color="C7", lw=0.8, alpha=0.7)
        twin.set_ylabel("time per frame (ms)", color="C7")
    _finish(ax_z, "ZNCC")
    ax_z.set_title("Template similarity (and time per frame, grey)")
    section.items.append(FigureItem(f"tracking__{slug}__error", fig, "e_AL per frame (lost frames shaded)."))

    if errors is not None:
        curve = precision_curve(errors)
        fig = _figure(1, 1, width=6.5, height=4.0)
        (ax,) = _axes(fig)
        ax.plot(PRECISION_THRESHOLDS_PX, curve, color="C0", lw=1.8)
        at5 = float(precision_curve(errors, np.array([5.0]))[0])
        ax.axvline(5.0, color="C7", ls=":", lw=1)
        ax.annotate(f"P@5px = {at5:.3f}", (5.0, at5), textcoords="offset points", xytext=(8, -14))
        ax.set_ylim(0, 1.02)
        ax.set_xlim(0, 20)
        _finish(ax, "fraction of frames with e_AL ≤ t", xlabel="threshold t (px)", legend=False)
        ax.set_title("Precision curve")
        section.items.append(
            FigureItem(f"tracking__{slug}__precision", fig, "Precision over thresholds 0–20 px.")
        )
        rows = [
            {"quantity": f"precision @ {p:g} px", "value": float(precision_curve(errors, np.array([p]))[0])}
            for p in (2.0, 5.0, 10.0)
        ]
        rows.append(
            {
                "quantity": f"success rate (e_AL ≤ {threshold:g} px)",
                "value": float(np.mean(np.nan_to_num(errors, nan=np.inf) <= threshold)),
            }
        )
        rows += [{"quantity": f"e_AL {k} (px)", "value": v} for k, v in stats_block(errors).items()]
        if ok is not None:
            rows.append({"quantity": "frames tracked (ok)", "value": float(np.mean(ok > 0.5))})
        section.items.append(
            TableItem(f"tracking__{slug}__accuracy", pd.DataFrame(rows), "Tracking accuracy.")
        )

    strip = run.path / "strip.png"
    if strip.is_file():
        section.items.append(
            ImageItem(f"tracking__{slug}__strip", strip, "Frames with the tracked template.")
        )

    blocks = {k: v for k, v in _walk_blocks(run.metrics) if "3d" in k.lower() or "mm" in k.lower()}
    per_feature = list(blocks.items())
    if per_feature:
        fig = _figure(1, 1, width=7.0, height=3.8)
        (ax,) = _axes(fig)
        names = [k for k, _ in per_feature]
        x = np.arange(len(names))
        for j, stat in enumerate(("rmse", "mean", "median", "max")):
            values = [float(v.get(stat, np.nan)) for _, v in per_feature]
            ax.bar(x + (j - 1.5) * 0.2, values, width=0.2, label=stat)
        ax.set_xticks(x, names, rotation=15, fontsize="small")
        _finish(ax, "3D feature error", xlabel="")
        ax.set_title("3D feature errors")
        section.items.append(FigureItem(f"tracking__{slug}__error3d", fig, "3D feature error statistics."))
    f3d = _feature_3d_errors(run)
    if f3d is not None:
        fig = _figure(1, 1, height=3.6)
        (ax,) = _axes(fig)
        for i, series in enumerate(f3d.T):
            ax.plot(t, series, lw=1, label=f"feature {i}")
        _finish(ax, "3D error (mm)")
        ax.set_title("3D feature error per frame")
        section.items.append(FigureItem(f"tracking__{slug}__error3d_time", fig, "3D error of each feature."))
    section.items.extend(_metrics_items(f"tracking__{slug}__metrics", run.metrics, "metrics.json"))
    return section


def _feature_3d_errors(run: Run) -> FloatArray | None:
    cols = [c for c in run.table.columns if c.startswith("e3d") and c.endswith("_mm")]
    if not cols:
        return None
    return run.table[sorted(cols)].to_numpy(dtype=float)


# ---------------------------------------------------------------- velocity estimation


def _twist_panels(
    t: FloatArray, table: pd.DataFrame, title: str, *, band: bool = True
) -> tuple[Figure, list[dict[str, Any]]]:
    fig = _figure(3, 2, height=7.6)
    axes = _axes(fig)
    stats_rows: list[dict[str, Any]] = []
    for i, (comp, unit) in enumerate(zip(TWIST, TWIST_UNITS, strict=True)):
        ax = axes[(i % 3) * 2 + i // 3]
        truth = _col(table, f"vd_true_{comp}")
        est = _col(table, f"vd_hat_{comp}")
        if truth is not None:
            ax.plot(t, truth, color="k", lw=1.2, label="truth")
        if est is not None:
            ax.plot(t, est, color="C0", lw=1.2, label="estimate")
            var = _col(table, f"var_{comp}")
            if band and var is not None:
                sd = 2.0 * np.sqrt(np.clip(var, 0, None))
                ax.fill_between(t, est - sd, est + sd, color="C0", alpha=0.2, lw=0, label="±2σ")
        shown = np.concatenate([v[np.isfinite(v)] for v in (truth, est) if v is not None] or [np.zeros(1)])
        if shown.size:
            lo, hi = float(shown.min()), float(shown.max())
            pad = 0.15 * max(hi - lo, 1e-6)
            ax.set_ylim(lo - pad, hi + pad)  # the initial ±2σ band would dwarf the signal
        if truth is not None and est is not None:
            stats_rows.append({"component": comp, "unit": unit, **stats_block(est - truth)})
        ax.set_title(f"v_d {comp}", fontsize="medium")
        _finish(ax, unit, legend=i == 0)
    fig.suptitle(title)
    return fig, stats_rows


def _nis_dof(run: Run) -> FloatArray | None:
    table = run.table
    n_meas = _col(table, "n_measured")
    if n_meas is not None:
        return 3.0 * n_meas
    for key in ("nis_dof", "nis.dof", "dof.nis"):
        value = get_path(run.metrics, key)
        if isinstance(value, (int, float)):
            return np.full(len(table), float(value))
    source = run.config.get("input")
    if source:
        tracking = Path(source) / "tracking.csv"
        if tracking.is_file():
            header = pd.read_csv(tracking, nrows=1)
            n = len(_indices(header, "x", ""))
            if n:
                return np.full(len(table), 3.0 * n)
    return None


def estimate_section(run: Run) -> Section:
    """Estimate against truth per component, error statistics, NIS/NEES against their bounds."""
    slug = _slug(run.label)
    section = Section(
        f"Velocity estimate: {run.label}", f"estimate-{slug}", intro=f"Run folder `{run.path}`."
    )
    table = run.table
    t = _time_s(table)
    fig, stats_rows = _twist_panels(t, table, "Relative twist v_d: EKF estimate against ground truth")
    if "reset" in table.columns:
        resets = t[pd.to_numeric(table["reset"], errors="coerce").fillna(0).to_numpy() > 0.5]
        for ax in _axes(fig):
            for r in resets[1:]:
                ax.axvline(r, color="C3", lw=0.6, alpha=0.5)
    section.items.append(
        FigureItem(f"estimate__{slug}__components", fig, "v_d per component (resets in red).")
    )
    section.notes.extend(_estimate_verdict_notes(run))
    if "vd_smooth_vx" in table.columns:
        section.items.append(
            FigureItem(
                f"estimate__{slug}__smooth", _smooth_panels(t, table), "Offline RTS smoother (--smooth)."
            )
        )
    if stats_rows:
        section.items.append(
            TableItem(
                f"estimate__{slug}__errors", pd.DataFrame(stats_rows), "Error (estimate − truth) statistics."
            )
        )
    else:
        section.notes.append("No ground-truth v_d in this run: error statistics are not available.")
    section.items.extend(_consistency(run, t, slug))
    section.items.extend(_metrics_items(f"estimate__{slug}__metrics", run.metrics, "metrics.json"))
    return section


def _consistency(run: Run, t: FloatArray, slug: str) -> list[FigureItem | TableItem]:
    table = run.table
    nis, nees = _col(table, "nis"), _col(table, "nees")
    if nis is None and nees is None:
        return []
    fig = _figure(2, 1, height=5.6)
    ax_nis, ax_nees = _axes(fig)
    rows: list[dict[str, Any]] = []
    for ax, values, dof, name in (
        (ax_nis, nis, _nis_dof(run), "NIS"),
        (ax_nees, nees, np.full(len(table), 6.0), "NEES"),
    ):
        ax.set_title(f"{name} against its chi-square 95% bounds")
        if values is None:
            ax.text(0.5, 0.5, f"no {name} recorded", ha="center", va="center", transform=ax.transAxes)
            continue
        ax.plot(t, values, color="C0", lw=0.9, label=name)
        if dof is not None:
            lo, hi = _chi2_bounds(dof)
            ax.plot(t, lo, color="C3", ls="--", lw=1, label="2.5% / 97.5% quantiles")
            ax.plot(t, hi, color="C3", ls="--", lw=1)
            finite = np.isfinite(values)
            inside = (values >= lo) & (values <= hi)
            rows.append(
                {
                    "statistic": name,
                    "dof": float(np.nanmedian(dof)),
                    "mean": float(np.nanmean(values)),
                    "mean / dof": float(np.nanmean(values[finite] / dof[finite]))
                    if finite.any()
                    else math.nan,
                    "fraction inside 95% bounds": float(np.mean(inside[finite]))
                    if finite.any()
                    else math.nan,
                }
            )
        if np.nanmax(values, initial=0) > 0:
            ax.set_yscale("log")
        _finish(ax, name)
    items: list[FigureItem | TableItem] = [
        FigureItem(
            f"estimate__{slug}__consistency", fig, "Filter consistency: NIS (dof 3n) and NEES (dof 6)."
        )
    ]
    if rows:
        items.append(
            TableItem(f"estimate__{slug}__consistency", pd.DataFrame(rows), "Consistency statistics.")
        )
    return items


# ---------------------------------------------------------------- closed loop


def _norm3(table: pd.DataFrame, prefix: str, comps: Sequence[str]) -> FloatArray | None:
    cols = [f"{prefix}{c}" for c in comps]
    if not set(cols) <= set(table.columns):
        return None
    return np.linalg.norm(table[cols].to_numpy(dtype=float), axis=1)


def _joint_limits(run: Run, n: int) -> tuple[FloatArray, FloatArray, FloatArray] | None:
    if get_path(run.config, "robot.kind", "iiwa7") != "iiwa7":
        return None
    try:
        from vscli.robot import DEFAULT_URDF, RobotModel

        urdf = get_path(run.config, "robot.urdf") or DEFAULT_URDF
        limits = RobotModel(Path(urdf)).limits
    except Exception:  # a report still shows the joints when the robot model cannot be built
        return None
    if len(limits.lower) != n:
        return None
    return limits.lower, limits.upper, limits.velocity


def _project(run: Run, xyz: FloatArray) -> tuple[FloatArray, FloatArray, bool]:
    """Pixels (u, v) of camera-frame points (..., 3) with the run's intrinsics, else (X/Z, Y/Z)."""
    z = np.where(np.abs(xyz[..., 2]) > 1e-9, xyz[..., 2], np.nan)
    x, y = xyz[..., 0] / z, xyz[..., 1] / z
    camera = run.config.get("camera")
    if isinstance(camera, dict) and all(k in camera for k in ("fx", "fy", "cx", "cy")):
        return camera["fx"] * x + camera["cx"], camera["fy"] * y + camera["cy"], True
    return x, y, False


def simulate_section(run: Run) -> Section:
    """Stability margins and the image-plane behaviour of one closed-loop run."""
    slug = _slug(run.label)
    table = run.table
    t = _time_s(table)
    section = Section(f"Closed loop: {run.label}", f"simulate-{slug}", intro=f"Run folder `{run.path}`.")
    t_f = get_path(run.config, "controller.t_f")
    proposed = get_path(run.config, "controller.kind", "proposed") == "proposed"

    fig = _figure(2, 2, height=6.4)
    ax_rmse, ax_gain, ax_margin, ax_dv = _axes(fig)
    rmse = _col(table, "rmse")
    if rmse is not None:
        ax_rmse.plot(t, rmse * 1e3, color="C0", lw=1.3, label="RMSE (measured)")
    rmse_true = _col(table, "rmse_true")
    if rmse_true is not None:
        ax_rmse.plot(t, rmse_true * 1e3, color="C1", lw=1.0, ls="--", label="RMSE (true features)")
    if isinstance(t_f, (int, float)) and proposed:
        ax_rmse.axvline(float(t_f), color="C7", ls=":", lw=1, label="t_f")
    _finish(ax_rmse, "feature RMSE (mm)")
    ax_rmse.set_title("Feature error")
    for name, style, label in (
        ("lambda_T", dict(color="C0", lw=1.4), "λT (applied)"),
        ("lambda_T_star", dict(color="C2", ls="--", lw=1), "x* (optimum)"),
        ("lambda_T_max", dict(color="C3", ls="--", lw=1), "x_max (bound)"),
    ):
        values = _col(table, name)
        if values is not None:
            ax_gain.plot(t, values, label=label, **style)  # type: ignore[arg-type]
    _finish(ax_gain, "x = λT")
    ax_gain.set_title("Gain against x* and x_max (31)")
    lam, lam_max = _col(table, "lambda_T"), _col(table, "lambda_T_max")
    saturated = _col(table, "saturated")
    if lam is not None and lam_max is not None:
        margin = lam_max - lam
        ax_margin.plot(t, margin, color="C4", lw=1.2, label="x_max − λT")
        ax_margin.axhline(0.0, color="k", lw=0.8)
        _shade(ax_margin, t, margin <= 0, "C3", "margin ≤ 0")
    if saturated is not None:
        _shade(ax_margin, t, saturated > 0.5, "C1", "saturated")
    _finish(ax_margin, "stability margin")
    ax_margin.set_title("Margin x_max − λT (Proposition 1)")
    dv = _col(table, "dV")
    if dv is not None:
        ax_dv.plot(t, dv, color="C0", lw=0.9, label="ΔV")
        bound = _col(table, "dV_bound")
        if bound is not None:
            ax_dv.plot(t, bound, color="C2", lw=0.9, ls="--", label="bound (34)-(35)")
        pos = dv > 0
        if pos.any():
            ax_dv.plot(t[pos], dv[pos], "o", color="C3", ms=3, label="ΔV > 0")
        scale = np.nanmax(np.abs(dv), initial=0.0)
        if scale > 0:
            ax_dv.set_yscale("symlog", linthresh=max(scale * 1e-3, 1e-12))
        ax_dv.axhline(0.0, color="k", lw=0.8)
    _finish(ax_dv, "ΔV (m²)")
    ax_dv.set_title("Lyapunov change ΔV = ‖e(k+1)‖² − ‖e(k)‖²")
    section.items.append(FigureItem(f"simulate__{slug}__stability", fig, "Stability margins per period."))

    v_norm, w_norm = _norm3(table, "vc_", TWIST[:3]), _norm3(table, "vc_", TWIST[3:])
    if v_norm is not None and w_norm is not None:
        v_max, w_max = get_path(run.config, "robot.v_max"), get_path(run.config, "robot.w_max")
        fig = _figure(1, 1, height=3.4)
        (ax,) = _axes(fig)
        if isinstance(v_max, (int, float)) and isinstance(w_max, (int, float)):
            ax.plot(t, v_norm / v_max, color="C0", lw=1.2, label=f"‖v‖ / v_M ({v_max:g} m/s)")
            ax.plot(t, w_norm / w_max, color="C1", lw=1.2, label=f"‖ω‖ / ω_M ({w_max:g} rad/s)")
            ax.axhline(1.0, color="C3", ls="--", lw=1, label="limit")
            ylabel = "fraction of the limit"
        else:
            ax.plot(t, v_norm, color="C0", lw=1.2, label="‖v‖ (m/s)")
            ax.plot(t, w_norm, color="C1", lw=1.2, label="‖ω‖ (rad/s)")
            ylabel = "commanded speed"
        if saturated is not None:
            _shade(ax, t, saturated > 0.5, "C1", "saturated step")
        _finish(ax, ylabel)
        ax.set_title("Camera velocity command against its limits (31c)")
        section.items.append(FigureItem(f"simulate__{slug}__velocity_limits", fig, "Velocity-limit usage."))

    joints = _indices(table, "q", "")
    joints = [j for j in joints if f"qd{j}" in table.columns]
    if joints:
        q = table[[f"q{j}" for j in joints]].to_numpy(dtype=float)
        qd = table[[f"qd{j}" for j in joints]].to_numpy(dtype=float)
        limits = _joint_limits(run, len(joints))
        fig = _figure(2, 1, height=5.8)
        ax_q, ax_qd = _axes(fig)
        for k, j in enumerate(joints):
            if limits is not None:
                lower, upper, speed = limits
                mid, half = (upper[k] + lower[k]) / 2, (upper[k] - lower[k]) / 2
                ax_q.plot(t, (q[:, k] - mid) / half, lw=1.1, label=f"joint {j}")
                ax_qd.plot(t, qd[:, k] / speed[k], lw=1.1, label=f"joint {j}")
            else:
                ax_q.plot(t, q[:, k], lw=1.1, label=f"joint {j}")
                ax_qd.plot(t, qd[:, k], lw=1.1, label=f"joint {j}")
        if limits is not None:
            for ax in (ax_q, ax_qd):
                ax.axhline(1.0, color="C3", ls="--", lw=1)
                ax.axhline(-1.0, color="C3", ls="--", lw=1)
            _finish(ax_q, "position / limit (−1 … 1)")
            _finish(ax_qd, "speed / limit")
        else:
            _finish(ax_q, "position (rad)")
            _finish(ax_qd, "speed (rad/s)")
        ax_q.set_title("Joint positions against their limits")
        ax_qd.set_title("Joint speeds against their limits")
        section.items.append(FigureItem(f"simulate__{slug}__joints", fig, "Joints against their limits."))

    section.items.extend(_image_trajectories(run, slug))
    if _col(table, "vd_hat_vx") is not None and _col(table, "vd_true_vx") is not None:
        fig, stats_rows = _twist_panels(
            t, table, "Object velocity v_d in the loop: EKF estimate against truth", band=False
        )
        section.items.append(FigureItem(f"simulate__{slug}__vd", fig, "EKF estimate of v_d inside the loop."))
        if stats_rows:
            section.items.append(
                TableItem(
                    f"simulate__{slug}__vd_errors",
                    pd.DataFrame(stats_rows),
                    "v_d error statistics in the loop.",
                )
            )
    section.items.extend(_metrics_items(f"simulate__{slug}__summary", run.summary, "summary.json"))
    return section


def _image_trajectories(run: Run, slug: str) -> list[FigureItem]:
    table = run.table
    feats = [
        i for i in _indices(table, "s", "_x") if {f"s{i}_y", f"s{i}_z", f"sref{i}_x"} <= set(table.columns)
    ]
    if not feats:
        return []
    s = np.stack([table[[f"s{i}_x", f"s{i}_y", f"s{i}_z"]].to_numpy(dtype=float) for i in feats], axis=1)
    ref = np.stack(
        [table[[f"sref{i}_x", f"sref{i}_y", f"sref{i}_z"]].to_numpy(dtype=float) for i in feats], axis=1
    )
    su, sv, pixels = _project(run, s)
    ru, rv, _ = _project(run, ref)
    fig = _figure(1, 1, width=7.5, height=6.0)
    (ax,) = _axes(fig)
    colors = itertools.cycle([f"C{k}" for k in range(10)])
    for k, color in zip(range(len(feats)), colors, strict=False):
        ax.plot(ru[:, k], rv[:, k], color=color, ls="--", lw=0.9, alpha=0.8)
        ax.plot(su[:, k], sv[:, k], color=color, lw=1.4)
        ax.plot(su[0, k], sv[0, k], "o", color=color, mfc="none", ms=8)
        ax.plot(su[-1, k], sv[-1, k], "s", color=color, ms=6)
        ax.plot(ru[-1, k], rv[-1, k], "x", color="k", ms=8, mew=1.5)
    handles = [
        ax.plot([], [], "k-", lw=1.4, label="feature s_i(t)")[0],
        ax.plot([], [], "k--", lw=0.9, label="reference s*_i(t)")[0],
        ax.plot([], [], "ko", mfc="none", label="initial")[0],
        ax.plot([], [], "ks", label="final")[0],
        ax.plot([], [], "kx", mew=1.5, label="reference, final")[0],
    ]
    ax.legend(handles=handles, fontsize="small", loc="best")
    camera = run.config.get("camera") if pixels else None
    if isinstance(camera, dict) and "width" in camera and "height" in camera:
        ax.set_xlim(0, camera["width"])
        ax.set_ylim(camera["height"], 0)
        ax.set_aspect("equal")
        ax.set_xlabel("u (px)")
        ax.set_ylabel("v (px)")
    else:
        ax.invert_yaxis()
        ax.set_xlabel("u (px)" if pixels else "X/Z")
        ax.set_ylabel("v (px)" if pixels else "Y/Z")
    ax.grid(True, alpha=0.3)
    ax.set_title("Feature trajectories in the image")
    return [
        FigureItem(f"simulate__{slug}__image", fig, "Features in the image: initial, reference and final.")
    ]


# ---------------------------------------------------------------- comparisons and sweeps


def _labels(runs: Sequence[Run]) -> tuple[list[str], dict[str, list[Any]]]:
    diffs = config_differences(runs)
    diffs = {k: v for k, v in diffs.items() if not k.startswith(("sequence", "input", "target"))}
    shown = list(diffs)[:3]
    labels = []
    for i, run in enumerate(runs):
        extra = ", ".join(f"{k}={diffs[k][i]}" for k in shown)
        labels.append(f"{run.label} ({extra})" if extra else run.label)
    return labels, diffs


# The results a comparison table shows first (those a run has), by kind of run.
_KEY_RESULTS = (
    "status",
    "rmse",
    "rmse_max_after_approach",
    "max_rmse_after_t_f",
    "lambda_T_mean_after_approach",
    "margin_min",
    "min_margin",
    "dV_positive_steps",
    "hidden_oscillations",
    "saturated_steps",
    "joint_limit_contacts",
    "vd_hat_linear_error_rms",
    "real_time_factor",
    "e_al_px.rmse",
    "precision.5px",
    "success_rate",
    "losses",
    "feature_error_mm.rmse",
    "fps",
    "error.linear_norm.rmse",
    "error.angular_norm.rmse",
    "consistency.nis.inside",
    "consistency.nees.inside",
)


def comparison_section(runs: Sequence[Run]) -> Section:
    """Several runs of one kind: a comparison table and overlaid curves."""
    kind = runs[0].kind
    title = {"simulate": "closed-loop runs", "estimate": "velocity estimates", "tracking": "tracking runs"}[
        kind
    ]
    section = Section(f"Comparison of {len(runs)} {title}", f"compare-{kind}")
    labels, diffs = _labels(runs)
    rows = []
    for run, label in zip(runs, labels, strict=True):
        row: dict[str, Any] = {"run": label}
        source = run.summary if kind == "simulate" else run.metrics
        for key, value in flatten(source).items():
            if (isinstance(value, (int, float)) and not isinstance(value, bool)) or isinstance(value, str):
                row[key] = value
        rows.append(row)
    table = pd.DataFrame(rows)
    if diffs:
        section.intro = "Runs differ in: " + ", ".join(f"`{k}`" for k in list(diffs)[:8]) + "."
    if kind == "simulate":
        fig = _figure(2, 2, height=6.4)
        ax_rmse, ax_gain, ax_v, ax_vd = _axes(fig)
        for k, (run, label) in enumerate(zip(runs, labels, strict=True)):
            t = _time_s(run.table)
            color = f"C{k % 10}"
            rmse = _col(run.table, "rmse")
            if rmse is not None:
                ax_rmse.plot(t, rmse * 1e3, color=color, lw=1.3, label=label)
            lam = _col(run.table, "lambda_T")
            if lam is not None:
                ax_gain.plot(t, lam, color=color, lw=1.2, label=label)
            v = _norm3(run.table, "vc_", TWIST[:3])
            if v is not None:
                ax_v.plot(t, v, color=color, lw=1.1, label=label)
            truth, est = _norm3(run.table, "vd_true_", TWIST[:3]), _norm3(run.table, "vd_hat_", TWIST[:3])
            if truth is not None:
                ax_vd.plot(t, truth, color=color, lw=1.0, ls=":", label=f"{label}: truth")
            if est is not None and np.isfinite(est).any():
                ax_vd.plot(t, est, color=color, lw=1.2, label=f"{label}: EKF")
        _finish(ax_rmse, "feature RMSE (mm)")
        ax_rmse.set_title("Feature error")
        _finish(ax_gain, "λT")
        ax_gain.set_title("Applied gain λT")
        _finish(ax_v, "‖v_c‖ (m/s)")
        ax_v.set_title("Commanded linear speed")
        _finish(ax_vd, "‖η‖ (m/s)")
        ax_vd.set_title("Object linear velocity: truth and EKF")
        section.items.append(FigureItem("compare__simulate", fig, "Closed-loop runs overlaid."))
        key_cols = [c for c in table.columns if c != "run"]
        preferred = ("rmse_max_after_approach", "max_rmse_after_t_f", "rmse_max")
        rmse_cols = [c for c in preferred if c in key_cols] + [c for c in key_cols if "rmse" in c]
        if rmse_cols:
            ref = pd.to_numeric(table[rmse_cols[0]], errors="coerce")
            if len(ref) >= 2 and np.isfinite(ref).all() and ref.min() > 0:
                section.notes.append(
                    f"Largest / smallest `{rmse_cols[0]}` across runs: {ref.max() / ref.min():.2f}×."
                )
    elif kind == "estimate":
        fig = _figure(2, 1, height=5.6)
        ax_v, ax_w = _axes(fig)
        for k, (run, label) in enumerate(zip(runs, labels, strict=True)):
            t = _time_s(run.table)
            for ax, comps in ((ax_v, TWIST[:3]), (ax_w, TWIST[3:])):
                cols_hat = [f"vd_hat_{c}" for c in comps]
                cols_true = [f"vd_true_{c}" for c in comps]
                if set(cols_hat + cols_true) <= set(run.table.columns):
                    err = run.table[cols_hat].to_numpy(float) - run.table[cols_true].to_numpy(float)
                    ax.plot(t, np.linalg.norm(err, axis=1), color=f"C{k % 10}", lw=1.1, label=label)
        _finish(ax_v, "‖η̂ − η‖ (m/s)")
        ax_v.set_title("Linear velocity error")
        _finish(ax_w, "‖ζ̂ − ζ‖ (rad/s)")
        ax_w.set_title("Angular velocity error")
        section.items.append(FigureItem("compare__estimate", fig, "Estimation errors overlaid."))
    else:
        fig = _figure(1, 2, height=4.0)
        ax_err, ax_prec = _axes(fig)
        for k, (run, label) in enumerate(zip(runs, labels, strict=True)):
            errors = tracking_errors(run)
            if errors is None:
                continue
            ax_err.plot(_time_s(run.table), errors, color=f"C{k % 10}", lw=1.0, label=label)
            ax_prec.plot(
                PRECISION_THRESHOLDS_PX, precision_curve(errors), color=f"C{k % 10}", lw=1.5, label=label
            )
        _finish(ax_err, "e_AL (px)")
        ax_err.set_title("Alignment error")
        _finish(ax_prec, "precision", xlabel="threshold (px)")
        ax_prec.set_title("Precision curves")
        section.items.append(FigureItem("compare__tracking", fig, "Tracking runs overlaid."))
    key_results = [c for c in _KEY_RESULTS if c in table.columns]
    shorter = len(key_results) >= 2 and len(table.columns) > len(key_results) + 1
    section.items.insert(
        0, TableItem(f"compare__{kind}", table, "Every result of each run.", collapsed=shorter)
    )
    if shorter:
        section.items.insert(
            0, TableItem(f"compare__{kind}__key", table[["run", *key_results]], "Key results per run.")
        )
    return section


_SKIP_METRIC_WORDS = ("time", "elapsed", "fps", "real_time", "count", "seed", "index")


def _sweep_keys(run: Run) -> list[str]:
    keys = list(run.config.get("grid", {}) or {}) + list(run.config.get("zip", {}) or {})
    keys = [k for k in keys if k in run.table.columns]
    if not keys:  # a summary.csv without its sweep file: take the dotted columns
        keys = [c for c in run.table.columns if "." in c and run.table[c].nunique() > 1][:3]
    return keys


def _ordered_values(run: Run, table: pd.DataFrame, key: str) -> list[Any]:
    """The values of sweep key ``key`` present in ``table``, in the sweep file's order."""
    present = table[key].dropna().unique().tolist()
    listed = (run.config.get("grid", {}) or {}).get(key) or (run.config.get("zip", {}) or {}).get(key) or []
    order = {str(v).lower(): i for i, v in enumerate(listed)}
    return sorted(present, key=lambda v: (order.get(str(v).lower(), len(order)), str(v)))


def _sweep_curves(run: Run, ok: pd.DataFrame, keys: list[str], slug: str) -> FigureItem | None:
    """RMSE over time of each sweep point (mean over its seeds, band = min..max) from the runs'
    ``timeseries.csv``; None when the sweep's run folders hold no time series."""
    if "run_id" not in ok.columns or not keys:
        return None
    points = list(itertools.product(*(_ordered_values(run, ok, k) for k in keys)))
    fig = _figure(1, 1, height=4.2)
    (ax,) = _axes(fig)
    drawn = 0
    for k, point in enumerate(points):
        sel = ok
        for key, value in zip(keys, point, strict=True):
            sel = sel[sel[key] == value]
        series = []
        for run_id in sel["run_id"]:
            path = run.path / str(run_id) / "timeseries.csv"
            if path.is_file():
                frame = pd.read_csv(path, usecols=lambda c: c in ("t", "rmse"))
                if {"t", "rmse"} <= set(frame.columns):
                    series.append(frame)
        if not series:
            continue
        n = min(len(f) for f in series)
        t = series[0]["t"].to_numpy(float)[:n]
        values = np.stack([f["rmse"].to_numpy(float)[:n] for f in series]) * 1e3
        label = ", ".join(f"{key}={value}" for key, value in zip(keys, point, strict=True))
        color = f"C{k % 10}"
        ax.plot(t, values.mean(axis=0), color=color, lw=1.3, label=label)
        if len(series) > 1:
            ax.fill_between(t, values.min(axis=0), values.max(axis=0), color=color, alpha=0.15, lw=0)
        drawn += 1
    if not drawn:
        return None
    _finish(ax, "feature RMSE (mm)")
    ax.set_title("Feature error per sweep point (mean over seeds, band: min–max)")
    return FigureItem(f"sweep__{slug}__rmse", fig, "RMSE over time of every sweep point.")


def sweep_section(run: Run) -> Section:
    """A sweep's summary.csv: table of means over seeds, grouped bars of the main metrics."""
    slug = _slug(run.label)
    table = run.table.copy()
    section = Section(
        f"Sweep: {run.label}", f"sweep-{slug}", intro=f"Batch folder `{run.path}`, {len(table)} runs."
    )
    status = table["status"] if "status" in table.columns else pd.Series(["ok"] * len(table))
    failed = table[status != "ok"]
    if len(failed):
        cols = [c for c in ("run_id", "error") if c in failed.columns]
        section.items.append(
            TableItem(f"sweep__{slug}__failed", failed[cols], f"{len(failed)} failed run(s).")
        )
    keys = _sweep_keys(run)
    ok = table[status == "ok"]
    metrics = [
        c
        for c in ok.columns
        if c not in keys
        and c not in ("run_id", "status", "error", "seed")
        and pd.api.types.is_numeric_dtype(ok[c])
        and not pd.api.types.is_bool_dtype(ok[c])
        and ok[c].notna().any()
        and not any(w in c.lower() for w in _SKIP_METRIC_WORDS)
    ]
    preferred = [c for c in metrics if "rmse" in c] + [c for c in metrics if "rmse" not in c]
    main = preferred[:4]
    if keys and main and len(ok):
        grouped = ok.groupby(keys, dropna=False)[main]
        summary = grouped.mean().add_suffix(" mean").join(grouped.std().add_suffix(" std"))
        summary.insert(0, "runs", grouped.size())
        section.items.append(
            TableItem(
                f"sweep__{slug}__grouped", summary.reset_index(), "Means and standard deviations over seeds."
            )
        )
        fig = _figure(math.ceil(len(main) / 2), min(2, len(main)), height=3.4 * math.ceil(len(main) / 2))
        x_key, hue_keys = keys[0], keys[1:]
        x_values = _ordered_values(run, ok, x_key)
        hues = list(itertools.product(*(_ordered_values(run, ok, k) for k in hue_keys)))
        width = 0.8 / max(1, len(hues))
        for ax, metric in zip(_axes(fig), main, strict=False):
            for h, hue in enumerate(hues):
                sel = ok
                for key, value in zip(hue_keys, hue, strict=True):
                    sel = sel[sel[key] == value]
                means = [sel[sel[x_key] == xv][metric].mean() for xv in x_values]
                stds = [sel[sel[x_key] == xv][metric].std() for xv in x_values]
                label = ", ".join(f"{k}={v}" for k, v in zip(hue_keys, hue, strict=True)) or metric
                pos = np.arange(len(x_values)) + (h - (len(hues) - 1) / 2) * width
                ax.bar(pos, means, width=width, yerr=np.nan_to_num(stds), capsize=3, label=label)
            ax.set_xticks(np.arange(len(x_values)), [str(v) for v in x_values])
            _finish(ax, metric, xlabel=x_key, legend=bool(hue_keys))
            ax.set_title(metric)
        for ax in _axes(fig)[len(main) :]:
            ax.set_visible(False)
        section.items.append(
            FigureItem(f"sweep__{slug}__bars", fig, "Main metrics per sweep point (mean ± std).")
        )
    else:
        section.notes.append("No sweep keys or numeric results to group.")
    from vscli.evaluation import ekf_ratio_per_seed

    ratio = ekf_ratio_per_seed(ok)  # an EKF on/off sweep over seeds: the paper's ratio per seed
    if ratio is not None:
        section.items.append(TableItem(f"sweep__{slug}__ekf_ratio", ratio.table, ratio.describe() + "."))
    curves = _sweep_curves(run, ok, keys, slug)
    if curves is not None:
        section.items.append(curves)
    first = ["run_id", "status", "outcome", "outcome_cause"]
    shown = [c for c in [*first, *keys, "seed", *main] if c in table.columns]
    section.items.append(TableItem(f"sweep__{slug}__runs", table[list(dict.fromkeys(shown))], "Every run."))
    return section


def _estimate_verdict_notes(run: Run) -> list[str]:
    """The consistency verdict of ``vscli estimate`` (``metrics.json`` ``verdict.text``)."""
    verdict = run.metrics.get("verdict") if isinstance(run.metrics, dict) else None
    if isinstance(verdict, dict) and isinstance(verdict.get("text"), str):
        return [f"Consistency verdict: {verdict['text']}"]
    return []


def _smooth_panels(t: FloatArray, table: pd.DataFrame) -> Figure:
    """Truth, causal EKF estimate and RTS-smoothed estimate per component."""
    fig = _figure(3, 2, height=7.6)
    axes = _axes(fig)
    for i, (comp, unit) in enumerate(zip(TWIST, TWIST_UNITS, strict=True)):
        ax = axes[(i % 3) * 2 + i // 3]
        for name, colour, label in (
            ("vd_true", "k", "truth"),
            ("vd_hat", "C0", "causal"),
            ("vd_smooth", "C2", "smoothed"),
        ):
            values = _col(table, f"{name}_{comp}")
            if values is not None:
                ax.plot(t, values, color=colour, lw=1.1, label=label)
        ax.set_title(f"v_d {comp}", fontsize="medium")
        _finish(ax, unit, legend=i == 0)
    fig.suptitle("Relative twist v_d: causal EKF and offline smoother against ground truth")
    return fig
