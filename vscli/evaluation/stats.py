"""Statistics blocks shared by every metric (evo style: rmse, mean, median, std, min, max)."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

__all__ = ["stats_block"]


def stats_block(values: ArrayLike) -> dict[str, float]:
    """rmse, mean, median, std, min, max and count of the finite entries of ``values``.

    NaN entries (e.g. frames without ground truth) are ignored; with no finite entry every
    statistic is NaN and ``count`` is 0.
    """
    arr = np.asarray(values, dtype=float).ravel()
    arr = arr[np.isfinite(arr)]
    if arr.size == 0:
        nan = float("nan")
        return {"rmse": nan, "mean": nan, "median": nan, "std": nan, "min": nan, "max": nan, "count": 0}
    return {
        "rmse": float(np.sqrt(np.mean(arr**2))),
        "mean": float(np.mean(arr)),
        "median": float(np.median(arr)),
        "std": float(np.std(arr)),
        "min": float(np.min(arr)),
        "max": float(np.max(arr)),
        "count": int(arr.size),
    }
