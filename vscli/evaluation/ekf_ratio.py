"""The paper's experiment-2 figure over seeds: how much higher the error bound is without the EKF.

The paper (section 6 of MODEL.md) reports, from one run each way, that the feature-error RMSE bound
during the hand-held perturbation is "about 2.5 times higher" without ``-v̂_d`` in (24). Over a
sweep that varies ``controller.use_ekf`` and the seed, :func:`ekf_ratio_per_seed` pairs the two runs
of every seed (same object motion, same noise) and gives each seed's ratio, with mean ± std.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd

__all__ = ["EkfRatio", "ekf_ratio_per_seed"]

USE_EKF = "controller.use_ekf"
_CONFIG_SECTIONS = ("camera", "controller", "features", "object", "robot", "target", "task", "outcome")


@dataclass(frozen=True)
class EkfRatio:
    """Per-seed ratios (``table``: ``seed``, the metric without and with the EKF, ``ratio``) and
    their ``mean``, ``std`` (sample, ddof = 1), ``min``, ``max``; ``metric`` is the summary column."""

    metric: str
    table: pd.DataFrame
    mean: float
    std: float
    min: float
    max: float

    def describe(self) -> str:
        """``ratio 3.20 ± 0.50 over 10 seeds (2.69 to 3.66): seed 0 3.10, …``."""
        per_seed = ", ".join(
            f"seed {int(s)} {r:.2f}" for s, r in zip(self.table["seed"], self.table["ratio"], strict=True)
        )
        return (
            f"no-EKF / EKF ratio of {self.metric}: {self.mean:.2f} ± {self.std:.2f} over {len(self.table)} "
            f"seeds ({self.min:.2f} to {self.max:.2f}): {per_seed}"
        )


def _as_bool(value: object) -> bool | None:
    text = str(value).strip().lower()
    if text in ("true", "1", "1.0"):
        return True
    if text in ("false", "0", "0.0"):
        return False
    return None


def ekf_ratio_per_seed(summary: pd.DataFrame, metric: str = "rmse_max_after_approach") -> EkfRatio | None:
    """Pair the runs of a batch ``summary.csv`` table by seed and compute ``metric`` without the
    EKF over ``metric`` with it, per seed. None when the table has no ``controller.use_ekf``
    column with both values, no ``seed`` or no ``metric`` column, or no seed with both runs done.

    Other sweep keys (columns with a dot besides ``controller.use_ekf``) must be constant: the
    ratio compares like with like (None otherwise)."""
    needed = {USE_EKF, "seed", metric}
    if not needed <= set(summary.columns):
        return None
    table = summary
    if "status" in table.columns:
        table = table[table["status"] == "ok"]
    # only the EKF switch (and the seed) may vary: config keys of the sweep are dotted columns
    varying = [
        c
        for c in table.columns
        if c != USE_EKF and c.split(".")[0] in _CONFIG_SECTIONS and table[c].astype(str).nunique() > 1
    ]
    if varying:
        return None
    ekf = table[USE_EKF].map(_as_bool)
    rows = []
    for seed, group in table.groupby("seed", sort=True):
        on = group[ekf.loc[group.index] == True][metric]  # noqa: E712 (object column)
        off = group[ekf.loc[group.index] == False][metric]  # noqa: E712
        if len(on) == 1 and len(off) == 1:
            v_on, v_off = float(on.iloc[0]), float(off.iloc[0])
            ratio = v_off / v_on if v_on > 0 else math.nan
            rows.append(
                {"seed": int(str(seed)), f"{metric} no EKF": v_off, f"{metric} EKF": v_on, "ratio": ratio}
            )
    if not rows:
        return None
    out = pd.DataFrame(rows)
    ratios = out["ratio"].to_numpy(dtype=float)
    std = float(np.std(ratios, ddof=1)) if len(ratios) > 1 else math.nan
    return EkfRatio(metric, out, float(np.mean(ratios)), std, float(np.min(ratios)), float(np.max(ratios)))
