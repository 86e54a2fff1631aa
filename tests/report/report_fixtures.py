"""Run folders with the exact tables of CONTRACTS.md, filled with physically consistent curves.

Each writer goes through ``vscli.runs.run_folder`` like the real runners. The closed-loop table
is an exponentially converging servo on four target points seen by a D435i-class camera; the
estimate table is a first-order filter of a known twist; the tracking table is a homography
trajectory with a known ground truth in a TUM sequence folder.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pandas as pd
import yaml

from vscli.runs import run_folder, write_csv, write_json

TWIST = ("vx", "vy", "vz", "wx", "wy", "wz")
CAMERA = {"fx": 615.0, "fy": 615.0, "cx": 320.0, "cy": 240.0, "width": 640, "height": 480}


def sim_config(use_ekf: bool, seed: int = 0) -> dict[str, Any]:
    return {
        "duration_s": 8.0,
        "seed": seed,
        "fps": 30.0,
        "camera": CAMERA,
        "robot": {"kind": "iiwa7", "urdf": None, "v_max": 0.25, "w_max": 0.8},
        "object": {"motion": "handheld"},
        "controller": {"kind": "proposed", "use_ekf": use_ekf, "t_f": 4.0},
    }


def write_sim_run(out: Path, *, use_ekf: bool, seed: int = 0) -> Path:
    rng = np.random.default_rng(seed)
    t = np.arange(0, 8.0, 1 / 30)
    n = t.size
    bound = 0.002 if use_ekf else 0.005  # the paper: without the EKF about 2.5x higher
    rmse = 0.03 * np.exp(-t / 0.8) + bound * (1 + 0.3 * np.sin(2 * np.pi * 0.4 * t)) * (t > 3)
    landing = np.clip(rmse / 0.05, 0.1, 1.0)
    alpha = 1.0 + 0.2 * rng.random(n)
    w1 = 0.3 * np.exp(-t)
    x_max = 2 * landing / (1 + alpha * w1)
    x_star = landing / (1 + alpha * w1)
    lam = np.minimum(x_star, 0.02 if use_ekf else 0.05) * (0.9 + 0.1 * rng.random(n))
    e2 = (rmse * 2) ** 2
    dv = np.diff(e2, append=e2[-1])
    cols: dict[str, Any] = {
        "t": t,
        "rmse": rmse,
        "lambda_T": lam,
        "lambda_T_star": x_star,
        "lambda_T_max": x_max,
        "alpha": alpha,
        "landing": landing,
        "dV": dv,
        "saturated": (t < 0.3).astype(int),
    }
    vd_true = np.stack([0.03 * np.sin(0.5 * t + k) * (t > 3) for k in range(6)], axis=1)
    for k, comp in enumerate(TWIST):
        cols[f"vc_{comp}"] = 0.2 * np.exp(-t) * np.cos(k + t) - (vd_true[:, k] if use_ekf else 0)
        cols[f"vcam_{comp}"] = cols[f"vc_{comp}"] + 0.001 * rng.normal(size=n)
        cols[f"vd_true_{comp}"] = vd_true[:, k]
        cols[f"vd_hat_{comp}"] = (
            np.convolve(vd_true[:, k], np.ones(8) / 8, mode="same") if use_ekf else np.full(n, np.nan)
        )
    corners = np.array([[-0.05, -0.05, 0.35], [0.05, -0.05, 0.35], [0.05, 0.05, 0.35], [-0.05, 0.05, 0.35]])
    start = corners * 1.3 + np.array([0.03, -0.02, 0.12])
    for i in range(4):
        blend_ref = np.clip(t / 4.0, 0, 1)[:, None] ** 2 * (3 - 2 * np.clip(t / 4.0, 0, 1)[:, None])
        ref = start[i] + blend_ref * (corners[i] - start[i])
        feat = ref + rmse[:, None] * 0.6 * np.array([1.0, -1.0, 0.3])
        for a, axis in enumerate("xyz"):
            cols[f"s{i}_{axis}"] = feat[:, a]
            cols[f"sref{i}_{axis}"] = ref[:, a]
    q0 = np.array([0.0, 0.55, 0.0, -1.45, 0.0, 1.15, 0.0])
    for j in range(7):
        q = q0[j] + 0.2 * np.sin(0.3 * t + j) * (1 - np.exp(-t))
        cols[f"q{j}"] = q
        cols[f"qd{j}"] = np.gradient(q, t)
    summary = {
        "status": "ok",
        "outcome": "converged" if use_ekf else "bounded",
        "outcome_cause": None,
        "final_rmse": float(rmse[-1]),
        "max_rmse_after_t_f": float(rmse[t > 4].max()),
        "min_margin": float(np.min(x_max - lam)),
        "n_dV_positive": int(np.sum(dv > 0)),
        "n_hidden_oscillations": 0,
        "n_saturated": int(np.sum(t < 0.3)),
        "n_joint_limit_contacts": 0,
        "real_time_factor": 3.2,
    }
    with run_folder(out, command="simulate", config=sim_config(use_ekf, seed), seed=seed) as run:
        write_csv(run.file("timeseries.csv"), pd.DataFrame(cols))
        write_json(run.file("summary.json"), summary)
    return out


def write_estimate_run(out: Path, *, seed: int = 0, lag: int = 6) -> Path:
    rng = np.random.default_rng(seed)
    n = 150
    stamps = (np.arange(n) * (1e9 / 30)).astype(np.int64) + 1_700_000_000_000_000_000
    t = np.arange(n) / 30
    cols: dict[str, Any] = {"stamp_ns": stamps}
    for k, comp in enumerate(TWIST):
        truth = 0.05 * np.sin(1.2 * t + k)
        est = np.convolve(truth, np.ones(lag) / lag, mode="full")[:n] + 0.003 * rng.normal(size=n)
        cols[f"vd_hat_{comp}"] = est
        cols[f"vd_true_{comp}"] = truth
        cols[f"var_{comp}"] = np.full(n, 1e-5) + 1e-3 * np.exp(-t)
    cols["innovation_norm"] = np.abs(rng.normal(0, 1e-3, n))
    cols["nis"] = rng.chisquare(12, n)
    cols["nees"] = rng.chisquare(6, n) * 1.3
    cols["reset"] = np.r_[1, np.zeros(n - 1, dtype=int)]
    metrics = {"vd_error": {"linear": {"rmse": 0.01, "mean": 0.008, "max": 0.03}}, "nis_dof": 12}
    with run_folder(out, command="estimate", config={"input": None, "model": "exact"}) as run:
        write_csv(run.file("estimate.csv"), pd.DataFrame(cols))
        write_json(run.file("metrics.json"), metrics)
        write_json(run.file("summary.json"), {"status": "ok", **metrics})
    return out


def write_tracking_run(out: Path, sequence: Path, *, seed: int = 0, noise_px: float = 0.8) -> Path:
    """A TUM-style sequence folder with ``homography.txt`` and ``target.yaml``, and its tracking run."""
    rng = np.random.default_rng(seed)
    n = 120
    sequence.mkdir(parents=True, exist_ok=True)
    template = [[20.0, 20.0], [300.0, 20.0], [300.0, 220.0], [20.0, 220.0]]
    yaml.safe_dump({"image": "target.png", "template": template}, (sequence / "target.yaml").open("w"))
    stamps_s = 1000.0 + np.arange(n) / 30
    lines = ["# t h00 h01 h02 h10 h11 h12 h20 h21 h22"]
    rows: list[dict[str, Any]] = []
    for k in range(n):
        angle = 0.2 * np.sin(0.05 * k)
        c, s = np.cos(angle), np.sin(angle)
        gt = np.array([[c, -s, 150 + 2 * k], [s, c, 100 + k], [1e-5 * k, 0, 1.0]])
        lines.append(f"{stamps_s[k]:.6f} " + " ".join(f"{v:.12g}" for v in gt.ravel()))
        est = gt.copy()
        jitter = noise_px * (3.0 if 60 <= k < 70 else 1.0)
        est[0, 2] += rng.normal(0, jitter)
        est[1, 2] += rng.normal(0, jitter)
        ok = not 90 <= k < 95
        row: dict[str, Any] = {"stamp_ns": round(stamps_s[k] * 1e9)}
        row.update({f"h{r}{cc}": est[r, cc] for r in range(3) for cc in range(3)})
        row.update({"ok": int(ok), "zncc": 0.95 - 0.1 * (60 <= k < 70), "iterations": 5, "time_ms": 8.0})
        for i, (u, v) in enumerate(template):
            p = est @ np.array([u + 10, v + 10, 1.0])
            row.update(
                {f"u{i}": p[0] / p[2], f"v{i}": p[1] / p[2], f"x{i}": 0.01 * i, f"y{i}": 0.0, f"z{i}": 0.5}
            )
        rows.append(row)
    (sequence / "homography.txt").write_text("\n".join(lines) + "\n")
    strip = np.zeros((120, 480, 3), np.uint8)
    strip[:, :, 1] = np.linspace(40, 200, 480, dtype=np.uint8)[None, :]
    cv2.rectangle(strip, (20, 20), (200, 100), (0, 0, 255), 2)
    config = {"sequence": str(sequence), "target": None, "success_threshold_px": 5.0}
    metrics = {"success_rate": 0.9, "error_3d_mm": {"rmse": 3.1, "mean": 2.5, "median": 2.2, "max": 9.0}}
    with run_folder(out, command="track", config=config) as run:
        write_csv(run.file("tracking.csv"), pd.DataFrame(rows))
        write_json(run.file("metrics.json"), metrics)
        write_json(run.file("summary.json"), {"status": "ok", **metrics})
        _, png = cv2.imencode(".png", strip)
        run.file("strip.png").write_bytes(png.tobytes())
    return out


def write_sweep_folder(out: Path) -> Path:
    """A batch folder as vscli.batch writes it: sweep.resolved.yaml and summary.csv."""
    rng = np.random.default_rng(3)
    out.mkdir(parents=True)
    sweep = {
        "kind": "simulate",
        "base": None,
        "grid": {"controller.use_ekf": [True, False], "object.velocity_mps": ["slow", "mid", "fast"]},
        "zip": {},
        "seeds": [0, 1],
    }
    yaml.safe_dump(sweep, (out / "sweep.resolved.yaml").open("w"), sort_keys=False)
    rows = []
    index = 0
    for ekf in (True, False):
        for k, speed in enumerate(("slow", "mid", "fast")):
            for seed in (0, 1):
                bound = (0.002 if ekf else 0.005) * (1 + k)
                rows.append(
                    {
                        "run_id": f"run-{index:03d}__controller.use_ekf={str(ekf).lower()}__seed={seed}",
                        "status": "failed" if index == 11 else "ok",
                        "error": "SimulationError: diverged" if index == 11 else "",
                        "controller.use_ekf": ekf,
                        "object.velocity_mps": speed,
                        "seed": seed,
                        "max_rmse_after_t_f": np.nan if index == 11 else bound * (1 + 0.1 * rng.random()),
                        "final_rmse": np.nan if index == 11 else bound / 2,
                        "real_time_factor": 2.0,
                        "outcome": "" if index == 11 else ("stopped" if index == 10 else "converged"),
                        "outcome_cause": "singularity: arm near a singular pose at 6.10 s"
                        if index == 10
                        else "",
                        "dls_damped_steps": 37 if index == 4 else 0,
                    }
                )
                index += 1
    pd.DataFrame(rows).to_csv(out / "summary.csv", index=False)
    return out
