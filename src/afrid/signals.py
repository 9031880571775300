"""Signal tables: the time axis and stacked experiments (SPEC.md, "Signal table")."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pandas as pd

from .errors import DataError

__all__ = ["time_step", "experiments", "experiment_rows", "experiment_rows_of_keys",
           "experiment_key"]


def time_step(time: np.ndarray, source: str, *, rtol: float = 1e-6) -> float:
    """The sample time of a strictly increasing, uniform time axis.

    Raises
    ------
    DataError
        Fewer than two samples, NaN, repeated or decreasing stamps, or a non-uniform step
        (the first offending row is named).
    """
    t = np.asarray(time, dtype=float)
    if t.size < 2:
        raise DataError(f"{source}: column 'time' needs at least 2 samples, got {t.size}")
    if not np.all(np.isfinite(t)):
        row = int(np.flatnonzero(~np.isfinite(t))[0])
        raise DataError(f"{source}: column 'time' has NaN at row {row}; fix the time axis")
    dt = np.diff(t)
    if np.any(dt <= 0):
        row = int(np.flatnonzero(dt <= 0)[0]) + 1
        raise DataError(
            f"{source}: column 'time' must be strictly increasing, but row {row} "
            f"(t = {t[row]!r}) repeats or goes back; sort the table and drop repeated stamps"
        )
    # the mean step of a uniform axis is its step; the median (for the message) only on error
    step = float((t[-1] - t[0]) / (t.size - 1))
    tol = rtol * max(step, 1e-12) + 1e-9 * max(1.0, abs(float(t[0])), abs(float(t[-1])))
    if np.abs(dt - step).max() > tol:
        step = float(np.median(dt))
        bad = np.abs(dt - step) > tol
        row = int(np.flatnonzero(bad)[0]) + 1 if bad.any() else 1
        raise DataError(
            f"{source}: column 'time' is not uniform: step {dt[row - 1]:.6g} s at row {row}, "
            f"expected {step:.6g} s; resample to a uniform axis first"
        )
    return step


def experiment_key(frame: pd.DataFrame) -> str | None:
    """``"OP1/air"`` for a one-experiment frame with ``op`` / ``path`` columns, else None."""
    if "op" in frame.columns and "path" in frame.columns and len(frame):
        return f"{frame['op'].iloc[0]}/{frame['path'].iloc[0]}"
    return None


def experiments(frame: pd.DataFrame) -> Iterator[tuple[str | None, pd.DataFrame]]:
    """The experiments of a (possibly stacked) table, in file order.

    A table with ``op`` and ``path`` columns is split on them; each part keeps its rows'
    order. Without those columns the whole table is one experiment with key ``None``.
    """
    for key, rows in experiment_rows(frame):
        yield key, frame if rows is None else frame.iloc[rows]


def experiment_rows(frame: pd.DataFrame) -> Iterator[tuple[str | None, np.ndarray | None]]:
    """Like :func:`experiments`, but the row positions of each part (``None``: all rows)."""
    keys = None
    if "op" in frame.columns and "path" in frame.columns:
        keys = (frame["op"].astype(str) + "/" + frame["path"].astype(str)).to_numpy()
    yield from experiment_rows_of_keys(keys)


def experiment_rows_of_keys(
    keys: np.ndarray | None,
) -> Iterator[tuple[str | None, np.ndarray | None]]:
    """Row positions per distinct ``"OP/path"`` key, in order of first appearance."""
    if keys is None:
        yield None, None
        return
    uniq = pd.unique(keys)
    if len(uniq) == 1:
        yield str(uniq[0]), None
        return
    for key in uniq:
        yield str(key), np.flatnonzero(keys == key)
