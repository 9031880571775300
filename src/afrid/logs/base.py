"""What every ECU log reader returns: the channels as logged, before any mapping or resampling.

A :class:`RawLog` keeps the values exactly as stored (``raw``) together with each channel's
descriptor (:class:`Channel`: units, scale, transform, digits), so that a reader can be checked
against a reference decoding bit for bit, and the physical value is computed in one place:
``physical = (raw + transform) * scale``.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import LogFormatError

__all__ = ["Channel", "Marker", "RawLog", "read_log_bytes"]


@dataclass(frozen=True, kw_only=True)
class Channel:
    """One logged channel (an MLG logger field, or a column of a text log).

    Parameters
    ----------
    name, units
        As in the log (trailing NULs and blanks removed).
    type_name
        Storage type: ``U08``, ``S08``, ``U16``, ``S16``, ``U32``, ``S32``, ``S64``, ``F32``,
        ``U08_BITFIELD``, ``U16_BITFIELD``, ``U32_BITFIELD``, or ``text`` for text logs.
    scale, transform
        ``physical = (raw + transform) * scale``.
    digits
        Display digits (decimal places) the logger suggests.
    display_style
        ``Float``, ``Hex``, ``bits``, ``Date``, ``On/Off`` ...
    category
        Format version 2 only; empty otherwise.
    bit_names
        Names of the bits of a bit field, lowest bit first (empty for scalars).
    """

    name: str
    units: str = ""
    type_name: str = "F32"
    scale: float = 1.0
    transform: float = 0.0
    digits: int = 0
    display_style: str = "Float"
    category: str = ""
    bit_names: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if not isinstance(self.name, str):
            raise TypeError(f"name must be a str, got {type(self.name).__name__}")
        if not np.isfinite(self.scale) or not np.isfinite(self.transform):
            raise ValueError(
                f"scale and transform of {self.name!r} must be finite, "
                f"got {self.scale!r} and {self.transform!r}"
            )

    @property
    def is_bitfield(self) -> bool:
        """True for bit fields and other integer flags that must not be interpolated."""
        return self.type_name.endswith("BITFIELD") or self.display_style != "Float" or (
            self.units.lower() == "bits"
        )

    def as_dict(self) -> dict[str, Any]:
        """The descriptor as plain JSON-ready values."""
        out: dict[str, Any] = {
            "name": self.name,
            "units": self.units,
            "type": self.type_name,
            "scale": float(self.scale),
            "transform": float(self.transform),
            "digits": int(self.digits),
            "display_style": self.display_style,
        }
        if self.category:
            out["category"] = self.category
        if self.bit_names:
            out["bit_names"] = list(self.bit_names)
        return out


@dataclass(frozen=True, kw_only=True)
class Marker:
    """A marker the driver or the logger set: its time [s] on the log's time axis and text.

    ``tick`` is the raw block timestamp (MLG: 10 us ticks, wrapping at 65536).
    """

    time: float
    message: str = ""
    tick: int | None = None


@dataclass(frozen=True, kw_only=True)
class RawLog:
    """An ECU log as read: channel descriptors, raw values, time axis, markers, header.

    Parameters
    ----------
    source
        File name, for messages and metadata.
    format
        ``MLVLG``, ``MSL`` or ``CSV``.
    version
        Format version (MLG 1 or 2), ``None`` for text logs.
    header
        What the file says about itself: ``signature`` (ECU firmware), ``capture_date``,
        ``timestamp`` (ISO 8601, MLG only), ``info`` (the header lines).
    channels
        Descriptors, in file order.
    raw
        Stored values per channel name, one entry per record.
    time
        Time of each record [s] as logged (not yet uniform, not yet from 0).
    time_source
        Where ``time`` came from (``"field 'Time'"`` or ``"block timestamps"``).
    time_channel
        The channel that holds the time, if any (left out of ``--keep all``).
    ticks
        MLG only: each record's raw block timestamp (10 us ticks, wrapping at 65536).
    markers
        Markers, in file order.
    """

    source: str
    format: str
    version: int | None = None
    header: Mapping[str, Any] = field(default_factory=dict)
    channels: tuple[Channel, ...] = ()
    raw: Mapping[str, np.ndarray] = field(default_factory=dict)
    time: np.ndarray = field(default_factory=lambda: np.zeros(0))
    time_source: str = ""
    time_channel: str | None = None
    ticks: np.ndarray | None = None
    markers: tuple[Marker, ...] = ()

    def __post_init__(self) -> None:
        names = [c.name for c in self.channels]
        missing = [n for n in names if n not in self.raw]
        if missing:
            raise ValueError(f"raw must hold every channel, missing {missing!r}")
        n = len(self.time)
        bad = {k: len(v) for k, v in self.raw.items() if len(v) != n}
        if bad:
            raise ValueError(f"every channel must have {n} values like time, got {bad!r}")

    @property
    def n_records(self) -> int:
        return len(self.time)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(c.name for c in self.channels)

    def channel(self, name: str) -> Channel:
        """The descriptor of ``name`` (``KeyError`` if absent)."""
        for c in self.channels:
            if c.name == name:
                return c
        raise KeyError(name)

    def physical(self, name: str) -> np.ndarray:
        """Physical values of ``name`` as float64: ``(raw + transform) * scale``."""
        c = self.channel(name)
        values = np.asarray(self.raw[name], dtype=np.float64)
        if c.transform == 0.0 and c.scale == 1.0:
            return values
        return (values + c.transform) * c.scale


def read_log_bytes(path: str | os.PathLike, name: str | None = None) -> tuple[bytes, str]:
    """The bytes of a log file and the name used for it in messages."""
    p = Path(path)
    name = name or p.name
    try:
        return p.read_bytes(), name
    except OSError as exc:
        raise LogFormatError(f"{name}: cannot be read ({exc.strerror or exc})") from exc
