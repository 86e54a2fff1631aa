"""``vscli.table.ColumnTable``: the columns it gives and the CSV it writes, pandas as the oracle."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from vscli.runs import write_csv
from vscli.table import ColumnTable


def _sample() -> ColumnTable:
    rng = np.random.default_rng(6)
    data = rng.standard_normal((40, 5)) * 10.0 ** rng.integers(-12, 12, (40, 5))
    data[3, 1] = data[7, 4] = np.nan
    data[5] = [np.inf, -np.inf, -0.0, 0.0, 1e-320]
    data[9] = [1.0, 2.0, 123456789.0, 1234567891.0, 0.1 + 0.2]
    return ColumnTable(["t", "rmse", "vc_vx", "q1", "s1_x"], data)


def test_csv_text_is_what_pandas_writes(tmp_path) -> None:
    table = _sample()
    frame = pd.DataFrame(table.data, columns=list(table.columns))
    for fmt in ("%.9g", "%.17g", "%.3f"):
        expected = frame.to_csv(index=False, float_format=fmt, lineterminator="\n")
        assert table.to_csv_text(fmt) == expected
    write_csv(tmp_path / "a.csv", table)
    write_csv(tmp_path / "b.csv", frame)
    assert (tmp_path / "a.csv").read_bytes() == (tmp_path / "b.csv").read_bytes()
    empty = ColumnTable(["t", "rmse"], np.zeros((0, 2)))
    assert empty.empty and len(empty) == 0
    assert empty.to_csv_text() == pd.DataFrame(columns=["t", "rmse"]).to_csv(index=False, lineterminator="\n")


def test_columns_select_and_pandas() -> None:
    table = _sample()
    np.testing.assert_array_equal(table["rmse"], table.data[:, 1])
    np.testing.assert_array_equal(table[["q1", "t"]], table.data[:, [3, 0]])
    assert "q1" in table and "q2" not in table and len(table) == 40 and not table.empty
    picked = table.select(["s1_x", "t"])
    assert picked.columns == ("s1_x", "t")
    np.testing.assert_array_equal(picked.data, table.data[:, [4, 0]])
    frame = table.to_pandas()
    assert list(frame.columns) == list(table.columns)
    np.testing.assert_array_equal(frame.to_numpy(), table.data)
    frame.iloc[0, 0] = 99.0  # a copy: the table is not changed through the frame
    assert table.data[0, 0] != 99.0
    copy = table.copy()
    copy["t"][0] = -1.0  # a column is a view of its table
    assert copy.data[0, 0] == -1.0 and table.data[0, 0] != -1.0


def test_bad_shapes_are_refused() -> None:
    with pytest.raises(ValueError, match="shape"):
        ColumnTable(["a", "b"], np.zeros((3, 3)))
    with pytest.raises(ValueError, match="repeat"):
        ColumnTable(["a", "a"], np.zeros((3, 2)))
