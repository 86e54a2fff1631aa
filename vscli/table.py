"""A table of named float columns on one NumPy array: the closed loop's time series without pandas.

``vscli simulate`` only writes its table and reduces a few columns for ``summary.json``; importing
pandas for that cost ~0.3-0.4 s of every start-up (docs/performance.md, Round 6). Callers that want
a DataFrame ask for one (:meth:`ColumnTable.to_pandas`, which imports pandas then).
"""

from __future__ import annotations

import csv
import io
from collections.abc import Sequence
from typing import TYPE_CHECKING, overload

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    import pandas as pd

__all__ = ["ColumnTable"]

FloatArray = NDArray[np.float64]


class ColumnTable:
    """Rows x named columns of floats. ``table["rmse"]`` is a column (a view: writing to it writes
    the table), ``table[["q1", "q2"]]`` the (rows, 2) array of those columns (a copy)."""

    def __init__(self, columns: Sequence[str], data: FloatArray) -> None:
        data = np.asarray(data, dtype=float)
        if data.ndim != 2 or data.shape[1] != len(columns):
            raise ValueError(f"data of shape {data.shape} for {len(columns)} columns")
        self.columns: tuple[str, ...] = tuple(columns)
        self.data = data
        self._index = {name: j for j, name in enumerate(self.columns)}
        if len(self._index) != len(self.columns):
            raise ValueError("column names repeat")

    @overload
    def __getitem__(self, key: str) -> FloatArray: ...
    @overload
    def __getitem__(self, key: Sequence[str]) -> FloatArray: ...
    def __getitem__(self, key: str | Sequence[str]) -> FloatArray:
        if isinstance(key, str):
            return self.data[:, self._index[key]]
        return self.data[:, [self._index[name] for name in key]]

    def __contains__(self, name: object) -> bool:
        return name in self._index

    def __len__(self) -> int:
        return self.data.shape[0]

    @property
    def empty(self) -> bool:
        """No rows (or no columns), as ``DataFrame.empty``."""
        return self.data.size == 0

    def select(self, columns: Sequence[str]) -> ColumnTable:
        """A table of these columns, in this order (a copy)."""
        return ColumnTable(columns, self[list(columns)])

    def copy(self) -> ColumnTable:
        return ColumnTable(self.columns, self.data.copy())

    def to_csv_text(self, float_format: str = "%.9g") -> str:
        """The table as CSV text: a header, one line per row, ``float_format`` for every value and
        an empty field for NaN, ``\\n`` line ends; the same text as pandas' ``DataFrame.to_csv(
        index=False, float_format=..., lineterminator="\\n")`` of a float table."""
        out = io.StringIO()
        writer = csv.writer(out, lineterminator="\n")
        writer.writerow(self.columns)
        writer.writerows(
            [float_format % value if value == value else "" for value in row] for row in self.data.tolist()
        )
        return out.getvalue()

    def to_pandas(self) -> pd.DataFrame:
        """The table as a pandas DataFrame (a copy; imports pandas)."""
        import pandas as pd

        return pd.DataFrame(self.data.copy(), columns=list(self.columns))
