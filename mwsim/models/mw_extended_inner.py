r"""The inner problem of a packing under the extended Morse-Witten law: its kernels and driver.

All contact forces of a packing at fixed centroids maximise the concave complementary energy

    Π*(F) = Σ_b R_b² Φ_b(F/R_b) − Σ_c F_c δ_c,      F_c ≥ 0      (units γR0²),

Φ_b the extended potential of bubble b (:mod:`mwsim.models.mw_extended`). Its gradient is
g_c = Σ_{entries e of c} R_b x_e − δ_c (a length, R0) and its Hessian H = Σ_b ∇²Φ_b a sum
of per-bubble blocks (1/γ; docs/energy.md). :func:`solve_kernel` maximises it by the
projected Newton method of the engine's Morse-Witten inner solve (docs/engine.md, "The inner
problem"), every step in compiled code:

1. contacts at F = 0 that ask for load (g_c > 0) restart at 1/(restarts of the busier
   bubble) times their exact 1-D maximiser (:func:`_coordinate_max`): by concavity of each
   Φ_b, Π* increases without a line search;
2. the ε-active set (Bertsekas) moves unloading contacts with 0 < F_c ≤ ε, g_c < 0 to 0;
3. the Newton direction solves −H_FF d = g_F by Jacobi-preconditioned conjugate
   gradients over every bubble's block restricted to its free entries (compacted and
   packed, never assembled), to the relative residual of :func:`cg_forcing`. While CG
   meets only positive curvature its iterate is an ascent direction; where it does not,
   each block that is not negative definite is shifted on its diagonal (modified Newton:
   Gershgorin, else a Cholesky per bubble) and CG runs again on −(H − diag τ)_FF;
4. an Armijo arc search on Π* along P(F + t d); near the maximum, where Π* changes below
   its own round-off, a full step that halves the projected gradient is accepted;
5. converged when the projected gradient is below ``tol``.

Unlike Morse-Witten, whose off-diagonal −G is fixed by the directions, the extended blocks
depend on the forces (−G_ij − 2 D_ij (f_i + f_j)); they are kept packed (the upper triangle
with the diagonal, row by row per bubble from ``hoff[b]``) and refreshed with every
evaluation. Everything runs in one thread, so results do not depend on the thread count.

Layout: per-bubble CSR lists (``offsets``, ``entry_contact``, ``entry_bubble``; ``dirs``
(E, 3) the unit direction of each entry from its bubble's centre), ``c_ent`` (m, 2) the
entries of each contact (−1: one entry). Forces in γR0, f = F/R_b; radii and gaps in R0.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from mwsim.models.linalg import cholesky_in_place, next_shift
from mwsim.engine.coordinate_ascent import _counts_above, _violation
from mwsim.engine.green_blocks import _COS_CLAMP, FAST, _max_block, _pk
from mwsim.engine.inner_evaluate import _energy_sum, _log_forces
from mwsim.engine.vector_log import GREEN_BLOCK, block_log, log_over_lambda
from mwsim.models.morse_witten import F_RUNAWAY, PI, projected_gradient_norm
from mwsim.models.mw_extended import packed_terms, self_terms

#: largest relative CG residual of one inexact Newton step (:func:`cg_forcing`)
ETA_MAX = 1e-2
#: the CG residual a Newton step aims at, as a fraction of the inner tolerance
ETA_TOL = 0.1
#: the local finish (:func:`local_finish`) drives every contact to LOCAL_TARGET × tol; it
#: runs when at most LOCAL_MAX_FRACTION of the contacts is above that target after a
#: Newton step, and gives up after LOCAL_UPDATES_PER_CONTACT updates per such contact
#: (+ 1024): the values of the Morse-Witten solve (docs/engine.md, "The inner problem")
LOCAL_MAX_FRACTION = 1.0 / 16.0
LOCAL_TARGET = 0.1
LOCAL_UPDATES_PER_CONTACT = 4
#: Armijo constant of the arc search
ARMIJO = 1e-4
#: upper end of the ε-active band, relative to the largest force
EPS_ACTIVE = 1e-3

# status codes of :func:`solve_kernel`
#: converged (or stationary to round-off)
OK = 0
#: the iteration budget ran out
MAXITER = 1
#: a force ran past F_RUNAWAY R_b in a Newton step (``bad``: the contact)
RUNAWAY = 2
#: a contact's restart found no 1-D maximiser below F_RUNAWAY R_b (``bad``: the contact)
RESTART_RUNAWAY = 3
#: no ascent along the Newton direction away from the maximum
NO_ASCENT = 4


# ---------------------------------------------------------------------------
# the blocks and their layout
# ---------------------------------------------------------------------------

@njit(cache=True)
def block_offsets(offsets):
    """Start of each bubble's packed block, its k_b (k_b + 1)/2 values (the upper triangle
    with the diagonal, :func:`_row`), in the flat ∇²Φ_b array; the couplings GD of bubble b
    start at 2 hoff[b] (k_b (k_b − 1) values)."""
    nb = offsets.shape[0] - 1
    hoff = np.zeros(nb + 1, dtype=np.int64)
    for b in range(nb):
        k = offsets[b + 1] - offsets[b]
        hoff[b + 1] = hoff[b] + k * (k + 1) // 2
    return hoff


@njit(cache=True, inline="always")
def _row(s, n, a):
    """Start of row a of a packed symmetric n × n block at s (its upper triangle, row by
    row: entry (a, q), q ≥ a, at _row(s, n, a) + q − a)."""
    return s + a * n - (a * (a - 1)) // 2


@njit(cache=True)
def block_pairs(offsets, entry_contact, hoff):
    """(row, column) contact of every value of the packed blocks (upper triangle, row by
    row per bubble)."""
    nb = offsets.shape[0] - 1
    rows = np.empty(hoff[nb], dtype=np.int64)
    cols = np.empty(hoff[nb], dtype=np.int64)
    for b in range(nb):
        lo = offsets[b]
        k = offsets[b + 1] - lo
        pos = hoff[b]
        for i in range(k):
            for j in range(i, k):
                rows[pos] = entry_contact[lo + i]
                cols[pos] = entry_contact[lo + j]
                pos += 1
    return rows, cols


@njit(cache=True)
def _couplings_of(GD, where, xf, kf, lg, n):
    """GD[where[q]] holds a clamped cos θ (q < n; xf[q] = (1 − c)/2): G and D of that pair
    in its two slots, the logarithms of xf in one vectorised pass."""
    block_log(xf, kf, lg, n)
    for q in range(n):
        w = where[q]
        c = GD[w]
        g = -(0.5 + 4.0 * c / 3.0 + c * lg[q]) / (4.0 * PI)
        GD[w] = g
        GD[w + 1] = (-2.0 * g + (1.0 + 3.0 * c) / (4.0 * PI)) / (4.0 * PI * 4.0)


@njit(cache=True)
def coupling_blocks(offsets, dirs, hoff):
    """The couplings of every bubble's pairs i < j, interleaved and packed from
    GD[2 hoff[b]] (the layout of :func:`mwsim.models.mw_extended.packed_terms`; k(k − 1)
    values): G_ij = −[1/2 + 4c/3 + c ln((1 − c)/2)]/(4π) (eq. green) and
    D_ij = [−2 G_ij + (1 + 3c)/(4π)]/(16π)
    (:func:`mwsim.models.mw_extended.disk_coupling_cos`), c = cos θ_ij clamped to
    [−1, _COS_CLAMP] (directions closer than 1e-3° give a large finite G instead of +∞, as
    in the Morse-Witten solve; two such loaded contacts are refused by the geometry
    check); the logarithms in the vectorised passes of mwsim.engine.vector_log, GREEN_BLOCK
    pairs at a time. Returns (GD, cmax), cmax the largest cos θ_ij before the clamp (−1
    without pairs): the geometry check is needed only above its limit."""
    nb = offsets.shape[0] - 1
    GD = np.empty(2 * hoff[nb])
    xf = np.empty(GREEN_BLOCK)
    kf = np.empty(GREEN_BLOCK)
    lg = np.empty(GREEN_BLOCK)
    where = np.empty(GREEN_BLOCK, dtype=np.int64)
    cmax = -1.0
    n = 0
    for b in range(nb):
        lo = offsets[b]
        k = offsets[b + 1] - lo
        out = 2 * hoff[b]
        for i in range(k):
            u0, u1, u2 = dirs[lo + i, 0], dirs[lo + i, 1], dirs[lo + i, 2]
            for j in range(i + 1, k):
                c = u0 * dirs[lo + j, 0] + u1 * dirs[lo + j, 1] + u2 * dirs[lo + j, 2]
                cmax = max(cmax, c)
                c = min(max(c, -1.0), _COS_CLAMP)
                GD[out] = c
                where[n] = out
                xf[n] = 0.5 * (1.0 - c)
                n += 1
                out += 2
                if n == GREEN_BLOCK:
                    _couplings_of(GD, where, xf, kf, lg, n)
                    n = 0
    if n > 0:
        _couplings_of(GD, where, xf, kf, lg, n)
    return GD, cmax


# ---------------------------------------------------------------------------
# evaluation: x, Φ, ∇²Φ per bubble; Π* and its gradient
# ---------------------------------------------------------------------------

@njit(cache=True)
def evaluate_blocks(offsets, entry_contact, radii, hoff, GD, F, xe, pot, Hf):
    """Every bubble's x = ∇Φ_b (into ``xe``), R_b² Φ_b (into ``pot``) and ∇²Φ_b (into
    ``Hf``) at the contact forces F (f = F/R_b), from the packed couplings GD
    (:func:`mwsim.models.mw_extended.packed_terms`), the logarithms ln(f/Λ) of all entries
    taken first in vectorised passes (mwsim.engine.inner_evaluate._log_forces: 0 where
    f/Λ is not a normal number; a loaded entry below 2.2e-308 takes libm's log here)."""
    nb = offsets.shape[0] - 1
    kmax = _max_block(offsets)
    f = np.empty(kmax)
    L = np.empty(kmax)
    lf = np.empty(entry_contact.shape[0])
    _log_forces(offsets, entry_contact, radii, F, 0, nb, lf, np.empty(GREEN_BLOCK),
                np.empty(GREEN_BLOCK))
    for b in range(nb):
        lo = offsets[b]
        k = offsets[b + 1] - lo
        if k == 0:
            pot[b] = 0.0
            continue
        R = radii[b]
        for i in range(k):
            f[i] = F[entry_contact[lo + i]] / R
            L[i] = log_over_lambda(f[i], lf[lo + i]) if f[i] > 0.0 else 0.0
        pot[b] = R * R * packed_terms(f, L, k, GD, 2 * hoff[b], xe, lo, Hf, hoff[b])


@njit(cache=True)
def gradient(entry_contact, entry_bubble, radii, xe, gaps, g):
    """g_c = Σ_{entries e of c} R_b x_e − δ_c (a length, R0)."""
    for c in range(gaps.shape[0]):
        g[c] = -gaps[c]
    for e in range(xe.shape[0]):
        g[entry_contact[e]] += radii[entry_bubble[e]] * xe[e]


@njit(cache=True)
def _evaluate(offsets, entry_contact, entry_bubble, radii, hoff, GD, F, gaps, xe, pot,
              Hf, g):
    """Π*(F), filling x, R_b² Φ_b, the blocks ∇²Φ_b and g = ∇Π* at F."""
    evaluate_blocks(offsets, entry_contact, radii, hoff, GD, F, xe, pot, Hf)
    gradient(entry_contact, entry_bubble, radii, xe, gaps, g)
    return _energy_sum(F, gaps, pot)


@njit(cache=True)
def contact_diagonal(c_ent, entry_bubble, offsets, hoff, Hf):
    """H_cc = Σ_b ∇²Φ_b[e, e'] over the entries e, e' of contact c in each bubble b (its
    one or two entries; both in one bubble for a self-image contact, with their coupling)
    (1/γ)."""
    m = c_ent.shape[0]
    diag = np.zeros(m)
    for c in range(m):
        for q in range(2):
            e = c_ent[c, q]
            if e < 0:
                continue
            b = entry_bubble[e]
            lo = offsets[b]
            k = offsets[b + 1] - lo
            diag[c] += Hf[_row(hoff[b], k, e - lo)]
        e0, e1 = c_ent[c, 0], c_ent[c, 1]
        if e1 >= 0 and entry_bubble[e0] == entry_bubble[e1]:
            b = entry_bubble[e0]
            lo = offsets[b]
            k = offsets[b + 1] - lo
            i, j = min(e0, e1) - lo, max(e0, e1) - lo
            diag[c] += 2.0 * Hf[_row(hoff[b], k, i) + j - i]
    return diag


# ---------------------------------------------------------------------------
# restarts: exact 1-D maximisation along one contact
# ---------------------------------------------------------------------------

@njit(cache=True)
def _entry_coupling(e, c, offsets, entry_contact, entry_bubble, radii, hoff, GD, F):
    """(A_e, B_e) of entry e of contact c: with f = F/R_b on the entries j of its bubble that
    are not of contact c, x_e = (s + s₂ + s₃)(t) − A_e − B_e t − (terms of c's own other
    entry) at f_e = t, A_e = Σ_j (G_ej f_j + D_ej f_j²), B_e = 2 Σ_j D_ej f_j."""
    b = entry_bubble[e]
    lo = offsets[b]
    k = offsets[b + 1] - lo
    i = e - lo
    R = radii[b]
    A = 0.0
    B = 0.0
    for j in range(k):
        cj = entry_contact[lo + j]
        if j == i or cj == c or not (F[cj] > 0.0):
            continue
        fj = F[cj] / R
        p = 2 * (hoff[b] + _pk(i, j, k))
        A += GD[p] * fj + GD[p + 1] * fj * fj
        B += 2.0 * GD[p + 1] * fj
    return A, B


@njit(cache=True)
def _coordinate_terms(c, c_ent, entry_bubble, offsets, entry_contact, radii, hoff, GD, F):
    """(two, R0, A0, B0, R1, A1, B1, g12, d12): g_c along contact c's own force t from its
    entries' couplings (:func:`_entry_coupling`; R1 = 1, A1 = B1 = 0 for a wall contact)
    and, for a self-image contact (both entries on one bubble), their own G and D
    (:func:`_gap_and_slope`)."""
    e0 = c_ent[c, 0]
    e1 = c_ent[c, 1]
    R0 = radii[entry_bubble[e0]]
    A0, B0 = _entry_coupling(e0, c, offsets, entry_contact, entry_bubble, radii, hoff, GD, F)
    R1, A1, B1 = 1.0, 0.0, 0.0
    g12, d12 = 0.0, 0.0
    two = e1 >= 0
    if two:
        b = entry_bubble[e1]
        R1 = radii[b]
        A1, B1 = _entry_coupling(e1, c, offsets, entry_contact, entry_bubble, radii, hoff, GD,
                                 F)
        if b == entry_bubble[e0]:
            first = offsets[b]
            p = 2 * (hoff[b] + _pk(e0 - first, e1 - first, offsets[b + 1] - first))
            g12, d12 = GD[p], GD[p + 1]
    return two, R0, A0, B0, R1, A1, B1, g12, d12


@njit(cache=True)
def restart(F, g, c_ent, entry_bubble, offsets, entry_contact, radii, hoff, GD, gaps,
            rmin, count, Fnew):
    """Contacts at F = 0 that ask for load (g > 0) moved to w_c times their exact 1-D
    maximisers, w_c = 1/max(n_a, n_b), n_b the number of such contacts on bubble b (by
    concavity of each Φ_b, Π* increases). Returns (started, bad): how many, and the first
    contact whose maximiser runs past F_RUNAWAY (−1: none). ``count`` (N,) and ``Fnew``
    (m,): work arrays."""
    m = F.shape[0]
    for b in range(count.shape[0]):
        count[b] = 0
    started = 0
    for c in range(m):
        if F[c] > 0.0 or not (g[c] > 0.0):
            continue
        started += 1
        b0 = entry_bubble[c_ent[c, 0]]
        count[b0] += 1
        if c_ent[c, 1] >= 0 and entry_bubble[c_ent[c, 1]] != b0:
            count[entry_bubble[c_ent[c, 1]]] += 1
    if started == 0:
        return 0, -1
    for c in range(m):
        Fnew[c] = F[c]
        if F[c] > 0.0 or not (g[c] > 0.0):
            continue
        t = _coordinate_max(c, c_ent, entry_bubble, offsets, entry_contact, radii, hoff, GD, F,
                            gaps, rmin)
        if t < 0.0:
            return started, c
        n_max = count[entry_bubble[c_ent[c, 0]]]
        if c_ent[c, 1] >= 0:
            n_max = max(n_max, count[entry_bubble[c_ent[c, 1]]])
        Fnew[c] = t / n_max
    for c in range(m):
        F[c] = Fnew[c]
    return started, -1


# ---------------------------------------------------------------------------
# definiteness and the Newton system, on the free entries of every block
# ---------------------------------------------------------------------------

@njit(cache=True)
def free_blocks(offsets, entry_contact, hoff, Hf, free, nfree, foff, fidx, A):
    """Every bubble's A_b = −∇²Φ_b restricted to its entries whose contact is ``free``,
    compacted and packed: nfree[b] = n_b such entries, their contacts at
    fidx[offsets[b] + a], a < n_b, the upper triangle of A_b from A[foff[b]] (:func:`_row`;
    ``A`` of the size of the packed ``Hf`` at least)."""
    nb = offsets.shape[0] - 1
    idx = np.empty(_max_block(offsets), dtype=np.int64)
    pos = 0
    for b in range(nb):
        lo = offsets[b]
        k = offsets[b + 1] - lo
        n = 0
        for i in range(k):
            c = entry_contact[lo + i]
            if free[c]:
                idx[n] = i
                fidx[lo + n] = c
                n += 1
        nfree[b] = n
        foff[b] = pos
        s = hoff[b]
        for a in range(n):
            ia = idx[a]
            row = _row(s, k, ia) - ia
            for q in range(a, n):
                A[pos] = -Hf[row + idx[q]]
                pos += 1
    foff[nb] = pos


@njit(cache=True)
def _gershgorin_definite(A, s, n, w, rs):
    """Whether the packed symmetric n × n block at A[s] is positive definite by
    Gershgorin, plain (A_ii > Σ_{j≠i} |A_ij| on every row) or after the congruence W A W,
    W = diag(w), w = A_ii^(−1/2) (w_i A_ii > Σ_{j≠i} |A_ij| w_j; the same definiteness for
    any positive w): sufficient, not necessary (the Cholesky decides where both fail).
    ``w`` (≥ n), ``rs`` (≥ 2n): work buffers."""
    for a in range(n):
        daa = A[_row(s, n, a)]
        if not (daa > 0.0):
            return False
        w[a] = 1.0 / math.sqrt(daa)
        rs[a] = 0.0
        rs[n + a] = 0.0
    for a in range(n):
        r = _row(s, n, a)
        for q in range(a + 1, n):
            v = abs(A[r + q - a])
            rs[a] += v
            rs[q] += v
            rs[n + a] += v * w[q]
            rs[n + q] += v * w[a]
    plain = True
    scaled = True
    for a in range(n):
        daa = A[_row(s, n, a)]
        if not (daa > rs[a]):
            plain = False
        if not (rs[n + a] < w[a] * daa):
            scaled = False
    return plain or scaled


@njit(cache=True)
def shift_blocks(nfree, foff, A, shifts):
    """Per bubble the smallest diagonal shift τ_b ≥ 0 (from mwsim.models.linalg.next_shift)
    with A_b + τ_b I positive definite (Gershgorin, else a Cholesky per trial), added to
    A_b's diagonal (modified Newton: −(∇²Φ_b − τ_b I) on the free entries). Returns the
    first bubble that needed a shift (−1: none)."""
    nb = nfree.shape[0]
    kmax = 1
    for b in range(nb):
        kmax = max(kmax, nfree[b])
    L = np.zeros((kmax, kmax))
    w = np.empty(kmax)
    rs = np.empty(2 * kmax)
    first = -1
    for b in range(nb):
        shifts[b] = 0.0
        n = nfree[b]
        s = foff[b]
        if n == 0 or _gershgorin_definite(A, s, n, w, rs):
            continue
        tau = 0.0
        while True:
            for a in range(n):
                for q in range(a + 1):
                    L[a, q] = A[_row(s, n, q) + a - q]
                L[a, a] += tau
            if cholesky_in_place(L, n):
                break
            tau = next_shift(tau)
            if tau > 1e12:
                break
        shifts[b] = tau
        for a in range(n):
            A[_row(s, n, a)] += tau
        if tau > 0.0 and first < 0:
            first = b
    return first


@njit(cache=True)
def definite_shifts(offsets, entry_contact, hoff, Hf, use, shifts):
    """Per bubble, the smallest diagonal shift τ ≥ 0 with ∇²Φ_b − τ I negative definite on
    the entries whose contact is in ``use`` (:func:`shift_blocks`); returns the first
    bubble that needed a shift (−1: none)."""
    nb = offsets.shape[0] - 1
    nfree = np.empty(nb, dtype=np.int64)
    foff = np.empty(nb + 1, dtype=np.int64)
    fidx = np.empty(entry_contact.shape[0], dtype=np.int64)
    A = np.empty(Hf.shape[0])
    free_blocks(offsets, entry_contact, hoff, Hf, use, nfree, foff, fidx, A)
    return shift_blocks(nfree, foff, A, shifts)


@njit(cache=True, fastmath=FAST)
def _block_matvec(offsets, nfree, foff, fidx, A, v, vl, acc, y):
    """y = Σ_b A_b v over the compacted, packed free blocks (0 off the free set): per
    bubble, v gathered on its free entries, one pass over the upper triangle (each value
    read once, for both rows), and the sum into y per contact."""
    for c in range(y.shape[0]):
        y[c] = 0.0
    for b in range(nfree.shape[0]):
        n = nfree[b]
        lo = offsets[b]
        pos = foff[b]
        for a in range(n):
            vl[a] = v[fidx[lo + a]]
            acc[a] = 0.0
        for a in range(n):
            va = vl[a]
            ai = A[pos] * va
            pos += 1
            for q in range(a + 1, n):
                h = A[pos]
                pos += 1
                ai += h * vl[q]
                acc[q] += h * va
            acc[a] += ai
        for a in range(n):
            y[fidx[lo + a]] += acc[a]


@njit(cache=True)
def _block_diagonal(offsets, nfree, foff, fidx, A, diag):
    """Diagonal of Σ_b A_b per contact: both entries of a contact add theirs, and the two
    entries of a self-image contact (one contact twice in one bubble) also their
    coupling."""
    for c in range(diag.shape[0]):
        diag[c] = 0.0
    for b in range(nfree.shape[0]):
        n = nfree[b]
        lo = offsets[b]
        s = foff[b]
        for a in range(n):
            c = fidx[lo + a]
            r = _row(s, n, a)
            diag[c] += A[r]
            for q in range(a + 1, n):
                if fidx[lo + q] == c:
                    diag[c] += 2.0 * A[r + q - a]


@njit(cache=True, fastmath=FAST)
def pcg(offsets, nfree, foff, fidx, A, free, rhs, out, rtol, maxiter):
    """Solve (Σ_b A_b)_FF out = rhs_F by Jacobi-preconditioned CG over the compacted, packed
    free blocks (:func:`free_blocks`, where needed shifted by :func:`shift_blocks`: −(H −
    diag τ) on the free set); ``out`` is 0 off it. For a gradient rhs = g in R0 this is the
    Newton direction in γR0. Stops at a largest residual ≤ ``rtol`` × the largest |rhs_F|
    or after ``maxiter`` iterations. Returns the iterations, or −1 − (iterations done) on
    a non-positive diagonal or curvature (``out`` then holds the last iterate, an ascent
    direction: every CG iterate is one while the curvature met is positive, as in
    Steihaug's truncated CG). Off the free set the inverse diagonal is 0, so r, p and the
    product stay 0 there and the vector updates need no test."""
    m = rhs.shape[0]
    diag = np.empty(m)
    _block_diagonal(offsets, nfree, foff, fidx, A, diag)
    kmax = 1
    for b in range(nfree.shape[0]):
        kmax = max(kmax, nfree[b])
    vl = np.empty(kmax)
    acc = np.empty(kmax)
    dinv = np.zeros(m)
    r = np.zeros(m)
    p = np.zeros(m)
    q = np.zeros(m)
    bnorm = 0.0
    for c in range(m):
        out[c] = 0.0
        if free[c]:
            if not (diag[c] > 0.0):
                return -1
            dinv[c] = 1.0 / diag[c]
            r[c] = rhs[c]
            bnorm = max(bnorm, abs(rhs[c]))
    if bnorm == 0.0:
        return 0
    rz = 0.0
    for c in range(m):
        p[c] = r[c] * dinv[c]
        rz += r[c] * p[c]
    for it in range(maxiter):
        _block_matvec(offsets, nfree, foff, fidx, A, p, vl, acc, q)
        pq = 0.0
        for c in range(m):
            pq += p[c] * q[c]
        if not (pq > 0.0):
            return -1 - it
        alpha = rz / pq
        rmax = 0.0
        rz_new = 0.0
        for c in range(m):
            out[c] += alpha * p[c]
            rc = r[c] - alpha * q[c]
            r[c] = rc
            rmax = max(rmax, abs(rc))
            rz_new += rc * rc * dinv[c]
        if rmax <= rtol * bnorm:
            return it + 1
        beta = rz_new / rz
        rz = rz_new
        for c in range(m):
            p[c] = r[c] * dinv[c] + beta * p[c]
    return maxiter


@njit(cache=True)
def cg_forcing(pg, tol, cg_rtol):
    """Relative CG tolerance of one inexact Newton step at projected gradient ``pg``:
    η = min(ETA_MAX, pg) (superlinear convergence), but never below ETA_TOL · tol/pg, the
    residual at which the step's linear model already meets ``tol`` (a tighter solve
    cannot bring the next iterate below tol sooner), nor below ``cg_rtol``."""
    eta = pg
    if pg > 0.0:
        eta = max(pg, ETA_TOL * tol / pg)
    return max(cg_rtol, min(ETA_MAX, eta))


# ---------------------------------------------------------------------------
# local finish: exact coordinate ascent on the few contacts a Newton step leaves
# ---------------------------------------------------------------------------

@njit(cache=True)
def local_finish(c_ent, entry_bubble, offsets, entry_contact, radii, hoff, GD, F, gaps, g,
                 rmin, target, max_updates):
    """Drive every |P(g)_c| below ``target`` by exact coordinate ascent on Π* (Gauss-Seidel
    with a work queue, from the contacts above it): each update moves one force to the
    maximiser of Π* along it alone (:func:`_coordinate_max`), so Π* increases and the
    Newton iteration can go on from any point it stops at. Moving F_c by ΔF (u = F_c/R_b)
    changes x of every other entry j of its bubbles by −[G_jc Δu + D_jc (2 f_j Δu +
    Δ(u²))], so g of their contacts by R_b times that;
    those above ``target`` join the queue. ``g`` is kept up to date incrementally (the
    caller evaluates again). Returns the updates, or −1 when ``max_updates`` ran out or a
    maximiser ran past F_RUNAWAY."""
    m = F.shape[0]
    queue = np.empty(m, dtype=np.int64)
    queued = np.zeros(m, dtype=np.bool_)
    head = 0
    n = 0
    for c in range(m):
        if _violation(F, g, c) > target:
            queue[n] = c
            queued[c] = True
            n += 1
    updates = 0
    while n > 0:
        c = queue[head]
        head = head + 1 if head + 1 < m else 0
        n -= 1
        queued[c] = False
        if not (_violation(F, g, c) > target):
            continue
        if updates >= max_updates:
            return -1
        updates += 1
        t = _coordinate_max(c, c_ent, entry_bubble, offsets, entry_contact, radii, hoff, GD,
                            F, gaps, rmin)
        if t < 0.0:
            return -1
        Fold = F[c]
        if t == Fold:
            continue
        for q in range(2):
            e = c_ent[c, q]
            if e < 0:
                continue
            b = entry_bubble[e]
            if q == 1 and b == entry_bubble[c_ent[c, 0]]:
                continue                    # a self-image contact: its bubble once
            lo = offsets[b]
            k = offsets[b + 1] - lo
            R = radii[b]
            du = (t - Fold) / R
            du2 = (t * t - Fold * Fold) / (R * R)
            for qq in range(2):             # the contact's own entries in this bubble
                ee = c_ent[c, qq]
                if ee < 0 or entry_bubble[ee] != b:
                    continue
                i = ee - lo
                for j in range(k):
                    cj = entry_contact[lo + j]
                    if cj == c:
                        continue
                    fj = F[cj] / R
                    p = 2 * (hoff[b] + _pk(i, j, k))
                    g[cj] -= R * (GD[p] * du + GD[p + 1] * (2.0 * fj * du + du2))
                    if not queued[cj] and _violation(F, g, cj) > target:
                        tail = head + n
                        queue[tail if tail < m else tail - m] = cj
                        queued[cj] = True
                        n += 1
        F[c] = t
        g[c] = _coordinate_gap(t, c, c_ent, entry_bubble, offsets, entry_contact, radii, hoff,
                               GD, F, gaps)
    return updates


@njit(cache=True)
def _coordinate_gap(t, c, c_ent, entry_bubble, offsets, entry_contact, radii, hoff, GD, F,
                    gaps):
    """g_c with contact c alone at force t, the others as in F (:func:`_gap_and_slope`)."""
    two, R0, A0, B0, R1, A1, B1, g12, d12 = _coordinate_terms(
        c, c_ent, entry_bubble, offsets, entry_contact, radii, hoff, GD, F)
    return _gap_and_slope(t, gaps[c], two, R0, A0, B0, R1, A1, B1, g12, d12)[0]


@njit(cache=True)
def _gap_and_slope(t, gap, two, R0, A0, B0, R1, A1, B1, g12, d12):
    """(g_c(t), dg_c/dt) along contact c's own force t from :func:`_coordinate_terms`
    (R0, 1/γ): each side gives R x_e = R (s(u) − A − B u) and s'(u) − B at u = t/R (s the
    extended self-term), a self-image contact −2R (G u + 3 D u²) and −2 (G + 6 D u)."""
    u = t / R0
    s0, ds0, _p = self_terms(u) if u > 0.0 else (0.0, -1e300, 0.0)
    r = R0 * (s0 - A0 - B0 * u) - gap
    dr = ds0 - B0
    if two:
        v = t / R1
        s1, ds1, _q = self_terms(v) if v > 0.0 else (0.0, -1e300, 0.0)
        r += R1 * (s1 - A1 - B1 * v)
        dr += ds1 - B1
        r -= 2.0 * R0 * (g12 * u + 3.0 * d12 * u * u)
        dr -= 2.0 * (g12 + 6.0 * d12 * u)
    return r, dr


@njit(cache=True)
def _coordinate_max(c, c_ent, entry_bubble, offsets, entry_contact, radii, hoff, GD, F, gaps,
                    rmin):
    """The maximiser of Π* along F_c alone, the others fixed (the restart of an unloaded
    contact and each update of the local finish): 0 where g_c(0) ≤ 0, else the root of
    g_c(t), decreasing while Π* is concave along the coordinate, by Newton's method from
    the present F_c (from 1e-3 R_min at F_c = 0), kept inside the bracket it builds
    (bisection where a step leaves it); −1 where it runs past F_RUNAWAY R_min. x_e is linear
    in the other entries' couplings (:func:`_coordinate_terms`), so each trial costs one
    logarithm per entry."""
    two, R0, A0, B0, R1, A1, B1, g12, d12 = _coordinate_terms(
        c, c_ent, entry_bubble, offsets, entry_contact, radii, hoff, GD, F)
    if not (_gap_and_slope(0.0, gaps[c], two, R0, A0, B0, R1, A1, B1, g12, d12)[0] > 0.0):
        return 0.0
    lo, hi = 0.0, -1.0                      # g_c(lo) > 0; g_c(hi) ≤ 0 once hi ≥ 0
    t = F[c] if F[c] > 0.0 else 1e-3 * rmin
    for _ in range(200):
        r, dr = _gap_and_slope(t, gaps[c], two, R0, A0, B0, R1, A1, B1, g12, d12)
        if r > 0.0:
            lo = t
        else:
            hi = t
        tn = t - r / dr if dr < 0.0 else -1.0
        if hi < 0.0:
            if not (tn > t):
                tn = 4.0 * t
            if tn > F_RUNAWAY * rmin:
                return -1.0
        elif not (lo < tn < hi):
            tn = math.sqrt(lo * hi) if lo > 0.0 else 0.5 * hi
        if abs(tn - t) <= 1e-15 * t:
            return tn
        t = tn
    return t


# ---------------------------------------------------------------------------
# the driver
# ---------------------------------------------------------------------------

@njit(cache=True)
def _arc_search(offsets, entry_contact, entry_bubble, radii, hoff, GD, F, gaps, d,
                release, psi, pg, g, xe, pot, Hf, Ft, gt):
    """Armijo backtracking along P(F + t d) (released contacts at 0). On acceptance F
    becomes the trial and (xe, pot, Hf, g) hold its evaluation; returns (accepted, Π*).
    When every trial fails, F is kept and its evaluation restored."""
    m = F.shape[0]
    t = 1.0
    for _ls in range(60):
        gain = 0.0
        for c in range(m):
            v = F[c] + t * d[c]
            Ft[c] = 0.0 if (release[c] or v < 0.0) else v
            gain += g[c] * (Ft[c] - F[c])
        psi_t = _evaluate(offsets, entry_contact, entry_bubble, radii, hoff, GD, Ft, gaps,
                          xe, pot, Hf, gt)
        ok = psi_t >= psi + ARMIJO * gain
        if not ok and t == 1.0:
            # near the maximum Π* changes below its own round-off: a full Newton step
            # that halves the projected gradient is taken as it is
            ok = (psi_t >= psi - 1e-15 * (1.0 + abs(psi))
                  or projected_gradient_norm(Ft, gt) <= 0.5 * pg)
        if ok:
            for c in range(m):
                F[c] = Ft[c]
                g[c] = gt[c]
            return True, psi_t
        t *= 0.5
    psi = _evaluate(offsets, entry_contact, entry_bubble, radii, hoff, GD, F, gaps, xe,
                    pot, Hf, g)
    return False, psi


@njit(cache=True)
def solve_kernel(offsets, entry_contact, entry_bubble, c_ent, radii, hoff, GD, gaps, F,
                 tol, maxiter, cg_rtol, xe, pot, Hf):
    """Maximise Π* under F ≥ 0 (module docstring) from the warm start ``F`` (m,), in place.
    On return ``xe``, ``pot`` and ``Hf`` hold x, R_b² Φ_b and ∇²Φ_b at the final F.
    Returns (status, iterations, bad, cg_iterations): status OK, MAXITER, RUNAWAY or
    RESTART_RUNAWAY (bad: the contact), NO_ASCENT."""
    m = F.shape[0]
    nb = offsets.shape[0] - 1
    g = np.empty(m)
    gt = np.empty(m)
    Ft = np.empty(m)
    d = np.zeros(m)
    free = np.zeros(m, dtype=np.bool_)
    release = np.zeros(m, dtype=np.bool_)
    shifts = np.zeros(nb)
    count = np.zeros(nb, dtype=np.int64)
    nfree = np.empty(nb, dtype=np.int64)
    foff = np.empty(nb + 1, dtype=np.int64)
    fidx = np.empty(entry_contact.shape[0], dtype=np.int64)
    A = np.empty(Hf.shape[0])
    rmin = radii[0]
    for b in range(nb):
        rmin = min(rmin, radii[b])
    for c in range(m):
        if not (F[c] > 0.0):
            F[c] = 0.0
    cg_total = 0
    psi = _evaluate(offsets, entry_contact, entry_bubble, radii, hoff, GD, F, gaps, xe,
                    pot, Hf, g)
    for it in range(maxiter):
        started, bad = restart(F, g, c_ent, entry_bubble, offsets, entry_contact, radii, hoff,
                               GD, gaps, rmin, count, Ft)
        if bad >= 0:
            return RESTART_RUNAWAY, it, bad, cg_total
        if started > 0:
            psi = _evaluate(offsets, entry_contact, entry_bubble, radii, hoff, GD, F, gaps,
                            xe, pot, Hf, g)
        pg = projected_gradient_norm(F, g)
        if pg < tol:
            return OK, it, -1, cg_total
        fmax = 0.0
        step = 0.0
        for c in range(m):
            fmax = max(fmax, F[c])
            step = max(step, abs(F[c] - max(F[c] + g[c], 0.0)))
        eps = min(EPS_ACTIVE * fmax, step)
        for c in range(m):
            release[c] = F[c] > 0.0 and F[c] <= eps and g[c] < 0.0
            free[c] = F[c] > 0.0 and not release[c]
        # CG on −H_FF itself: while it meets only positive curvature its iterate is an
        # ascent direction, so the per-bubble shifts are computed only when it does not
        free_blocks(offsets, entry_contact, hoff, Hf, free, nfree, foff, fidx, A)
        eta = cg_forcing(pg, tol, cg_rtol)
        ncg = pcg(offsets, nfree, foff, fidx, A, free, g, d, eta, 4 * m + 50)
        if ncg < 0:
            cg_total -= ncg
            shift_blocks(nfree, foff, A, shifts)
            ncg = pcg(offsets, nfree, foff, fidx, A, free, g, d, eta, 4 * m + 50)
        if ncg < 0:
            # negative curvature despite the shifts (round-off): the diagonally scaled
            # gradient, still an ascent direction
            for c in range(m):
                d[c] = 1e-3 * g[c] if free[c] else 0.0
            ncg = -ncg
        cg_total += ncg
        for c in range(m):
            if release[c]:
                d[c] = -F[c]
        ok, psi_t = _arc_search(offsets, entry_contact, entry_bubble, radii, hoff, GD, F,
                                gaps, d, release, psi, pg, g, xe, pot, Hf, Ft, gt)
        if not ok:
            if pg < 1e3 * tol:
                return OK, it, -1, cg_total
            return NO_ASCENT, it, -1, cg_total
        psi = psi_t
        for c in range(m):
            if F[c] > F_RUNAWAY * rmin:
                return RUNAWAY, it, c, cg_total
        # a Newton step leaves only a few contacts above tol: finish them locally
        n_tol, n_target = _counts_above(F, g, tol, LOCAL_TARGET * tol)
        if 0 < n_tol and n_target <= LOCAL_MAX_FRACTION * m:
            local_finish(c_ent, entry_bubble, offsets, entry_contact, radii, hoff, GD, F, gaps,
                         g, rmin, LOCAL_TARGET * tol,
                         LOCAL_UPDATES_PER_CONTACT * n_target + 1024)
            psi = _evaluate(offsets, entry_contact, entry_bubble, radii, hoff, GD, F, gaps, xe,
                            pot, Hf, g)
            if projected_gradient_norm(F, g) < tol:
                return OK, it + 1, -1, cg_total
    return MAXITER, maxiter, -1, cg_total


@njit(cache=True)
def closest_loaded_pk(offsets, entry_contact, dirs, F):
    """(bubble, contact, contact, cos θ) of the two most nearly parallel loaded entries of
    one bubble (distinct contacts)."""
    best = -2.0
    bb, ci, cj = -1, -1, -1
    nb = offsets.shape[0] - 1
    for b in range(nb):
        for e in range(offsets[b], offsets[b + 1]):
            if F[entry_contact[e]] <= 0.0:
                continue
            for q in range(e + 1, offsets[b + 1]):
                if F[entry_contact[q]] <= 0.0 or entry_contact[q] == entry_contact[e]:
                    continue
                c = dirs[e, 0] * dirs[q, 0] + dirs[e, 1] * dirs[q, 1] + dirs[e, 2] * dirs[q, 2]
                if c > best:
                    best = c
                    bb, ci, cj = b, entry_contact[e], entry_contact[q]
    return bb, ci, cj, best
