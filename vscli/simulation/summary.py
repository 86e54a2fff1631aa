"""The run's summary (``summary.json``): the paper's stability margins and the task's outcome."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from vscli.geometry import TWIST_COMPONENTS
from vscli.simulation.config import SimulationConfig
from vscli.simulation.loop import SimulationResult

__all__ = ["summarise"]

TW = TWIST_COMPONENTS


def _max(values: np.ndarray) -> float:
    return float(np.max(values)) if values.size else math.nan


def summarise(cfg: SimulationConfig, result: SimulationResult) -> dict[str, Any]:
    """Summary of a run: final RMSE, max RMSE after the approach (t > t_f), min stability margin
    ``x_max − x``, steps with ``ΔV > 0``, hidden oscillations, saturated steps, joint-limit
    contacts, real-time factor, and whether the gain law's bounds held at every step."""
    tab = result.table
    n = result.n_features
    t_f = cfg.controller.t_f
    out: dict[str, Any] = {"status": result.status, "reason": result.reason}
    if tab.empty:
        out.update(periods=0, simulated_s=0.0, real_time_factor=math.nan)
        return out
    t = tab["t"].to_numpy()
    rmse = tab["rmse"].to_numpy()
    after = t > t_f
    x = tab["lambda_T"].to_numpy()
    x_star = tab["lambda_T_star"].to_numpy()
    x_max = tab["lambda_T_max"].to_numpy()
    sat = tab["saturated"].to_numpy() > 0
    dv = tab["dV"].to_numpy()
    tol = cfg.hidden_oscillation_tol_m
    # ΔV > 0 beyond round-off and the tolerance scale: ‖e‖² changes below n·tol² are not counted
    dv_tol = n * tol * tol
    v_ratio = tab["v_norm"].to_numpy() / tab["v_max"].to_numpy()
    w_ratio = tab["w_norm"].to_numpy() / tab["w_max"].to_numpy()
    vd_err = (
        tab[[f"vd_hat_{c}" for c in ("vx", "vy", "vz")]].to_numpy()
        - tab[[f"vd_true_{c}" for c in ("vx", "vy", "vz")]].to_numpy()
    )
    out.update(
        controller=cfg.controller.kind,
        use_ekf=cfg.controller.use_ekf,
        robot=cfg.robot.kind,
        features=cfg.features.source,
        object_motion=cfg.object.motion,
        periods=len(tab),
        simulated_s=result.simulated_s,
        rmse=float(rmse[-1]),
        rmse_max=float(np.max(rmse)),
        rmse_max_after_approach=_max(rmse[after]),
        rmse_true_final=float(tab["rmse_true"].to_numpy()[-1]),
        rmse_true_max_after_approach=_max(tab["rmse_true"].to_numpy()[after]),
        lambda_T_mean_after_approach=float(np.mean(x[after])) if after.any() else math.nan,
        lambda_T_max_after_approach=_max(x[after]),
        margin_min=float(np.min(x_max - x)),
        dV_positive_steps=int(np.sum(dv[np.isfinite(dv)] > dv_tol)),
        hidden_oscillations=int(tab["hidden_osc"].sum()),
        hidden_oscillations_approach=int(tab["hidden_osc"].to_numpy()[~after].sum()),
        hidden_rise_max=float(tab["hidden_rise"].max()),
        saturated_steps=int(sat.sum()),
        joint_limit_contacts=int(tab["joint_contact"].sum()),
        joint_speed_clipped_steps=int(tab["speed_clipped"].sum()),
        dls_damped_steps=int(tab["dls_damped"].sum()),
        twist_tracking_error_max=float(
            np.max(
                np.linalg.norm(
                    tab[[f"vcam_{c}" for c in TW]].to_numpy() - tab[[f"vc_{c}" for c in TW]].to_numpy(),
                    axis=1,
                )
            )
        ),
        ekf_resets=int(tab["ekf_reset"].sum()),
        vd_hat_linear_error_rms=float(np.sqrt(np.mean(np.sum(vd_err**2, axis=1)))),
        checks={
            "lambda_T_below_max": bool(np.all(x < x_max)),
            "lambda_T_at_most_star": bool(np.all(x <= x_star * (1 + 1e-12))),
            "limits_respected_or_saturated": bool(
                np.all(sat | ((v_ratio <= 1 + 1e-9) & (w_ratio <= 1 + 1e-9)))
            ),
        },
        wall_s=round(result.wall_s, 4),
        time_ms_per_period=result.extra.get("time_ms_per_period", {}),
        real_time_factor=result.simulated_s / result.wall_s if result.wall_s > 0 else math.inf,
    )
    return out
