"""``vscli simulate``: the closed loop on a simulated robot."""

from __future__ import annotations

import math
import threading
from pathlib import Path
from typing import Any

import typer

from vscli.cli.common import OutOption, progress_bar, user_errors
from vscli.cli.help import ConfigByName, SetSimulate


def simulate(
    config: ConfigByName = None, out: OutOption = Path("reports/simulate"), set_: SetSimulate = None
) -> None:
    """Run the closed-loop visual tracking task; writes timeseries.csv and summary.json.

    Exit code 2 when the outcome is diverged or stopped (the cause is printed), 1 on bad input.

    Without CONFIG: the built-in task (iiwa 7, static target, ideal features, proposed controller
    with the EKF, t_f = 6 s); see `vscli config dump simulate`.
    """
    from vscli.config import load_config
    from vscli.simulation import SimulationConfig, run_simulation

    with user_errors(inputs=[config]):
        cfg = load_config(SimulationConfig, config, set_ or [])
        with progress_bar("simulating") as progress:
            notice = _slow_kernels_notice(cfg)

            def shown(done: int, total: int) -> None:
                if notice is not None:
                    notice.cancel()  # the first period ran: the kernels are loaded
                progress(done, total)

            try:
                summary = run_simulation(cfg, out, progress=shown)
            finally:
                if notice is not None:
                    notice.cancel()
    after = summary.get("rmse_max_after_approach")
    after_text = (
        f"max RMSE after the approach {after * 1e3:.3f} mm"
        if isinstance(after, (int, float)) and math.isfinite(after)
        else "no time after the approach (t_f) to measure"
    )
    rmse, rtf = summary.get("rmse", math.nan), summary.get("real_time_factor", math.nan)
    line = (  # a run stopped before its first period has neither figure: n/a, not "nan mm"
        f"{summary['simulated_s']:.2f} s simulated ({summary['status']}), final RMSE "
        + (f"{rmse * 1e3:.3f} mm" if math.isfinite(rmse) else "n/a")
        + f", {after_text}, "
        + (f"{rtf:.1f}x real time" if math.isfinite(rtf) else "real time factor n/a")
        + f" -> {out}"
    )
    if summary["reason"]:
        line += f" ({summary['reason']})"
    from vscli.evaluation.verdicts import BAD_OUTCOMES, with_notes

    outcome = summary.get("outcome", "")
    cause = summary.get("outcome_cause")
    # the verdict first: "completed" alone would read as success for a run that diverged
    note = summary.get("outcome_note")  # why a static object's run is bounded, not converged
    typer.echo(f"outcome: {outcome}" + (f" ({cause})" if cause else f" ({note})" if note else ""))
    checks = summary.get("checks") or {}
    if checks:  # summary.json's checks: a false one is a verdict too, whatever the outcome
        broken = with_notes([name for name, ok in checks.items() if not ok], summary.get("check_notes"))
        typer.echo(
            f"checks: {len(checks) - len(broken)} of {len(checks)} hold"
            + (f"; false: {', '.join(broken)}" if broken else "")
        )
    typer.echo(line)
    if outcome in BAD_OUTCOMES:
        raise typer.Exit(2)


_NOTICE_AFTER_S = 2.5  # loading cached kernels and the rest of the set-up take ~1 s


def _slow_kernels_notice(cfg: Any) -> threading.Timer | None:
    """When the run uses compiled kernels (docs/simulation.md "The compiled kernels"): a timer that
    says, if the set-up is still running after ``_NOTICE_AFTER_S``, that numba is compiling them
    (the first run after an install, unless ``vscli demo`` did it); None otherwise."""
    from vscli.simulation.scenario import compiled_kernels

    if not any(compiled_kernels(cfg)):
        return None
    timer = threading.Timer(
        _NOTICE_AFTER_S,
        typer.echo,
        args=(
            "compiling the closed loop's kernels with numba: once after an install (~10 s; `vscli demo` "
            "does it too); later runs load them in under a second",
        ),
        kwargs={"err": True},
    )
    timer.daemon = True
    timer.start()
    return timer
