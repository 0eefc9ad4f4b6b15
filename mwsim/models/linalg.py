r"""Dense linear algebra for the small per-bubble blocks of the Morse-Witten law.

One bubble's Hessian ∇²Φ = diag(s'(f_i)) − G (eq. green, eq. interactionlaw) has one row
per contact of that bubble, a dozen or so: factorisations are written out here as numba
kernels rather than called from LAPACK, so that they run inside other kernels (per
bubble, in parallel over bubbles) without allocating. They are dimensionless: the caller
fills the matrix in whatever units its problem has.

One Cholesky serves both the one-bubble solve (:mod:`mwsim.models.morse_witten`: the
Newton direction and the definiteness test at its solution) and the engine's inner
solve (:mod:`mwsim.engine.inner_hessian`: the per-bubble definiteness test and diagonal
shifts). The callers gather the block they need (−∇²Φ on the loaded or free contacts, with
a shift) into the lower triangle of ``L`` and factor it in place.
"""

from __future__ import annotations

import math

from numba import njit

#: first diagonal shift τ of a modified Newton step (:func:`next_shift`), in the units of
#: the shifted matrix's diagonal (s' is dimensionless)
SHIFT_START = 1e-3
#: factor by which a diagonal shift grows while the shifted block is still not definite
SHIFT_GROWTH = 10.0


@njit(cache=True)
def cholesky_in_place(L, n):
    """Cholesky factor of a symmetric n × n matrix A, in place: on entry the lower triangle
    of L[:n, :n] (a ≥ b) holds A, on return the factor L with L Lᵀ = A (row by row, L[a, b]
    = (A[a, b] − Σ_{c<b} L[a, c] L[b, c]) / L[b, b]). Returns False, leaving L partly
    overwritten, as soon as a pivot is not positive: A is not positive definite. The
    upper triangle is neither read nor written."""
    for a in range(n):
        for b in range(a + 1):
            acc = L[a, b]
            for c in range(b):
                acc -= L[a, c] * L[b, c]
            if a == b:
                if not (acc > 0.0):
                    return False
                L[a, a] = math.sqrt(acc)
            else:
                L[a, b] = acc / L[b, b]
    return True


@njit(cache=True)
def cholesky_solve(L, n, rhs, out):
    """Solve (L Lᵀ) out = rhs for the leading n × n factor L of :func:`cholesky_in_place`
    (forward then back substitution; ``out`` and ``rhs`` of length ≥ n, in the units of
    rhs divided by those of A)."""
    for a in range(n):
        acc = rhs[a]
        for c in range(a):
            acc -= L[a, c] * out[c]
        out[a] = acc / L[a, a]
    for a in range(n - 1, -1, -1):
        acc = out[a]
        for c in range(a + 1, n):
            acc -= L[c, a] * out[c]
        out[a] = acc / L[a, a]


@njit(cache=True)
def next_shift(tau):
    """The diagonal shift to try after τ failed to make a block definite: SHIFT_START
    after none (τ = 0), else SHIFT_GROWTH · τ (modified Newton: the shift grows
    geometrically until the Cholesky of the shifted block succeeds)."""
    return SHIFT_START if tau == 0.0 else SHIFT_GROWTH * tau
