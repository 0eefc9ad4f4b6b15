r"""The inner problem: all contact forces of a packing at fixed centroids (Morse-Witten).

PHYSICS.md "An energy for the engine". Contact c joins bubbles a, b (or a and a wall);
its dimensional force F_c ≥ 0 (units γR0, γ = 1) and gap δ_c (centre distance − R_a − R_b;
wall: distance − R_a) are given. The forces maximise the concave complementary energy

    Π*(F) = Σ_b R_b² Φ_b(F/R_b) − Σ_c F_c δ_c,      F_c ≥ 0,

Φ_b the Morse-Witten potential of bubble b (eq. interactionlaw is x = ∇Φ). Its gradient
is g_c = Σ_{entries e of c} R_b x_{b,e}(F/R_b) − δ_c (a flat film R_a x_a + R_b x_b = δ_c
on loaded contacts; walls R_a x_a = δ_c), its Hessian H_cc' = Σ_b ∇²Φ_b[e, e'] (the R_b
factors cancel), a sum of per-bubble blocks. max Π* = U = Σ_b R_b² E_b, the elastic
energy, and ∂U/∂δ_c = −F_c.

Method (provably convergent for a concave objective under bounds): projected Newton
with the ε-active set of Bertsekas (1982) and an Armijo arc search on Π*:

1. contacts at F = 0 whose gradient asks for load (g_c > 0) are (re)started by an exact
   1-D maximisation of Π* along that coordinate (s'(0) = −∞: a Newton step cannot leave
   F = 0), all at once, each to w_c = 1/max(n_a, n_b) of its 1-D maximiser (n_b: how many
   contacts of bubble b restart): by concavity of each bubble's Φ_b this raises Π*
   without a line search (:func:`_restart_damped`). The full simultaneous restart it
   replaces needed a backtracking search whose length grew with N (10 evaluations per
   solve at N = 4096, 17 at 10 000, each a pass over all bubbles);
2. the Newton direction on the free set solves (−H_FF) d = g_F by conjugate gradients
   with a Jacobi (diagonal) preconditioner (relative tolerance from :func:`_cg_forcing`:
   min(1e-2, pg) for a tight tolerance, 0.05 tol/pg when a loose one is reached in one
   step), matrix-free over the per-bubble blocks: only G is stored (packed, i < j: see
   :func:`green_blocks`), ∇²Φ_b = diag(s') − G
   is applied from G and the per-entry diagonal (s' comes with every evaluation, one
   logarithm per entry for s, s' and φ). While CG meets only positive curvature its
   iterate is an ascent direction; when it does not (possible far from the solution),
   every bubble whose block is not negative definite on its free contacts gets a
   diagonal shift (modified Newton, a Cholesky per bubble) and CG runs again;
3. contacts with 0 < F_c ≤ ε and g_c < 0 are moved straight to 0 (ε-active set) so a
   contact that unloads cannot stall the arc search;
4. local finish: when a Newton step leaves only a few contacts above tol (at N = 4096 and
   tol = 1e-5, 1 to 34 of 17 000, where the warm start had ~9000) and at most
   LOCAL_MAX_FRACTION of them above LOCAL_TARGET × tol, they are finished by exact
   coordinate ascent instead of a second global Newton step (:func:`_local_finish`:
   Gauss-Seidel on them and on the neighbours each update disturbs, down to LOCAL_TARGET
   × tol; then only the bubbles whose forces changed are evaluated again,
   :func:`_evaluate_bubbles`). Each update is the exact 1-D
   maximiser of Π*, so Π* still increases and the iteration keeps its convergence; the
   global step cost CG, an arc search and its evaluations for a handful of contacts
   (68 solves of one N = 4096 relaxation: 1.65 → 1.06 Newton iterations a solve, 0.87×
   the time);
5. converged when the projected gradient max_c |P(g)_c| < tol (a length, default 1e-13
   R̄); then each bubble's ∇²Φ_b on its loaded contacts must be negative definite
   (per-bubble Gershgorin test, Cholesky where it is not conclusive), otherwise the model
   has no solution there.

A SELF-IMAGE contact (one-bubble periodic cell) appears twice in its bubble's list (+n
and −n): its gradient is R x_+ + R x_− − δ and its 1-D restart includes the G(π)
coupling between its two entries.

Layout: per-bubble CSR lists (``offsets``, ``entry_contact``; the direction of an entry
from the bubble's centre toward the contact is sign · normal of its contact, or a row per
entry: :class:`InnerProblem`) as given by ``ContactSet.bubble_csr``; ``gaps`` per contact. Everything hot is a numba kernel in this
module; no Python loop over bubbles or contacts. Per-bubble kernels run in parallel over
bubbles (prange) and write only their bubble's entries; sums over contacts are serial
gathers through ``c_ent``, so results do not depend on the thread count.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit, prange

from mwsim.errors import ContactGeometryError, ConvergenceError, InputError, ModelValidityError
from mwsim.models.morse_witten import (F_TURN, LAMBDA, MIN_CONTACT_ANGLE_DEG, PI,
                                       projected_gradient_norm, s, s_prime, s_terms_of_log)

OK = 0
MAXITER = 1
NOT_DEFINITE = 2
RUNAWAY = 3

#: cos of the smallest angle used inside G: directions closer than this are clamped in
#: the iteration (G stays finite, no inf·0 = NaN) and reported if both are loaded.
_COS_CLAMP = math.cos(math.radians(1e-3))
FAST = {'reassoc', 'contract', 'nsz', 'arcp'}
#: largest relative CG residual of one inexact Newton step (:func:`_cg_forcing`; 1e-1 was
#: tried: fewer CG iterations, more Newton ones, no faster)
ETA_MAX = 1e-2
_COS_MIN_ANGLE = math.cos(math.radians(MIN_CONTACT_ANGLE_DEG))
#: the local finish (:func:`_local_finish`) drives every contact to LOCAL_TARGET × tol
#: (0.1: about where the second global Newton step it replaces used to land, 1e-2 to 3e-1
#: tol at N = 4096; 1e-2 took up to 14 000 updates on one of twelve solves, 0.1 at most
#: 1300, ~1 µs each). It runs when at most LOCAL_MAX_FRACTION of the contacts is above
#: that target after a Newton step: it then takes 1.1–1.3 updates per such contact (51
#: solves of an N = 4096 relaxation), at most ~1 ms at 4096, where a global Newton step
#: costs ~3 (the first solve of a relaxation, 56 contacts above tol but 6077 above the
#: target, took 8845 updates, 7.7 ms: it stays global). It gives up after
#: LOCAL_UPDATES_PER_CONTACT updates per contact above the target (+ 1024).
LOCAL_MAX_FRACTION = 1.0 / 16.0
LOCAL_TARGET = 0.1
LOCAL_UPDATES_PER_CONTACT = 4


# ---------------------------------------------------------------------------
# per-bubble Green blocks and evaluations over the CSR lists
#
# Every per-bubble loop runs in parallel over bubbles (numba prange) and writes only its
# own bubble's entries; sums over contacts are serial gathers through ``c_ent``. So the
# results do not depend on the number of threads, bit for bit.
# ---------------------------------------------------------------------------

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


@njit(cache=True, parallel=True, fastmath=FAST)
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


# G(c) = −[1/2 + 4c/3 + c ln((1 − c)/2)]/(4π) over a flat array, in SIMD: numba calls
# libm's scalar log once per element (11 ns at N = 4096, 135 000 values a step), and a
# division under numba's default error model carries a zero check that keeps a loop from
# vectorising. Here the logarithm is fdlibm's (e_log.c, Sun Microsystems 1993: x = 2^k m,
# √2/2 ≤ m < √2, f = m − 1, s = f/(2 + f), ln m = f − s(f − R(s²)) with a degree-14
# minimax polynomial, error < 1 ulp), in three passes over blocks of GREEN_BLOCK values
# whose loops have no branch and no checked division: the exponent and mantissa split on
# the integer bits, the polynomial, the combination. 4× the speed of the libm loop on one
# core; the values differ from green_cos in the last bits only (tests/test_engine_inner.py).

#: values per pass of the vectorised Green function (4 scratch rows of this length per chunk)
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


#: smallest normal float64: the split below needs a normal x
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
    """out[j] ← ln xf[j], j < n, for normal positive xf, in the vectorised passes above
    (any n; the engine's callers pass blocks of GREEN_BLOCK values, whose scratch stays
    in L1); xf is overwritten by its mantissas, kf (≥ n) is scratch. ``out`` must not be
    ``xf``."""
    _split_exponent(xf, xf.view(np.int64), kf, n)
    _log_of_split(xf, kf, out, n)


@njit(cache=True)
def _split_half_gap(C, lo, n, xf, xi, kf):
    """:func:`_split_exponent` of x = (1 − c_j)/2, c_j = max(C[lo + j], −1). x is normal
    for c ≤ _COS_CLAMP (x ≥ 7.6e-11)."""
    for j in range(n):
        xf[j] = 0.5 * (1.0 - max(C[lo + j], -1.0))
    _split_exponent(xf, xi, kf, n)


@njit(cache=True)
def _log_forces(offsets, entry_contact, radii, F, b0, b1, hd, xf, kf):
    """hd[e] ← L_e = ln(f_e/Λ), f_e = F_c/R_b, for the entries of bubbles b0..b1−1 (contiguous)
    in the vectorised passes of the Green function; 0 where f_e/Λ is not a normal number
    (unloaded entries, which do not use it; a loaded one below 2.2e-308 takes libm's log in
    :func:`_terms_of_bubble`). ``xf``, ``kf``: scratch of GREEN_BLOCK values."""
    for b in range(b0, b1):
        R = radii[b]
        for e in range(offsets[b], offsets[b + 1]):
            hd[e] = log_input((F[entry_contact[e]] / R) / LAMBDA)
    e1 = offsets[b1]
    for lo in range(offsets[b0], e1, GREEN_BLOCK):
        n = min(GREEN_BLOCK, e1 - lo)
        for j in range(n):
            xf[j] = hd[lo + j]
        block_log(xf, kf, hd[lo:lo + n], n)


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


@njit(cache=True, error_model="numpy")
def _green_of_log(C, lo, n, lg):
    """C[lo + j] ← G of eq. green from c = max(C[lo + j], −1) and lg[j] = ln((1 − c)/2),
    the expression of green_cos."""
    Cv = C[lo:lo + n]
    for j in range(n):
        c = max(Cv[j], -1.0)
        Cv[j] = -(0.5 + 4.0 * c / 3.0 + c * lg[j]) / (4.0 * PI)


@njit(cache=True, parallel=True)
def _green_in_place(C):
    """C ← G(C) (eq. green) elementwise for cosines −1 ≤ c ≤ _COS_CLAMP (a cosine below −1
    by rounding counts as −1, as in green_cos), in fixed chunks over the flat array, each
    in vectorised passes over blocks of GREEN_BLOCK values (see above)."""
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
    """Per-bubble Green matrices G(cos θ_ee') (eq. green), packed: G is symmetric with a
    zero diagonal, so block b holds its k_b (k_b − 1)/2 values G_ij, i < j, row by row from
    G[gofs[b]] (:func:`_pk`; half the memory and half the reads of full blocks, the
    largest array of the inner solve). Entry directions from (rows, index, sign), see
    :func:`_direction`. Also returns cmax (N,): the largest cos θ
    between two entries of each bubble (−1 with fewer than two), which lets the contact
    geometry check skip every bubble whose directions are all far apart.

    Two passes: the cosines per bubble, then G of all of them in one flat loop (the
    logarithm dominates; in a flat loop it costs 4.3 instead of 6.8 ms at N = 16 384,
    bit for bit the same values)."""
    gofs, G, cmax = _packed_cosines(offsets, rows, index, sign)
    _green_in_place(G)
    return gofs, G, cmax


@njit(cache=True, inline="always")
def _contact_gradient(c_ent, entry_bubble, radii, xe, gaps, c):
    """g_c = Σ_{e∈c} R_b x_e − δ_c from the entries' x (one or two entries per contact)."""
    e0 = c_ent[c, 0]
    acc = -gaps[c] + radii[entry_bubble[e0]] * xe[e0]
    e1 = c_ent[c, 1]
    if e1 >= 0:
        acc += radii[entry_bubble[e1]] * xe[e1]
    return acc


@njit(cache=True, parallel=True)
def _gather_gradient(c_ent, entry_bubble, radii, xe, gaps, g):
    """g = ∇Π* for every contact (:func:`_contact_gradient`)."""
    for c in prange(g.shape[0]):
        g[c] = _contact_gradient(c_ent, entry_bubble, radii, xe, gaps, c)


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
def _block_cholesky_ok(G, hd, base, k, lo, entry_contact, free, shift, L, idx, inv):
    """Cholesky of −(∇²Φ_b + shift·I) = G − diag(hd) + shift·I on the free entries."""
    n = 0
    for i in range(k):
        if free[entry_contact[lo + i]]:
            idx[n] = i
            n += 1
    for a in range(n):
        ia = idx[a]
        for bb in range(a + 1):
            ib = idx[bb]
            if a == bb:
                acc = shift - hd[lo + ia]
            else:
                acc = G[base + _pk(ib, ia, k)]
            for c in range(bb):
                acc -= L[a, c] * L[bb, c]
            if a == bb:
                if not (acc > 0.0):
                    return False
                L[a, a] = math.sqrt(acc)
                inv[a] = 1.0 / L[a, a]
            else:
                L[a, bb] = acc * inv[bb]
    return True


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


@njit(cache=True, parallel=True)
def _definite_shifts(offsets, entry_contact, G, hd, gofs, free, shifts, kmax):
    """Per-bubble diagonal shift τ_b ≥ 0 making −(∇²Φ_b − τ_b I) SPD on free entries.

    Returns the first bubble needing a shift (−1 if none).
    """
    nb = offsets.shape[0] - 1
    nchunk = min(nb, 16)
    for t in prange(nchunk):
        L = np.zeros((kmax, kmax))
        idx = np.empty(kmax, dtype=np.int64)
        inv = np.empty(kmax)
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
                                         idx, inv):
                tau = 1e-3 if tau == 0.0 else 10.0 * tau
                if tau > 1e14:
                    break
            shifts[b] = tau
    for b in range(nb):
        if shifts[b] > 0.0:
            return b
    return -1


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


@njit(cache=True)
def _max_block(offsets):
    """Largest number of entries of one bubble (≥ 1)."""
    kmax = 1
    for b in range(offsets.shape[0] - 1):
        kmax = max(kmax, offsets[b + 1] - offsets[b])
    return kmax


@njit(cache=True, parallel=True, fastmath=FAST)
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


@njit(cache=True, parallel=True)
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
    the free contacts only; ``out`` is 0 elsewhere); returns iterations, or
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


# ---------------------------------------------------------------------------
# restart of unloaded contacts: exact 1-D maximisation along one coordinate
# ---------------------------------------------------------------------------

@njit(cache=True)
def _restart_h(F, rs, nr, a, c0):
    """h(F) = Σ_e R_e s(F/R_e) + a F + c0 and h'(F), the 1-D gradient along one contact."""
    h = a * F + c0
    dh = a
    for i in range(nr):
        h += rs[i] * s(F / rs[i])
        dh += s_prime(F / rs[i])
    return h, dh


@njit(cache=True)
def restart_force(rs, nr, a, c0):
    """Root F > 0 of h(F) = 0 given h(0) = c0 > 0 (h decreasing on (0, R_min Λ/e))."""
    rmin = rs[0]
    for i in range(nr):
        rmin = min(rmin, rs[i])
    hi = rmin * F_TURN
    hval, _ = _restart_h(hi, rs, nr, a, c0)
    if hval >= 0.0:
        return hi
    lo = 0.0
    # start: single-entry asymptotics f ≈ 4π t / ln(f/Λ) with t = −c0/(nr rmin)
    t = c0 / nr
    f = min(0.5 * hi, max(1e-300, 4.0 * math.pi * t / max(1.0, -math.log(4.0 * math.pi * t / rmin + 1e-300))))
    for _ in range(300):
        hval, dh = _restart_h(f, rs, nr, a, c0)
        if hval > 0.0:
            lo = f
        else:
            hi = f
        fn = f - hval / dh if dh < 0.0 else 0.5 * (lo + hi)
        if not (lo < fn < hi):
            fn = 0.5 * (lo + hi) if lo > 0.0 else 0.5 * hi
        if abs(fn - f) <= 1e-15 * f:
            return fn
        f = fn
    return f


@njit(cache=True, inline="always")
def _one_contact_terms(offsets, entry_contact, c_ent, entry_bubble, G, gofs, radii, c, rs):
    """(nr, a) of Π* along contact c alone: rs[:nr] the radii of its entries' bubbles (one
    or two) and a = −Σ G between its own two entries (a self-image contact, G(π); 0
    otherwise), so that its gradient along F_c = t is Σ_e R_e s(t/R_e) + a t + const."""
    nr = 0
    a = 0.0
    for q in range(2):
        e = c_ent[c, q]
        if e < 0:
            continue
        b = entry_bubble[e]
        rs[nr] = radii[b]
        nr += 1
        lo = offsets[b]
        k = offsets[b + 1] - lo
        i = e - lo
        for j in range(k):
            if j != i and entry_contact[lo + j] == c:
                a -= G[gofs[b] + _pk(i, j, k)]
    return nr, a


@njit(cache=True)
def _restart_damped(offsets, entry_contact, entry_bubble, G, gofs, radii, F, g, c_ent, Ft,
                    count):
    """Ft = F with every contact that asks for load (F_c = 0, g_c > 0) set to w_c times its
    exact 1-D maximiser Δ_c of Π*, w_c = 1 / max(n_a, n_b), n_b the number of such
    contacts on bubble b. Returns how many were started.

    Π* increases without a line search: Π* = Σ_b R_b² Φ_b − Σ F δ with Φ_b concave in the
    forces of b's contacts only, and on each bubble the step is a combination of the single
    moves Δ_c e_c with weights Σ_{c∈b} w_c ≤ 1, so by concavity ΔΠ* ≥ Σ_c w_c (gain of the
    single move c) > 0. A contact alone on its bubbles gets its full 1-D maximiser."""
    m = F.shape[0]
    for b in range(count.shape[0]):
        count[b] = 0
    asking = 0
    for c in range(m):
        if F[c] > 0.0 or not (g[c] > 0.0):
            continue
        asking += 1
        e0 = c_ent[c, 0]
        e1 = c_ent[c, 1]
        count[entry_bubble[e0]] += 1
        if e1 >= 0 and entry_bubble[e1] != entry_bubble[e0]:
            count[entry_bubble[e1]] += 1
    if asking == 0:
        return 0
    rs = np.empty(2)
    for c in range(m):
        Ft[c] = F[c]
        if F[c] > 0.0 or not (g[c] > 0.0):
            continue
        n_max = 1
        for q in range(2):
            if c_ent[c, q] >= 0:
                n_max = max(n_max, count[entry_bubble[c_ent[c, q]]])
        nr, a = _one_contact_terms(offsets, entry_contact, c_ent, entry_bubble, G, gofs,
                                   radii, c, rs)
        Ft[c] = restart_force(rs, nr, a, g[c]) / n_max
    return asking


# ---------------------------------------------------------------------------
# local finish: exact coordinate ascent on the few contacts a Newton step leaves
# ---------------------------------------------------------------------------

@njit(cache=True)
def _violation(F, g, c):
    """|P(g)_c| under F ≥ 0: |g_c| on a loaded contact, max(g_c, 0) at F_c = 0."""
    return abs(g[c]) if F[c] > 0.0 else max(g[c], 0.0)


@njit(cache=True)
def _coordinate_max(offsets, entry_contact, c_ent, entry_bubble, G, gofs, radii, F, g, c,
                    rs):
    """Maximiser of Π* along F_c alone, the other forces fixed, and ΔF to it.

    Along F_c = t the gradient is h(t) = Σ_{e∈c} R_e s(t/R_e) + a t + h(0), a = −Σ G between
    the contact's own two entries (a self-image contact; 0 otherwise), decreasing in t:
    the root when h(0) > 0 (:func:`restart_force`, the restart's exact 1-D maximisation),
    else the bound t = 0."""
    nr, a = _one_contact_terms(offsets, entry_contact, c_ent, entry_bubble, G, gofs, radii,
                               c, rs)
    own = 0.0
    for q in range(nr):
        own += rs[q] * s(F[c] / rs[q])
    h0 = g[c] - own - a * F[c]
    t = restart_force(rs, nr, a, h0) if h0 > 0.0 else 0.0
    return t - F[c]


@njit(cache=True)
def _counts_above(F, g, tol, target):
    """How many contacts have |P(g)_c| ≥ tol, and how many ≥ target, in one pass."""
    n_tol = 0
    n_target = 0
    for c in range(F.shape[0]):
        v = _violation(F, g, c)
        if not (v < tol):
            n_tol += 1
        if not (v < target):
            n_target += 1
    return n_tol, n_target


@njit(cache=True)
def _local_finish(offsets, entry_contact, c_ent, entry_bubble, G, gofs, radii, F, g, target,
                  max_updates, touched):
    """Drive every |P(g)_c| below ``target`` by exact coordinate ascent on Π*, starting
    from the contacts above it (Gauss-Seidel with a work queue). Returns (updates, n):
    updates = −1 when ``max_updates`` ran out first (F and g are still valid then: every
    update raises Π*, a concave function, so the global iteration can go on from there).

    Moving F_c by ΔF changes x of every other entry e' of its bubbles by −G_e'e ΔF/R_b
    (eq. interactionlaw), so g of their contacts by −G_e'e ΔF; those above ``target``
    join the queue. g is kept up to date incrementally. ``touched`` (N,) int32: on return
    touched[:n] lists the n bubbles whose forces changed (n is the second value returned),
    all the caller has to evaluate again (:func:`_evaluate_bubbles`)."""
    m = F.shape[0]
    queue = np.empty(m, dtype=np.int32)
    queued = np.zeros(m, dtype=np.bool_)
    head = 0
    n = 0
    for c in range(m):
        if _violation(F, g, c) > target:
            queue[n] = c
            queued[c] = True
            n += 1
    rs = np.empty(2)
    updates = 0
    nt = 0
    seen = np.zeros(offsets.shape[0] - 1, dtype=np.bool_)
    while n > 0:
        c = queue[head]
        head = head + 1 if head + 1 < m else 0
        n -= 1
        queued[c] = False
        if not (_violation(F, g, c) > target):
            continue
        if updates >= max_updates:
            return -1, nt
        updates += 1
        dF = _coordinate_max(offsets, entry_contact, c_ent, entry_bubble, G, gofs, radii, F,
                             g, c, rs)
        Fold = F[c]
        Fnew = Fold + dF
        if Fnew < 0.0:
            Fnew = 0.0
        F[c] = Fnew
        dF = Fnew - Fold
        if dF == 0.0:
            continue
        for q in range(2):
            e = c_ent[c, q]
            if e < 0:
                continue
            b = entry_bubble[e]
            if not seen[b]:
                seen[b] = True
                touched[nt] = b
                nt += 1
            R = radii[b]
            g[c] += R * (s(Fnew / R) - s(Fold / R))
            lo = offsets[b]
            k = offsets[b + 1] - lo
            i = e - lo
            base = gofs[b]
            for j in range(k):
                if j == i:
                    continue
                c2 = entry_contact[lo + j]
                g[c2] -= G[base + _pk(i, j, k)] * dF
                if c2 != c and not queued[c2] and _violation(F, g, c2) > target:
                    tail = head + n
                    queue[tail if tail < m else tail - m] = c2
                    queued[c2] = True
                    n += 1
    return updates, nt


# ---------------------------------------------------------------------------
# the solver
# ---------------------------------------------------------------------------

@njit(cache=True, inline="always", fastmath=FAST)
def _terms_of_bubble(b, offsets, entry_contact, G, gofs, radii, F, xe, pot, hd, acc, fl):
    """x_e, hd_e of bubble b's entries and pot[b] = R_b² Φ_b (:func:`_bubble_terms`), hd
    holding ln(f_e/Λ) on entry (:func:`_log_forces`); ``acc``, ``fl``: work buffers of
    length ≥ k_b."""
    lo = offsets[b]
    k = offsets[b + 1] - lo
    R = radii[b]
    base = gofs[b]
    for j in range(k):
        fl[j] = F[entry_contact[lo + j]]
        acc[j] = 0.0
    _packed_symv(G, base, k, fl, 0, acc)
    tot = 0.0
    for i in range(k):
        fi = fl[i] / R
        a = acc[i] / R
        if fi > 0.0:
            L = log_over_lambda(fi, hd[lo + i])             # hd: ln(f/Λ) from _log_forces
            si, dsi, phii = s_terms_of_log(fi, L)
            xe[lo + i] = si - a
            hd[lo + i] = dsi
            tot += phii - 0.5 * fi * a
        else:
            xe[lo + i] = -a
            hd[lo + i] = -1e300
    pot[b] = R * R * tot


@njit(cache=True, parallel=True, fastmath=FAST)
def _bubble_terms(offsets, entry_contact, G, gofs, radii, F, xe, pot, hd):
    """One pass per bubble: x_e = s(f_e) − Σ_e' G_ee' f_e' (eq. interactionlaw),
    R_b² Φ_b = R_b² [Σ_e φ(f_e) − ½ Σ_e f_e Σ_e' G_ee' f_e'] (the potential whose gradient is x)
    and the Hessian diagonal hd_e = s'(f_e) (−1e300 at f = 0, as :func:`_hessian_diagonal`),
    s, s' and φ from one logarithm per entry (:func:`s_terms_of_log`), the logarithms of
    each chunk's entries taken first in one vectorised pass (:func:`_log_forces`). G·F in
    column order into a local buffer, as :func:`_neg_hess_entries`."""
    nb = offsets.shape[0] - 1
    kmax = _max_block(offsets)
    nchunk = min(nb, 16)
    for t in prange(nchunk):
        acc = np.empty(kmax)
        fl = np.empty(kmax)
        xf = np.empty(GREEN_BLOCK)
        kf = np.empty(GREEN_BLOCK)
        b0 = t * nb // nchunk
        b1 = (t + 1) * nb // nchunk
        _log_forces(offsets, entry_contact, radii, F, b0, b1, hd, xf, kf)
        for b in range(b0, b1):
            _terms_of_bubble(b, offsets, entry_contact, G, gofs, radii, F, xe, pot, hd, acc,
                             fl)


@njit(cache=True, fastmath=FAST)
def _terms_of_bubbles(offsets, entry_contact, G, gofs, radii, F, xe, pot, hd, bubbles, nsel):
    """:func:`_terms_of_bubble` for bubbles[:nsel], in turn (compiled as :func:`_bubble_terms`
    is, so each bubble's terms have the same bits)."""
    kmax = _max_block(offsets)
    acc = np.empty(kmax)
    fl = np.empty(kmax)
    xf = np.empty(GREEN_BLOCK)
    kf = np.empty(GREEN_BLOCK)
    for q in range(nsel):
        b = bubbles[q]
        _log_forces(offsets, entry_contact, radii, F, b, b + 1, hd, xf, kf)
        _terms_of_bubble(b, offsets, entry_contact, G, gofs, radii, F, xe, pot, hd,
                         acc, fl)


@njit(cache=True)
def _evaluate_bubbles(offsets, entry_contact, c_ent, entry_bubble, G, gofs, radii, F, gaps,
                      xe, g, pot, hd, bubbles, nsel):
    """:func:`_evaluate` after F changed only on contacts of ``bubbles[:nsel]``: x, hd and
    R_b² Φ_b of those bubbles, g of their contacts, and Π* (x_e depends only on the forces
    of its own bubble's entries, so no other term can have changed; the result has the
    bits of a full evaluation)."""
    _terms_of_bubbles(offsets, entry_contact, G, gofs, radii, F, xe, pot, hd, bubbles, nsel)
    for q in range(nsel):
        b = bubbles[q]
        for e in range(offsets[b], offsets[b + 1]):
            c = entry_contact[e]
            g[c] = _contact_gradient(c_ent, entry_bubble, radii, xe, gaps, c)
    return _energy_sum(F, gaps, pot)


@njit(cache=True)
def _energy_sum(F, gaps, pot):
    """Π* = Σ_b R_b² Φ_b − Σ_c F_c δ_c (in index order)."""
    tot = 0.0
    for b in range(pot.shape[0]):
        tot += pot[b]
    for c in range(F.shape[0]):
        tot -= F[c] * gaps[c]
    return tot


@njit(cache=True)
def _evaluate(offsets, entry_contact, c_ent, entry_bubble, G, gofs, radii, F, gaps, xe, g,
              pot, hd):
    """Π*(F) = Σ_b R_b² Φ_b − Σ_c F_c δ_c, filling x per entry, g = ∇Π*, R_b² Φ_b and the
    Hessian diagonal hd."""
    _bubble_terms(offsets, entry_contact, G, gofs, radii, F, xe, pot, hd)
    _gather_gradient(c_ent, entry_bubble, radii, xe, gaps, g)
    return _energy_sum(F, gaps, pot)


@njit(cache=True)
def _arc_search(offsets, entry_contact, c_ent, entry_bubble, G, gofs, radii, F, gaps, g, d,
                psi0, pg0, xe, pot, hd):
    """Armijo backtracking along the projected arc P(F + t d). Returns (accepted, Π*).

    Each trial Ft is evaluated in place into (xe, g, pot, hd): on acceptance F becomes Ft and
    they hold its evaluation (the common case costs no copies); when every trial fails F is
    kept and they are restored by one evaluation at F. The trial point and the gradient at
    F are allocated here, after CG has returned its work arrays, so they do not add to the
    solve's peak memory.

    Near the solution the gain g·ΔF falls below the round-off of Π* (1e-13 |Π*|); a step
    is then accepted when Π* did not drop beyond round-off AND the projected gradient
    decreased (pg0 → smaller), so the iteration cannot cycle.
    """
    m = F.shape[0]
    Ft = np.empty(m)
    g0 = g.copy()
    t = 1.0
    noise = 1e-13 * (1.0 + abs(psi0))
    for _ls in range(80):
        gain = 0.0
        for c in range(m):
            v = F[c] + t * d[c]
            Ft[c] = v if v > 0.0 else 0.0
            gain += g0[c] * (Ft[c] - F[c])
        psi = _evaluate(offsets, entry_contact, c_ent, entry_bubble, G, gofs, radii, Ft, gaps,
                        xe, g, pot, hd)
        accept = False
        if gain < noise:
            # round-off regime: Π* cannot resolve the gain; the projected gradient must fall
            if pg0 > 0.0 and psi >= psi0 - noise:
                accept = projected_gradient_norm(Ft, g) < (1.0 - 1e-3) * pg0
        else:
            accept = psi >= psi0 + 1e-4 * gain
        if accept:
            F[:] = Ft
            return True, psi
        t *= 0.5
    _evaluate(offsets, entry_contact, c_ent, entry_bubble, G, gofs, radii, F, gaps, xe, g, pot,
              hd)
    return False, psi0


@njit(cache=True)
def _cg_forcing(pg, tol, cg_rtol):
    """Relative CG tolerance of one inexact Newton step (Eisenstat–Walker-like).

    η = min(1e-2, pg) gives quadratic convergence and lands far below a tight ``tol``
    (the default 1e-13 R̄ is near round-off, and Newton on the outer problem needs the
    forces to ~1e-15). A loose ``tol`` (> 1e-11: FIRE far from equilibrium) is met in one
    step with η = 0.05 tol/pg, so CG stops there instead (fewer iterations per step).
    """
    eta = pg
    if tol > 1e-11 and pg > 0.0:
        eta = max(pg, 0.05 * tol / pg)
    return max(cg_rtol, min(ETA_MAX, eta))


@njit(cache=True)
def _final_status(offsets, entry_contact, G, hd, gofs, F, free, shifts, kmax):
    """(status, bubble) at a converged F: (OK, −1), or (NOT_DEFINITE, the first bubble
    whose ∇²Φ_b on its loaded contacts is not negative definite: no solution there).
    ``free`` becomes the loaded set F > 0."""
    for c in range(F.shape[0]):
        free[c] = F[c] > 0.0
    bad = _definite_shifts(offsets, entry_contact, G, hd, gofs, free, shifts, kmax)
    return (NOT_DEFINITE if bad >= 0 else OK), bad


@njit(cache=True)
def solve_kernel(offsets, entry_contact, entry_bubble, rows, index, sign, c_ent, radii,
                 gaps, F, tol, maxiter, cg_rtol, xe, pot):
    """Maximise Π* under F ≥ 0 (see module docstring). ``F`` is the warm start, in place.

    Entry directions from (rows, index, sign) (:func:`_direction`). On return ``xe`` (E,) holds x of every entry and ``pot`` (N,) R_b² Φ_b at the final F.
    Returns (status, iterations, bad_bubble, cg_iterations_total, cos_max), cos_max the
    largest cos θ between two entries of one bubble (see :func:`green_blocks`).
    status: OK, MAXITER, NOT_DEFINITE (∇²Φ_b of bubble bad_bubble is not negative
    definite on its loaded contacts at the solution) or RUNAWAY (forces past the
    turning point: no bounded maximiser, i.e. no solution within the model).
    """
    m = F.shape[0]
    ne = entry_contact.shape[0]
    nb = offsets.shape[0] - 1
    gofs, G, cmax = green_blocks(offsets, rows, index, sign)
    cos_max = -1.0
    for b in range(nb):
        cos_max = max(cos_max, cmax[b])
    kmax = _max_block(offsets)
    g = np.empty(m)
    d = np.zeros(m)
    free = np.zeros(m, dtype=np.bool_)
    shifts = np.zeros(nb)
    hd = np.empty(ne)
    count = np.zeros(nb, dtype=np.int32)
    rmax = 0.0
    for b in range(nb):
        rmax = max(rmax, radii[b])
    cg_total = 0
    for c in range(m):
        if not (F[c] > 0.0):
            F[c] = 0.0
    psi = _evaluate(offsets, entry_contact, c_ent, entry_bubble, G, gofs, radii, F, gaps, xe,
                    g, pot, hd)
    for it in range(maxiter):
        # 1. restart the unloaded contacts that ask for load (damped: Π* increases)
        # (d, free until CG fills it, holds the restarted point)
        if _restart_damped(offsets, entry_contact, entry_bubble, G, gofs, radii, F, g,
                           c_ent, d, count) > 0:
            psi = _evaluate(offsets, entry_contact, c_ent, entry_bubble, G, gofs, radii, d,
                            gaps, xe, g, pot, hd)
            F[:] = d
        pg = projected_gradient_norm(F, g)
        if pg < tol:
            status, bad = _final_status(offsets, entry_contact, G, hd, gofs, F, free, shifts,
                                        kmax)
            return status, it, bad, cg_total, cos_max
        # 2. ε-active set: loaded contacts about to unload go straight to zero
        eps = min(1e-6 * rmax, 10.0 * pg)
        for c in range(m):
            free[c] = F[c] > 0.0 and not (F[c] <= eps and g[c] < 0.0)
        # Newton direction (inexact): loose CG far from the solution and when tol is loose. CG runs
        # on −H_FF itself; as long as it meets only positive curvature every iterate is an
        # ascent direction (g·d = Σ α_i r_i·z_i > 0, as in Steihaug's truncated CG), so the
        # per-bubble shifts (a Cholesky per bubble) are computed only when it does not
        eta = _cg_forcing(pg, tol, cg_rtol)
        shifts[:] = 0.0
        ncg = pcg(offsets, entry_contact, c_ent, entry_bubble, G, gofs, hd, shifts, free, g,
                  d, eta, 4 * m + 50)
        if ncg < 0:
            cg_total -= ncg
            _definite_shifts(offsets, entry_contact, G, hd, gofs, free, shifts, kmax)
            ncg = pcg(offsets, entry_contact, c_ent, entry_bubble, G, gofs, hd, shifts, free,
                      g, d, eta, 4 * m + 50)
        if ncg < 0:
            # negative curvature despite the shifts (round-off): fall back to the
            # diagonally scaled gradient, still an ascent direction
            for c in range(m):
                d[c] = g[c] * 1e-3 if free[c] else 0.0
            ncg = -ncg
        cg_total += ncg
        for c in range(m):              # d holds CG's solution on the free set, 0 elsewhere
            if not free[c] and F[c] > 0.0:
                d[c] = -F[c]
        ok, psi_t = _arc_search(offsets, entry_contact, c_ent, entry_bubble, G, gofs, radii, F,
                                gaps, g, d, psi, pg, xe, pot, hd)
        if not ok:
            # the Newton step acts on loaded contacts only; unloaded contacts that ask for
            # load (g > 0 at F = 0: e.g. reached by the bulge of a contact just restarted)
            # are started by the next iteration's restart, which always gains
            asking = False
            for c in range(m):
                if F[c] <= 0.0 and g[c] > 0.0:
                    asking = True
                    break
            if asking:
                continue
            # no ascent possible in floating point: stationary to round-off?
            if pg < 1e3 * tol:
                status, bad = _final_status(offsets, entry_contact, G, hd, gofs, F, free,
                                            shifts, kmax)
                return status, it, bad, cg_total, cos_max
            return MAXITER, it, -1, cg_total, cos_max
        psi = psi_t                     # F, xe, g, pot, hd: the accepted trial and its evaluation
        # runaway past the turning point: the maximiser is unbounded
        for b in range(nb):
            for e in range(offsets[b], offsets[b + 1]):
                if F[entry_contact[e]] > 50.0 * F_TURN * radii[b]:
                    return RUNAWAY, it, b, cg_total, cos_max
        # a Newton step leaves only a few contacts above tol: finish them locally
        # (when at most a fraction of the contacts is above the finish's target)
        nv, na = _counts_above(F, g, tol, LOCAL_TARGET * tol)
        if 0 < nv and na <= LOCAL_MAX_FRACTION * m:
            _u, nt = _local_finish(offsets, entry_contact, c_ent, entry_bubble, G, gofs,
                                   radii, F, g, LOCAL_TARGET * tol,
                                   LOCAL_UPDATES_PER_CONTACT * na + 1024, count)
            psi = _evaluate_bubbles(offsets, entry_contact, c_ent, entry_bubble, G, gofs,
                                    radii, F, gaps, xe, g, pot, hd, count, nt)
            if projected_gradient_norm(F, g) < tol:
                status, bad = _final_status(offsets, entry_contact, G, hd, gofs, F, free,
                                            shifts, kmax)
                return status, it + 1, bad, cg_total, cos_max
    return MAXITER, maxiter, -1, cg_total, cos_max


@njit(cache=True)
def contact_entries(offsets, entry_contact, m):
    """(m, 2) table of the entries of each contact (−1 where a contact has one entry) and
    the bubble of each entry, int32 (entries and bubbles are counted far below 2³¹)."""
    c_ent = -np.ones((m, 2), dtype=np.int32)
    nb = offsets.shape[0] - 1
    entry_bubble = np.empty(entry_contact.shape[0], dtype=np.int32)
    for b in range(nb):
        for e in range(offsets[b], offsets[b + 1]):
            entry_bubble[e] = b
            c = entry_contact[e]
            if c_ent[c, 0] < 0:
                c_ent[c, 0] = e
            else:
                c_ent[c, 1] = e
    return c_ent, entry_bubble


@njit(cache=True)
def close_loaded_pair(offsets, entry_contact, rows, index, sign, F, cos_min):
    """First (bubble, entry i, entry j, cos) of two LOADED contacts closer than the limit."""
    nb = offsets.shape[0] - 1
    for b in range(nb):
        lo = offsets[b]
        hi = offsets[b + 1]
        for i in range(lo, hi):
            if not (F[entry_contact[i]] > 0.0):
                continue
            u0, u1, u2 = _direction(rows, index, sign, i)
            for j in range(i + 1, hi):
                if not (F[entry_contact[j]] > 0.0):
                    continue
                v0, v1, v2 = _direction(rows, index, sign, j)
                c = u0 * v0 + u1 * v1 + u2 * v2
                if c > cos_min:
                    return b, i, j, c
    return -1, -1, -1, 1.0


# ---------------------------------------------------------------------------
# Python API
# ---------------------------------------------------------------------------

@dataclass
class InnerSolution:
    """Result of :func:`solve_contact_forces`.

    forces (m,) F_c ≥ 0 in γR0; x_entries (E,) x of each bubble-side entry (units of that
    bubble's radius); bubble_energy (N,) R_b² E_b in γR0²; energy U = Σ bubble_energy;
    iterations (Newton), cg_iterations (total CG iterations).
    """

    forces: np.ndarray
    x_entries: np.ndarray
    bubble_energy: np.ndarray
    energy: float
    iterations: int
    cg_iterations: int


@dataclass
class InnerProblem:
    """The CSR description of a packing's contacts for the inner solve.

    radii (N,); offsets (N+1,); entry_contact (E,); gaps (m,) δ_c; the unit direction of
    each entry from its bubble's centre toward the contact, given either as ``entry_dir``
    (E, 3) or, as the engine does, by the contacts' normals ``contact_normal`` (m, 3) and
    ``entry_sign`` (E,) (+1 on a contact's bubble a, −1 on its b: the direction is
    sign · normal, and no (E, 3) copy is kept; :meth:`directions` builds one on demand).
    Derived: c_ent, entry_bubble (:func:`contact_entries`, unless the caller built them
    with its CSR, as the engine does). Index arrays are held as int32, offsets as int64.
    """

    radii: np.ndarray
    offsets: np.ndarray
    entry_contact: np.ndarray
    entry_dir: np.ndarray | None
    gaps: np.ndarray
    contact_normal: np.ndarray | None = None
    entry_sign: np.ndarray | None = None
    c_ent: np.ndarray | None = None
    entry_bubble: np.ndarray | None = None

    def __post_init__(self):
        self.radii = np.ascontiguousarray(self.radii, dtype=np.float64)
        self.offsets = np.ascontiguousarray(self.offsets, dtype=np.int64)
        self.entry_contact = np.ascontiguousarray(self.entry_contact, dtype=np.int32)
        self.gaps = np.ascontiguousarray(self.gaps, dtype=np.float64)
        n_entries = self.entry_contact.shape[0]
        if self.entry_dir is not None:
            self.entry_dir = np.ascontiguousarray(np.reshape(self.entry_dir, (-1, 3)),
                                                  dtype=np.float64)
            self._rows = self.entry_dir
            self._index = np.arange(n_entries, dtype=np.int32)
            self._sign = np.ones(n_entries, dtype=np.int8)
        elif self.contact_normal is not None and self.entry_sign is not None:
            self.contact_normal = np.ascontiguousarray(
                np.reshape(self.contact_normal, (-1, 3)), dtype=np.float64)
            self.entry_sign = np.ascontiguousarray(self.entry_sign, dtype=np.int8)
            self._rows = self.contact_normal
            self._index = self.entry_contact
            self._sign = self.entry_sign
        else:
            raise InputError("InnerProblem needs entry_dir (E, 3), or contact_normal (m, 3) "
                             "and entry_sign (E,)")
        if self.c_ent is None or self.entry_bubble is None:
            self.c_ent, self.entry_bubble = contact_entries(self.offsets, self.entry_contact,
                                                            self.gaps.shape[0])

    @property
    def direction_arrays(self) -> tuple:
        """(rows, index, sign): entry e points along sign[e] · rows[index[e]]."""
        return self._rows, self._index, self._sign

    def directions(self) -> np.ndarray:
        """(E, 3) unit direction of every entry (a copy where only normals are kept)."""
        if self.entry_dir is not None:
            return self.entry_dir
        return self._sign[:, None] * self._rows[self._index]

    @property
    def n_contacts(self) -> int:
        return int(self.gaps.shape[0])

    def global_contacts_of(self, bubble: int) -> tuple[int, ...]:
        lo, hi = self.offsets[bubble], self.offsets[bubble + 1]
        return tuple(int(c) for c in self.entry_contact[lo:hi])


def solve_contact_forces(problem: InnerProblem, F0=None, *, tol: float | None = None,
                         maxiter: int = 200, cg_rtol: float = 1e-10) -> InnerSolution:
    """All contact forces of a packing at fixed centroids (Morse-Witten, PHYSICS.md).

    ``F0`` warm start (m,) in γR0 (default zeros). ``tol``: projected-gradient tolerance,
    a length (default 1e-13 · max R). Raises ModelValidityError (naming the bubble and its
    global contact indices) when no solution exists within the model, ContactGeometryError
    when two loaded contacts of one bubble are closer than MIN_CONTACT_ANGLE_DEG (15°),
    ConvergenceError when the iteration budget runs out.
    """
    p = problem
    m = p.n_contacts
    F = np.zeros(m) if F0 is None else np.array(F0, dtype=np.float64).reshape(m)
    F[~np.isfinite(F)] = 0.0
    if tol is None:
        tol = 1e-13 * (float(p.radii.max()) if p.radii.size else 1.0)
    if m == 0:
        return InnerSolution(F, np.zeros(0), np.zeros(p.radii.shape[0]), 0.0, 0, 0)
    xe = np.empty(p.entry_contact.shape[0])
    pot = np.zeros(p.radii.shape[0])
    status, its, bad, ncg, cos_max = solve_kernel(p.offsets, p.entry_contact, p.entry_bubble,
                                                  *p.direction_arrays, p.c_ent, p.radii,
                                                  p.gaps, F, tol, maxiter, cg_rtol, xe, pot)
    if cos_max > _COS_MIN_ANGLE:
        _check_geometry(p, F)          # some bubble has two entries closer than the limit
    if status in (NOT_DEFINITE, RUNAWAY):
        contacts = tuple(c for c in p.global_contacts_of(bad) if F[c] > 0.0)
        f_b = F[list(contacts)] / p.radii[bad] if contacts else np.zeros(0)
        why = ("∇²Φ is not negative definite on its loaded contacts" if status == NOT_DEFINITE
               else "its forces run away past the turning point of the Morse-Witten law")
        raise ModelValidityError(
            f"bubble {bad}: {why} (contacts {contacts}, f = "
            f"{np.array2string(f_b, precision=4)}): the inner problem has no solution "
            f"within the model's validity", bubble=int(bad), contacts=contacts)
    if status == MAXITER:
        # An iteration that ends where Π* is not concave has crept toward a saddle (e.g. a
        # bubble squeezed between plates to x ≈ −0.7: a stationary point exists, but no
        # maximiser within the model): that is the model having no solution, named by
        # bubble, not a budget problem (it used to surface as an anonymous ConvergenceError).
        bad = _first_indefinite_bubble(p, F)
        if bad >= 0:
            contacts = tuple(c for c in p.global_contacts_of(bad) if F[c] > 0.0)
            f_b = F[list(contacts)] / p.radii[bad]
            raise ModelValidityError(
                f"bubble {bad}: ∇²Φ is not negative definite on its loaded contacts after "
                f"{maxiter} iterations (contacts {contacts}, f = "
                f"{np.array2string(f_b, precision=4)}): the inner problem has no solution "
                f"within the model's validity", bubble=int(bad), contacts=contacts)
        worst = _worst_bubble(p, F, xe)
        raise ConvergenceError(f"inner contact-force solve did not converge in {maxiter} "
                               f"Newton iterations ({m} contacts; largest projected gradient "
                               f"at bubble {worst})")
    return _energies(p, F, xe, pot, int(its), int(ncg))


def _first_indefinite_bubble(p: InnerProblem, F) -> int:
    """First bubble whose ∇²Φ_b on its loaded contacts is not negative definite (−1: none)."""
    gofs, G, _ = green_blocks(p.offsets, *p.direction_arrays)
    hd = np.empty(p.entry_contact.shape[0])
    _hessian_diagonal(p.offsets, p.entry_contact, p.radii, F, hd)
    nb = p.radii.shape[0]
    kmax = max(1, int(np.diff(p.offsets).max())) if nb else 1
    return int(_definite_shifts(p.offsets, p.entry_contact, G, hd, gofs, F > 0.0, np.zeros(nb),
                                kmax))


def _worst_bubble(p: InnerProblem, F, xe) -> int:
    """Bubble holding the contact with the largest projected gradient |P(g)_c| at F."""
    g = np.bincount(p.entry_contact, weights=p.radii[p.entry_bubble] * xe,
                    minlength=p.n_contacts) - p.gaps
    pg = np.abs(np.where(F > 0.0, g, np.maximum(g, 0.0)))
    c = int(np.argmax(pg))
    return int(p.entry_bubble[p.c_ent[c, 0]])


@njit(cache=True)
def _bubble_energies(offsets, entry_contact, radii, F, xe, pot):
    """R_b² E_b = R_b² Φ_b − Σ_e F_e R_b x_e per bubble (PHYSICS.md: E = Φ − f·x)."""
    nb = offsets.shape[0] - 1
    be = np.empty(nb)
    for b in range(nb):
        fx = 0.0
        for e in range(offsets[b], offsets[b + 1]):
            fx += F[entry_contact[e]] * xe[e]
        be[b] = pot[b] - radii[b] * fx
    return be


def _energies(p: InnerProblem, F, xe, pot, its, ncg) -> InnerSolution:
    """Per-bubble energies R_b² E_b = R_b² Φ_b − Σ_e F_e R_b x_e."""
    be = _bubble_energies(p.offsets, p.entry_contact, p.radii, F, xe, pot)
    return InnerSolution(F, xe, be, float(be.sum()), its, ncg)


def _check_geometry(p: InnerProblem, F) -> None:
    b, i, j, c = close_loaded_pair(p.offsets, p.entry_contact, *p.direction_arrays, F,
                                   _COS_MIN_ANGLE)
    if b >= 0:
        ang = math.degrees(math.acos(min(1.0, max(-1.0, c))))
        ci, cj = int(p.entry_contact[i]), int(p.entry_contact[j])
        raise ContactGeometryError(
            f"bubble {b}: loaded contacts {ci} and {cj} are {ang:.3g}° apart; the "
            f"Morse-Witten Green's function diverges as θ → 0 and directions closer than "
            f"{MIN_CONTACT_ANGLE_DEG}° are not allowed (MIN_CONTACT_ANGLE_DEG)",
            bubble=int(b), contacts=(ci, cj), angle_deg=ang)
