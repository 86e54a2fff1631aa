"""The no-EKF / EKF ratio of a batch summary, per seed."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from vscli.evaluation import ekf_ratio_per_seed


def _summary(on: list[float], off: list[float], **extra: list[object]) -> pd.DataFrame:
    rows = []
    for seed, (a, b) in enumerate(zip(on, off, strict=True)):
        rows.append(
            {
                "run_id": f"on{seed}",
                "status": "ok",
                "controller.use_ekf": True,
                "seed": seed,
                "rmse_max_after_approach": a,
            }
        )
        rows.append(
            {
                "run_id": f"off{seed}",
                "status": "ok",
                "controller.use_ekf": False,
                "seed": seed,
                "rmse_max_after_approach": b,
            }
        )
    table = pd.DataFrame(rows)
    for key, values in extra.items():
        table[key] = values
    return table


def test_ratio_per_seed_with_mean_and_sample_std() -> None:
    on, off = [0.003, 0.004, 0.002], [0.009, 0.010, 0.007]
    ratio = ekf_ratio_per_seed(_summary(on, off))
    assert ratio is not None
    expected = np.array(off) / np.array(on)
    np.testing.assert_allclose(ratio.table["ratio"], expected)
    assert ratio.mean == pytest.approx(expected.mean())
    assert ratio.std == pytest.approx(expected.std(ddof=1))
    assert (ratio.min, ratio.max) == (pytest.approx(expected.min()), pytest.approx(expected.max()))
    text = ratio.describe()
    assert "over 3 seeds" in text and "seed 0 3.00" in text and "seed 2 3.50" in text


def test_ratio_reads_the_batch_csv_spelling_and_skips_failed_or_unpaired_runs(tmp_path) -> None:
    table = _summary([0.003, 0.004], [0.009, 0.010])
    table.loc[3, "status"] = "failed"  # seed 1 without EKF failed: seed 1 has no pair
    path = tmp_path / "summary.csv"
    table.to_csv(path, index=False)
    ratio = ekf_ratio_per_seed(pd.read_csv(path))
    assert ratio is not None and list(ratio.table["seed"]) == [0] and math.isnan(ratio.std)


def test_no_ratio_without_both_ekf_settings_or_when_another_key_varies() -> None:
    assert ekf_ratio_per_seed(_summary([0.003], [0.009]).drop(columns="controller.use_ekf")) is None
    mixed = _summary([0.003, 0.004], [0.009, 0.010], **{"object.velocity_mps": ["a", "a", "b", "b"]})
    assert ekf_ratio_per_seed(mixed) is None
