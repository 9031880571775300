"""Local-model and network files (SPEC.md kinds ``local-model`` and ``network``).

One row per local model. A network file adds the validity widths ``sigma_ne``,
``sigma_tr_above``, ``sigma_tr_below`` (``inf`` allowed) and carries ``sample_time``, ``lth``,
``delta`` and the writing afrid version in its metadata.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np
import pandas as pd

from . import __version__
from .errors import ModelError, SchemaError
from .files import Table, read_table, write_table
from .model import LocalARX, Network, PathNetwork, Validity

__all__ = [
    "local_models_to_frame",
    "local_models_from_table",
    "read_local_models",
    "write_local_models",
    "network_to_frame",
    "network_from_table",
    "read_network",
    "write_network",
]

LOCAL_COLUMNS = ("op", "path", "ne_e", "tr_e", "u_e", "y_e", "ny", "nu", "d", "a", "b", "c")
QUALITY_FLOAT = ("ssr_sim", "fit_percent")
QUALITY_INT = ("n_est", "n_val")
QUALITY_LIST = ("a_std", "b_std")
SIGMA_COLUMNS = ("sigma_ne", "sigma_tr_above", "sigma_tr_below")


def local_models_to_frame(models: Sequence[LocalARX]) -> pd.DataFrame:
    """One row per model, SPEC columns plus ``sample_time`` and the quality figures."""
    rows = []
    for m in models:
        q = m.quality
        row: dict[str, Any] = {
            "op": m.op, "path": m.path, "ne_e": m.ne_e, "tr_e": m.tr_e, "u_e": m.u_e,
            "y_e": m.y_e, "ny": m.ny, "nu": m.nu, "d": m.d,
            "a": [float(x) for x in m.a], "b": [float(x) for x in m.b], "c": m.c,
            "sample_time": m.sample_time,
        }
        for key in QUALITY_FLOAT:
            row[key] = float(q.get(key, math.nan))
        for key in QUALITY_INT:
            row[key] = int(q.get(key, 0))
        for key in QUALITY_LIST:
            row[key] = [float(x) for x in q.get(key, [])]
        rows.append(row)
    frame = pd.DataFrame(rows)
    for col in ("ny", "nu", "d", *QUALITY_INT):
        frame[col] = frame[col].astype("int64")
    return frame


def _row_model(row: pd.Series, source: str, index: int, sample_time: float | None) -> LocalARX:
    where = f"{source}, row {index}"
    try:
        a = np.asarray(row["a"], dtype=float)
        b = np.asarray(row["b"], dtype=float)
        ny, nu, d = int(row["ny"]), int(row["nu"]), int(row["d"])
    except (TypeError, ValueError) as exc:
        raise SchemaError(f"{where}: a, b must be lists of numbers and ny, nu, d integers") from exc
    if a.size != ny or b.size != d + nu:
        raise SchemaError(
            f"{where}: len(a) must equal ny = {ny} and len(b) must equal d + nu = {d + nu}, got "
            f"{a.size} and {b.size}"
        )
    ts = row.get("sample_time", sample_time)
    if ts is None or (isinstance(ts, float) and math.isnan(ts)):
        ts = sample_time if sample_time is not None else 0.1
    quality: dict[str, Any] = {}
    for key in QUALITY_FLOAT + QUALITY_INT:
        if key in row and not pd.isna(row[key]):
            quality[key] = row[key].item() if hasattr(row[key], "item") else row[key]
    for key in QUALITY_LIST:
        if key in row and row[key] is not None and len(row[key]):
            quality[key] = [float(x) for x in row[key]]
    try:
        return LocalARX(
            a=a, b=b, d=d, u_e=row["u_e"], y_e=row["y_e"], ne_e=row["ne_e"], tr_e=row["tr_e"],
            c=row["c"], op=str(row["op"]), path=str(row["path"]), sample_time=float(ts),
            quality=quality,
        )
    except ModelError as exc:
        raise ModelError(f"{where}: {exc}") from exc


def _check_columns(table: Table, columns: Iterable[str]) -> None:
    missing = [c for c in columns if c not in table.frame.columns]
    if missing:
        raise SchemaError(f"{table.source}: column(s) {missing} missing; is this an afrid model?")


def local_models_from_table(table: Table) -> list[LocalARX]:
    _check_columns(table, LOCAL_COLUMNS)
    ts = table.meta.get("sample_time")
    return [
        _row_model(row, table.source, i, ts) for i, (_, row) in enumerate(table.frame.iterrows())
    ]


def read_local_models(path: str | os.PathLike) -> list[LocalARX]:
    """Read the local models of a ``local-model`` (or ``network``) file."""
    return local_models_from_table(read_table(path, kind=("local-model", "network"),
                                              require_meta=True))


def write_local_models(models: Sequence[LocalARX], path: str | os.PathLike, **meta: Any) -> None:
    if not models:
        raise ModelError("no local models to write")
    meta.setdefault("sample_time", models[0].sample_time)
    meta.setdefault("afrid_version", __version__)
    write_table(local_models_to_frame(models), path, kind="local-model", meta=meta)


def network_to_frame(network: Network) -> pd.DataFrame:
    frames = []
    for p in network.paths():
        f = local_models_to_frame(p.models)
        for col in SIGMA_COLUMNS:
            f[col] = [float(getattr(v, col)) for v in p.validities]
        frames.append(f)
    return pd.concat(frames, ignore_index=True)


def network_from_table(table: Table) -> Network:
    _check_columns(table, (*LOCAL_COLUMNS, *SIGMA_COLUMNS))
    meta = table.meta
    for key in ("sample_time", "delta"):
        if key not in meta:
            raise SchemaError(f"{table.source}: network metadata lacks {key!r}")
    models = local_models_from_table(table)
    frame = table.frame
    paths: dict[str, tuple[list[LocalARX], list[Validity]]] = {}
    for i, m in enumerate(models):
        row = frame.iloc[i]
        try:
            v = Validity(ne_e=m.ne_e, tr_e=m.tr_e, **{c: float(row[c]) for c in SIGMA_COLUMNS})
        except ModelError as exc:
            raise ModelError(f"{table.source}, row {i}: {exc}") from exc
        paths.setdefault(m.path, ([], []))
        paths[m.path][0].append(m)
        paths[m.path][1].append(v)
    built = {
        name: PathNetwork(path=name, models=tuple(ms), validities=tuple(vs))
        for name, (ms, vs) in paths.items()
    }
    extra = {k: v for k, v in meta.items() if k not in ("kind", "version", "delta", "lth")}
    return Network(
        air=built.get("air"), fuel=built.get("fuel"), delta=int(meta["delta"]),
        lth=float(meta.get("lth", 14.64)), meta=extra,
    )


def read_network(path: str | os.PathLike) -> Network:
    """Read a ``network`` file (refusing any other kind)."""
    table = read_table(path, kind="network", require_meta=True)
    try:
        return network_from_table(table)
    except ModelError as exc:
        if table.source in str(exc):
            raise
        raise ModelError(f"{table.source}: {exc}") from exc


def write_network(network: Network, path: str | os.PathLike, **meta: Any) -> None:
    full = {
        **network.meta, **meta,
        "sample_time": network.sample_time, "lth": network.lth, "delta": network.delta,
        "afrid_version": __version__,
    }
    write_table(network_to_frame(network), path, kind="network", meta=full)
