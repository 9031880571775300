"""Signal tables: the time axis and stacked experiments (SPEC.md, "Signal table")."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pandas as pd

from .errors import DataError

__all__ = ["time_step", "experiments", "experiment_rows", "experiment_rows_of_keys"]


def time_step(time: np.ndarray, source: str, *, rtol: float = 1e-6) -> float:
    """The sample time of a strictly increasing, uniform time axis.

    ``rtol`` is the accepted deviation of any interval from the step, relative to the step
    (loggers' float time stamps jitter; 1e-3 suits raw logs, 1e-6 tables afrid wrote).

    Raises
    ------
    DataError
        Fewer than two samples, NaN, repeated or decreasing stamps, or a non-uniform step;
        the first offending row is named.
    """
    t = np.asarray(time, dtype=float)
    if t.size < 2:
        raise DataError(f"{source}: column 'time' needs at least 2 samples, got {t.size}")
    bad = ~np.isfinite(t)
    if bad.any():
        raise DataError(
            f"{source}: column 'time' has NaN or infinite values (first at row "
            f"{int(np.flatnonzero(bad)[0])}); time stamps cannot be repaired, cut the log"
        )
    dt = np.diff(t)
    nonpos = dt <= 0
    if nonpos.any():
        i = int(np.flatnonzero(nonpos)[0])
        what = "repeated" if dt[i] == 0 else "decreasing"
        raise DataError(
            f"{source}: {what} time stamps at row {i + 1} (time {t[i + 1]:.6g} s after "
            f"{t[i]:.6g} s); drop duplicate rows, or, for stacked experiments, add the "
            "'op' and 'path' columns"
        )
    # the mean step of a uniform axis is its step; the median (for the message) only on error
    step = float((t[-1] - t[0]) / (t.size - 1))
    tol = rtol * step + 1e-12 * max(1.0, abs(float(t[0])), abs(float(t[-1])))
    dev = np.abs(dt - step)
    if dev.max() > tol:
        median = float(np.median(dt))
        worst = int(np.argmax(np.abs(dt - median)))
        raise DataError(
            f"{source}: non-uniform time: interval {dt[worst]:.6g} s at row {worst + 1}, the "
            f"median is {median:.6g} s; resample to a uniform grid first (afrid preprocess, "
            "or afrid import --rate)"
        )
    return step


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
