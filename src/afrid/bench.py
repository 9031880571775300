"""The virtual engine test bench: a network model as the true engine, logged as a real bench.

The engine is a discrete-time ARX network (sample time ``T``), run with its own scheduling at
the operating point: constant speed, the excited input from the excitation file (held between
clock edges), the other input held at its steady value. Its outputs at ``t = kT`` are the
truth. The bench writes a log at ``rate`` (1 kHz) as a real bench would:

- commands ``tr``, ``fp`` held between their clock edges (exact, as a rapid-prototyping
  system's commands are);
- the engine's masses between model samples by band-limited (Kaiser-windowed sinc)
  interpolation, which passes through every model sample exactly, so the noise-free signal at
  ``t = kT`` is the model output and the signal has no content above ``1 / (2T)``;
- ``lambda = ma / (Lth mf)`` with crank-synchronous ripple at the firing frequency of the
  confluence point and at the firing frequency of one bank (bank imbalance), plus white EGO
  sensor noise;
- ``maf = ma n_cyl / T_cyc`` [g/s] with intake pulsation at the firing frequency and noise;
- ``ne`` with a little white noise around the constant true speed.

docs/bench.md describes the model and what it cannot show.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from .errors import DataError, DesignError, ModelError
from .excitation import SIGNALS, engine_timing
from .model import Network, PathNetwork
from .simulate import simulate, simulate_path

__all__ = [
    "BenchConfig",
    "BenchRun",
    "OperatingPoint",
    "StepResponse",
    "bench_engine",
    "operating_point",
    "bandlimited_interpolate",
    "run_bench",
    "small_signal_response",
]

DEFAULT_ENGINE = "paper-all-fuel"


def bench_engine() -> Network:
    """The default true engine: the published model with all nine fuel-path models.

    Several fuel models share a speed, so an infinite throttle width (Table IV's fuel path)
    could not tell them apart; the air path's Table IV widths (0.4 %, edges extrapolating) are
    used for the fuel path too (:func:`afrid.paper.published_network`).
    """
    from .paper import ALL_OPS, published_network

    return published_network(fuel_ops=ALL_OPS)


@dataclass(frozen=True, kw_only=True)
class BenchConfig:
    """Sensor and engine-geometry settings of the bench (defaults: the paper's V6).

    Noise levels are standard deviations at the log rate; ``noise_maf`` and the ripple and
    pulsation amplitudes are relative to the signal.
    """

    rate: float = 1000.0
    cylinders: int = 6
    revs_per_cycle: int = 2
    banks: int = 2
    noise_lambda: float = 0.003
    noise_maf: float = 0.01
    noise_ne: float = 2.0
    ripple_lambda: float = 0.01
    ripple_bank: float = 0.005
    pulsation_maf: float = 0.03
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("noise_lambda", "noise_maf", "noise_ne", "ripple_lambda", "ripple_bank",
                     "pulsation_maf"):
            v = float(getattr(self, name))
            if not math.isfinite(v) or v < 0:
                raise DesignError(f"{name} must be >= 0, got {getattr(self, name)!r}")
            object.__setattr__(self, name, v)
        if self.ripple_lambda + self.ripple_bank >= 0.5:
            raise DesignError("ripple_lambda + ripple_bank must be < 0.5 (relative amplitudes)")
        rate = float(self.rate)
        if not math.isfinite(rate) or rate <= 0:
            raise DesignError(f"rate must be > 0 Hz, got {self.rate!r}")
        object.__setattr__(self, "rate", rate)
        engine_timing(1000.0, cylinders=self.cylinders, revs_per_cycle=self.revs_per_cycle,
                      banks=self.banks)

    def to_meta(self) -> dict[str, Any]:
        return {
            "noise": {"lambda": self.noise_lambda, "maf_relative": self.noise_maf,
                      "ne": self.noise_ne},
            "ripple": {"lambda_firing": self.ripple_lambda, "lambda_bank": self.ripple_bank,
                       "maf_firing": self.pulsation_maf},
        }


@dataclass(frozen=True)
class OperatingPoint:
    """The true steady state of the bench engine at one operating point."""

    op: str
    ne_e: float
    tr_e: float
    fp_e: float
    ma_e: float
    mf_e: float
    lambda_e: float

    def as_dict(self) -> dict[str, Any]:
        return {"op": self.op, "ne_e": self.ne_e, "tr_e": self.tr_e, "fp_e": self.fp_e,
                "ma_e": self.ma_e, "mf_e": self.mf_e, "lambda_e": self.lambda_e}


def _find(path: PathNetwork | None, op: str):
    if path is None:
        return None
    return next((m for m in path.models if m.op == op), None)


def _steady(path: PathNetwork, u: float, ne: float, tr: float, delta: int) -> float:
    # the simulation's initial state is the steady state of the model frozen at k = 0
    return float(simulate_path(path, np.array([u]), np.array([ne]), np.array([tr]), delta)[0])


def _stoichiometric_fp(network: Network, ne: float, tr: float, ma: float) -> float:
    """Pulse width for lambda = 1 (the fuel path's steady state is affine in fp)."""
    fuel = network.path("fuel")
    y0 = _steady(fuel, 0.0, ne, tr, network.delta)
    y1 = _steady(fuel, 1.0, ne, tr, network.delta)
    if y1 == y0:
        raise ModelError("the fuel path has zero static gain; cannot find a steady pulse width")
    return (ma / network.lth - y0) / (y1 - y0)


def operating_point(
    network: Network, op: str, *, tr: float | None = None, fp: float | None = None
) -> OperatingPoint:
    """The engine's steady state at ``op`` (speed and throttle of the op's local model).

    ``fp`` defaults to the op's fuel-model steady pulse width, or, when the network has no fuel
    model at ``op``, the pulse width that gives lambda = 1. ``tr`` defaults to the op's
    throttle; give ``tr`` / ``fp`` for the steady state at other held inputs.

    Raises
    ------
    ModelError
        ``op`` is not an operating point of the network, or a path is missing.
    """
    air, fuel = network.path("air"), network.path("fuel")
    ref = _find(air, op) or _find(fuel, op)
    if ref is None:
        known = sorted({m.op for p in network.paths() for m in p.models})
        raise ModelError(f"operating point {op!r} is not in the model (it has {known})")
    ne = ref.ne_e
    tr = ref.tr_e if tr is None else float(tr)
    ma = _steady(air, tr, ne, tr, network.delta)
    if fp is None:
        fm = _find(fuel, op)
        fp = fm.u_e if fm is not None else _stoichiometric_fp(network, ne, tr, ma)
    fp = float(fp)
    mf = _steady(fuel, fp, ne, tr, network.delta)
    return OperatingPoint(op=op, ne_e=ne, tr_e=tr, fp_e=fp, ma_e=ma, mf_e=mf,
                          lambda_e=ma / (network.lth * mf))


@dataclass(frozen=True)
class StepResponse:
    """Small-step response of the true engine at an operating point.

    ``gain`` is the steady change of the path's mass per input unit (the small-signal static
    gain); ``gain_lambda`` the same seen through lambda with the other mass taken as constant
    (Eq. 13 / 14: what identification from lambda can see; on the air path the fuel path's
    weights move with the throttle too). ``response`` is the mass deviation per input unit at
    ``time`` (step applied at t = 0).
    """

    op: str
    path: str
    u_e: float
    y_e: float
    step: float
    gain: float
    gain_lambda: float
    time: np.ndarray
    response: np.ndarray


def small_signal_response(
    network: Network | None = None,
    op: str = "OP1",
    path: str = "air",
    *,
    step: float | None = None,
    n: int = 200,
) -> StepResponse:
    """Step response and static gain of the bench engine at ``op`` (a small step by default).

    Parameters
    ----------
    network
        The true engine (default :func:`bench_engine`).
    op, path
        Operating point and path (``"air"``: throttle step; ``"fuel"``: pulse-width step).
    step
        Step size in input units (default 0.01 % throttle or 0.001 ms); a larger step gives
        the secant gain over that step, which is what a PRBS of that amplitude excites.
    n
        Samples after the step (the gain is read at the end: the engine must settle).

    Examples
    --------
    >>> r = small_signal_response(op="OP1", path="air")
    >>> bool(0.02 < r.gain < 0.04)
    True
    """
    net = bench_engine() if network is None else network
    if path not in SIGNALS.values():
        raise ModelError(f"path must be 'air' or 'fuel', got {path!r}")
    point = operating_point(net, op)
    if step is None:
        step = 0.01 if path == "air" else 0.001
    step = float(step)
    if step == 0 or not math.isfinite(step):
        raise ModelError(f"step must be finite and non-zero, got {step!r}")
    pre = 20
    total = pre + n
    ne = np.full(total, point.ne_e)
    tr = np.full(total, point.tr_e)
    fp = np.full(total, point.fp_e)
    (tr if path == "air" else fp)[pre:] += step
    sim = simulate(net, ne, tr, fp)
    if path == "air":
        y, y_e = sim.ma_s, point.ma_e
        lam_mass = point.ma_e * sim.lambda_s / point.lambda_e
    else:
        y, y_e = sim.mf_s, point.mf_e
        lam_mass = point.mf_e * point.lambda_e / sim.lambda_s
    resp = (y[pre:] - y_e) / step
    return StepResponse(
        op=op, path=path, u_e=point.tr_e if path == "air" else point.fp_e, y_e=y_e, step=step,
        gain=float(resp[-1]), gain_lambda=float((lam_mass[-1] - y_e) / step),
        time=np.arange(n) * net.sample_time, response=resp,
    )


def bandlimited_interpolate(y: np.ndarray, factor: int, *, zeros: int = 8) -> np.ndarray:
    """Interpolate ``y`` by a whole ``factor`` with a Kaiser-windowed sinc.

    The kernel is zero at every non-zero multiple of ``factor``, so ``out[k * factor] == y[k]``
    exactly; between samples the signal is band-limited to half the input rate. The ends are
    extended with the first and last value (the engine is steady before the log and holds its
    last state after it). Returns ``len(y) * factor`` samples.
    """
    from scipy.signal import upfirdn
    from scipy.signal.windows import kaiser

    y = np.asarray(y, dtype=float)
    factor = int(factor)
    if factor == 1:
        return y.copy()
    half = zeros * factor
    n = np.arange(-half, half + 1)
    h = np.sinc(n / factor) * kaiser(2 * half + 1, 8.0)
    h[n % factor == 0] = 0.0
    h[half] = 1.0
    ypad = np.concatenate([np.full(zeros + 1, y[0]), y, np.full(zeros + 1, y[-1])])
    z = upfirdn(h, ypad, up=factor)
    start = half + (zeros + 1) * factor
    return z[start : start + y.size * factor]


@dataclass(frozen=True)
class BenchRun:
    """A bench run: the raw log, its metadata and the noise-free truth at the model rate."""

    frame: pd.DataFrame
    meta: Mapping[str, Any]
    truth: pd.DataFrame
    point: OperatingPoint
    clean_lambda: np.ndarray = field(repr=False)


def _excitation_command(exc: pd.DataFrame, signal: str, sample_time: float, source: str):
    time = exc["time"].to_numpy(dtype=float)
    value = exc[signal].to_numpy(dtype=float)
    if time.size < 2:
        raise DataError(f"{source}: the excitation needs at least two samples")
    if not (np.all(np.isfinite(time)) and np.all(np.isfinite(value))):
        raise DataError(f"{source}: the excitation has NaN or infinite values")
    dt = np.diff(time)
    step = float(np.median(dt))
    if step <= 0 or np.max(np.abs(dt - step)) > 1e-6 * step + 1e-9:
        raise DataError(f"{source}: the excitation's time must be uniform and increasing")
    if abs(time[0]) > 1e-9:
        raise DataError(f"{source}: the excitation's time must start at 0, got {time[0]:g}")
    duration = time[-1] + step
    k = int(round(duration / sample_time))
    if k < 2:
        raise DataError(f"{source}: the excitation is shorter than two model samples")
    # the command at t = kT is the latest excitation sample at or before kT (held)
    idx = np.searchsorted(time, np.arange(k) * sample_time + 1e-9 * step, side="right") - 1
    return value[idx]


def run_bench(
    excitation: pd.DataFrame,
    *,
    op: str,
    network: Network | None = None,
    path: str | None = None,
    config: BenchConfig | None = None,
    hold: float | None = None,
    engine_name: str | None = None,
    excitation_meta: Mapping[str, Any] | None = None,
    source: str = "excitation",
) -> BenchRun:
    """Run the virtual test bench on one excitation.

    Parameters
    ----------
    excitation
        Columns ``time`` (from 0, uniform) and ``tr`` or ``fp``; held between samples.
    op
        Operating point of the engine model (its speed and, for the other input, its steady
        value).
    network
        The true engine; default :func:`bench_engine`.
    path
        ``"air"`` or ``"fuel"``; default from the excitation's column.
    config
        Sensor settings and seed (:class:`BenchConfig`).
    hold
        Value of the input that is not excited (default: the op's steady value; see
        :func:`operating_point`).
    excitation_meta
        The excitation's design metadata; its speed is checked against the op's.

    Returns
    -------
    BenchRun
        ``frame``: ``time, ne, tr, fp, lambda, maf`` at ``config.rate``; ``truth``: the
        noise-free engine at the model sample times.
    """
    cfg = config or BenchConfig()
    net = bench_engine() if network is None else network
    name = engine_name or (DEFAULT_ENGINE if network is None else "model")
    signals = [s for s in SIGNALS if s in excitation.columns]
    if path is None:
        if len(signals) != 1:
            raise DataError(
                f"{source}: the excitation must have one of the columns 'tr' or 'fp', got "
                f"{list(excitation.columns)}"
            )
        signal = signals[0]
        path = SIGNALS[signal]
    else:
        if path not in SIGNALS.values():
            raise DataError(f"path must be 'air' or 'fuel', got {path!r}")
        signal = "tr" if path == "air" else "fp"
        if signal not in excitation.columns:
            raise DataError(
                f"{source}: the {path} path is excited by {signal!r}, which the excitation "
                f"lacks (columns: {list(excitation.columns)})"
            )
    if "time" not in excitation.columns:
        raise DataError(f"{source}: the excitation has no 'time' column")
    ts = net.sample_time
    per = cfg.rate * ts
    if abs(per - round(per)) > 1e-9 * per or round(per) < 1:
        raise DesignError(
            f"rate must be a whole multiple of the model rate {1 / ts:g} Hz, got {cfg.rate:g}"
        )
    factor = int(round(per))
    u = _excitation_command(excitation, signal, ts, source)
    base = operating_point(net, op)
    if excitation_meta and "ne" in excitation_meta:
        if abs(float(excitation_meta["ne"]) - base.ne_e) > 1e-6 * base.ne_e:
            raise DesignError(
                f"{source}: the excitation was designed for {excitation_meta['ne']:g} 1/min "
                f"but {op} runs at {base.ne_e:g} 1/min; design it for this speed"
            )
    if path == "air":
        point = operating_point(net, op, tr=u[0], fp=hold)
        tr_k, fp_k = u, np.full(u.size, point.fp_e)
    else:
        point = operating_point(net, op, tr=hold, fp=u[0])
        tr_k, fp_k = np.full(u.size, point.tr_e), u
    ne_k = np.full(u.size, point.ne_e)
    sim = simulate(net, ne_k, tr_k, fp_k)
    ma_k, mf_k = sim.ma_s, sim.mf_s
    lam_k = ma_k / (net.lth * mf_k)
    if np.any(lam_k <= 0) or np.any(mf_k <= 0):
        raise ModelError(
            f"the engine model gives a non-positive mass at {op}; the excitation leaves the "
            "model's range: lower its amplitude"
        )

    timing = engine_timing(point.ne_e, cylinders=cfg.cylinders,
                           revs_per_cycle=cfg.revs_per_cycle, banks=cfg.banks)
    n = u.size * factor
    t = np.arange(n) / cfg.rate
    ma_t = bandlimited_interpolate(ma_k, factor)
    mf_t = bandlimited_interpolate(mf_k, factor)
    lam_t = ma_t / (net.lth * mf_t)

    rng = np.random.default_rng(cfg.seed)
    phases = rng.uniform(0.0, 2.0 * np.pi, 3)
    f_fire = timing.firing_frequency
    ripple = cfg.ripple_lambda * np.sin(2 * np.pi * f_fire * t + phases[0])
    freqs = [f_fire]
    if cfg.banks > 1 and cfg.ripple_bank > 0:
        f_bank = timing.bank_firing_frequency
        ripple += cfg.ripple_bank * np.sin(2 * np.pi * f_bank * t + phases[1])
        freqs.append(f_bank)
    lam_meas = lam_t * (1.0 + ripple) + cfg.noise_lambda * rng.standard_normal(n)
    maf_t = ma_t * cfg.cylinders / timing.t_cyc
    maf_scale = float(np.mean(maf_t[:factor]))
    maf_meas = (maf_t * (1.0 + cfg.pulsation_maf * np.sin(2 * np.pi * f_fire * t + phases[2]))
                + cfg.noise_maf * maf_scale * rng.standard_normal(n))
    ne_meas = point.ne_e + cfg.noise_ne * rng.standard_normal(n)

    frame = pd.DataFrame({
        "time": t, "ne": ne_meas, "tr": np.repeat(tr_k, factor), "fp": np.repeat(fp_k, factor),
        "lambda": lam_meas, "maf": maf_meas,
    })
    truth = pd.DataFrame({
        "time": np.arange(u.size) * ts, "ne": ne_k, "tr": tr_k, "fp": fp_k, "ma": ma_k,
        "mf": mf_k, "lambda": lam_k,
    })
    meta: dict[str, Any] = {
        "source": "afrid synth", "engine": name, "op": op, "path": path, "rate": cfg.rate,
        "sample_time": ts, "cylinders": cfg.cylinders, "revs_per_cycle": cfg.revs_per_cycle,
        "banks": cfg.banks, "seed": cfg.seed, "truth": point.as_dict(),
        "ripple_frequencies": freqs, "interpolation": "kaiser-windowed sinc, 8 zeros",
        **cfg.to_meta(),
    }
    if excitation_meta:
        meta["excitation"] = {k: excitation_meta[k] for k in (
            "signal", "order", "n_r", "t_c", "levels", "lead", "seed", "periods")
            if k in excitation_meta}
    return BenchRun(frame=frame, meta=meta, truth=truth, point=point, clean_lambda=lam_t)
