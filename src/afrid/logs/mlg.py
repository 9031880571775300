"""MegaLogViewer binary logs (``.mlg``, format ``MLVLG``, versions 1 and 2).

Layout (all integers big-endian):

- header: ``"MLVLG\\0"``, format version (int16), capture time (int32, Unix s), start of the
  info text (uint16 in version 1, uint32 in version 2), start of the data (uint32), record
  length (uint16, the field values of one record), number of logger fields (uint16);
- one descriptor per logger field, 55 bytes (version 1) or 89 bytes (version 2, adds a
  34-byte category): type (uint8), name (34), units (10), display style (uint8), then for a
  scalar ``scale`` (float32), ``transform`` (float32), ``digits`` (int8), for a bit field its
  bit style (uint8), offset of its bit names (int32), number of bits (uint8), 3 spare bytes;
- the bit names (NUL-separated), then the info text (ECU signature, capture date; version 2
  files often append the whole tune), NUL-terminated;
- data blocks: block type (uint8: 0 record, 1 marker), counter (uint8), timestamp (uint16,
  10 us ticks, wrapping), then a record's field values and a checksum (uint8, the sum of the
  value bytes modulo 256), or a marker's 50-byte message.

Records are decoded with one numpy structured dtype over each run of consecutive records; the
only Python loop is over markers, which interrupt the runs.
"""

from __future__ import annotations

import os
import re
import warnings
from datetime import UTC, datetime

import numpy as np

from ..errors import LogFormatError
from .base import Channel, Marker, RawLog, read_log_bytes

__all__ = ["read_mlg", "MAGIC", "FIELD_TYPES"]

MAGIC = b"MLVLG\x00"
_HEADER_V1 = np.dtype(
    [("magic", "S6"), ("version", ">i2"), ("timestamp", ">i4"), ("info_start", ">u2"),
     ("data_start", ">u4"), ("record_length", ">u2"), ("n_fields", ">u2")]
)
_HEADER_V2 = np.dtype(
    [("magic", "S6"), ("version", ">i2"), ("timestamp", ">i4"), ("info_start", ">u4"),
     ("data_start", ">u4"), ("record_length", ">u2"), ("n_fields", ">u2")]
)
_SCALAR = [("type", "u1"), ("name", "S34"), ("units", "S10"), ("style", "u1"),
           ("scale", ">f4"), ("transform", ">f4"), ("digits", "i1")]
_BITS = [("type", "u1"), ("name", "S34"), ("units", "S10"), ("style", "u1"),
         ("bit_style", "u1"), ("names_at", ">i4"), ("bits", "u1"), ("spare", "V3")]
_DESCRIPTOR = {
    1: (np.dtype(_SCALAR), np.dtype(_BITS)),
    2: (np.dtype(_SCALAR + [("category", "S34")]), np.dtype(_BITS + [("category", "S34")])),
}

#: Field type code -> (name, numpy dtype of the stored value).
FIELD_TYPES: dict[int, tuple[str, str]] = {
    0: ("U08", "u1"),
    1: ("S08", "i1"),
    2: ("U16", ">u2"),
    3: ("S16", ">i2"),
    4: ("U32", ">u4"),
    5: ("S32", ">i4"),
    6: ("S64", ">i8"),
    7: ("F32", ">f4"),
    10: ("U08_BITFIELD", "u1"),
    11: ("U16_BITFIELD", ">u2"),
    12: ("U32_BITFIELD", ">u4"),
}
_STYLES = ("Float", "Hex", "bits", "Date", "On/Off", "Yes/No", "High/Low", "Active/Inactive",
           "True/False")
_BLOCK_HEAD = 4
_MARKER_LENGTH = 50
_TICK = 1e-5  # s per block timestamp tick


def _text(raw: bytes) -> str:
    return raw.split(b"\x00", 1)[0].decode("latin-1").strip()


def read_mlg(path: str | os.PathLike | None = None, *, data: bytes | None = None,
             name: str | None = None) -> RawLog:
    """Read a MegaLogViewer binary log.

    Parameters
    ----------
    path
        The ``.mlg`` file (or give its bytes as ``data``).
    data
        The file's content, instead of ``path``.
    name
        Name used in messages (default: the path's file name).

    Returns
    -------
    RawLog
        Raw values as stored, descriptors, time from the ``Time`` field (or the unwrapped
        block timestamps when the log has none), markers and header.

    Raises
    ------
    LogFormatError
        Wrong magic, unsupported version, descriptors or info past the end of the file, a
        truncated record, an unknown block type, or an unknown field type whose size cannot
        be inferred; the message names the byte offset.

    Warns
    -----
    UserWarning
        A field of unknown type (skipped, its size inferred from the record length), or
        records whose checksum does not match (dropped).

    Examples
    --------
    >>> log = read_mlg("tests/data/mlg/short.mlg")
    >>> log.n_records, log.physical("RPM")[:2]
    (66, array([431., 431.]))
    """
    if data is None:
        if path is None:
            raise TypeError("read_mlg needs a path or data")
        data, name = read_log_bytes(path, name)
    name = name or "<bytes>"
    buf = np.frombuffer(data, dtype=np.uint8)
    size = len(data)

    if size < 6 or data[:6] != MAGIC:
        raise LogFormatError(
            f"{name}: byte 0: magic must be {MAGIC!r} (a MegaLogViewer binary log), "
            f"got {bytes(data[:6])!r}; is this a text log (.msl/.csv) or another format?"
        )
    if size < 8:
        raise LogFormatError(f"{name}: byte 6: file ends inside the header ({size} bytes)")
    version = int.from_bytes(data[6:8], "big", signed=True)
    if version not in _DESCRIPTOR:
        raise LogFormatError(
            f"{name}: byte 6: format version must be 1 or 2, got {version}"
        )
    head_dtype = _HEADER_V1 if version == 1 else _HEADER_V2
    if size < head_dtype.itemsize:
        raise LogFormatError(
            f"{name}: byte {size}: file ends inside the {head_dtype.itemsize}-byte header"
        )
    head = np.frombuffer(data, dtype=head_dtype, count=1)[0]
    info_start, data_start = int(head["info_start"]), int(head["data_start"])
    record_length, n_fields = int(head["record_length"]), int(head["n_fields"])

    scalar_dt, bits_dt = _DESCRIPTOR[version]
    desc_size = scalar_dt.itemsize
    fields_at = head_dtype.itemsize
    fields_end = fields_at + n_fields * desc_size
    if fields_end > size:
        raise LogFormatError(
            f"{name}: byte {fields_at}: {n_fields} field descriptors of {desc_size} bytes "
            f"would end at byte {fields_end}, past the end of the file ({size} bytes); "
            "the header is corrupted or the file truncated"
        )
    if not fields_end <= info_start <= data_start <= size:
        raise LogFormatError(
            f"{name}: byte 12: the info text must start after the descriptors (byte "
            f"{fields_end}) and the data after it, within the file ({size} bytes), got info "
            f"at {info_start} and data at {data_start}"
        )

    scalars = np.frombuffer(data, dtype=scalar_dt, count=n_fields, offset=fields_at)
    bitdescs = np.frombuffer(data, dtype=bits_dt, count=n_fields, offset=fields_at)
    channels: list[Channel] = []
    layout: list[tuple[str, str, int]] = []  # (channel name, dtype, offset in record)
    unknown: list[tuple[int, str, int]] = []  # (descriptor index, name, type code)
    offset = _BLOCK_HEAD
    offsets: list[int | None] = []
    for i in range(n_fields):
        code = int(scalars["type"][i])
        fname = _text(scalars["name"][i])
        if code not in FIELD_TYPES:
            unknown.append((i, fname, code))
            offsets.append(None)
            continue
        tname, dt = FIELD_TYPES[code]
        offsets.append(offset)
        offset += np.dtype(dt).itemsize
    known_size = offset - _BLOCK_HEAD
    if unknown:
        spare = record_length - known_size
        if len(unknown) > 1 and spare != 0:
            raise LogFormatError(
                f"{name}: byte {fields_at + unknown[0][0] * desc_size}: {len(unknown)} fields "
                f"of unknown type ({', '.join(str(u[2]) for u in unknown)}) share "
                f"{spare} bytes of each record; their layout cannot be inferred"
            )
        for i, fname, code in unknown:
            warnings.warn(
                f"{name}: field {i} ({fname or 'unnamed'!r}, descriptor at byte "
                f"{fields_at + i * desc_size}) has unknown type {code}; skipped",
                UserWarning,
                stacklevel=2,
            )
        # Shift the fields after a single unknown one by its (inferred) size.
        first = unknown[0][0]
        offsets = [o if (o is None or j < first) else o + spare for j, o in enumerate(offsets)]
        known_size += spare
    if known_size != record_length:
        raise LogFormatError(
            f"{name}: byte 18: record length must be the sum of the field sizes "
            f"({known_size} bytes), got {record_length}"
        )

    bit_area = data[fields_end:info_start]
    for i in range(n_fields):
        code = int(scalars["type"][i])
        if code not in FIELD_TYPES:
            continue
        tname, dt = FIELD_TYPES[code]
        fname = _text(scalars["name"][i]) or f"field{i}"
        units = _text(scalars["units"][i])
        style = _STYLES[s] if (s := int(scalars["style"][i])) < len(_STYLES) else str(s)
        category = _text(scalars["category"][i]) if version == 2 else ""
        if tname.endswith("BITFIELD"):
            b = bitdescs[i]
            at = int(b["names_at"]) - fields_end
            names = bit_area[at:].split(b"\x00") if 0 <= at < len(bit_area) else []
            nbits = int(b["bits"])
            channel = Channel(
                name=fname, units=units, type_name=tname, display_style=style,
                category=category,
                bit_names=tuple(n.decode("latin-1") for n in names[:nbits]),
            )
        else:
            scale, transform = float(scalars["scale"][i]), float(scalars["transform"][i])
            if not (np.isfinite(scale) and np.isfinite(transform)):
                raise LogFormatError(
                    f"{name}: byte {fields_at + i * desc_size}: field {i} ({fname!r}) must have "
                    f"a finite scale and transform, got {scale!r} and {transform!r}; the "
                    "descriptor is corrupted"
                )
            channel = Channel(
                name=fname, units=units, type_name=tname, display_style=style,
                scale=scale, transform=transform,
                digits=int(scalars["digits"][i]), category=category,
            )
        if any(c.name == fname for c in channels):
            raise LogFormatError(f"{name}: field {i}: name {fname!r} appears twice")
        channels.append(channel)
        layout.append((fname, dt, offsets[i]))

    info = data[info_start:data_start].split(b"\x00", 1)[0].decode("latin-1")
    header = _header(info, int(head["timestamp"]))

    stride = _BLOCK_HEAD + record_length + 1
    record_dtype = np.dtype({
        "names": ["block", "counter", "tick"] + [f"f{k}" for k in range(len(layout))] + ["crc"],
        "formats": ["u1", "u1", ">u2"] + [dt for _, dt, _ in layout] + ["u1"],
        "offsets": [0, 1, 2] + [o for _, _, o in layout] + [stride - 1],
        "itemsize": stride,
    })
    runs, marker_at = _scan_blocks(buf, data_start, stride, name)

    parts = [np.frombuffer(data, dtype=record_dtype, count=k, offset=at) for at, k in runs]
    records = np.concatenate(parts) if parts else np.zeros(0, dtype=record_dtype)
    starts = np.concatenate([at + stride * np.arange(k) for at, k in runs]) if runs else (
        np.zeros(0, dtype=np.int64)
    )
    records, starts = _check_crc(buf, runs, records, starts, stride, name)

    raw = {cname: records[f"f{k}"].astype(np.dtype(dt).newbyteorder("="))
           for k, (cname, dt, _) in enumerate(layout)}
    ticks = records["tick"].astype(np.int64)
    unwrapped = np.concatenate([[0], np.cumsum(np.diff(ticks) % 65536)]) * _TICK
    if "Time" in raw:
        time_channel = next(c for c in channels if c.name == "Time")
        time = (raw["Time"].astype(np.float64) + time_channel.transform) * time_channel.scale
        time_source, time_name = "field 'Time'", "Time"
    else:
        time = unwrapped
        time_source, time_name = "block timestamps", None

    markers = []
    for at, _ in marker_at:
        msg = _text(data[at + _BLOCK_HEAD:at + _BLOCK_HEAD + _MARKER_LENGTH])
        tick = int.from_bytes(data[at + 2:at + 4], "big")
        # Place the marker after the record before it, by the tick difference.
        k = int(np.searchsorted(starts, at)) - 1
        if k >= 0:
            t = float(time[k]) + ((tick - int(ticks[k])) % 65536) * _TICK
        else:
            t = float(time[0]) if len(time) else 0.0
        markers.append(Marker(time=t, message=msg, tick=tick))

    return RawLog(
        source=name, format="MLVLG", version=version, header=header,
        channels=tuple(channels), raw=raw, time=time, time_source=time_source,
        time_channel=time_name, markers=tuple(markers), ticks=records["tick"].astype(np.uint16),
    )


def _scan_blocks(buf: np.ndarray, at: int, stride: int, name: str):
    """Split the data area into runs of records and find the markers between them.

    Returns ``(runs, markers)``: ``runs`` is a list of ``(offset, count)``, ``markers`` a
    list of ``(offset, records before)``.
    """
    size = len(buf)
    runs: list[tuple[int, int]] = []
    markers: list[tuple[int, int]] = []
    done = 0
    while at < size:
        n = (size - at) // stride
        if n:
            kinds = buf[at:at + n * stride:stride]
            hit = np.flatnonzero(kinds)
            k = int(hit[0]) if hit.size else n
            if k:
                runs.append((at, k))
                done += k
                at += k * stride
        if at >= size:
            break
        kind = int(buf[at])
        if kind == 1:
            if at + _BLOCK_HEAD + _MARKER_LENGTH > size:
                raise LogFormatError(
                    f"{name}: byte {at}: marker block needs {_BLOCK_HEAD + _MARKER_LENGTH} "
                    f"bytes, the file has {size - at} left; the file is truncated"
                )
            markers.append((at, done))
            at += _BLOCK_HEAD + _MARKER_LENGTH
        elif kind == 0:
            raise LogFormatError(
                f"{name}: byte {at}: record {done} needs {stride} bytes, the file has "
                f"{size - at} left; the file is truncated (cut the last "
                f"{size - at} bytes to keep the {done} complete records)"
            )
        else:
            raise LogFormatError(
                f"{name}: byte {at}: block type must be 0 (record) or 1 (marker), got "
                f"{kind}, after {done} records; the file is corrupted here"
            )
    return runs, markers


def _check_crc(buf, runs, records, starts, stride, name):
    """Drop records whose checksum byte is not the sum of their value bytes (with a warning)."""
    if not len(records):
        return records, starts
    sums = np.concatenate([
        buf[at:at + k * stride].reshape(k, stride)[:, _BLOCK_HEAD:-1].sum(axis=1, dtype=np.uint32)
        for at, k in runs
    ]) % 256
    bad = sums != records["crc"]
    if bad.any():
        first = int(starts[np.flatnonzero(bad)[0]])
        warnings.warn(
            f"{name}: {int(bad.sum())} of {len(records)} records have a wrong checksum, the "
            f"first at byte {first}; dropped",
            UserWarning,
            stacklevel=3,
        )
        return records[~bad], starts[~bad]
    return records, starts


_CAPTURE = re.compile(r"capture date:\s*(.+)", re.IGNORECASE)


def _header(info: str, timestamp: int) -> dict:
    """Signature, capture date and header lines from the info text."""
    lines = []
    for line in info.splitlines():
        line = line.strip().strip('"').strip()
        if line.startswith("NEW_INFO_PROVIDER") or line.startswith("<?xml"):
            break  # version 2 appends the whole tune; keep the header lines only
        if line:
            lines.append(line)
    out: dict = {"info": lines}
    if lines and not _CAPTURE.match(lines[0]):
        out["signature"] = lines[0]
    for line in lines:
        if m := _CAPTURE.match(line):
            out["capture_date"] = m.group(1).strip()
    if timestamp:
        out["timestamp"] = datetime.fromtimestamp(timestamp, UTC).strftime(
            "%Y-%m-%dT%H:%M:%SZ"
        )
    tune = info.find("NEW_INFO_PROVIDER")
    if tune >= 0:
        out["embedded_tune_chars"] = len(info) - tune
    return out
