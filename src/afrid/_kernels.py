"""The compiled kernel of :mod:`afrid.simulate` (numba, cached on disk).

Kept apart so that numba (about 0.25 s to import) is loaded only when a record is long enough
to pay for it (:data:`afrid.simulate.COMPILED_MIN`); ``cache=True`` stores the machine code
beside this file, so a process loads it instead of compiling (once per installation).

One call simulates one path over the whole record, block by block (256 samples, so a block's
weights and blended parameters stay in the first-level cache): the log-validities, their
exponentials, the blend of every parameter and the total weight, then the recursion. No
Python runs between blocks. The kernel releases the GIL: :func:`afrid.simulate.simulate` runs
the two paths of a long record on two threads.

The exponential is written out (:func:`_exp_block`) because numpy's and LLVM's ``exp`` of
float64 are scalar calls on CPUs without AVX-512: 9 exponentials a sample took 60 of the
140 ms of the air path on 10^6 samples (measured on this project's 2-core AVX2 machine);
the polynomial below vectorises and is within 2 ulp of ``numpy.exp`` on [-700, 0].
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["path_recursion", "exp_nonpositive", "BLOCK"]

BLOCK = 256

# exp(x) = 2**k * exp(r), k = round(x / ln 2), |r| <= ln(2) / 2; exp(r) by its Taylor series
# to r**13 / 13! (truncation below 2e-17 relative). k is rounded by adding 1.5 * 2**52, which
# leaves it in the low bits of the sum; that needs IEEE rounding at every step, so the flags
# below allow contraction into FMA but no reassociation (fastmath=True would fold the shift).
_LOG2E = 1.4426950408889634
_LN2_HI = 6.93147180369123816490e-01
_LN2_LO = 1.90821492927058770002e-10
_SHIFT = 6755399441055744.0
_SHIFT_BITS = int(np.array(_SHIFT).view(np.int64))
_FLOOR = -700.0  # exp(-700) ~ 1e-304: weights below it are zero to any double sum
_FLAGS = {"contract", "nnan", "ninf", "nsz", "arcp"}


@njit(cache=True, nogil=True, fastmath=_FLAGS)
def _exp_block(x, out, scale, m):  # pragma: no cover - compiled
    """``out[:m] = exp(x[:m])`` for ``x <= 0``; ``scale`` is float64 scratch (length >= m).

    Three loops that each vectorise: the polynomial and the shifted sum, the exponent bits
    ``2**k`` built in place (an int64 view of the sums), the product.
    """
    for i in range(m):
        v = max(x[i], _FLOOR)
        t = v * _LOG2E + _SHIFT
        k = t - _SHIFT
        r = (v - k * _LN2_HI) - k * _LN2_LO
        # Estrin's scheme: a dependency chain of 4 multiply-adds instead of Horner's 13
        r2 = r * r
        r4 = r2 * r2
        s0 = (1.0 + r) + (0.5 + r * (1.0 / 6.0)) * r2
        s1 = (1.0 / 24.0 + r * (1.0 / 120.0)) + (1.0 / 720.0 + r * (1.0 / 5040.0)) * r2
        s2 = ((1.0 / 40320.0 + r * (1.0 / 362880.0))
              + (1.0 / 3628800.0 + r * (1.0 / 39916800.0)) * r2)
        s3 = 1.0 / 479001600.0 + r * (1.0 / 6227020800.0)
        p = (s0 + s1 * r4) + (s2 + s3 * r4) * (r4 * r4)
        out[i] = p
        scale[i] = t
    bits = scale.view(np.int64)
    for i in range(m):
        bits[i] = (bits[i] - _SHIFT_BITS + 1023) << 52
    for i in range(m):
        out[i] *= scale[i]


@njit(cache=True, nogil=True, fastmath=_FLAGS)
def _blend(theta, w, P, m):  # pragma: no cover - compiled
    """``P[j, :m] = sum_h theta[h, j] w[h, :m]``, three models a pass (a third of the loads and
    stores of ``P`` that one model a pass costs)."""
    nm, npar = theta.shape
    for j in range(npar):
        for r in range(m):
            P[j, r] = 0.0
        h = 0
        while h + 3 <= nm:
            t0 = theta[h, j]
            t1 = theta[h + 1, j]
            t2 = theta[h + 2, j]
            for r in range(m):
                P[j, r] += t0 * w[h, r] + t1 * w[h + 1, r] + t2 * w[h + 2, r]
            h += 3
        while h < nm:
            t0 = theta[h, j]
            for r in range(m):
                P[j, r] += t0 * w[h, r]
            h += 1


@njit(cache=True, nogil=True)
def exp_nonpositive(x):  # pragma: no cover - compiled
    """The kernel's exponential on an array of values ``<= 0`` (for tests)."""
    out = np.empty(x.size)
    _exp_block(x, out, np.empty(x.size), x.size)
    return out


@njit(cache=True, nogil=True, fastmath=_FLAGS)
def path_recursion(ne, trd, u, cn, isn, ct, isa, isb, theta, ny, y):  # pragma: no cover
    """Simulate one path: ``y[k]`` for every sample of ``u`` (Eq. 5-9).

    ``theta[h] = [c, a_1..a_ny, b_1..b_nb, 1]`` holds each local model's parameters and a 1
    (the blend of that column is the total weight); ``cn, isn, ct, isa, isb`` are the
    validities' centres and inverse widths. Log-validities are shifted per sample so the
    largest is 0 (no underflow to all zeros far outside the grid). Outputs before ``k = 0``
    are the steady state of the model blended at the first sample, inputs before it ``u[0]``.
    In the recursion everything that does not depend on ``y(k - 1)`` is summed first, so one
    multiply-add and one multiplication by ``1 / total weight`` stand between two outputs.
    """
    n = u.size
    nm, npar = theta.shape
    nb = npar - 2 - ny
    lw = np.empty((nm, BLOCK))
    w = np.empty((nm, BLOCK))
    P = np.empty((npar, BLOCK))
    top = np.empty(BLOCK)
    scale = np.empty(BLOCK)
    u0 = u[0]
    y0 = 0.0
    for k0 in range(0, n, BLOCK):
        m = min(BLOCK, n - k0)
        for h in range(nm):
            c_ne = cn[h]
            s_ne = isn[h]
            c_tr = ct[h]
            s_up = isa[h]
            s_dn = isb[h]
            for r in range(m):
                dt = trd[k0 + r] - c_tr
                x = (ne[k0 + r] - c_ne) * s_ne
                up = max(dt, 0.0) * s_up
                dn = min(dt, 0.0) * s_dn
                lw[h, r] = -(x * x + up * up + dn * dn)
        for r in range(m):
            top[r] = lw[0, r]
        for h in range(1, nm):
            for r in range(m):
                top[r] = max(top[r], lw[h, r])
        for h in range(nm):
            for r in range(m):
                lw[h, r] -= top[r]
            _exp_block(lw[h], w[h], scale, m)
        _blend(theta, w, P, m)
        if k0 == 0:
            total = P[npar - 1, 0]
            sa = 0.0
            for i in range(ny):
                sa += P[1 + i, 0] / total
            sb = 0.0
            for i in range(nb):
                sb += P[1 + ny + i, 0] / total
            y0 = (sb * u0 + P[0, 0] / total) / (1.0 + sa)
        for r in range(m):
            k = k0 + r
            inv = 1.0 / P[npar - 1, r]
            acc = P[0, r]
            for i in range(nb):
                j = k - 1 - i
                acc += P[1 + ny + i, r] * (u[j] if j >= 0 else u0)
            for i in range(ny - 1, 0, -1):
                j = k - 1 - i
                acc -= P[1 + i, r] * (y[j] if j >= 0 else y0)
            j = k - 1
            y[k] = (acc - P[1, r] * (y[j] if j >= 0 else y0)) * inv
