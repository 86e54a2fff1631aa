"""Benchmark of the velocity EKF (``python benchmarks/bench_ekf.py``), on one core.

1. Filter steps per second (predict + update) for 4, 8 and 16 features: vscli's ``VelocityEKF``
   (exact model, and its Euler mode) against a plain filterpy ``ExtendedKalmanFilter`` on the
   forward-Euler model written the textbook way (full Kronecker-product Jacobian and the stacked
   interaction matrix every step), in the same run, as a ratio.
2. Accuracy, exact versus forward-Euler model, under fast rotation (1.4 rad/s orbit about the
   target) at 30 Hz and 10 Hz: velocity RMSE after 2 s, ideal features with the paper's noise.
3. Offline (``--offline-only`` runs just this): ``--tune`` on a 600-frame, 6-feature sequence
   drawn from the filter's own model, and the RTS smoother's cost against the filter pass it
   smooths (the filter with and without recording its history, in the same run), and the
   Student-t smoother's whole cost (its weighted filter passes) in plain filter passes.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # one core: no BLAS threads

import argparse  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402
from datetime import UTC, datetime  # noqa: E402
from functools import partial  # noqa: E402

import numpy as np  # noqa: E402
from filterpy.kalman import ExtendedKalmanFilter  # noqa: E402

from vscli.estimation.config import EstimateConfig, SmootherConfig  # noqa: E402
from vscli.estimation.ekf import VelocityEKF, process_model  # noqa: E402
from vscli.estimation.run import EstimationInput, estimate_features  # noqa: E402
from vscli.estimation.smoother import smooth_history  # noqa: E402
from vscli.estimation.synthetic import orbit_twist, rigid_motion_features, square_target  # noqa: E402
from vscli.estimation.tuning import tune_covariances  # noqa: E402
from vscli.model import interaction_matrix, skew, step_euler  # noqa: E402

X_STD = float(np.sqrt(1e-7))


class PlainEulerEKF:
    """The peer: filterpy's EKF on the forward-Euler model, Jacobian built with np.kron each step."""

    def __init__(self, n: int, config: EstimateConfig) -> None:
        self.n = n
        dim = 6 + 3 * n
        self.kf = ExtendedKalmanFilter(dim_x=dim, dim_z=3 * n)
        self.kf.x = np.zeros(dim)
        self.kf.P = np.eye(dim) * 1e-2
        self.kf.Q = np.zeros((dim, dim))
        self.kf.Q[:6, :6] = config.gamma_matrix()
        self.kf.Q[6:, 6:] = np.kron(np.eye(n), config.sigma_block())
        self.kf.R = np.kron(np.eye(n), config.chi_block())
        self.H = np.hstack([np.zeros((3 * n, 6)), np.eye(3 * n)])
        self.started = False

    def step(self, y: np.ndarray, v_c: np.ndarray, T: float) -> np.ndarray:
        kf, n = self.kf, self.n
        if not self.started:
            kf.x[6:] = y.ravel()
            self.started = True
            return kf.x[:6]
        s = kf.x[6:].reshape(n, 3)
        twist = v_c + kf.x[:6]
        L = interaction_matrix(s)
        F = np.eye(6 + 3 * n)
        F[6:, :6] = T * L
        F[6:, 6:] = np.eye(3 * n) - T * np.kron(np.eye(n), skew(twist[3:]))
        kf.F = F
        kf.x = np.concatenate([kf.x[:6], step_euler(s, twist, T).ravel()])
        kf.P = F @ kf.P @ F.T + kf.Q
        H = self.H
        kf.update(y.ravel(), HJacobian=lambda _x: H, Hx=lambda x: H @ x)
        return kf.x[:6]


def _steps_per_second(make: Callable[[], object], n: int, steps: int, repeats: int) -> float:
    rng = np.random.default_rng(0)
    twist = orbit_twist([0.1, 0.3, 0.2], [0.0, 0.0, 0.6])
    start = np.eye(4)
    start[:3, 3] = [0.0, 0.0, -0.6]
    s, _ = rigid_motion_features(square_target(n), start, np.tile(twist, (steps, 1)), 1 / 30)
    y = s + X_STD * rng.standard_normal(s.shape)
    zero = np.zeros(6)
    best = 0.0
    for _ in range(repeats):
        filt = make()
        step = filt.step  # type: ignore[attr-defined]
        step(y[0], zero, 1 / 30)
        t0 = time.process_time()
        for k in range(1, steps + 1):
            step(y[k], zero, 1 / 30)
        best = max(best, steps / (time.process_time() - t0))
    return best


def _orbit(modulated: bool) -> Callable[[float], np.ndarray]:
    def twist(t: float) -> np.ndarray:
        gain = 1.0 + (0.15 * np.sin(2 * np.pi * 0.2 * t) if modulated else 0.0)
        return orbit_twist(np.array([0.3, 1.1, 0.8]) * gain, [0.0, 0.0, 0.6])

    return twist


def _accuracy(
    model: str, fps: float, modulated: bool, seed: int, gamma_scale: float = 1.0
) -> tuple[float, float]:
    T = 1.0 / fps
    k_max = round(6.0 / T)
    twists = np.array([_orbit(modulated)(k * T) for k in range(k_max)])
    start = np.eye(4)
    start[:3, 3] = [0.0, 0.0, -0.6]
    s, _ = rigid_motion_features(square_target(6), start, twists, T)
    y = s + X_STD * np.random.default_rng(seed).standard_normal(s.shape)
    gamma = [g * gamma_scale for g in EstimateConfig().gamma_matrix().diagonal()]
    cfg = EstimateConfig(model=model, gamma=gamma, reset={"consecutive": 0})  # type: ignore[arg-type]
    ekf = VelocityEKF(6, cfg)
    hat = np.array([ekf.step(y[k], np.zeros(6), T).vd_hat for k in range(len(y))])
    first = round(2.0 / T)
    err = hat[first:] - twists[first - 1 :]
    return (
        float(np.sqrt(np.mean(np.sum(err[:, :3] ** 2, axis=1)))),
        float(np.sqrt(np.mean(np.sum(err[:, 3:] ** 2, axis=1)))),
    )


def _model_sequence(n: int, k_max: int, seed: int = 3) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Features (k_max, n, 3) from the model (19)-(21) with Γ = paper x (40, 25), X = paper / 10."""
    rng = np.random.default_rng(seed)
    T = 1 / 30
    gamma = np.array([2e-5] * 3 + [5e-5] * 3)
    vd = np.array([0.02, -0.01, 0.0, 0.05, 0.0, -0.03])
    s = square_target(n) + np.array([0.0, 0.0, 0.6])
    ys = []
    for k in range(k_max):
        if k:
            x = process_model(np.concatenate([vd, s.ravel()]), np.zeros(6), T)
            s = x[6:].reshape(n, 3) + rng.normal(0.0, np.sqrt(1e-9), (n, 3))
            vd = vd + rng.normal(0.0, np.sqrt(gamma))
        ys.append(s + rng.normal(0.0, 1e-4, (n, 3)))
    stamps = np.round(np.arange(k_max) * T * 1e9).astype(np.int64)
    return np.array(ys), stamps, gamma


def _offline(repeats: int) -> None:
    y, stamps, gamma = _model_sequence(6, 600)
    k_max = len(y)
    zero = np.zeros((k_max, 6))
    print("## Offline: --tune and --smooth (600 frames, 6 features, CPU time of this process)")
    print()
    tune_s, result = [], None
    for _ in range(repeats):
        t0 = time.process_time()
        result = tune_covariances(y, np.ones(k_max, bool), zero, stamps, EstimateConfig())
        tune_s.append(time.process_time() - t0)
    assert result is not None
    ratio = np.diagonal(result.gamma) / gamma
    print(
        f"- tuning: best {min(tune_s):.2f} s, worst {max(tune_s):.2f} s of {repeats} "
        f"({result.record['search']['evaluations']} batched likelihood passes, "
        f"{len(result.record['search']['rounds'])} linearisation rounds); chosen/true "
        f"Γ linear {ratio[0]:.3f}, angular {ratio[3]:.3f}, X {result.chi[0, 0] / 1e-8:.3f}"
    )
    plain_s, filt_s, smooth_s = [], [], []
    cfg = result.config(EstimateConfig())
    for _ in range(repeats):
        t0 = time.process_time()
        ekf = VelocityEKF(6, cfg)
        for k in range(k_max):
            ekf.step(y[k], zero[k], 1 / 30)
        t1 = time.process_time()
        ekf = VelocityEKF(6, cfg, record=True)
        for k in range(k_max):
            ekf.step(y[k], zero[k], 1 / 30)
        t2 = time.process_time()
        assert ekf.history is not None
        smooth_history(ekf.history)
        t3 = time.process_time()
        plain_s.append(t1 - t0)
        filt_s.append(t2 - t1)
        smooth_s.append(t3 - t2)
    print(
        f"- filter pass: {1e3 * min(plain_s):.1f} ms, recording its history {1e3 * min(filt_s):.1f} ms; "
        f"smoother {1e3 * min(smooth_s):.1f} ms = {min(smooth_s) / min(filt_s):.3f} of the recording "
        f"filter ({min(smooth_s) / min(plain_s):.3f} of the plain one); best of {repeats}"
    )
    # The Student-t smoother (smoother.process_noise: student_t): weighted filter passes + RTS
    data = EstimationInput(
        stamps_ns=stamps, features=y, frame_ok=np.ones(k_max, bool), v_c=zero, vd_true=None
    )
    robust = cfg.model_copy(update={"smooth": True, "smoother": SmootherConfig(process_noise="student_t")})
    robust_s, record = [], None
    for _ in range(repeats):
        t0 = time.process_time()
        _, _, record = estimate_features(data, robust)
        robust_s.append(time.process_time() - t0)
    assert record is not None
    print(
        f"- Student-t smoother (the whole estimate, its causal pass included): {min(robust_s):.2f} s = "
        f"{min(robust_s) / min(plain_s):.1f} plain filter passes, {record['iterations']} weighted "
        f"passes, ν {record['dof']:.1f} (Gaussian increments: large), converged {record['converged']}"
    )


def _cpu() -> str:
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            for line in fh:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=3000, help="filter steps per timing run")
    parser.add_argument("--repeats", type=int, default=3, help="timing runs (the best is kept)")
    parser.add_argument("--seeds", type=int, default=3, help="noise seeds of the accuracy table")
    parser.add_argument("--speed-only", action="store_true", help="skip the accuracy table")
    parser.add_argument("--offline-only", action="store_true", help="only the --tune / --smooth timings")
    args = parser.parse_args()

    now = datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC")
    print(f"# bench_ekf  {now}  nproc={os.cpu_count()}  cpu={_cpu()}  python={platform.python_version()}")
    print(f"# load average {os.getloadavg()[0]:.2f} {os.getloadavg()[1]:.2f} {os.getloadavg()[2]:.2f}")
    print()
    if args.offline_only:
        _offline(args.repeats)
        return
    print("## Filter steps per second (predict + update, CPU time of this one process, best of runs)")
    print()
    print("| features | vscli exact | vscli euler | plain filterpy Euler EKF | ratio exact/plain |")
    print("|---:|---:|---:|---:|---:|")
    for n in (4, 8, 16):
        euler_cfg = EstimateConfig(model="euler")
        exact = _steps_per_second(partial(VelocityEKF, n), n, args.steps, args.repeats)
        euler = _steps_per_second(partial(VelocityEKF, n, euler_cfg), n, args.steps, args.repeats)
        plain = _steps_per_second(partial(PlainEulerEKF, n, EstimateConfig()), n, args.steps, args.repeats)
        print(f"| {n} | {exact:,.0f} | {euler:,.0f} | {plain:,.0f} | {exact / plain:.2f} |")
    if args.speed_only:
        return
    print()
    _offline(args.repeats)
    print()
    print("## Exact vs forward-Euler model: velocity RMSE after 2 s (orbit at 1.4 rad/s, 6 features)")
    print()
    print(
        "| motion | Γ | fps | exact linear (m/s) | euler linear (m/s) | exact angular (rad/s) "
        "| euler angular (rad/s) | euler/exact (linear, angular) |"
    )
    print("|---|---|---:|---:|---:|---:|---:|---:|")
    for modulated, gamma_scale in [(False, 1.0), (True, 1.0), (True, 100.0)]:
        for fps in (30.0, 10.0):
            runs = range(args.seeds)
            ex = np.mean([_accuracy("exact", fps, modulated, s, gamma_scale) for s in runs], axis=0)
            eu = np.mean([_accuracy("euler", fps, modulated, s, gamma_scale) for s in runs], axis=0)
            label = "orbit ±15% at 0.2 Hz" if modulated else "constant orbit"
            gamma = "paper" if gamma_scale == 1.0 else f"paper × {gamma_scale:g}"
            print(
                f"| {label} | {gamma} | {fps:.0f} | {ex[0]:.4f} | {eu[0]:.4f} | {ex[1]:.4f} "
                f"| {eu[1]:.4f} | {eu[0] / ex[0]:.1f}, {eu[1] / ex[1]:.1f} |"
            )


if __name__ == "__main__":
    main()
