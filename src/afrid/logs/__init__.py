"""ECU log readers: MegaLogViewer binary (``.mlg``), TunerStudio text (``.msl``) and CSV.

:func:`read_log` reads any of them into a :class:`RawLog` (values as logged);
:func:`to_signals` maps the channels to afrid's columns, resamples to a uniform time axis and
marks gaps and engine-off stretches in a ``segment`` column. See ``docs/real-logs.md``.

Examples
--------
>>> from afrid.logs import read_log, to_signals
>>> table = to_signals([read_log("tests/data/mlg/long.mlg")], keep="MAP,Gego")
>>> table.frame.columns.tolist()
['time', 'ne', 'tr', 'fp', 'lambda', 'MAP', 'Gego', 'segment']
"""

from __future__ import annotations

import os
from pathlib import Path

from ..errors import LogFormatError
from .base import Channel, Marker, RawLog
from .channels import CANDIDATES, OFF_SEGMENT, parse_mapping, resolve_mapping, to_signals
from .mlg import read_mlg
from .msl import read_text_log

__all__ = [
    "Channel",
    "Marker",
    "RawLog",
    "read_log",
    "read_mlg",
    "read_text_log",
    "to_signals",
    "resolve_mapping",
    "parse_mapping",
    "CANDIDATES",
    "OFF_SEGMENT",
]


def read_log(path: str | os.PathLike) -> RawLog:
    """Read an ECU log, telling the format from its first bytes (not its extension).

    Raises
    ------
    LogFormatError
        The file is missing, unreadable, or not a log in a known format.
    """
    p = Path(path)
    if not p.exists():
        raise LogFormatError(f"{p}: no such file; check the path")
    if p.is_dir():
        raise LogFormatError(f"{p}: is a directory, expected a log file")
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise LogFormatError(f"{p}: cannot be read ({exc.strerror or exc})") from exc
    if data[:5] == b"MLVLG" or p.suffix.lower() == ".mlg":
        return read_mlg(data=data, name=p.name)
    if b"\x00" in data[:4096]:
        raise LogFormatError(
            f"{p.name}: byte 0: is binary but not a MegaLogViewer log (magic 'MLVLG'), got "
            f"{data[:6]!r}; afrid reads .mlg, .msl and .csv logs"
        )
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        text = data.decode("latin-1")
    return read_text_log(text=text, name=p.name)
