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


@dataclass(frozen=True)
class Table:
    """A Parquet table as read: the data, its ``afrid`` metadata and where it came from."""

    frame: pd.DataFrame
    meta: Mapping[str, Any] = field(default_factory=dict)
    source: str = "<memory>"

    @property
    def kind(self) -> str | None:
        return self.meta.get("kind")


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
) -> Table:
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

    Raises
    ------
    FileFormatError
        The file is missing or not readable as Parquet.
    SchemaError
        Wrong kind, missing metadata or a newer schema version.
    """
    name = display_name(path)
    arrow = _read_arrow(path)
    meta = _decode_meta(arrow.schema, name)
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
    frame = arrow.to_pandas()
    return Table(frame=frame, meta=meta, source=name)


def require_columns(
    table: Table, columns: Iterable[str], *, numeric: bool = True, finite: bool = False
) -> None:
    """Check that ``columns`` exist (and are numeric, and finite) in ``table``.

    Raises
    ------
    SchemaError
        A column is missing or not numeric.
    DataError
        ``finite`` and a column holds NaN or infinity.
    """
    frame = table.frame
    for col in columns:
        if col not in frame.columns:
            have = ", ".join(map(str, frame.columns)) or "none"
            raise SchemaError(
                f"{table.source}: column {col!r} is missing (columns: {have}); add it or pick "
                "another file"
            )
        if numeric and not pd.api.types.is_numeric_dtype(frame[col].dtype):
            raise SchemaError(
                f"{table.source}: column {col!r} must be numeric, got {frame[col].dtype}"
            )
        if finite:
            values = frame[col].to_numpy(dtype=float)
            bad = ~np.isfinite(values)
            if bad.any():
                first = int(np.flatnonzero(bad)[0])
                raise DataError(
                    f"{table.source}: column {col!r} has {int(bad.sum())} NaN or infinite "
                    f"value(s), the first at row {first}; fill or cut them before this step"
                )


def _to_arrow(frame: pd.DataFrame, meta: Mapping[str, Any]) -> pa.Table:
    arrow = pa.Table.from_pandas(frame, preserve_index=False)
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


def write_table(
    frame: pd.DataFrame,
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
    # dictionary encoding only pays for strings; on float signals it costs time for nothing
    options = {"use_dictionary": [f.name for f in arrow.schema
                                  if not pa.types.is_floating(f.type)]}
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
