"""TunerStudio / MegaLogViewer text logs (``.msl``) and CSV exports.

An ``.msl`` file is tab-separated: header lines in double quotes (ECU signature, capture
date), a row of channel names, a row of units, then one row of physical values per record.
Marker lines (``MARK 000 - Manual - ...``, or any single non-numeric cell) may sit between
records. CSV exports have the same names and units rows, separated by ``;`` or ``,`` (with a
decimal comma when ``;`` separates and values hold ``,``), usually without header lines.

The values are already physical: every channel gets ``scale = 1``, ``transform = 0``.
"""

from __future__ import annotations

import io
import os
import re

import numpy as np
import pandas as pd

from ..errors import LogFormatError
from .base import Channel, Marker, RawLog, read_log_bytes

__all__ = ["read_text_log"]

_NUMBER = re.compile(r"^[+-]?(\d+([.,]\d*)?|[.,]\d+)([eE][+-]?\d+)?$")
_CAPTURE = re.compile(r"capture date:\s*(.+)", re.IGNORECASE)


def _cells(line: str, sep: str) -> list[str]:
    return [c.strip().strip('"').strip() for c in line.split(sep)]


def read_text_log(path: str | os.PathLike | None = None, *, text: str | None = None,
                  name: str | None = None) -> RawLog:
    """Read a TunerStudio ``.msl`` text log or a CSV export.

    Parameters
    ----------
    path
        The file (or give its content as ``text``).
    text
        The file's content, instead of ``path``.
    name
        Name used in messages (default: the path's file name).

    Returns
    -------
    RawLog
        ``format`` is ``"MSL"`` (tab-separated) or ``"CSV"``.

    Raises
    ------
    LogFormatError
        No names row, no units row, no ``Time`` column, a row with the wrong number of
        cells, a value that is not a number; the message names the line.
    """
    if text is None:
        if path is None:
            raise TypeError("read_text_log needs a path or text")
        raw, name = read_log_bytes(path, name)
        try:
            text = raw.decode("utf-8")
        except UnicodeDecodeError:
            text = raw.decode("latin-1")
    name = name or "<text>"
    lines = text.splitlines()

    header_lines: list[str] = []
    i = 0
    while i < len(lines):
        stripped = lines[i].strip()
        if not stripped:
            i += 1
            continue
        if any(s in stripped for s in ("\t", ";", ",")) and not (
            stripped.startswith('"') and stripped.endswith('"') and stripped.count('"') == 2
        ):
            break
        header_lines.append(stripped.strip('"').strip())
        i += 1
    if i >= len(lines):
        raise LogFormatError(
            f"{name}: no row of channel names (tab, ';' or ',' separated) found in "
            f"{len(lines)} line(s); is this a log?"
        )
    names_line = lines[i]
    sep = "\t" if "\t" in names_line else (";" if ";" in names_line else ",")
    fmt = "MSL" if sep == "\t" else "CSV"
    names = _cells(names_line, sep)
    if len(set(names)) != len(names):
        dup = sorted({n for n in names if names.count(n) > 1})
        raise LogFormatError(f"{name}: line {i + 1}: channel names must be unique, {dup} repeat")
    if i + 1 >= len(lines):
        raise LogFormatError(
            f"{name}: line {i + 2}: a units row must follow the names row, got the end of file"
        )
    units = _cells(lines[i + 1], sep)
    numeric = [u for u in units if _NUMBER.match(u)]
    if len(units) != len(names) or (units and len(numeric) > len(units) // 2):
        raise LogFormatError(
            f"{name}: line {i + 2}: a units row must follow the names row (one cell per "
            f"channel, may be empty), got {lines[i + 1][:60]!r}; add a units row"
        )

    first_data = i + 2
    data_lines: list[str] = []
    line_no: list[int] = []
    marks: list[tuple[int, str]] = []  # (records before, message)
    width = len(names) - 1
    for k in range(first_data, len(lines)):
        line = lines[k]
        if not line.strip():
            continue
        count = line.count(sep)
        if count != width:
            cell = line.strip().strip('"')
            if count == 0 and not _NUMBER.match(cell):
                marks.append((len(data_lines), cell))
                continue
            raise LogFormatError(
                f"{name}: line {k + 1}: must have {len(names)} cells like the names row, "
                f"got {count + 1}"
            )
        if line.lstrip().startswith("MARK"):
            marks.append((len(data_lines), line.strip()))
            continue
        data_lines.append(line)
        line_no.append(k + 1)

    decimal = "."
    if sep == ";" and data_lines and "," in data_lines[0]:
        decimal = ","
    if data_lines:
        try:
            frame = pd.read_csv(
                io.StringIO("\n".join(data_lines)), sep=sep, header=None, names=names,
                decimal=decimal, quotechar='"', dtype=np.float64, engine="c",
                skipinitialspace=True,
            )
        except ValueError as exc:
            bad = _first_bad(data_lines, sep, decimal)
            where = f"line {line_no[bad[0]]}, column {names[bad[1]]!r}" if bad else "a line"
            raise LogFormatError(
                f"{name}: {where}: every value must be a number ({exc})"
            ) from exc
        values = {n: frame[n].to_numpy() for n in names}
    else:
        values = {n: np.zeros(0) for n in names}

    time_name = next((n for n in names if n.casefold() == "time"), None)
    if time_name is None:
        raise LogFormatError(
            f"{name}: line {i + 1}: no 'Time' column among the {len(names)} channels; "
            "afrid needs the log's time in seconds"
        )
    time = values[time_name]
    channels = tuple(Channel(name=n, units=u, type_name="text") for n, u in zip(names, units,
                                                                                 strict=True))
    markers = tuple(
        Marker(time=float(time[max(k - 1, 0)]) if len(time) else 0.0, message=msg)
        for k, msg in marks
    )
    header: dict = {"info": header_lines}
    if header_lines and not _CAPTURE.match(header_lines[0]):
        header["signature"] = header_lines[0]
    for line in header_lines:
        if m := _CAPTURE.match(line):
            header["capture_date"] = m.group(1).strip()
    return RawLog(
        source=name, format=fmt, version=None, header=header, channels=channels, raw=values,
        time=time, time_source=f"column {time_name!r}", time_channel=time_name,
        markers=markers,
    )


def _first_bad(lines: list[str], sep: str, decimal: str) -> tuple[int, int] | None:
    """(row, column) of the first cell that is not a number (slow path, for the message)."""
    for r, line in enumerate(lines):
        for c, cell in enumerate(_cells(line, sep)):
            try:
                float(cell.replace(decimal, ".") if decimal != "." else cell)
            except ValueError:
                return r, c
    return None
