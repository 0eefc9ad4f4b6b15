r"""The inner problem's Hessian: per-bubble blocks, definiteness, shifts, and the CG solve.

H = ∇²Π* is a sum of per-bubble blocks ∇²Φ_b = diag(s'(f_e)) − G (eq. interactionlaw,
eq. green; the R_b factors cancel: units R0/(γR0) = 1/γ). It is never
stored: products with −H are formed matrix-free from the packed G
(:mod:`mwsim.engine.green_blocks`) and the per-entry diagonal hd_e = s'(f_e). Each block
is tested for negative definiteness on its free contacts by Gershgorin (plain or
diagonally scaled) and, where that is not conclusive, a Cholesky
(:func:`mwsim.models.linalg.cholesky_in_place`); a block that is not definite gets a
diagonal shift τ_b (modified Newton). The Newton direction solves −(H + shifts)_FF d = g_F
by Jacobi-preconditioned conjugate gradients (:func:`pcg`). docs/engine.md, "The inner
problem", gives the reasons.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from mwsim.engine.green_blocks import FAST, _block_offsets, _max_block, _packed_symv, _pk
from mwsim.models.linalg import cholesky_in_place, next_shift
from mwsim.models.morse_witten import s_prime


@njit(cache=True)
def _hessian_blocks(offsets, entry_contact, G, gofs, radii, F):
    """(hofs, Hb): per-bubble ∇²Φ_b = diag(s'(f_e)) − G as full row-major k_b × k_b blocks
    from Hb[hofs[b]]; for the Newton Jacobian. The inner solve itself keeps only the
    diagonal and the packed G."""
    nb = offsets.shape[0] - 1
    hofs = _block_offsets(offsets, False)
    Hb = np.empty(hofs[nb])
    for b in range(nb):
        lo = offsets[b]
        k = offsets[b + 1] - lo
        base = gofs[b]
        hb = hofs[b]
        R = radii[b]
        for i in range(k):
            for j in range(k):
                if j != i:
                    Hb[hb + i * k + j] = -G[base + _pk(i, j, k)]
            fi = F[entry_contact[lo + i]] / R
            Hb[hb + i * k + i] = s_prime(fi) if fi > 0.0 else -1e300
    return hofs, Hb


@njit(cache=True, parallel=True)
def _hessian_diagonal(offsets, entry_contact, radii, F, hd):
    """hd_e = s'(f_e), the diagonal of ∇²Φ_b (its off-diagonal is −G); −1e300 at f = 0."""
    nb = offsets.shape[0] - 1
    for b in prange(nb):
        R = radii[b]
        for e in range(offsets[b], offsets[b + 1]):
            fi = F[entry_contact[e]] / R
            hd[e] = s_prime(fi) if fi > 0.0 else -1e300


@njit(cache=True)
def _block_cholesky_ok(G, hd, base, k, lo, entry_contact, free, shift, L, idx):
    """Whether −(∇²Φ_b − shift·I) = G − diag(hd) + shift·I is positive definite on bubble
    b's free entries: that block gathered into the lower triangle of ``L`` (k_b × k_b at
    least; ``idx``: work buffer of length ≥ k_b) and factored in place by
    :func:`mwsim.models.linalg.cholesky_in_place`."""
    n = 0
    for i in range(k):
        if free[entry_contact[lo + i]]:
            idx[n] = i
            n += 1
    for a in range(n):
        ia = idx[a]
        L[a, a] = shift - hd[lo + ia]
        for bb in range(a):
            L[a, bb] = G[base + _pk(idx[bb], ia, k)]
    return cholesky_in_place(L, n)


@njit(cache=True, fastmath=FAST)
def _diagonally_dominant(G, hd, base, k, lo, entry_contact, free, w, rsum):
    """−∇²Φ_b = G − diag(hd) on the free entries is SPD by a Gershgorin test, plain or
    after the symmetric scaling W (·) W, W = diag(w), w = (−hd)^(−1/2) (a congruence: same
    definiteness, for any positive w, so the rounding of w cannot void it): positive
    diagonal and, for every free i, −hd_i > Σ_j |G_ij| or w_i (−hd_i) > Σ_j |G_ij| w_j.
    One pass over the packed pairs for both sums (``w``, ``rsum``: work buffers of
    length ≥ 2k)."""
    for i in range(k):
        if free[entry_contact[lo + i]]:
            if not (hd[lo + i] < 0.0):
                return False
            w[i] = 1.0 / math.sqrt(-hd[lo + i])
        else:
            w[i] = 0.0                  # a fixed entry takes no part in either sum
        rsum[i] = 0.0
        rsum[k + i] = 0.0
    pos = base
    for i in range(k):
        wi = w[i]
        if wi == 0.0:
            pos += k - 1 - i
            continue
        ai = 0.0                        # row i's sums in registers, the columns' in memory
        bi = 0.0
        for j in range(i + 1, k):
            a = abs(G[pos])
            pos += 1
            wj = w[j]
            if wj > 0.0:
                ai += a
                bi += a * wj
                rsum[j] += a
                rsum[k + j] += a * wi
        rsum[i] += ai
        rsum[k + i] += bi
    plain = True
    scaled = True
    for i in range(k):
        if w[i] > 0.0:
            if not (-hd[lo + i] > rsum[i]):
                plain = False
            if not (rsum[k + i] < w[i] * -hd[lo + i]):
                scaled = False          # Gershgorin on W M W: w_i d_i > Σ_j |G_ij| w_j
    return plain or scaled


@njit(parallel=True)  # not cached (docs/numba-cache.md)
def _definite_shifts(offsets, entry_contact, G, hd, gofs, free, shifts, kmax):
    """Per-bubble diagonal shift τ_b ≥ 0 making −(∇²Φ_b − τ_b I) SPD on free entries.

    Returns the first bubble needing a shift (−1 if none).
    """
    nb = offsets.shape[0] - 1
    nchunk = min(nb, 16)
    for t in prange(nchunk):
        L = np.zeros((kmax, kmax))
        idx = np.empty(kmax, dtype=np.int64)
        w = np.empty(kmax)
        rsum = np.empty(2 * kmax)
        for b in range(t * nb // nchunk, (t + 1) * nb // nchunk):
            lo = offsets[b]
            k = offsets[b + 1] - lo
            shifts[b] = 0.0
            if k == 0:
                continue
            base = gofs[b]
            tau = 0.0
            if _diagonally_dominant(G, hd, base, k, lo, entry_contact, free, w, rsum):
                continue                # SPD by Gershgorin: no factorisation needed
            while not _block_cholesky_ok(G, hd, base, k, lo, entry_contact, free, tau, L,
                                         idx):
                tau = next_shift(tau)
                if tau > 1e14:
                    break
            shifts[b] = tau
    for b in range(nb):
        if shifts[b] > 0.0:
            return b
    return -1



@njit(cache=True)
def definite_shifts(offsets, entry_contact, G, hd, gofs, free, shifts, kmax):
    """:func:`_definite_shifts` for calls from Python: a cached kernel around the uncached
    parallel one, which is compiled into it (docs/numba-cache.md)."""
    return _definite_shifts(offsets, entry_contact, G, hd, gofs, free, shifts, kmax)


@njit(parallel=True, fastmath=FAST)  # not cached (docs/numba-cache.md)
def _neg_hess_entries(offsets, entry_contact, G, gofs, hd, shifts, free, v, ye):
    """Per entry e of a free contact: ye_e = (τ_b − s'(f_e)) v_e + Σ_e' G_ee' v_e' (free e').

    Over the packed pairs i < j (each G_ij read once, for both rows), the bubble's v
    gathered into a local buffer; the bubbles are split into fixed chunks, one pair of
    buffers each."""
    nb = offsets.shape[0] - 1
    kmax = _max_block(offsets)
    nchunk = min(nb, 16)
    for t in prange(nchunk):
        acc = np.empty(kmax)
        vl = np.empty(kmax)
        for b in range(t * nb // nchunk, (t + 1) * nb // nchunk):
            lo = offsets[b]
            k = offsets[b + 1] - lo
            base = gofs[b]
            sb = shifts[b]
            for i in range(k):
                c = entry_contact[lo + i]
                vi = v[c] if free[c] else 0.0
                vl[i] = vi
                acc[i] = (sb - hd[lo + i]) * vi
            _packed_symv(G, base, k, vl, 0, acc)
            for i in range(k):
                ye[lo + i] = acc[i] if free[entry_contact[lo + i]] else 0.0


@njit(parallel=True)  # not cached (docs/numba-cache.md)
def _neg_hess_matvec(offsets, entry_contact, c_ent, G, gofs, hd, shifts, free, v, ye, y):
    """y = −(H + shifts) v on the free contacts (matrix-free over bubble blocks)."""
    _neg_hess_entries(offsets, entry_contact, G, gofs, hd, shifts, free, v, ye)
    for c in prange(y.shape[0]):
        if free[c]:
            acc = ye[c_ent[c, 0]]
            e1 = c_ent[c, 1]
            if e1 >= 0:
                acc += ye[e1]
            y[c] = acc
        else:
            y[c] = 0.0


@njit(cache=True)
def _neg_hess_diagonal(offsets, c_ent, entry_bubble, G, gofs, hd, shifts, diag):
    """Diagonal of −(H + shifts): Σ over the contact's entries (and, for a self-image
    contact, the G coupling between its two entries)."""
    for c in range(diag.shape[0]):
        e0 = c_ent[c, 0]
        b0 = entry_bubble[e0]
        acc = shifts[b0] - hd[e0]
        e1 = c_ent[c, 1]
        if e1 >= 0:
            b1 = entry_bubble[e1]
            acc += shifts[b1] - hd[e1]
            if b1 == b0:
                lo = offsets[b0]
                k = offsets[b0 + 1] - lo
                acc += 2.0 * G[gofs[b0] + _pk(e0 - lo, e1 - lo, k)]
        diag[c] = acc


@njit(cache=True)
def pcg(offsets, entry_contact, c_ent, entry_bubble, G, gofs, hd, shifts, free, rhs, out,
        rtol, maxiter):
    """Solve −(H + shifts)_FF out = rhs_F by Jacobi-preconditioned CG (``rhs`` is read on
    the free contacts only; ``out`` is 0 elsewhere): the Newton direction in γR0 for a
    gradient rhs = g in R0. Stops at a largest residual ≤ ``rtol`` × the largest |rhs_F|
    or after ``maxiter`` iterations. Returns iterations, or
    −1 − (iterations done) when it meets a non-positive diagonal or curvature p·q ≤ 0
    (``out`` then holds the last iterate). The preconditioned residual z = r/diag is
    formed on the fly, not stored."""
    m = rhs.shape[0]
    ne = entry_contact.shape[0]
    diag = np.empty(m)
    _neg_hess_diagonal(offsets, c_ent, entry_bubble, G, gofs, hd, shifts, diag)
    ye = np.empty(ne)
    r = np.zeros(m)
    p = np.zeros(m)
    q = np.zeros(m)
    bnorm = 0.0
    for c in range(m):
        out[c] = 0.0
        if free[c]:
            r[c] = rhs[c]
            bnorm = max(bnorm, abs(rhs[c]))
    if bnorm == 0.0:
        return 0
    rz = 0.0
    for c in range(m):
        if free[c]:
            if not (diag[c] > 0.0):
                return -1               # −H_FF not positive definite (its diagonal is not)
            p[c] = r[c] / diag[c]
            rz += r[c] * p[c]
    for it in range(maxiter):
        _neg_hess_matvec(offsets, entry_contact, c_ent, G, gofs, hd, shifts, free, p, ye, q)
        pq = 0.0
        for c in range(m):
            pq += p[c] * q[c]
        if not (pq > 0.0):
            return -1 - it
        alpha = rz / pq
        rmax = 0.0
        for c in range(m):
            out[c] += alpha * p[c]
            r[c] -= alpha * q[c]
            if abs(r[c]) > rmax:
                rmax = abs(r[c])
        if rmax <= rtol * bnorm:
            return it + 1
        rz_new = 0.0
        for c in range(m):
            if free[c]:
                rz_new += r[c] * r[c] / diag[c]
        beta = rz_new / rz
        rz = rz_new
        for c in range(m):
            if free[c]:
                p[c] = r[c] / diag[c] + beta * p[c]
    return maxiter

