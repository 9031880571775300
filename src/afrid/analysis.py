"""Properties of a network's local models (``afrid inspect``) and the paper's scenarios."""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

from .errors import ModelError
from .model import Network

__all__ = ["local_model_summary", "summary_records", "format_summary", "scenario", "SCENARIOS"]


def local_model_summary(network: Network) -> pd.DataFrame:
    """One row per local model: structure, static gain, poles, time constant, stability."""
    rows = []
    for p in network.paths():
        for m, v in zip(p.models, p.validities, strict=True):
            poles = m.poles
            rows.append({
                "path": m.path, "op": m.op, "ne_e": m.ne_e, "tr_e": m.tr_e,
                "ny": m.ny, "nu": m.nu, "d": m.d, "static_gain": m.static_gain,
                "poles": [complex(z) for z in poles],
                "max_pole_modulus": m.max_pole_modulus,
                "time_constant_s": m.dominant_time_constant,
                "stable": m.is_stable, "c": m.c,
                "sigma_ne": v.sigma_ne, "sigma_tr_above": v.sigma_tr_above,
                "sigma_tr_below": v.sigma_tr_below,
            })
    return pd.DataFrame(rows)


def _fmt_pole(z: complex) -> str:
    if abs(z.imag) < 1e-12:
        return f"{z.real:.4f}"
    return f"{z.real:.4f}{z.imag:+.4f}j"


def summary_records(summary: pd.DataFrame) -> list[dict[str, Any]]:
    """JSON-ready records of :func:`local_model_summary` (poles as [re, im] pairs)."""
    out = []
    for rec in summary.to_dict("records"):
        rec = {k: (v.item() if hasattr(v, "item") else v) for k, v in rec.items()}
        rec["poles"] = [[z.real, z.imag] for z in rec["poles"]]
        for key in ("time_constant_s", "sigma_ne", "sigma_tr_above", "sigma_tr_below"):
            if not np.isfinite(rec[key]):
                rec[key] = None  # JSON has no infinity; null means infinite here
        out.append(rec)
    return out


def format_summary(summary: pd.DataFrame) -> str:
    """The summary as a fixed-width text table for the terminal."""
    head = (f"{'path':<5} {'op':<5} {'ny':>2} {'nu':>2} {'d':>2} {'gain':>10} {'|p|max':>7} "
            f"{'tau[s]':>7} {'stable':<6} poles")
    lines = [head, "-" * len(head)]
    for r in summary.itertuples():
        stable = "yes" if r.stable else "NO"
        lines.append(
            f"{r.path:<5} {r.op:<5} {r.ny:>2} {r.nu:>2} {r.d:>2} {r.static_gain:>10.5f} "
            f"{r.max_pole_modulus:>7.4f} {r.time_constant_s:>7.3f} {stable:<6} "
            + " ".join(_fmt_pole(z) for z in r.poles)
        )
    return "\n".join(lines)


def _hold(values: list[float], seconds: float, dt: float) -> np.ndarray:
    return np.repeat(np.asarray(values, dtype=float), int(round(seconds / dt)))


def _ramps(knots: list[tuple[float, float]], t: np.ndarray) -> np.ndarray:
    kt, kv = zip(*knots, strict=True)
    return np.interp(t, kt, kv)


def scenario(name: str, sample_time: float = 0.1) -> pd.DataFrame:
    """The paper's synthetic inputs as a signal table (``time, ne, tr, fp``).

    ``fig13``: throttle steps between 2 and 10 % every 10 s while the speed moves between
    1000 and 2000 1/min over 200 s (Fig. 13). ``fig14``: pulse width steps between 3.5 and
    5 ms over 60 s at 1500 1/min and constant throttle (Fig. 14 shows m_f of about
    0.010-0.014 g). The other input is held at the steady value of a central operating point.
    """
    dt = sample_time
    if name == "fig13":
        tr = _hold([2, 4, 3, 6, 5, 8, 7, 10, 9, 6, 4, 2, 5, 8, 3, 10, 7, 4, 6, 2], 10.0, dt)
        t = np.arange(tr.size) * dt
        ne = _ramps([(0, 1000), (30, 1000), (60, 2000), (100, 2000), (120, 1500),
                     (150, 1500), (170, 1000), (200, 1000)], t)
        fp = np.full(t.size, 4.0210)
    elif name == "fig14":
        fp = _hold([3.8, 4.5, 3.5, 5.0, 4.0, 3.6, 4.8, 3.9, 4.4, 3.5, 5.0, 4.2,
                    3.7, 4.6, 3.8], 4.0, dt)
        t = np.arange(fp.size) * dt
        ne = np.full(t.size, 1500.0)
        tr = np.full(t.size, 6.25)
    else:
        raise ModelError(f"scenario must be one of {sorted(SCENARIOS)}, got {name!r}")
    return pd.DataFrame({"time": t, "ne": ne, "tr": tr, "fp": fp})


SCENARIOS = {
    "fig13": "throttle steps 2-10 % with speed 1000-2000 1/min over 200 s (Fig. 13)",
    "fig14": "pulse width steps 3.5-5 ms at 1500 1/min over 60 s (Fig. 14)",
}
