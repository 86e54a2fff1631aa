"""Small helpers for the simulation tests: read the logged table back as arrays."""

from __future__ import annotations

import numpy as np
import pandas as pd
from scipy.linalg import expm

TWIST = ("vx", "vy", "vz", "wx", "wy", "wz")


def features(table: pd.DataFrame, prefix: str) -> np.ndarray:
    """(K, n, 3) features ``{prefix}{i}_{x,y,z}`` of the logged table."""
    n = (
        sum(1 for c in table.columns if c.startswith(prefix) and c[len(prefix) :].split("_")[0].isdigit())
        // 3
    )
    cols = [f"{prefix}{i + 1}_{a}" for i in range(n) for a in "xyz"]
    return table[cols].to_numpy().reshape(len(table), n, 3)


def twists(table: pd.DataFrame, prefix: str) -> np.ndarray:
    """(K, 6) twists ``{prefix}_{vx..wz}``."""
    return table[[f"{prefix}_{c}" for c in TWIST]].to_numpy()


def hat(twist: np.ndarray) -> np.ndarray:
    """se(3) matrix (4, 4) of a twist [v; ω]."""
    v, w = twist[:3], twist[3:]
    out = np.zeros((4, 4))
    out[:3, :3] = [[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]]
    out[:3, 3] = v
    return out


def rigid_step(s: np.ndarray, twist: np.ndarray, T: float) -> np.ndarray:
    """Oracle of (10): points fixed in the world seen from a camera moved by expm(T twist^)."""
    g = expm(hat(twist) * T)
    return (s - g[:3, 3]) @ g[:3, :3]
