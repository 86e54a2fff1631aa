"""The Foxglove layout written beside an exported MCAP: image, 3D and plot panels on its topics.

Built with the SDK's own layout types (``foxglove.layouts``), so the JSON is what Foxglove's
"Import layout" expects. One image panel per run with frames (its annotations on), one 3D panel
following the first run's world frame, and per run a tab container of plot panels.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from vscli.export.runs import RunStreams

__all__ = ["PLOT_FIELDS", "layout_json"]

#: Plot tabs per table: (tab title, series), each series plotted when its column exists; every
#: other column can be added in Foxglove by its name, ``/<run>/<table>.<column>``.
PLOT_FIELDS: dict[str, tuple[tuple[str, tuple[str, ...]], ...]] = {
    "tracking": (
        ("tracking", ("zncc", "e_al_px", "iterations")),
        ("time", ("time_ms",)),
    ),
    "estimate": (
        (
            "v_d linear",
            ("vd_hat_vx", "vd_true_vx", "sigma_vx", "vd_hat_vy", "vd_true_vy", "vd_hat_vz", "vd_true_vz"),
        ),
        ("v_d angular", ("vd_hat_wx", "vd_true_wx", "vd_hat_wy", "vd_true_wy", "vd_hat_wz", "vd_true_wz")),
        ("consistency", ("nis", "nees")),
    ),
    "timeseries": (
        ("error and gain", ("rmse", "rmse_true", "lambda_T", "lambda_T_star", "lambda_T_max", "margin")),
        ("ΔV and its bound", ("dV", "dV_bound")),
        ("twists", ("vc_vx", "vcam_vx", "vd_hat_vx", "vd_true_vx", "vc_wz", "vcam_wz")),
        ("limits", ("v_norm", "v_max", "w_norm", "w_max")),
    ),
}


def layout_json(runs: Sequence[RunStreams]) -> str:
    """The layout (JSON text) for the exported ``runs``."""
    import foxglove.layouts as fl

    images = []
    for run in runs:
        if run.images is None:
            continue
        p = f"/{run.name}"
        annotations = {f"{p}/camera/annotations": fl.ImageAnnotationSettings(visible=True)}
        mode = fl.ImageModeConfig(
            image_topic=f"{p}/camera/image",
            calibration_topic=f"{p}/camera/calibration",
            annotations=annotations,
        )
        images.append(
            fl.SplitItem(
                content=fl.ImagePanel(title=f"{run.name}: frames", config=fl.ImageConfig(image_mode=mode))
            )
        )
    scene_topics: dict[str, Any] = {}
    for run in runs:
        if run.features_3d is not None:
            scene_topics[f"/{run.name}/scene"] = fl.BaseRendererSceneUpdateTopicSettings(visible=True)
    first = next((r for r in runs if r.poses), None)
    follow = None
    if first is not None:
        follow = f"{first.name}/{first.poses[0].parent}"
    three_d = fl.ThreeDeePanel(
        title="poses and 3D features", config=fl.ThreeDeeConfig(topics=scene_topics, follow_tf=follow)
    )
    plots = []
    for run in runs:
        tabs = []
        for table in run.tables:
            for title, fields in PLOT_FIELDS.get(table.name, ()):
                series = [
                    fl.PlotSeries(value=f"/{run.name}/{table.name}.{name}", label=name)
                    for name in fields
                    if name in table.columns
                ]
                if series:
                    tabs.append(
                        fl.TabItem(title=title, content=fl.PlotPanel(config=fl.PlotConfig(paths=series)))
                    )
        if tabs:
            plots.append(fl.SplitItem(content=fl.TabContainer(tabs=tabs)))
    columns = []
    if images:
        columns.append(fl.SplitItem(content=fl.SplitContainer(direction="column", items=images)))
    columns.append(fl.SplitItem(content=three_d))
    if plots:
        columns.append(fl.SplitItem(content=fl.SplitContainer(direction="column", items=plots)))
    return str(fl.Layout(content=fl.SplitContainer(direction="row", items=columns)).to_json()) + "\n"
