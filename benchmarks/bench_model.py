"""Speed of the sampled-data model and the controller pieces (run on demand, not by pytest).

    python benchmarks/bench_model.py

Compares, in the same run, the per-point step (10) with (a) the dense 3n x 3n form
``s + P_matrix(ω) L(s) v`` and (b) the rigid-motion oracle (SciPy ``expm`` of the 4x4 twist),
and times the feed-forward solve (26) and the gain law (31) per control period.
"""

from __future__ import annotations

import platform
import time
from collections.abc import Callable

import numpy as np
from scipy.linalg import expm

from vscli.control import GainParams, VelocityLimits, feedforward, select_gain
from vscli.model import P_matrix, dp3_domega, interaction_matrix, p3, skew, step

T = 1.0 / 30.0


def _per_call(fn: Callable[[], object], repeat: int) -> float:
    fn()
    best = np.inf
    for _ in range(5):
        start = time.perf_counter()
        for _ in range(repeat):
            fn()
        best = min(best, (time.perf_counter() - start) / repeat)
    return float(best)


def main() -> None:
    rng = np.random.default_rng(0)
    twist = np.array([0.1, -0.05, 0.2, 0.3, -0.6, 0.4])
    hat = np.zeros((4, 4))
    hat[:3, :3], hat[:3, 3] = skew(twist[3:]), twist[:3]
    print(f"python {platform.python_version()}, numpy {np.__version__}")
    print(f"{'n':>5} {'step us':>10} {'dense us':>10} {'expm us':>10} {'dense/step':>11} {'expm/step':>10}")
    for n in (4, 16, 64, 256):
        s = rng.normal(scale=0.1, size=(n, 3)) + np.array([0.0, 0.0, 0.8])

        def dense(s: np.ndarray = s, n: int = n) -> np.ndarray:
            return s.reshape(-1) + P_matrix(twist[3:], T, n) @ interaction_matrix(s) @ twist

        def rigid(s: np.ndarray = s) -> np.ndarray:
            g = expm(hat * T)
            return (s - g[:3, 3]) @ g[:3, :3]

        repeat = 2000 if n <= 64 else 200
        t_step = _per_call(lambda s=s: step(s, twist, T), repeat)
        t_dense = _per_call(dense, repeat)
        t_expm = _per_call(rigid, repeat)
        print(
            f"{n:>5} {t_step * 1e6:>10.1f} {t_dense * 1e6:>10.1f} {t_expm * 1e6:>10.1f} "
            f"{t_dense / t_step:>11.1f} {t_expm / t_step:>10.1f}"
        )
    w = twist[3:]
    print(
        f"p3: {_per_call(lambda: p3(w, T), 5000) * 1e6:.1f} us, "
        f"dp3_domega: {_per_call(lambda: dp3_domega(w, T), 5000) * 1e6:.1f} us"
    )
    s = rng.normal(scale=0.1, size=(4, 3)) + np.array([0.0, 0.0, 0.8])
    delta = step(s, twist, T) - s
    e = rng.normal(scale=0.01, size=s.shape)
    limits, params = VelocityLimits(0.5, 1.0), GainParams()
    t_ff = _per_call(lambda: feedforward(s, delta, T), 300)
    t_gain = _per_call(lambda: select_gain(e, s, twist, T, limits, params), 2000)
    print(
        f"n=4: feedforward (26): {t_ff * 1e6:.0f} us, select_gain (31): {t_gain * 1e6:.0f} us "
        f"(budget per period at 30 Hz: {T * 1e6:.0f} us)"
    )


if __name__ == "__main__":
    main()
