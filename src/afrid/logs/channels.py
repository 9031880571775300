"""From a raw ECU log to afrid's signal table: channel mapping, uniform time, segments.

An ECU log samples whenever the serial link delivers a record: the interval jitters (Speeduino
over USB: 57-86 ms around a median of 69 ms), the logger stops and restarts (minutes without
data), and the engine stalls and is restarted in the middle of a drive. afrid needs a uniform
time axis, so every log is resampled to one rate, but nothing is interpolated across a hole:

- a **gap** is an interval between two records longer than ``max_gap``; grid points inside it
  hold NaN;
- **engine-off** is where ``ne < min_rpm`` (values kept: they are real);
- a **short** run is a stretch of running engine shorter than ``min_segment``.

The ``segment`` column numbers the usable stretches 0, 1, 2 ... and holds
:data:`OFF_SEGMENT` (-1) on every other sample; the metadata lists every stretch with its
start, end and reason. Continuous channels are interpolated linearly between neighbouring
records; bit fields and flags are held (previous record), since a blend of two bit patterns
means nothing.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import pandas as pd

from ..errors import DataError, LogFormatError
from ..files import Table
from .base import RawLog

__all__ = [
    "OFF_SEGMENT",
    "CANDIDATES",
    "COLUMN_UNITS",
    "resolve_mapping",
    "parse_mapping",
    "to_signals",
]

#: ``segment`` value of samples in a gap, with the engine off, or in a too short run.
OFF_SEGMENT = -1

#: afrid column -> channel names tried in turn (exact, then ignoring case).
CANDIDATES: dict[str, tuple[str, ...]] = {
    "ne": ("RPM", "Engine Speed", "EngineSpeed", "nmot"),
    "tr": ("TPS", "TPS1", "Throttle", "Throttle Position"),
    "fp": ("PW", "PW1", "Pulse Width", "PulseWidth1", "Pulsewidth 1", "InjPW"),
    "lambda": ("Lambda", "Lambda1", "Lambda 1"),
    "afr": ("AFR", "AFR1", "AFR 1", "O2"),
    "maf": (),  # only by --map maf=NAME: MAF channels come in g/s, kg/h or Hz
}
COLUMN_UNITS = {"time": "s", "ne": "1/min", "tr": "%", "fp": "ms", "lambda": "-",
                "maf": "g/s", "segment": "-"}
_FP_UNITS = {"ms": 1.0, "msec": 1.0, "": 1.0, "us": 1e-3, "µs": 1e-3, "usec": 1e-3,
             "s": 1e3, "sec": 1e3}


def parse_mapping(items: Sequence[str]) -> dict[str, str]:
    """``["ne=RPM", "tr=TPS,fp=PW1"]`` -> ``{"ne": "RPM", "tr": "TPS", "fp": "PW1"}``.

    Raises
    ------
    ValueError
        An item is not ``COLUMN=CHANNEL`` or names an unknown column.
    """
    out: dict[str, str] = {}
    for item in items:
        for part in filter(None, (p.strip() for p in item.split(","))):
            col, sep, chan = part.partition("=")
            col, chan = col.strip(), chan.strip()
            if not sep or not col or not chan:
                raise ValueError(f"--map must be COLUMN=CHANNEL, e.g. ne=RPM, got {part!r}")
            if col not in CANDIDATES:
                raise ValueError(
                    f"--map column must be one of {', '.join(CANDIDATES)}, got {col!r}"
                )
            out[col] = chan
    return out


def _find(log: RawLog, names: Sequence[str]) -> str | None:
    have = log.names
    for n in names:
        if n in have:
            return n
    folded = {h.casefold(): h for h in have}
    for n in names:
        if n.casefold() in folded:
            return folded[n.casefold()]
    return None


def resolve_mapping(
    log: RawLog, overrides: Mapping[str, str] | None = None, *, afr_stoich: float | None = None
) -> dict[str, str]:
    """Which log channel feeds which afrid column.

    ``lambda`` comes from a lambda channel, or with ``afr_stoich`` from the AFR channel
    (``lambda = AFR / afr_stoich``); the mapping then holds ``afr`` instead of ``lambda``.

    Raises
    ------
    LogFormatError
        No channel for ``ne`` or for lambda, or an override names a channel not in the log.
    """
    overrides = dict(overrides or {})
    have = ", ".join(log.names) or "none"
    for col, chan in overrides.items():
        if chan not in log.names:
            found = _find(log, [chan])
            if found is None:
                raise LogFormatError(
                    f"{log.source}: --map {col}={chan}: the log has no channel {chan!r} "
                    f"(channels: {have})"
                )
            overrides[col] = found
    wanted = [c for c in CANDIDATES if c not in ("lambda", "afr")]
    wanted += ["afr"] if afr_stoich is not None else ["lambda"]
    mapping: dict[str, str] = {}
    for col in wanted:
        chan = overrides.get(col) or _find(log, CANDIDATES[col])
        if chan is not None:
            mapping[col] = chan
    if "ne" not in mapping:
        raise LogFormatError(
            f"{log.source}: no engine speed channel (tried {', '.join(CANDIDATES['ne'])}); "
            f"name it with --map ne=CHANNEL (channels: {have})"
        )
    if afr_stoich is not None and "afr" not in mapping:
        raise LogFormatError(
            f"{log.source}: --afr-stoich needs an AFR channel (tried "
            f"{', '.join(CANDIDATES['afr'])}); name it with --map afr=CHANNEL (channels: {have})"
        )
    if afr_stoich is None and "lambda" not in mapping:
        afr = _find(log, CANDIDATES["afr"])
        hint = (
            f"the log has {afr!r}: give --afr-stoich 14.7 to use lambda = {afr} / 14.7"
            if afr else "name it with --map lambda=CHANNEL"
        )
        raise LogFormatError(
            f"{log.source}: no lambda channel (tried {', '.join(CANDIDATES['lambda'])}); "
            f"{hint} (channels: {have})"
        )
    return mapping


def _column(log: RawLog, col: str, chan: str, afr_stoich: float | None) -> np.ndarray:
    values = log.physical(chan)
    units = log.channel(chan).units.strip().lower()
    if col == "fp":
        if units not in _FP_UNITS:
            raise LogFormatError(
                f"{log.source}: pulse width channel {chan!r} must be in ms, us or s, got "
                f"units {units!r}; map another channel with --map fp=CHANNEL"
            )
        return values * _FP_UNITS[units]
    if col == "afr":
        return values / afr_stoich
    if col == "lambda" and len(values) and np.nanmedian(values) > 5.0:
        raise LogFormatError(
            f"{log.source}: lambda channel {chan!r} must hold lambda (about 1), got a median "
            f"of {np.nanmedian(values):.4g}, an AFR; give --afr-stoich 14.7 --map afr={chan}"
        )
    return values


def _keep_names(log: RawLog, keep: Sequence[str] | str, time_channel: str | None) -> list[str]:
    if isinstance(keep, str):
        keep = [keep]
    names: list[str] = []
    for item in keep:
        for part in filter(None, (p.strip() for p in item.split(","))):
            if part.lower() == "all":
                names += [n for n in log.names if n != time_channel]
                continue
            found = _find(log, [part])
            if found is None:
                raise LogFormatError(
                    f"{log.source}: --keep {part}: the log has no channel {part!r} "
                    f"(channels: {', '.join(log.names)})"
                )
            names.append(found)
    return list(dict.fromkeys(names))


def _runs(state: np.ndarray) -> list[tuple[int, int, int]]:
    """``(first, last, value)`` of each run of equal values."""
    if not len(state):
        return []
    edges = np.flatnonzero(np.diff(state)) + 1
    starts = np.concatenate([[0], edges])
    ends = np.concatenate([edges, [len(state)]]) - 1
    return [(int(a), int(b), int(state[a])) for a, b in zip(starts, ends, strict=True)]


_MAX_SAMPLES = 5e7  # 58 days at 10 Hz: beyond that the time channel is corrupt
_RUNNING, _GAP, _OFF, _SHORT = 0, 1, 2, 3
_REASONS = {_RUNNING: "running", _GAP: "gap", _OFF: "engine-off", _SHORT: "short"}


def _median_interval(log: RawLog) -> float:
    dt = np.diff(log.time)
    dt = dt[dt > 0]
    if not len(dt):
        raise DataError(f"{log.source}: needs at least two records at different times")
    return float(np.median(dt))


def to_signals(
    logs: Sequence[RawLog],
    *,
    mapping: Mapping[str, str] | None = None,
    afr_stoich: float | None = None,
    keep: Sequence[str] | str = (),
    rate: float | None = None,
    max_gap: float | None = None,
    min_rpm: float = 300.0,
    min_segment: float = 1.0,
) -> Table:
    """Map, resample and segment one or more logs into a signal table (SPEC "Signal table").

    Parameters
    ----------
    logs
        Logs as read by :func:`afrid.logs.read_log`. Several logs are stacked, each with its
        own time axis from 0, told apart by a ``log`` column (the file name).
    mapping
        Overrides ``{column: channel}`` of the default channel choice (:data:`CANDIDATES`).
    afr_stoich
        Compute ``lambda = AFR / afr_stoich`` from the AFR channel.
    keep
        Original channels to keep, under their names in the log, or ``"all"``.
    rate
        Sample rate of the table [Hz]; default the inverse of the first log's median
        record interval (rounded to 1 us).
    max_gap
        Longest record interval [s] interpolated across; default 5 sample intervals.
    min_rpm
        Below this speed [1/min] the engine counts as off.
    min_segment
        Running stretches shorter than this [s] are not numbered.

    Returns
    -------
    Table
        ``time, ne, tr, fp, lambda`` (those mapped), the kept channels, ``segment`` (and
        ``log`` for several logs); the metadata of the module docstring.

    Raises
    ------
    LogFormatError
        No speed or lambda channel, a mapped or kept channel missing.
    DataError
        Time running backwards, fewer than two records, a bad rate.
    """
    if not logs:
        raise ValueError("logs must hold at least one log, got none")
    for name, value in (("rate", rate), ("max_gap", max_gap)):
        if value is not None and not (np.isfinite(value) and value > 0):
            raise DataError(f"{name} must be a positive number, got {value!r}")
    if afr_stoich is not None and not (np.isfinite(afr_stoich) and afr_stoich > 0):
        raise DataError(f"afr_stoich must be a positive number, got {afr_stoich!r}")
    if min_segment < 0:
        raise DataError(f"min_segment must be >= 0, got {min_segment!r}")
    if rate is not None:
        dt: float | None = 1.0 / rate
    else:
        usable = [log for log in logs if len(np.unique(log.time)) >= 2]
        dt = round(_median_interval(usable[0]), 6) if usable else None
    gap = max_gap if max_gap is not None else (5.0 * dt if dt else 0.0)

    frames: list[pd.DataFrame] = []
    per_log: list[dict[str, Any]] = []
    units: dict[str, str] = {"time": "s"}
    next_id = 0
    for log in logs:
        frame, info, next_id = _one(
            log, mapping=mapping, afr_stoich=afr_stoich, keep=keep, dt=dt, gap=gap,
            min_rpm=min_rpm, min_segment=min_segment, first_id=next_id,
        )
        for col in frame.columns:
            units.setdefault(col, info["units"][col])
        if len(logs) > 1:
            frame.insert(0, "log", log.source)
        frames.append(frame)
        per_log.append(info)
    frame = pd.concat(frames, ignore_index=True) if len(frames) > 1 else frames[0]
    cols = [c for c in frame.columns if c != "segment"] + ["segment"]
    frame = frame[cols]
    meta: dict[str, Any] = {
        "rate": 1.0 / dt if dt else None,
        "sample_time": dt,
        "max_gap": gap,
        "min_rpm": min_rpm,
        "min_segment": min_segment,
        "off_segment": OFF_SEGMENT,
        "units": {c: units.get(c, "") for c in frame.columns},
        "logs": per_log,
    }
    if len(per_log) == 1:
        meta.update({k: v for k, v in per_log[0].items() if k != "units"})
    source = ", ".join(log.source for log in logs)
    return Table(frame=frame, meta=meta, source=source)


def _one(log, *, mapping, afr_stoich, keep, dt, gap, min_rpm, min_segment, first_id):
    cols = resolve_mapping(log, mapping, afr_stoich=afr_stoich)
    kept = _keep_names(log, keep, log.time_channel)

    t = np.asarray(log.time, dtype=np.float64)
    step = np.diff(t)
    if (step < 0).any():
        k = int(np.flatnonzero(step < 0)[0]) + 1
        raise DataError(
            f"{log.source}: time must not decrease, but record {k} is at {t[k]:.6g} s after "
            f"{t[k - 1]:.6g} s; the log holds several sessions: split it"
        )
    if not np.isfinite(t).all():
        raise DataError(f"{log.source}: time holds NaN or infinite values")
    unique = np.concatenate([[True], step > 0])[: len(t)]  # repeated stamps: keep the first
    t = t[unique]
    if len(t) >= 2 and dt:
        span_n = (t[-1] - t[0]) / dt
        if span_n > _MAX_SAMPLES:
            raise DataError(
                f"{log.source}: the time axis spans {t[-1] - t[0]:.6g} s, {span_n:.3g} samples "
                f"at {1 / dt:.6g} Hz (limit {_MAX_SAMPLES:.0e}); check the time channel or "
                "give a lower --rate"
            )
        n = int(np.floor(span_n + 1e-9)) + 1
        grid = t[0] + dt * np.arange(n)
        left = np.clip(np.searchsorted(t, grid, side="right") - 1, 0, len(t) - 2)
        span = t[left + 1] - t[left]
        w = np.clip((grid - t[left]) / span, 0.0, 1.0)
        in_gap = (span > gap) & (w > 0) & (w < 1)
    else:  # no records, or one: nothing to resample
        warnings.warn(
            f"{log.source}: has {log.n_records} record(s) (the logger stopped before logging "
            "began?); its table is empty" if log.n_records == 0 else
            f"{log.source}: has a single record; its table has one row",
            UserWarning,
            stacklevel=3,
        )
        n = len(t)
        left = np.zeros(n, dtype=np.int64)
        w = np.zeros(n)
        in_gap = np.zeros(n, dtype=bool)
    hold_at = np.where(w >= 1.0, left + 1, left)
    nxt = np.minimum(left + 1, max(len(t) - 1, 0))

    def linear(values: np.ndarray) -> np.ndarray:
        v = values[unique]
        out = v[left] + w * (v[nxt] - v[left])
        out[in_gap] = np.nan
        return out

    def hold(values: np.ndarray) -> np.ndarray:
        v = values[unique]
        out = v[hold_at].astype(np.float64)
        out[in_gap] = np.nan
        return out

    data: dict[str, np.ndarray] = {"time": (dt or 0.0) * np.arange(n)}
    units: dict[str, str] = {"time": "s"}
    for col in ("ne", "tr", "fp", "afr", "lambda", "maf"):
        if col in cols:
            name = "lambda" if col == "afr" else col
            data[name] = linear(_column(log, col, cols[col], afr_stoich))
            units[name] = COLUMN_UNITS[name]
    for chan in kept:
        c = log.channel(chan)
        name = chan if chan not in data and chan not in ("segment", "log") else f"{chan} (log)"
        data[name] = hold(log.physical(chan)) if c.is_bitfield else linear(log.physical(chan))
        units[name] = c.units

    state = np.full(n, _RUNNING, dtype=np.int8)
    state[data["ne"] < min_rpm] = _OFF
    state[in_gap] = _GAP
    runs = _runs(state)
    for a, b, s in runs:
        if s == _RUNNING and (b - a + 1) * (dt or 0.0) < min_segment:
            state[a:b + 1] = _SHORT
    runs = _runs(state)
    segment = np.full(n, OFF_SEGMENT, dtype=np.int64)
    segments = []
    for a, b, s in runs:
        entry = {"id": OFF_SEGMENT, "start": float(data["time"][a]),
                 "end": float(data["time"][b]), "reason": _REASONS[s]}
        if s == _RUNNING:
            entry["id"] = first_id
            segment[a:b + 1] = first_id
            first_id += 1
        segments.append(entry)
    data["segment"] = segment
    units["segment"] = "-"

    t0 = float(t[0]) if len(t) else 0.0
    mapping_used = {("lambda" if k == "afr" else k): v for k, v in cols.items()}
    info: dict[str, Any] = {
        "source": log.source,
        "format": log.format,
        "format_version": log.version,
        "header": dict(log.header),
        "records": log.n_records,
        "duplicate_times_dropped": int((~unique).sum()),
        "time_source": log.time_source,
        "start_offset": t0,
        "mapping": mapping_used,
        "afr_stoich": afr_stoich,
        "kept": kept,
        "units": units,
        "channels": [c.as_dict() for c in log.channels],
        "markers": [{"time": float(m.time - t0), "message": m.message} for m in log.markers],
        "segments": segments,
    }
    return pd.DataFrame(data), info, first_id
