r"""A contact-stiffness preconditioner for the L-BFGS outer relaxation.

L-BFGS (:mod:`mwsim.engine.lbfgs`) starts its two-loop recursion from H₀; with H₀ = γ I
every bubble is treated alike, whatever its contacts. Here H₀ = γ P with

    P ≈ (K + M)⁻¹,      K = Σ_c k_c n_c n_cᵀ   (3N × 3N, over loaded contacts),
    M = diag(μ_b) (each bubble's μ_b on its three rows),

K the stiffness matrix of the contact network: contact c between bubbles a and b with
unit normal n_c and normal stiffness k_c = −dF_c/dδ_c ≥ 0 adds k_c n nᵀ to the (a, a) and
(b, b) blocks and −k_c n nᵀ to (a, b) and (b, a); a wall contact only to (a, a); a
contact of a bubble with its own periodic image moves neither side relative to the
other and adds nothing. K resists motion along contact normals only, so its soft
directions (sliding, rattlers, the collective modes of a rearrangement) are those that
L-BFGS with a scalar H₀ crawls along; P amplifies them.

* Morse-Witten: k_c = 1 / (−s'(f_a) − s'(f_b)) (walls: 1 / (−s'(f_a))), f = F_c / R, the
  stiffness of the flat film R_a x_a + R_b x_b = δ_c of eq. interactionlaw with the other
  contacts' Green coupling left out (it is what makes the outer problem many-body; P need
  only be close). Pairwise laws: k_c = −dF/dd of the law.
* μ = MU_FRACTION · mean k_c regularises the soft directions instead of inverting them:
  much smaller μ lets P stretch near-null directions without bound, much larger μ turns
  P back into a scalar (docs/engine.md "The stiffness preconditioner").
* μ_b = μ (1 + max(0, MU_COORDINATION − z_b)), z_b the loaded contacts of bubble b
  (walls included; MU_COORDINATION = 6, the isostatic mean of frictionless spheres): a
  bubble held by fewer contacts has soft directions of its own, along which P would
  stretch its residual by ~1/μ, and since every L-BFGS step is scaled so that its largest
  bubble displacement stays under the cap, those few bubbles would set the step of all
  the others. ``mu_coordination=0`` is the uniform μ.
* P is applied by block-Jacobi preconditioned conjugate gradients on K + M (SPD: μ_b > 0),
  to a relative residual of CG_RTOL = 0.2, matrix-free over the per-bubble contact
  lists: y_b = μ_b v_b + Σ_{e ∈ b} k_e n_e (n_e · (v_b − v_{o(e)})), o(e) the partner
  bubble (none for a wall); each iteration is three parallel passes over NCHUNK fixed
  blocks of bubbles, the same bits for any thread count (:func:`stiffness_pcg`). A looser
  CG resolves the soft modes, which P is there to amplify, last. A truncated
  CG iterate x_k from zero is the (K + M)-orthogonal projection of the exact solution onto
  the Krylov space, so vᵀ P v = x_kᵀ (K + M) x_k > 0: the steepest-descent fallback P r
  goes downhill; a two-loop direction that does not (p · r ≤ 0) drops the memory, as
  without P.
* γ = sᵀy / yᵀ P y from the newest pair (Nocedal & Wright eq. 7.20 with H₀ = P; one more
  application of P per step): scale-free, so P needs no absolute stiffness. P y and P q
  (the two-loop's vector) are one CG run with two right-hand sides
  (:meth:`StiffnessPreconditioner.apply_many`): each iteration's three parallel passes
  serve both, and each result has the bits of its own run.

P is rebuilt at every step from the last evaluation and held only between two
evaluations: it adds nothing to the peak memory, which is inside the inner solve.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from mwsim.engine.inner import GREEN_BLOCK, block_log, log_input, log_over_lambda
from mwsim.models.morse_witten import LAMBDA, s_prime

#: μ = MU_FRACTION × mean k_c over loaded contacts (module docstring)
MU_FRACTION = 0.1
#: μ_b = μ (1 + max(0, MU_COORDINATION − z_b)) for a bubble with z_b loaded contacts
MU_COORDINATION = 6
#: relative residual at which the CG application of P stops (module docstring)
CG_RTOL = 0.2
#: CG iterations at most per application
CG_MAXITER = 200


@njit(cache=True)
def film_compliance(F, a, b, radii):
    """dδ/dF = −s'(F/R_a) − s'(F/R_b) > 0 of a loaded flat film (eq. interactionlaw,
    R_a x_a + R_b x_b = δ, without the other contacts' Green coupling); a wall (b < 0):
    a's side only."""
    comp = -s_prime(F / radii[a])
    if b >= 0:
        comp -= s_prime(F / radii[b])
    return comp


#: fixed blocks of contacts over which :func:`mw_contact_stiffness` runs in parallel
STIFFNESS_CHUNKS = 16


@njit(cache=True, error_model="numpy")
def _stiffness_block(a, b, radii, F, lo, n, xa, xb, kf, la, lb, k):
    """k[c] for the contacts lo..lo+n−1, the logarithms of s'(F/R_a) and s'(F/R_b) in the
    vectorised passes of :func:`mwsim.engine.inner.block_log` (values not used, and
    ratios below the smallest normal number, which :func:`mwsim.engine.inner.
    log_over_lambda` takes from libm: 1 → 0)."""
    for j in range(n):
        c = lo + j
        f = F[c]
        bb = b[c]
        ok = f > 0.0 and a[c] != bb
        xa[j] = log_input((f / radii[a[c]]) / LAMBDA) if ok else 1.0
        xb[j] = log_input((f / radii[bb]) / LAMBDA) if ok and bb >= 0 else 1.0
    block_log(xa, kf, la, n)
    block_log(xb, kf, lb, n)
    for j in range(n):
        c = lo + j
        f = F[c]
        bb = b[c]
        if not (f > 0.0) or a[c] == bb:
            k[c] = 0.0
            continue
        comp = -(log_over_lambda(f / radii[a[c]], la[j]) + 1.0) / (4.0 * math.pi)  # −s'(F/R_a),
        if bb >= 0:                                                    # s' = (L + 1)/(4π)
            comp -= (log_over_lambda(f / radii[bb], lb[j]) + 1.0) / (4.0 * math.pi)
        k[c] = 1.0 / comp


@njit(cache=True, parallel=True)
def mw_contact_stiffness(a, b, radii, F):
    """k_c = 1 / :func:`film_compliance` per contact; 0 on unloaded contacts and on a
    bubble's contact with its own image (a == b). The logarithms in vectorised blocks
    (:func:`_stiffness_block`; a force below 2.2e-308 R Λ, whose f/Λ is not a normal
    number, takes libm's log instead)."""
    m = a.shape[0]
    k = np.zeros(m)
    for t in prange(STIFFNESS_CHUNKS):
        xa = np.empty(GREEN_BLOCK)
        xb = np.empty(GREEN_BLOCK)
        kf = np.empty(GREEN_BLOCK)
        la = np.empty(GREEN_BLOCK)
        lb = np.empty(GREEN_BLOCK)
        hi = (t + 1) * m // STIFFNESS_CHUNKS
        for lo in range(t * m // STIFFNESS_CHUNKS, hi, GREEN_BLOCK):
            _stiffness_block(a, b, radii, F, lo, min(GREEN_BLOCK, hi - lo), xa, xb, kf, la, lb,
                             k)
    return k


@njit(parallel=True)  # not cached (docs/numba-cache.md)
def _contact_weights(normal, k):
    """w_c = √k_c n_c (m, 3) of every contact, so that k_c n nᵀ = w wᵀ: one row per contact,
    shared by its two entries (24 B per contact instead of 48 per pair of entries)."""
    m = k.shape[0]
    w = np.empty((m, 3))
    for c in prange(m):
        sk = math.sqrt(k[c])
        w[c, 0] = sk * normal[c, 0]
        w[c, 1] = sk * normal[c, 1]
        w[c, 2] = sk * normal[c, 2]
    return w


@njit(cache=True, inline="always")
def _bubble_mu_of(offsets, entry_contact, k, i, mu, z_star):
    """μ_b = μ (1 + max(0, z* − z_b)), z_b the loaded entries (k > 0) of bubble b = i."""
    z = 0
    for e in range(offsets[i], offsets[i + 1]):
        if k[entry_contact[e]] > 0.0:
            z += 1
    return mu * (1.0 + max(0, z_star - z))


#: where the 3 × 3 symmetric block-Jacobi inverse D_b⁻¹ keeps entry (i, j) in its 6 values
#: per bubble: 00, 01, 02, 11, 12, 22
_SYM = ((0, 1, 2), (1, 3, 4), (2, 4, 5))


@njit(cache=True, inline="always")
def _invert_block(offsets, entry_contact, w, mu_i, i, inv):
    """inv[i] = (μ_i I + Σ_{e∈i} w_c w_cᵀ)⁻¹, c = c(e), the diagonal block of K + M
    (adjugate / det), its 6 distinct values in the order of _SYM."""
    d00 = d11 = d22 = mu_i
    d01 = d02 = d12 = 0.0
    for e in range(offsets[i], offsets[i + 1]):
        c = entry_contact[e]
        w0, w1, w2 = w[c, 0], w[c, 1], w[c, 2]
        d00 += w0 * w0
        d11 += w1 * w1
        d22 += w2 * w2
        d01 += w0 * w1
        d02 += w0 * w2
        d12 += w1 * w2
    c00 = d11 * d22 - d12 * d12
    c01 = d02 * d12 - d01 * d22
    c02 = d01 * d12 - d02 * d11
    c11 = d00 * d22 - d02 * d02
    c12 = d01 * d02 - d00 * d12
    c22 = d00 * d11 - d01 * d01
    det = d00 * c00 + d01 * c01 + d02 * c02
    s = 1.0 / det
    inv[i, 0] = c00 * s
    inv[i, 1] = c01 * s
    inv[i, 2] = c02 * s
    inv[i, 3] = c11 * s
    inv[i, 4] = c12 * s
    inv[i, 5] = c22 * s


@njit(cache=True, parallel=True)
def _build_blocks(offsets, a, b, entry_contact, entry_sign, normal, k, mu, z_star):
    """Everything P needs from one configuration: w per contact (:func:`_contact_weights`),
    then in one parallel pass over the bubbles each entry's partner o(e) (b on a's side, a
    on b's side, −1 for a wall), μ_b per bubble (:func:`_bubble_mu_of`) and, with μ > 0,
    the block-Jacobi inverses (N, 6) (:func:`_invert_block`; an empty (0, 6) array when
    μ = 0: nothing is loaded). Each bubble's entries are its own (the CSR), so the bubbles
    are independent. The mat-vec streams ``other`` in entry order and gathers w and the
    partners' v."""
    nb = offsets.shape[0] - 1
    ne = entry_contact.shape[0]
    w = _contact_weights(normal, k)
    other = np.empty(ne, dtype=np.int32)
    mub = np.empty(nb)
    inv = np.empty((nb if mu > 0.0 else 0, 6))
    for i in prange(nb):
        for e in range(offsets[i], offsets[i + 1]):
            c = entry_contact[e]
            other[e] = b[c] if entry_sign[e] > 0 else a[c]
        mub[i] = _bubble_mu_of(offsets, entry_contact, k, i, mu, z_star)
        if mu > 0.0:
            _invert_block(offsets, entry_contact, w, mub[i], i, inv)
    return other, w, mub, inv


#: fixed number of blocks of bubbles over which the CG's vector passes run in parallel:
#: each dot product is summed block by block in bubble order and the block sums in block
#: order (:func:`_ordered_sum`), so P v is the same for any thread count, bit for bit
NCHUNK = 16


@njit(cache=True)
def _ordered_sum(part):
    """Σ part in index order (a plain loop: ``part.sum()`` inside a parallel kernel becomes a
    parallel reduction whose rounding depends on the thread count)."""
    tot = 0.0
    for t in range(part.shape[0]):
        tot += part[t]
    return tot


@njit(cache=True, inline="always")
def _relative_normal(w0, w1, w2, j, v0, v1, v2, p):
    """w_e · (v_i − v_j) for an entry of bubble i whose partner is j (a wall, j < 0: w_e · v_i)."""
    if j >= 0:
        return w0 * (v0 - p[j, 0]) + w1 * (v1 - p[j, 1]) + w2 * (v2 - p[j, 2])
    return w0 * v0 + w1 * v1 + w2 * v2


@njit(parallel=True)  # not cached (docs/numba-cache.md)
def _matvec_dot(offsets, entry_contact, other, w, mu, p, q, p2, q2, two):
    """q = (K + M) p and p · q (and, with ``two``, q2 = (K + M) p2 and p2 · q2: both
    right-hand sides of one L-BFGS step share the pass over the contact lists), in one
    parallel pass over NCHUNK blocks of bubbles; p, q, p2, q2 (N, 3), ``mu`` (N,) the
    diagonal of M, w (m, 3) per contact. Row i: μ_i v_i +
    Σ_{e∈i} w_c (w_c · (v_i − v_{o(e)})), c = c(e) (a wall: w_c (w_c · v_i)), summed by one
    thread in entry order, so q does not depend on the thread count nor on ``two``."""
    nb = offsets.shape[0] - 1
    part = np.zeros(NCHUNK)
    part2 = np.zeros(NCHUNK)
    for t in prange(NCHUNK):
        acc = 0.0
        acc2 = 0.0
        for i in range(t * nb // NCHUNK, (t + 1) * nb // NCHUNK):
            v0, v1, v2 = p[i, 0], p[i, 1], p[i, 2]
            y0 = mu[i] * v0
            y1 = mu[i] * v1
            y2 = mu[i] * v2
            u0 = u1 = u2 = z0 = z1 = z2 = 0.0
            if two:
                u0, u1, u2 = p2[i, 0], p2[i, 1], p2[i, 2]
                z0 = mu[i] * u0
                z1 = mu[i] * u1
                z2 = mu[i] * u2
            for e in range(offsets[i], offsets[i + 1]):
                c = entry_contact[e]
                w0, w1, w2 = w[c, 0], w[c, 1], w[c, 2]
                j = other[e]
                d = _relative_normal(w0, w1, w2, j, v0, v1, v2, p)
                y0 += d * w0
                y1 += d * w1
                y2 += d * w2
                if two:
                    d = _relative_normal(w0, w1, w2, j, u0, u1, u2, p2)
                    z0 += d * w0
                    z1 += d * w1
                    z2 += d * w2
            q[i, 0] = y0
            q[i, 1] = y1
            q[i, 2] = y2
            acc += v0 * y0 + v1 * y1 + v2 * y2
            if two:
                q2[i, 0] = z0
                q2[i, 1] = z1
                q2[i, 2] = z2
                acc2 += u0 * z0 + u1 * z1 + u2 * z2
        part[t] = acc
        part2[t] = acc2
    return _ordered_sum(part), _ordered_sum(part2)



@njit(cache=True)
def _matvec_dot_entry(offsets, entry_contact, other, w, mu, p, q, p2, q2, two):
    """:func:`_matvec_dot` for calls from Python: a cached kernel around the uncached
    parallel one, which is compiled into it (docs/numba-cache.md)."""
    return _matvec_dot(offsets, entry_contact, other, w, mu, p, q, p2, q2, two)


@njit(cache=True, inline="always")
def _step_rows(inv, alpha, p, q, x, r, z, lo, hi):
    """x += α p, r −= α q, z = D⁻¹ r on bubbles lo..hi−1; returns their (r·r, r·z)."""
    rr = 0.0
    rz = 0.0
    for i in range(lo, hi):
        for d in range(3):
            x[i, d] += alpha * p[i, d]
            r[i, d] -= alpha * q[i, d]
        r0, r1, r2 = r[i, 0], r[i, 1], r[i, 2]
        for d in range(3):
            s0, s1, s2 = _SYM[d]
            zd = inv[i, s0] * r0 + inv[i, s1] * r1 + inv[i, s2] * r2
            z[i, d] = zd
            rr += r[i, d] * r[i, d]
            rz += zd * r[i, d]
    return rr, rz


@njit(parallel=True)  # not cached (docs/numba-cache.md)
def _step_and_precondition(inv, alpha, p, q, x, r, z, alpha2, p2, q2, x2, r2, z2, two):
    """x += α p, r −= α q, z = D⁻¹ r (block Jacobi) in one parallel pass, and the same for
    the second right-hand side with ``two``; returns (r·r, r·z, r2·r2, r2·z2)."""
    nb = inv.shape[0]
    part = np.zeros((4, NCHUNK))
    for t in prange(NCHUNK):
        lo = t * nb // NCHUNK
        hi = (t + 1) * nb // NCHUNK
        part[0, t], part[1, t] = _step_rows(inv, alpha, p, q, x, r, z, lo, hi)
        if two:
            part[2, t], part[3, t] = _step_rows(inv, alpha2, p2, q2, x2, r2, z2, lo, hi)
    return (_ordered_sum(part[0]), _ordered_sum(part[1]), _ordered_sum(part[2]),
            _ordered_sum(part[3]))


@njit(parallel=True)  # not cached (docs/numba-cache.md)
def _next_direction(z, beta, p, z2, beta2, p2, two):
    """p = z + β p (and p2 = z2 + β2 p2 with ``two``)."""
    for i in prange(p.shape[0]):
        for d in range(3):
            p[i, d] = z[i, d] + beta * p[i, d]
        if two:
            for d in range(3):
                p2[i, d] = z2[i, d] + beta2 * p2[i, d]


@njit(cache=True, inline="always")
def _cg_next(rr, r0, rz_new, rz, rtol):
    """(still running, β, r·z) of one right-hand side after an iteration: stopped once
    |r|² ≤ rtol² |r₀|², else β = r·z (new) / r·z (old)."""
    if rr <= rtol * rtol * r0:
        return False, 0.0, rz
    return True, rz_new / rz, rz_new


@njit(cache=True)
def stiffness_pcg(offsets, entry_contact, other, w, mu, inv, rhs, rhs2, rtol, maxiter):
    """x ≈ (K + M)⁻¹ rhs (and x2 for ``rhs2``, unless it is None) by block-Jacobi PCG
    from 0, each stopped at |r| ≤ rtol |rhs| (rhs, x: (N, 3)). Returns (x, iterations,
    x2, iterations2). Three parallel passes per iteration (the mat-vec with p·q; the
    update of x and r with D⁻¹ r, r·r and r·z; the new direction), shared by the two
    right-hand sides while both run (the L-BFGS step applies P to two vectors: one pass
    over the contact lists and one set of parallel launches instead of two), their sums
    taken over NCHUNK fixed blocks: the same bits for any thread count, and x the same
    bits with or without a second right-hand side."""
    nb = rhs.shape[0]
    x = np.zeros((nb, 3))
    r = rhs.copy()
    z = np.empty((nb, 3))
    q = np.empty((nb, 3))
    p = np.empty((nb, 3))
    has2 = rhs2 is not None
    n2 = nb if has2 else 0
    x2 = np.zeros((n2, 3))
    r2 = rhs2.copy() if has2 else np.zeros((0, 3))
    z2 = np.empty((n2, 3))
    q2 = np.empty((n2, 3))
    p2 = np.empty((n2, 3))
    r0, rz, r02, rz2 = _step_and_precondition(inv, 0.0, x, x, x, r, z,
                                              0.0, x2, x2, x2, r2, z2, has2)   # z = D⁻¹ r
    run1 = r0 != 0.0
    run2 = has2 and r02 != 0.0
    p[:] = z
    if run2:
        p2[:] = z2
    its = 0
    its2 = 0
    for it in range(maxiter):
        if not (run1 or run2):
            break
        if run1:
            pq, pq2 = _matvec_dot(offsets, entry_contact, other, w, mu, p, q, p2, q2, run2)
        else:
            pq2, _unused = _matvec_dot(offsets, entry_contact, other, w, mu, p2, q2, p, q,
                                       False)
        alpha = rz / pq if run1 else 0.0
        alpha2 = rz2 / pq2 if run2 else 0.0
        if run1:
            rr, rz_new, rr2, rz_new2 = _step_and_precondition(inv, alpha, p, q, x, r, z,
                                                              alpha2, p2, q2, x2, r2, z2,
                                                              run2)
        else:
            rr2, rz_new2, rr, rz_new = _step_and_precondition(inv, alpha2, p2, q2, x2, r2,
                                                              z2, 0.0, p, q, x, r, z, False)
        beta = beta2 = 0.0
        if run1:
            its = it + 1
            run1, beta, rz = _cg_next(rr, r0, rz_new, rz, rtol)
        if run2:
            its2 = it + 1
            run2, beta2, rz2 = _cg_next(rr2, r02, rz_new2, rz2, rtol)
        if run1:
            _next_direction(z, beta, p, z2, beta2, p2, run2)
        elif run2:
            _next_direction(z2, beta2, p2, z, beta, p, False)
    return x, its, x2, its2


class StiffnessPreconditioner:
    """P ≈ (K + M)⁻¹ over one configuration's loaded contacts (module docstring).

    ``offsets, entry_contact, entry_sign``: the per-bubble contact lists (an
    Evaluation's CSR); ``a, b``: the contacts' bubbles (b < 0: wall); ``normal`` (m, 3);
    ``k`` (m,) normal stiffness, 0 where a contact carries nothing; ``mu_coordination``:
    z* of μ_b = μ (1 + max(0, z* − z_b)) (0: μ_b = μ for every bubble). ``apply(v)`` for v
    of shape (N, 3) or (3N,) returns P v in the same shape; ``mu``: the base μ,
    ``mu_bubble`` (N,): μ_b; ``iterations``: CG iterations of all applications so far."""

    def __init__(self, offsets, entry_contact, entry_sign, a, b, normal, k,
                 mu_fraction: float = MU_FRACTION, rtol: float = CG_RTOL,
                 maxiter: int = CG_MAXITER, mu_coordination: int = MU_COORDINATION):
        self.offsets = np.ascontiguousarray(offsets, dtype=np.int64)
        k = np.ascontiguousarray(k, dtype=np.float64)
        loaded = k > 0.0
        self.mu = mu_fraction * float(k[loaded].mean()) if loaded.any() else 0.0
        self.entry_contact = np.ascontiguousarray(entry_contact)
        self.other, self.w, self.mu_bubble, inv = _build_blocks(
            self.offsets, np.ascontiguousarray(a), np.ascontiguousarray(b),
            self.entry_contact, np.ascontiguousarray(entry_sign),
            np.ascontiguousarray(normal, dtype=np.float64), k, self.mu, int(mu_coordination))
        self.inv = inv if self.mu > 0.0 else None
        self.rtol = float(rtol)
        self.maxiter = int(maxiter)
        self.iterations = 0

    @property
    def active(self) -> bool:
        """False when no contact is loaded (nothing to precondition: P = I then)."""
        return self.inv is not None

    def block_inverse(self, bubble: int) -> np.ndarray:
        """D_b⁻¹ (3, 3) of ``bubble``: the CG's block-Jacobi inverse of the diagonal block
        μ_b I + Σ_c k_c n nᵀ of K + M (1/γ), unpacked from its 6 stored values."""
        return self.inv[int(bubble)][np.asarray(_SYM)]

    def apply(self, v) -> np.ndarray:
        """P v for v of shape (N, 3) or (3N,), in that shape."""
        if not self.active:
            return np.array(v, dtype=np.float64)
        x, its, _x2, _its2 = stiffness_pcg(self.offsets, self.entry_contact, self.other,
                                           self.w, self.mu_bubble, self.inv, self._rhs(v),
                                           None, self.rtol, self.maxiter)
        self.iterations += int(its)
        return x.reshape(np.shape(v))

    def apply_many(self, v, v2) -> tuple:
        """(P v, P v2) in one CG run over shared passes (:func:`stiffness_pcg`), each the
        same bits as :meth:`apply` alone."""
        if not self.active:
            return np.array(v, dtype=np.float64), np.array(v2, dtype=np.float64)
        x, its, x2, its2 = stiffness_pcg(self.offsets, self.entry_contact, self.other,
                                         self.w, self.mu_bubble, self.inv, self._rhs(v),
                                         self._rhs(v2), self.rtol, self.maxiter)
        self.iterations += int(its) + int(its2)
        return x.reshape(np.shape(v)), x2.reshape(np.shape(v2))

    @staticmethod
    def _rhs(v):
        return np.ascontiguousarray(np.reshape(v, (-1, 3)), dtype=np.float64)

    def matvec(self, v) -> np.ndarray:
        """(K + M) v, for tests."""
        vv = self._rhs(v)
        y = np.empty_like(vv)
        _matvec_dot_entry(self.offsets, self.entry_contact, self.other, self.w,
                          self.mu_bubble, vv, y, vv, y, False)     # the CG's own kernel
        return y.reshape(np.shape(v))


def contact_stiffness(ev) -> np.ndarray:
    """Normal stiffness k_c ≥ 0 (γ) of every contact of an Evaluation, from its law
    (``ContactLaw.contact_stiffness``: Morse-Witten from its forces,
    :func:`mw_contact_stiffness`; pairwise laws −dF/dd, 0 where open)."""
    return ev.law.contact_stiffness(ev)


def preconditioner_for(ev, k=None, rtol: float = CG_RTOL) -> StiffnessPreconditioner:
    """P at the configuration of Evaluation ``ev`` (``k``: its :func:`contact_stiffness`,
    when the caller has it already), applied by CG to the relative residual ``rtol``."""
    cs = ev.contacts
    if k is None:
        k = contact_stiffness(ev)
    return StiffnessPreconditioner(ev.offsets, ev.entry_contact, ev.entry_sign, cs.a, cs.b,
                                   cs.normal, k, rtol=rtol)
