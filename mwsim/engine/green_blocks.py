r"""Per-bubble Green's-function blocks of the inner solve, packed, and their layout.

Bubble b with k_b entries (its contacts, in the CSR order of ``offsets``) has the
symmetric k_b × k_b matrix G_ij = G(θ_ij) of eq. green between the entries' directions
(dimensionless), with a zero diagonal: only G_ij, i < j, is stored, row by row, k_b
(k_b − 1)/2 values from G[gofs[b]] (:func:`_pk`). It is the largest array of the inner
solve (:mod:`mwsim.engine.inner`).

Every per-bubble loop runs in parallel over bubbles (numba prange, in fixed chunks) and
writes only its own bubble's values, so the results do not depend on the number of
threads, bit for bit.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from mwsim.engine.vector_log import GREEN_BLOCK, _log_of_split, _split_exponent
from mwsim.models.morse_witten import PI

#: cos of the smallest angle used inside G: directions closer than this are clamped in
#: the iteration (G stays finite, no inf·0 = NaN) and reported if both are loaded.
_COS_CLAMP = math.cos(math.radians(1e-3))
#: numba fastmath flags of the inner solve's reductions (no ``nnan``/``ninf``: the solve
#: relies on −1e300 sentinels and NaN tests)
FAST = {'reassoc', 'contract', 'nsz', 'arcp'}


@njit(cache=True)
def _block_offsets(offsets, packed):
    """Start of each bubble's block: packed Green values, k_b (k_b − 1)/2 (i < j), or a full
    k_b × k_b block (the Newton Jacobian's ∇²Φ_b)."""
    nb = offsets.shape[0] - 1
    bofs = np.zeros(nb + 1, dtype=np.int64)
    for b in range(nb):
        k = offsets[b + 1] - offsets[b]
        bofs[b + 1] = bofs[b] + (k * (k - 1) // 2 if packed else k * k)
    return bofs


@njit(cache=True)
def _pk(i, j, k):
    """Index of G_ij (i ≠ j) in a bubble's packed block (upper triangle, row by row)."""
    if i > j:
        i, j = j, i
    return i * k - (i * (i + 1)) // 2 + j - i - 1


@njit(cache=True, inline="always")
def _direction(rows, index, sign, e):
    """Unit direction of entry e from its bubble's centre toward the contact:
    sign[e] · rows[index[e]] (the contact's normal, −1 on its b side; or a row per entry)."""
    r = index[e]
    s = float(sign[e])
    return s * rows[r, 0], s * rows[r, 1], s * rows[r, 2]


@njit(cache=True)
def _max_block(offsets):
    """Largest number of entries of one bubble (≥ 1)."""
    kmax = 1
    for b in range(offsets.shape[0] - 1):
        kmax = max(kmax, offsets[b + 1] - offsets[b])
    return kmax


@njit(parallel=True, fastmath=FAST)  # not cached (docs/numba-cache.md)
def _packed_cosines(offsets, rows, index, sign):
    """(gofs, C, cmax): per bubble the packed cos θ_ij, i < j, clamped at _COS_CLAMP, in
    the layout of :func:`green_blocks`, and the largest cos θ of each bubble. Each
    bubble's directions are gathered once into a local buffer (fixed chunks of bubbles,
    one buffer each), not once per pair."""
    nb = offsets.shape[0] - 1
    gofs = _block_offsets(offsets, True)
    C = np.empty(gofs[nb])
    cmax = np.full(nb, -1.0)
    kmax = _max_block(offsets)
    nchunk = min(nb, 16)
    for t in prange(nchunk):
        u = np.empty((3, kmax))
        for b in range(t * nb // nchunk, (t + 1) * nb // nchunk):
            lo = offsets[b]
            k = offsets[b + 1] - lo
            for i in range(k):
                u[0, i], u[1, i], u[2, i] = _direction(rows, index, sign, lo + i)
            pos = gofs[b]
            cm = -1.0
            for i in range(k):
                u0, u1, u2 = u[0, i], u[1, i], u[2, i]
                for j in range(i + 1, k):
                    c = u0 * u[0, j] + u1 * u[1, j] + u2 * u[2, j]
                    cm = max(cm, c)
                    C[pos + j - i - 1] = min(c, _COS_CLAMP)
                pos += k - i - 1
            cmax[b] = cm
    return gofs, C, cmax


@njit(cache=True)
def _split_half_gap(C, lo, n, xf, xi, kf):
    """:func:`mwsim.engine.vector_log._split_exponent` of x = (1 − c_j)/2,
    c_j = max(C[lo + j], −1). x is normal for c ≤ _COS_CLAMP (x ≥ 7.6e-11)."""
    for j in range(n):
        xf[j] = 0.5 * (1.0 - max(C[lo + j], -1.0))
    _split_exponent(xf, xi, kf, n)


@njit(cache=True, error_model="numpy")
def _green_of_log(C, lo, n, lg):
    """C[lo + j] ← G of eq. green from c = max(C[lo + j], −1) and lg[j] = ln((1 − c)/2),
    the expression of green_cos."""
    Cv = C[lo:lo + n]
    for j in range(n):
        c = max(Cv[j], -1.0)
        Cv[j] = -(0.5 + 4.0 * c / 3.0 + c * lg[j]) / (4.0 * PI)


@njit(parallel=True)  # not cached (docs/numba-cache.md)
def _green_in_place(C):
    """C ← G(C) (eq. green) elementwise for cosines −1 ≤ c ≤ _COS_CLAMP (a cosine below −1
    by rounding counts as −1, as in green_cos), in fixed chunks over the flat array, each
    in vectorised passes over blocks of GREEN_BLOCK values (:mod:`mwsim.engine.vector_log`)."""
    n = C.shape[0]
    nchunk = 16
    for t in prange(nchunk):
        xf = np.empty(GREEN_BLOCK)
        xi = xf.view(np.int64)
        kf = np.empty(GREEN_BLOCK)
        lg = np.empty(GREEN_BLOCK)
        hi = (t + 1) * n // nchunk
        for lo in range(t * n // nchunk, hi, GREEN_BLOCK):
            m = min(GREEN_BLOCK, hi - lo)
            _split_half_gap(C, lo, m, xf, xi, kf)
            _log_of_split(xf, kf, lg, m)
            _green_of_log(C, lo, m, lg)


@njit(cache=True)
def green_blocks(offsets, rows, index, sign):
    """Per-bubble Green matrices G(cos θ_ee') (eq. green, dimensionless), packed: G is
    symmetric with a zero diagonal, so block b holds its k_b (k_b − 1)/2 values G_ij,
    i < j, row by row from G[gofs[b]] (:func:`_pk`; half the memory and half the reads of
    full blocks, the largest array of the inner solve). Entry directions from (rows,
    index, sign), see :func:`_direction`. Returns (gofs, G, cmax), cmax (N,) the largest
    cos θ between two entries of each bubble (−1 with fewer than two), which lets the
    contact geometry check skip every bubble whose directions are all far apart.

    Two passes: the cosines per bubble, then G of all of them in one flat loop over the
    whole array (the logarithm dominates, and the flat loop keeps its vectorised passes
    full; the values are the same bit for bit)."""
    gofs, G, cmax = _packed_cosines(offsets, rows, index, sign)
    _green_in_place(G)
    return gofs, G, cmax


@njit(cache=True, fastmath=FAST)
def _packed_symv(G, base, k, v, vlo, acc):
    """acc[i] += Σ_j G_ij v[vlo + j] for one bubble's packed block (zero diagonal)."""
    pos = base
    for i in range(k):
        vi = v[vlo + i]
        ai = 0.0
        for j in range(i + 1, k):
            g = G[pos]
            ai += g * v[vlo + j]
            acc[j] += g * vi
            pos += 1
        acc[i] += ai

