"""The run's summary (``summary.json``): the paper's stability margins and the task's outcome.

The outcome is one of ``converged`` (true error below ``outcome.tolerance_m`` over the last
``outcome.settle_s`` with a static object), ``bounded`` (not converged, error after the approach
inside ``outcome.envelope_m`` and not growing; ``outcome_bound_m`` gives the bound), ``diverged``
(the error leaves the envelope or grows by ``outcome.growth_factor`` at the end) or ``stopped`` (the
run could not go on). ``outcome_cause`` names what happened first: a joint limit (which joint,
when), a singularity (the executed twist short of the command while the damped least squares are
active), the target out of view, the tracker lost; or, with no such event, the error itself.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from vscli.evaluation.verdicts import DV_BOUND_REMARK, DV_MOVING_ONLY
from vscli.geometry import TWIST_COMPONENTS
from vscli.simulation.config import SimulationConfig
from vscli.simulation.loop import SimulationResult
from vscli.simulation.plant import exp_twist_batch

__all__ = ["classify_outcome", "converged_tolerance_m", "outcome_note", "run_events", "summarise"]

TW = TWIST_COMPONENTS


def _max(values: np.ndarray) -> float:
    return float(np.max(values)) if values.size else math.nan


def _sum(values: np.ndarray) -> float:
    """Sum of the column's numbers, NaN (not recorded) left out."""
    return float(np.nansum(values))


def _max_present(values: np.ndarray) -> float:
    """Largest of the column's numbers, NaN (not recorded) left out; NaN when there are none."""
    return _max(values[~np.isnan(values)])


def run_events(cfg: SimulationConfig, result: SimulationResult) -> list[dict[str, Any]]:
    """The first joint-limit contact and the first singularity of a run, as
    ``{"kind", "t_s", "text"}`` in time order (empty for a free camera or a clean run)."""
    tab = result.timeseries
    events: list[dict[str, Any]] = []
    if tab.empty:
        return events
    t = tab["t"]
    T = cfg.period_s
    contact = np.flatnonzero(tab["joint_contact"] > 0)
    limits = result.extra.get("joint_limits")
    if contact.size and limits is not None:
        k = int(contact[0])
        lower, upper = (np.asarray(a, dtype=float) for a in limits)
        q = tab[[f"q{j + 1}" for j in range(len(lower))]][k]
        gap = np.minimum(q - lower, upper - q)
        j = int(np.argmin(gap))
        bound = lower[j] if q[j] - lower[j] <= upper[j] - q[j] else upper[j]
        events.append(
            {
                "kind": "joint limit",
                "t_s": float(t[k] + T),
                "text": f"joint limit: joint {j + 1} at {t[k] + T:.2f} s "
                f"({math.degrees(q[j]):.1f} deg, limit {math.degrees(bound):.1f} deg)",
            }
        )
    oc = cfg.outcome
    sigma = tab["sigma_min"]
    sv, sw = tab["shortfall_v"], tab["shortfall_w"]
    with np.errstate(invalid="ignore"):
        short = (sigma < cfg.robot.dls_threshold) & (
            (sv > oc.singularity_shortfall_mps) | (sw > oc.singularity_shortfall_radps)
        )
        low = sigma < oc.singularity_sigma_min
    hits = np.flatnonzero(short | low)
    if hits.size:
        k = int(hits[0])
        if short[k]:
            text = (
                f"singularity: σ_min(J) = {sigma[k]:.3f} < {cfg.robot.dls_threshold:g}, executed twist "
                f"short of the command by {sv[k]:.3f} m/s, {sw[k]:.3f} rad/s at {t[k]:.2f} s (levels "
                f"{oc.singularity_shortfall_mps:g} m/s, {oc.singularity_shortfall_radps:g} rad/s)"
            )
        else:
            text = (
                f"singularity: σ_min(J) = {sigma[k]:.3g} < outcome.singularity_sigma_min "
                f"{oc.singularity_sigma_min:g} at {t[k]:.2f} s"
            )
        events.append({"kind": "singularity", "t_s": float(t[k]), "text": text})
    return sorted(events, key=lambda e: e["t_s"])


def classify_outcome(
    cfg: SimulationConfig, result: SimulationResult, events: list[dict[str, Any]]
) -> tuple[str, str | None, float]:
    """``(outcome, outcome_cause, bound_m)`` of a run (module docstring); ``bound_m`` is the max
    true RMSE after the approach (NaN when the run has no rows after it)."""
    tab = result.timeseries
    oc = cfg.outcome
    if result.status == "stopped":
        stop_t = float(result.extra.get("stop_t", result.simulated_s))
        before = [e for e in events if e["t_s"] <= stop_t + 1e-9]
        cause = before[0]["text"] if before else result.reason
        if before:
            cause += f"; then {result.reason}"
        return "stopped", cause, math.nan
    if tab.empty:
        return "stopped", result.reason or "no period simulated", math.nan
    t = tab["t"]
    rt = tab["rmse_true"]
    after = t > cfg.controller.t_f
    # the proposed controller tracks its reference from t = 0: its error is judged throughout
    post_t, post = (t[after], rt[after]) if after.any() else (t, rt)
    envelope = np.full(len(post), oc.envelope_m)
    what = ""
    if not after.any() and cfg.controller.kind == "classic":
        # no reference: the classic servo starts at the whole approach error, which may exceed the
        # envelope. A run that ends before t_f is judged throughout: it leaves the envelope when
        # its error exceeds it and also its start value or its lowest value so far plus the
        # envelope (it used to be "bounded" whatever the error did, e.g. 20 mm growing to 133 mm)
        envelope = np.maximum(oc.envelope_m, np.minimum(rt[0], np.minimum.accumulate(rt) + oc.envelope_m))
        what = " (outcome.envelope_m, or the start error / the lowest error so far + envelope_m if larger)"
    bound = float(np.max(post))
    first = events[0]["text"] if events else None
    leave = np.flatnonzero(post > envelope)
    if leave.size:
        k = int(leave[0])
        cause = first or (
            f"error left the envelope: true RMSE {1e3 * post[k]:.1f} mm > {1e3 * envelope[k]:.3g} mm{what} "
            f"at {post_t[k]:.2f} s"
        )
        return "diverged", cause, bound
    tail = post_t >= post_t[0] + 0.8 * (post_t[-1] - post_t[0])
    if (~tail).any() and tail.any():
        last, prev = float(np.max(post[tail])), float(np.max(post[~tail]))
        if last > oc.tolerance_m and last > oc.growth_factor * max(prev, 1e-12):
            cause = first or (
                f"error growing: true RMSE {1e3 * last:.2f} mm after {post_t[tail][0]:.2f} s, "
                f"{last / prev:.1f}x its maximum {1e3 * prev:.2f} mm before"
            )
            return "diverged", cause, bound
    settle = _settle_window(cfg, t)
    if (
        _static(cfg)
        and _long_enough(cfg, t)
        and bool(np.all(rt[settle] <= converged_tolerance_m(cfg, result)))
    ):
        return "converged", None, bound
    return "bounded", None, bound


def _static(cfg: SimulationConfig) -> bool:
    """The object stays where it is for the whole run (a convergence can be judged)."""
    return cfg.object.motion == "static" or cfg.object.start_s >= cfg.duration_s


def _goal_time(cfg: SimulationConfig, t: np.ndarray) -> float:
    """From when the error is against the goal: the proposed controller's error before t_f is
    against the moving reference, so a settle window reaching back before t_f proves nothing."""
    return cfg.controller.t_f if cfg.controller.kind == "proposed" else float(t[0])


def _settle_window(cfg: SimulationConfig, t: np.ndarray) -> np.ndarray:
    """The rows of the run's last ``outcome.settle_s``, where a convergence is judged."""
    return np.asarray(t >= t[-1] - cfg.outcome.settle_s)


def _long_enough(cfg: SimulationConfig, t: np.ndarray) -> bool:
    """The run's last ``outcome.settle_s`` lie after the goal time and it ends after t_f."""
    return t[-1] - cfg.outcome.settle_s >= _goal_time(cfg, t) - 1e-9 and t[-1] > cfg.controller.t_f


def outcome_note(cfg: SimulationConfig, result: SimulationResult, outcome: str) -> str | None:
    """Why a run with a static object is ``bounded`` rather than ``converged`` (None otherwise):
    too short after t_f to judge, or its true RMSE at the end above the tolerance."""
    tab = result.timeseries
    if outcome != "bounded" or not _static(cfg) or tab.empty:
        return None
    t = tab["t"]
    if not _long_enough(cfg, t):
        need = max(_goal_time(cfg, t) + cfg.outcome.settle_s, cfg.controller.t_f)
        what = "controller.t_f + outcome.settle_s" if cfg.controller.kind == "proposed" else "controller.t_f"
        return (
            f"static object, too short to judge convergence: its last period starts at {t[-1]:.2f} s, "
            f"before {what} = {need:g} s"
        )
    tol = converged_tolerance_m(cfg, result)
    worst = float(np.max(tab["rmse_true"][_settle_window(cfg, t)]))
    return (
        f"static object, not converged: true RMSE up to {1e3 * worst:.3g} mm over the last "
        f"{cfg.outcome.settle_s:g} s, tolerance {1e3 * tol:.3g} mm"
    )


def converged_tolerance_m(cfg: SimulationConfig, result: SimulationResult) -> float:
    """The true RMSE below which a run converges (m): ``outcome.tolerance_m``, or
    ``outcome.tolerance_fraction`` of the goal features' RMS distance from their centroid when
    smaller (a small target). The reference features move rigidly, so any row's ``sref`` has the
    goal's spread; NaN-free rows only."""
    oc = cfg.outcome
    tab = result.timeseries
    n = result.n_features
    if oc.tolerance_fraction is None or tab.empty or n == 0:
        return oc.tolerance_m
    cols = [f"sref{i + 1}_{a}" for i in range(n) for a in "xyz"]
    if not set(cols) <= set(tab.columns):
        return oc.tolerance_m
    s = tab[cols][-1].reshape(n, 3)
    spread = float(np.sqrt(np.mean(np.sum((s - s.mean(axis=0)) ** 2, axis=1))))
    if not math.isfinite(spread) or spread <= 0.0:
        return oc.tolerance_m
    return min(oc.tolerance_m, oc.tolerance_fraction * spread)


def eq10_residual_m(cfg: SimulationConfig, result: SimulationResult) -> float:
    """Largest departure (m, any coordinate) of the true features from the sampled-data model (10)
    driven by the twist that actually moved them: ``s_{k+1} = exp(T (v_c + v_d))·s_k`` with
    ``v_c + v_d`` the camera's twist relative to the object over the period (``vc_* + vd_true_*``).
    Round-off for a rigid target; NaN with fewer than two rows."""
    tab = result.timeseries
    n = result.n_features
    if len(tab) < 2:
        return math.nan
    s = tab[[f"strue{i + 1}_{a}" for i in range(n) for a in "xyz"]].reshape(len(tab), n, 3)
    twist = tab[[f"vc_{c}" for c in TW]] + tab[[f"vd_true_{c}" for c in TW]]
    T = cfg.period_s
    worst = 0.0
    for k in range(len(tab) - 1):
        g = exp_twist_batch(twist[k], [T])[0]
        model = (s[k] - g[:3, 3]) @ g[:3, :3]
        worst = max(worst, float(np.max(np.abs(model - s[k + 1]))))
    return worst


def _dv_floor_m(cfg: SimulationConfig) -> float:
    """Per-feature noise ε (m) of the ΔV check's floor (``outcome.dv_noise_floor_m``)."""
    if cfg.outcome.dv_noise_floor_m is not None:
        return cfg.outcome.dv_noise_floor_m
    if cfg.features.source == "ideal":
        # the arm's velocity lag alone departs from (34) by ~1 µm per feature during the approach
        return max(cfg.features.noise_m * math.sqrt(3.0), cfg.hidden_oscillation_tol_m)
    return cfg.controller.gain.noise_level


def object_moving_steps(cfg: SimulationConfig, t: np.ndarray) -> np.ndarray:
    """Per step k (t_k → t_k + T): whether the object moves during it (``object.motion`` from
    ``object.start_s`` on; a conveyor at zero velocity or a hand-held motion of zero amplitudes
    stays at rest)."""
    obj = cfg.object
    still = (
        obj.motion == "static"
        or (obj.motion == "conveyor" and not any(obj.velocity_mps))
        or (obj.motion == "handheld" and not any(obj.amplitude_m) and not any(obj.rotation_amplitude_deg))
    )
    if still:
        return np.zeros(len(t), dtype=bool)
    return np.asarray(t + cfg.period_s > cfg.object.start_s)


def dv_bound_note(
    above: np.ndarray, finite: np.ndarray, moving: np.ndarray, lag_v: np.ndarray, lag_w: np.ndarray
) -> str | None:
    """Where ΔV exceeded the bound (34), for the ``dV_within_bound`` check. (34) assumes the
    closed-loop error (27): the camera executes ``v_c`` and the object's motion is compensated
    exactly (v̂_d = v_d); an estimate error folds into the error dynamics (the paper's Remark 1).
    Steps while the object moves may so exceed it without a fault of the gain law; at rest, a
    robot whose executed twist lags ``v_c`` (``lag_v``, ``lag_w``: ‖executed − commanded‖ per
    step, m/s and rad/s) departs from the premise too, and the note says by how much."""
    n_above = int(np.sum(above))
    if n_above == 0:
        return None
    text = f"{n_above} of {int(np.sum(finite))} steps above (34)"
    at_rest = above & ~moving
    n_rest = int(np.sum(at_rest))
    if n_rest == 0:
        return f"{text}, {DV_MOVING_ONLY}; {DV_BOUND_REMARK}"
    rest = f"{n_rest} of them with the object at rest" if n_rest < n_above else "with the object at rest"
    v, w = float(np.max(lag_v[at_rest])), float(np.max(lag_w[at_rest]))
    if v > 0.0 or w > 0.0:
        rest += (
            f", where the executed twist departs from v_c by up to {1e3 * v:.2g} mm/s, {1e3 * w:.2g} mrad/s"
        )
    return f"{text}, {rest}" + (f"; {DV_BOUND_REMARK}" if n_rest < n_above else "")


def summarise(cfg: SimulationConfig, result: SimulationResult) -> dict[str, Any]:
    """Summary of a run: final RMSE, max RMSE after the approach (t > t_f), min stability margin
    ``x_max − x``, steps with ``ΔV > 0``, hidden oscillations, saturated steps, joint-limit
    contacts, real-time factor, and whether the gain law's bounds held at every step."""
    tab = result.timeseries
    n = result.n_features
    t_f = cfg.controller.t_f
    events = run_events(cfg, result)
    outcome, cause, bound = classify_outcome(cfg, result, events)
    out: dict[str, Any] = {
        "status": result.status,
        "reason": result.reason,
        "outcome": outcome,
        "outcome_cause": cause,
        "outcome_bound_m": bound,
        "outcome_tolerance_m": converged_tolerance_m(cfg, result),
        "outcome_note": outcome_note(cfg, result, outcome),
        "events": events,
    }
    if result.extra.get("reference_path"):
        out["reference_path"] = result.extra["reference_path"]
    if tab.empty:
        out.update(periods=0, simulated_s=0.0, real_time_factor=math.nan)
        return out
    t = tab["t"]
    rmse = tab["rmse"]
    after = t > t_f
    x = tab["lambda_T"]
    x_star = tab["lambda_T_star"]
    x_max = tab["lambda_T_max"]
    sat = tab["saturated"] > 0
    dv = tab["dV"]
    tol = cfg.hidden_oscillation_tol_m
    # ΔV > 0 beyond round-off and the tolerance scale: ‖e‖² changes below n·tol² are not counted
    dv_tol = n * tol * tol
    x_applied = tab["lambda_T_applied"]
    slack = 1.0 + cfg.outcome.twist_limit_tolerance
    exec_ok = (tab["exec_v_norm"] <= slack * tab["v_max"]) & (tab["exec_w_norm"] <= slack * tab["w_max"])
    # ΔV_k against the bound (34) of that step, above a floor for the measurement noise ε per
    # feature: |‖e+ν'‖² - ‖e‖²| <= 2‖e‖‖ν'‖ + ‖ν'‖² with ‖ν‖ = √n ε, at both ends of the step
    eps = _dv_floor_m(cfg)
    e_norm = rmse * math.sqrt(n)
    floor = np.full_like(e_norm, math.nan)
    floor[:-1] = 2.0 * math.sqrt(n) * eps * (e_norm[:-1] + e_norm[1:]) + n * eps * eps
    bound34 = tab["dV_bound"]
    finite = np.isfinite(dv)
    above = finite & (dv > bound34 + floor + 1e-15)
    moving = object_moving_steps(cfg, t)
    # ‖executed − commanded‖ per period, linear and angular: the log's shortfall columns
    lag_v, lag_w = tab["shortfall_v"], tab["shortfall_w"]
    vd_err = (
        tab[[f"vd_hat_{c}" for c in ("vx", "vy", "vz")]] - tab[[f"vd_true_{c}" for c in ("vx", "vy", "vz")]]
    )
    out.update(
        controller=cfg.controller.kind,
        # what the command did: the classic law has no -v̂_d term whatever controller.use_ekf says
        use_ekf=cfg.controller.use_ekf and cfg.controller.kind == "proposed",
        robot=cfg.robot.kind,
        features=cfg.features.source,
        object_motion=cfg.object.motion,
        periods=len(tab),
        simulated_s=result.simulated_s,
        rmse=float(rmse[-1]),
        rmse_max=float(np.max(rmse)),
        rmse_max_after_approach=_max(rmse[after]),
        rmse_true_final=float(tab["rmse_true"][-1]),
        rmse_true_max_after_approach=_max(tab["rmse_true"][after]),
        lambda_T_mean_after_approach=float(np.mean(x[after])) if after.any() else math.nan,
        lambda_T_max_after_approach=_max(x[after]),
        margin_min=float(np.min(x_max - x)),
        dV_positive_steps=int(np.sum(dv[np.isfinite(dv)] > dv_tol)),
        hidden_oscillations=int(_sum(tab["hidden_osc"])),
        hidden_oscillations_approach=int(tab["hidden_osc"][~after].sum()),
        hidden_rise_max=_max_present(tab["hidden_rise"]),
        saturated_steps=int(sat.sum()),
        joint_limit_contacts=int(_sum(tab["joint_contact"])),
        joint_speed_clipped_steps=int(_sum(tab["speed_clipped"])),
        dls_damped_steps=int(_sum(tab["dls_damped"])),
        twist_tracking_error_max=float(
            np.max(
                np.linalg.norm(
                    tab[[f"vcam_{c}" for c in TW]] - tab[[f"vc_{c}" for c in TW]],
                    axis=1,
                )
            )
        ),
        ekf_resets=int(_sum(tab["ekf_reset"])),
        eq10_residual_m=eq10_residual_m(cfg, result),
        vd_hat_linear_error_rms=float(np.sqrt(np.mean(np.sum(vd_err**2, axis=1)))),
        lambda_T_applied_min=float(np.min(x_applied)),
        dV_above_bound_steps=int(np.sum(above)),
        dV_above_bound_steps_object_at_rest=int(np.sum(above & ~moving)),
        dV_noise_floor_m=eps,
        executed_twist_over_limits_steps=int(np.sum(~exec_ok)),
        sigma_min_min=float(np.nanmin(tab["sigma_min"])) if np.isfinite(tab["sigma_min"]).any() else math.nan,
        shortfall_v_max=_max_present(tab["shortfall_v"]),
        shortfall_w_max=_max_present(tab["shortfall_w"]),
        checks={
            "executed_twist_within_limits": bool(np.all(exec_ok)),
            "dV_within_bound": bool(not above.any()),
            "applied_gain_positive": bool(np.all(x_applied > 0.0)),
            "applied_gain_at_most_star": bool(np.all(x_applied <= x_star * (1 + 1e-12))),
            "applied_gain_below_max": bool(np.all(x_applied < x_max)),
        },
        # why a check is false, where that helps reading it (only dV_within_bound so far)
        check_notes={
            name: note
            for name, note in {"dV_within_bound": dv_bound_note(above, finite, moving, lag_v, lag_w)}.items()
            if note is not None
        },
        wall_s=round(result.wall_s, 4),
        time_ms_per_period=result.extra.get("time_ms_per_period", {}),
        joint_loop=result.extra.get("joint_loop"),
        joint_loop_note=result.extra.get("joint_loop_note"),
        plane_fit=result.extra.get("plane_fit"),
        plane_fit_note=result.extra.get("plane_fit_note"),
        hidden_check=result.extra.get("hidden_check"),
        hidden_check_note=result.extra.get("hidden_check_note"),
        ekf_step=result.extra.get("ekf_step"),
        ekf_step_note=result.extra.get("ekf_step_note"),
        controller_solvers=result.extra.get("controller_solvers"),
        controller_solvers_note=result.extra.get("controller_solvers_note"),
        real_time_factor=result.simulated_s / result.wall_s if result.wall_s > 0 else math.inf,
    )
    return out
