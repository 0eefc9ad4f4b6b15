r"""The natural logarithm over flat arrays, in SIMD passes (fdlibm's algorithm).

numba calls libm's scalar ``log`` once per element, and a division under numba's default
error model carries a zero check that keeps a loop from vectorising. The inner solve takes
one logarithm per pair of entries of a bubble (the Green's function, eq. green) and one per
entry of every evaluation (s, s' and φ of eq. interactionlaw share ln(f/Λ)), the
preconditioner one per entry: here they are taken in blocks of GREEN_BLOCK values, in
three passes whose loops have no branch and no checked division (``error_model="numpy"``):
the exponent and mantissa split on the integer bits, the polynomial, the combination.

The logarithm is fdlibm's (e_log.c, Sun Microsystems): x = 2^k m, √2/2 ≤ m < √2,
f = m − 1, s = f/(2 + f), ln m = f − s(f − R(s²)) with a degree-14 minimax polynomial R,
error < 1 ulp over every normal float64 (tests/test_engine_inner.py). Arguments are
dimensionless. docs/engine.md, "The inner problem", gives the reasons.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from mwsim.models.morse_witten import LAMBDA

#: values per pass of the vectorised logarithm: callers keep a few scratch rows of this
#: length per chunk of bubbles, small enough to stay in L1
GREEN_BLOCK = 512
_LN2_HI = 6.93147180369123816490e-01
_LN2_LO = 1.90821492927058770002e-10
_LG1 = 6.666666666666735130e-01
_LG2 = 3.999999999940941908e-01
_LG3 = 2.857142874366239149e-01
_LG4 = 2.222219843214978396e-01
_LG5 = 1.818357216161805012e-01
_LG6 = 1.531383769920937332e-01
_LG7 = 1.479819860511658591e-01
_MANTISSA_BITS = (1 << 52) - 1
_EXPONENT_ONE = 1023 << 52
_SQRT2 = math.sqrt(2.0)


#: smallest normal float64: the exponent split needs a normal x
_TINY = 2.2250738585072014e-308


@njit(cache=True, inline="always")
def log_input(x):
    """x as an input of the vectorised logarithm: x where it is a normal number (the
    pass's domain), 1 elsewhere (ln 1 = 0, a value its callers do not use)."""
    return x if x >= _TINY else 1.0


@njit(cache=True, inline="always")
def log_over_lambda(f, L_block):
    """ln(f/Λ): the vectorised pass's value ``L_block`` where f/Λ is a normal number,
    libm's log below (a loaded contact of a subnormal ratio, which :func:`log_input`
    left out of the pass)."""
    x = f / LAMBDA
    return L_block if x >= _TINY else math.log(x)


@njit(cache=True)
def _split_exponent(xf, xi, kf, n):
    """xf[j] = 2^k m (a normal number) → xf[j] ← m ∈ [1, 2), kf[j] ← k, on the integer bits
    (``xi`` is ``xf`` viewed as int64)."""
    for j in range(n):
        bits = xi[j]
        kf[j] = float((bits >> 52) - 1023)
        xi[j] = (bits & _MANTISSA_BITS) | _EXPONENT_ONE


@njit(cache=True)
def block_log(xf, kf, out, n):
    """out[j] ← ln xf[j], j < n, for normal positive xf, in the vectorised passes of this
    module (any n; the engine's callers pass blocks of GREEN_BLOCK values, whose scratch
    stays in L1); xf is overwritten by its mantissas, kf (≥ n) is scratch. ``out`` must not be
    ``xf``."""
    _split_exponent(xf, xf.view(np.int64), kf, n)
    _log_of_split(xf, kf, out, n)


@njit(cache=True, error_model="numpy")
def _log_of_split(xf, kf, out, n):
    """out[j] = ln(2^kf[j] xf[j]) for mantissas xf ∈ [1, 2) (fdlibm's __ieee754_log, its
    argument reduced to √2/2 ≤ m < √2)."""
    for j in range(n):
        m = xf[j]
        big = m > _SQRT2
        m = 0.5 * m if big else m
        k = kf[j] + (1.0 if big else 0.0)
        f = m - 1.0
        s_ = f / (2.0 + f)
        z = s_ * s_
        w = z * z
        t1 = w * (_LG2 + w * (_LG4 + w * _LG6))
        t2 = z * (_LG1 + w * (_LG3 + w * (_LG5 + w * _LG7)))
        hfsq = 0.5 * f * f
        out[j] = k * _LN2_HI - ((hfsq - (s_ * (hfsq + (t2 + t1)) + k * _LN2_LO)) - f)

