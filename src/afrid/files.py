"""Parquet files: the kinds of SPEC.md, the ``afrid`` metadata, strict reads, atomic writes.

Every file afrid reads or writes is Parquet. afrid's own facts about a file live in the
key-value metadata under the key ``afrid`` as a JSON object with at least ``kind`` and
``version``. ``-`` as a path means stdin (read) or stdout (write).

Writes are atomic: the table goes to a temporary file beside the target, which is renamed into
place only once it is complete, so a failed run never leaves a partial file or destroys a good
one.
"""

from __future__ import annotations

import io
import json
import os
import sys
import tempfile
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from .errors import DataError, FileFormatError, SchemaError

__all__ = [
    "SCHEMA_VERSION",
    "KINDS",
    "Table",
    "ArrowTable",
    "read_table",
    "write_table",
    "require_columns",
    "display_name",
]

SCHEMA_VERSION = 1
METADATA_KEY = b"afrid"
KINDS = ("signals", "excitation", "local-model", "network", "candidates", "metrics")


def display_name(path: str | os.PathLike) -> str:
    """The name used for a path in messages (``<stdin>`` / ``<stdout>`` for ``-``)."""
    return "<stdin>" if str(path) == "-" else str(path)


def _numeric(values: Any, dtype: Any, source: str, col: str, finite: bool) -> np.ndarray:
    """One column as float64, with the messages of :func:`require_columns`."""
    if isinstance(dtype, pa.DataType):
        ok = pa.types.is_integer(dtype) or pa.types.is_floating(dtype)
    else:
        ok = pd.api.types.is_numeric_dtype(dtype) and not pd.api.types.is_bool_dtype(dtype)
    if not ok:
        raise SchemaError(f"{source}: column {col!r} must be numeric, got {dtype}")
    out = np.asarray(values, dtype=float)
    if finite:
        bad = ~np.isfinite(out)
        if bad.any():
            first = int(np.flatnonzero(bad)[0])
            raise DataError(
                f"{source}: column {col!r} has {int(bad.sum())} NaN or infinite "
                f"value(s), the first at row {first}; fill or cut them before this step"
            )
    return out


def _missing(source: str, col: str, have: Iterable[str]) -> SchemaError:
    names = ", ".join(map(str, have)) or "none"
    return SchemaError(
        f"{source}: column {col!r} is missing (columns: {names}); add it or pick another file"
    )


@dataclass(frozen=True)
class Table:
    """A Parquet table as read: the data, its ``afrid`` metadata and where it came from."""

    frame: pd.DataFrame
    meta: Mapping[str, Any] = field(default_factory=dict)
    source: str = "<memory>"

    @property
    def kind(self) -> str | None:
        return self.meta.get("kind")

    @property
    def columns(self) -> list[str]:
        return [str(c) for c in self.frame.columns]

    def numeric(self, col: str, *, finite: bool = False) -> np.ndarray:
        """Column ``col`` as float64 (SchemaError if missing or not numeric)."""
        if col not in self.frame.columns:
            raise _missing(self.source, col, self.frame.columns)
        return _numeric(self.frame[col].to_numpy(), self.frame[col].dtype, self.source, col,
                        finite)

    def strings(self, col: str) -> np.ndarray:
        return self.frame[col].astype(str).to_numpy()

    def with_columns(self, columns: Mapping[str, np.ndarray]) -> pd.DataFrame:
        return self.frame.assign(**columns)


@dataclass(frozen=True)
class ArrowTable:
    """A table kept in Arrow form (no pandas conversion): for large signal files."""

    arrow: pa.Table
    meta: Mapping[str, Any] = field(default_factory=dict)
    source: str = "<memory>"

    @property
    def columns(self) -> list[str]:
        return list(self.arrow.column_names)

    def numeric(self, col: str, *, finite: bool = False) -> np.ndarray:
        if col not in self.arrow.column_names:
            raise _missing(self.source, col, self.arrow.column_names)
        column = self.arrow.column(col)
        if column.null_count:
            values = column.to_numpy(zero_copy_only=False)
        else:
            values = column.to_numpy()
        return _numeric(values, column.type, self.source, col, finite)

    def strings(self, col: str) -> np.ndarray:
        return np.asarray(self.arrow.column(col).cast(pa.string()).to_numpy(
            zero_copy_only=False), dtype=str)

    def with_columns(self, columns: Mapping[str, np.ndarray]) -> pa.Table:
        out = self.arrow
        for name, values in columns.items():
            if name in out.column_names:
                out = out.drop_columns([name])
            out = out.append_column(name, pa.array(values))
        return out


def _read_arrow(path: str | os.PathLike) -> pa.Table:
    name = display_name(path)
    try:
        if str(path) == "-":
            data = sys.stdin.buffer.read()
            if not data:
                raise FileFormatError(
                    "<stdin>: no data on standard input; pipe a Parquet file in or give a path"
                )
            return pq.read_table(pa.BufferReader(data))
        p = Path(path)
        if not p.exists():
            raise FileFormatError(f"{name}: no such file; check the path")
        if p.is_dir():
            raise FileFormatError(f"{name}: is a directory, expected a Parquet file")
        return pq.read_table(p)
    except FileFormatError:
        raise
    except (pa.ArrowException, OSError, ValueError) as exc:
        raise FileFormatError(
            f"{name}: cannot be read as Parquet ({exc}); the file may be truncated or not "
            "Parquet: write it again"
        ) from exc


def _decode_meta(schema: pa.Schema, name: str) -> dict[str, Any]:
    raw = (schema.metadata or {}).get(METADATA_KEY)
    if raw is None:
        return {}
    try:
        meta = json.loads(raw)
    except json.JSONDecodeError as exc:
        raise SchemaError(f"{name}: the 'afrid' metadata is not valid JSON ({exc})") from exc
    if not isinstance(meta, dict):
        raise SchemaError(f"{name}: the 'afrid' metadata must be a JSON object")
    return meta


def read_table(
    path: str | os.PathLike,
    *,
    kind: str | Iterable[str] | None = None,
    require_meta: bool = False,
    arrow: bool = False,
) -> Table | ArrowTable:
    """Read a Parquet file and check its ``afrid`` kind and schema version.

    Parameters
    ----------
    path
        File path, or ``-`` for stdin.
    kind
        Expected kind (or kinds). A file with another kind is refused. A file without
        ``afrid`` metadata is accepted unless ``require_meta`` (raw logs written by other tools).
    require_meta
        Refuse a file without ``afrid`` metadata.
    arrow
        Keep the data in Arrow form (:class:`ArrowTable`), skipping the pandas conversion.

    Raises
    ------
    FileFormatError
        The file is missing or not readable as Parquet.
    SchemaError
        Wrong kind, missing metadata or a newer schema version.
    """
    name = display_name(path)
    data = _read_arrow(path)
    meta = _decode_meta(data.schema, name)
    if meta:
        version = meta.get("version")
        if not isinstance(version, int):
            raise SchemaError(f"{name}: the 'afrid' metadata has no integer 'version'")
        if version > SCHEMA_VERSION:
            raise SchemaError(
                f"{name}: written with schema version {version}, this afrid reads up to "
                f"{SCHEMA_VERSION}; upgrade afrid"
            )
    kinds = (kind,) if isinstance(kind, str) else tuple(kind or ())
    if kinds:
        found = meta.get("kind")
        if found is None and require_meta:
            raise SchemaError(
                f"{name}: has no 'afrid' metadata, expected a {' or '.join(kinds)} file "
                "written by afrid"
            )
        if found is not None and found not in kinds:
            raise SchemaError(
                f"{name}: is a {found!r} file, expected {' or '.join(repr(k) for k in kinds)}"
            )
    if arrow:
        return ArrowTable(arrow=data, meta=meta, source=name)
    return Table(frame=data.to_pandas(), meta=meta, source=name)


def require_columns(
    table: Table | ArrowTable, columns: Iterable[str], *, numeric: bool = True,
    finite: bool = False,
) -> None:
    """Check that ``columns`` exist (and are numeric, and finite) in ``table``.

    Raises
    ------
    SchemaError
        A column is missing or not numeric.
    DataError
        ``finite`` and a column holds NaN or infinity.
    """
    for col in columns:
        if col not in table.columns:
            raise _missing(table.source, col, table.columns)
        if numeric:
            table.numeric(col, finite=finite)


def _to_arrow(frame: pd.DataFrame | pa.Table, meta: Mapping[str, Any]) -> pa.Table:
    arrow = frame if isinstance(frame, pa.Table) else pa.Table.from_pandas(
        frame, preserve_index=False)
    extra = dict(arrow.schema.metadata or {})
    extra[METADATA_KEY] = json.dumps(meta, allow_nan=False, default=_json_default).encode()
    return arrow.replace_schema_metadata(extra)


def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.floating):
        return float(obj)
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    raise TypeError(f"metadata value of type {type(obj).__name__} is not JSON serialisable")


def _encoding_options(arrow: pa.Table) -> dict[str, Any]:
    """Dictionary encoding and compression only for the columns where they pay.

    Measured signals (noisy floats) neither dictionary-encode nor compress; trying costs more
    than half the write time of a large table. Strings, integers and floats that repeat (held
    commands, steady segments) keep dictionary encoding and snappy compression.
    """
    packed = []
    for name, column in zip(arrow.column_names, arrow.columns, strict=True):
        if not pa.types.is_floating(column.type) or column.num_chunks == 0:
            packed.append(name)
            continue
        head = column.chunk(0).to_numpy(zero_copy_only=False)[:4096]
        if head.size < 16 or np.count_nonzero(np.diff(head)) < head.size // 2:
            packed.append(name)
    compression = {name: ("snappy" if name in packed else "none")
                   for name in arrow.column_names}
    return {"use_dictionary": packed, "compression": compression}


def write_table(
    frame: pd.DataFrame | pa.Table,
    path: str | os.PathLike,
    *,
    kind: str,
    meta: Mapping[str, Any] | None = None,
) -> None:
    """Write ``frame`` as Parquet with ``afrid`` metadata, atomically (``-`` for stdout).

    The ``afrid`` metadata is ``{"kind": kind, "version": SCHEMA_VERSION, **meta}``.
    """
    if kind not in KINDS:
        raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")
    full = {**dict(meta or {}), "kind": kind, "version": SCHEMA_VERSION}
    try:
        arrow = _to_arrow(frame, full)
    except ValueError as exc:  # NaN/inf in metadata or unconvertible columns
        raise SchemaError(f"{display_name(path)}: cannot be written ({exc})") from exc
    options = _encoding_options(arrow)
    if str(path) == "-":
        buf = io.BytesIO()
        pq.write_table(arrow, buf, **options)
        sys.stdout.buffer.write(buf.getvalue())
        sys.stdout.buffer.flush()
        return
    target = Path(path)
    if target.parent and not target.parent.exists():
        raise FileFormatError(f"{target}: the folder {target.parent} does not exist; create it")
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    os.close(fd)
    try:
        pq.write_table(arrow, tmp, **options)
        os.replace(tmp, target)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
