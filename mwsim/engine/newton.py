r"""Newton's method on the radial-force residual, with the implicit derivative of the inner solve.

Unknowns: the centroids X (3N). Residual (units γR0): r_b = −Σ_{e∈b} F_{c_e} u_e + F_buoy,b,
u_e the unit vector from bubble b toward the contact of its entry e.

Morse-Witten. On the loaded set A the inner problem says g_c(F, X) = Σ_{e∈c} R_b x_e − δ_c = 0.
Differentiating at fixed contact topology,

    H_AA dF_A + B dX = 0,          B = ∂g_A/∂X |_F,
    J dX = C dF_A + D dX,          C = ∂r/∂F_A, D = ∂r/∂X |_F,

so J = D − C H_AA⁻¹ B with H = Σ_b ∇²Φ_b (docs/energy.md; dF_A/dδ_A = H_AA⁻¹). The Newton
step solves the bordered sparse system ``[[H_AA, B], [C, D − μI]] [dF; dX] = [0; −r]`` (SuperLU via
scipy.sparse.linalg.spsolve) instead of forming H⁻¹. B holds −∂δ_c/∂X (= Σ_{e∈c} u_e on the
bubble of e) AND the terms of G(θ_ij) changing with the directions,
∂(R_b x_e)/∂X = −Σ_{e'} G'(cos θ_ee') F_e' ∂cos θ_ee'/∂X, so J is the exact Jacobian of the
radial residual (checked against finite differences in tests/test_engine_newton.py; the
paper's radial-force residual is the reference, the energy-gradient variant is not offered).
Directions to walls and to a bubble's own image do not depend on X.

Pairwise laws: J assembled directly, per contact K = k u uᵀ + (F/d)(I − u uᵀ), k = dF/dd.

Globalisation: Levenberg–Marquardt shift μ (start 1e-9; ×10 until every bubble's step is
≤ ``max_step`` and ‖r‖₂ decreases, ÷10 after a full step; it also removes the translation
null space of periodic scenes), with a short backtracking on ‖r‖₂. Topology (which contacts exist and are loaded)
is re-found at every trial point.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from mwsim.engine.inner import green_blocks, _hessian_blocks
from mwsim.models.morse_witten import green_dcos

log = logging.getLogger("mwsim.engine")

#: systems up to this size are solved densely (LAPACK); larger ones by SuperLU (pairwise)
#: or Newton–Krylov (Morse-Witten, :class:`KrylovSystem`).
DENSE_BELOW = 3000

_BLAS = {}


def single_threaded_blas():
    """Context limiting BLAS to one thread (threadpoolctl).

    The dense solves here are small to moderate; multithreaded OpenBLAS on a 2-core
    machine that is busy elsewhere (numba threads, other processes) can be hundreds of
    times slower than one thread on these small solves.
    """
    if "ctl" not in _BLAS:
        from threadpoolctl import ThreadpoolController
        _BLAS["ctl"] = ThreadpoolController()
    return _BLAS["ctl"].limit(limits=1, user_api="blas")


@njit(cache=True)
def _put_direction_terms(rows, cols, vals, n, row, col_partner, self_acc, scale, u, v, c):
    """∂/∂X of a unit direction v toward a partner: w_q = scale (u_q − c v_q) on the
    partner's coordinates (triplets at col_partner + q) and −w_q on the bubble's own,
    accumulated in ``self_acc`` (written once per row by the caller, so the matrix is
    assembled from fewer triplets). Returns the next free triplet index."""
    for q in range(3):
        w = scale * (u[q] - c * v[q])
        rows[n] = row
        cols[n] = col_partner + q
        vals[n] = w
        n += 1
        self_acc[q] -= w
    return n


@njit(cache=True)
def _mw_bordered(offsets, entry_contact, entry_dir, entry_partner, entry_dist, F, Gflat,
                 gofs, Hb, ia, nA, mu):
    """COO triplets of [[H_AA, B], [C, D − μI]] (see the module docstring); ``gofs`` are the
    offsets of Hb's full k_b × k_b blocks (inner._hessian_blocks), not G's packed ones."""
    nb = offsets.shape[0] - 1
    cap = 0
    for b in range(nb):
        # loaded entries bound every block: H k_A², direction terms 6 k_A², B, C, D 24 k_A
        kA = 0
        for e in range(offsets[b], offsets[b + 1]):
            if F[entry_contact[e]] > 0.0:
                kA += 1
        cap += kA * kA * 7 + kA * 24
    cap += 3 * nb
    rows = np.empty(cap, dtype=np.int32)
    cols = np.empty(cap, dtype=np.int32)
    vals = np.empty(cap)
    self_acc = np.zeros(3)
    n = 0
    for b in range(nb):
        lo = offsets[b]
        k = offsets[b + 1] - lo
        base = gofs[b]
        xb = nA + 3 * b
        for i in range(k):
            ei = lo + i
            ci = entry_contact[ei]
            ui = entry_dir[ei]
            pi = entry_partner[ei]
            mov_i = pi >= 0 and pi != b
            Fi = F[ci]
            if ia[ci] >= 0:
                row = ia[ci]
                # H block
                for j in range(k):
                    cj = entry_contact[lo + j]
                    if ia[cj] >= 0:
                        rows[n] = row
                        cols[n] = ia[cj]
                        vals[n] = Hb[base + i * k + j]
                        n += 1
                # −∂δ_c/∂X: +u_e on the bubble of entry e (its own-coordinate terms below)
                for q in range(3):
                    self_acc[q] = ui[q]
                # ∂(R x_e)/∂X from G(θ) changing with the directions
                for j in range(k):
                    if j == i:
                        continue
                    ej = lo + j
                    Fj = F[entry_contact[ej]]
                    if Fj == 0.0:
                        continue
                    uj = entry_dir[ej]
                    c = ui[0] * uj[0] + ui[1] * uj[1] + ui[2] * uj[2]
                    coef = -green_dcos(c) * Fj
                    if mov_i:
                        n = _put_direction_terms(rows, cols, vals, n, row, nA + 3 * pi,
                                                 self_acc, coef / entry_dist[ei], uj, ui, c)
                    pj = entry_partner[ej]
                    if pj >= 0 and pj != b:
                        n = _put_direction_terms(rows, cols, vals, n, row, nA + 3 * pj,
                                                 self_acc, coef / entry_dist[ej], ui, uj, c)
                for q in range(3):
                    rows[n] = row
                    cols[n] = xb + q
                    vals[n] = self_acc[q]
                    n += 1
                # C block: ∂r_b/∂F_c = −u_e
                for q in range(3):
                    rows[n] = xb + q
                    cols[n] = row
                    vals[n] = -ui[q]
                    n += 1
            # D block: ∂r_b/∂X = −F_e P_e/d_e (dX_p − dX_b)
            if mov_i and Fi != 0.0:
                di = entry_dist[ei]
                for q in range(3):
                    for s in range(3):
                        P = (1.0 if q == s else 0.0) - ui[q] * ui[s]
                        v = Fi * P / di
                        rows[n] = xb + q
                        cols[n] = nA + 3 * pi + s
                        vals[n] = -v
                        n += 1
                        rows[n] = xb + q
                        cols[n] = xb + s
                        vals[n] = v
                        n += 1
        for q in range(3):
            rows[n] = xb + q
            cols[n] = xb + q
            vals[n] = -mu
            n += 1
    return rows[:n], cols[:n], vals[:n]


def _partners(ev):
    """Partner bubble of each entry (−1 for a wall) and its centre distance."""
    cs = ev.contacts
    c = ev.entry_contact
    partner = np.where(ev.entry_sign > 0, cs.b[c], cs.a[c])
    partner = np.where(cs.wall[c] >= 0, -1, partner)
    return np.ascontiguousarray(partner, dtype=np.int64), np.ascontiguousarray(cs.distance[c])


def mw_system(ev, mu: float = 0.0):
    """(sparse bordered matrix, nA, active contact indices) at an MW evaluation."""
    import scipy.sparse as sp

    p = ev.state
    F = ev.forces
    active = np.flatnonzero(F > 0)
    nA = active.size
    ia = -np.ones(F.shape[0], np.int64)
    ia[active] = np.arange(nA)
    gofs, G, _ = green_blocks(p.offsets, *p.direction_arrays)
    hofs, Hb = _hessian_blocks(p.offsets, p.entry_contact, G, gofs, p.radii, F)
    partner, dist = _partners(ev)
    rows, cols, vals = _mw_bordered(p.offsets, p.entry_contact, p.directions(), partner, dist,
                                    F, G, hofs, Hb, ia, nA, float(mu))
    N = p.radii.shape[0]
    M = sp.csc_matrix((vals, (rows, cols)), shape=(nA + 3 * N, nA + 3 * N))
    return M, nA, active


def pairwise_jacobian(ev, n_bubbles: int, mu: float = 0.0, stiffness=None):
    """Sparse 3N×3N Jacobian ∂r/∂X of a pairwise evaluation (minus μI); ``stiffness``
    (m,) dF/dd per contact, default the evaluation's own."""
    import scipy.sparse as sp

    cs = ev.contacts
    F = ev.forces
    k = ev.stiffness if stiffness is None else stiffness
    u = cs.normal
    d = cs.distance
    eye = np.eye(3)
    K = k[:, None, None] * u[:, :, None] * u[:, None, :] + \
        (F / d)[:, None, None] * (eye[None] - u[:, :, None] * u[:, None, :])
    pair = (cs.b >= 0) & (cs.b != cs.a)
    wall = cs.wall >= 0
    Kw = k[:, None, None] * u[:, :, None] * u[:, None, :]
    blocks_r, blocks_c, blocks_v = [], [], []
    q = np.arange(3)

    def add(ri, ci, Kc, sign):
        r = (3 * ri[:, None, None] + q[None, :, None]) * np.ones((1, 1, 3), np.int64)
        c = (3 * ci[:, None, None] + q[None, None, :]) * np.ones((1, 3, 1), np.int64)
        blocks_r.append(r.ravel())
        blocks_c.append(c.ravel())
        blocks_v.append((sign * Kc).ravel())

    a, b = cs.a[pair], cs.b[pair]
    add(a, a, K[pair], 1.0)
    add(a, b, K[pair], -1.0)
    add(b, b, K[pair], 1.0)
    add(b, a, K[pair], -1.0)
    add(cs.a[wall], cs.a[wall], Kw[wall], 1.0)
    rows = np.concatenate(blocks_r + [np.arange(3 * n_bubbles)])
    cols = np.concatenate(blocks_c + [np.arange(3 * n_bubbles)])
    vals = np.concatenate(blocks_v + [np.full(3 * n_bubbles, -mu)])
    return sp.csc_matrix((vals, (rows, cols)), shape=(3 * n_bubbles, 3 * n_bubbles))


def dense_jacobian(ev, n_bubbles: int) -> np.ndarray:
    """Dense J = ∂r/∂X (3N×3N) at an evaluation, from its law (tests and small scenes)."""
    return ev.law.dense_jacobian(ev, n_bubbles)


def mw_dense_jacobian(ev, n_bubbles: int) -> np.ndarray:
    """Dense J = D − C H_AA⁻¹ B of a Morse-Witten evaluation (module docstring)."""
    M, nA, _ = mw_system(ev)
    M = M.toarray()
    H, B = M[:nA, :nA], M[:nA, nA:]
    C, D = M[nA:, :nA], M[nA:, nA:]
    if nA == 0:
        return D
    with single_threaded_blas():
        return D - C @ np.linalg.solve(H, B)


def _force_map(ev, n_bubbles: int):
    """A = ∂r/∂F (3N × m, sparse): −u_c on bubble a's rows, +u_c on b's (a pair that is
    not a bubble's own image). Also ∂d/∂X = Aᵀ at fixed directions (a wall's normal is
    fixed)."""
    import scipy.sparse as sp

    cs = ev.contacts
    m = len(cs)
    u = np.asarray(cs.normal, dtype=np.float64)
    a = np.asarray(cs.a, dtype=np.int64)
    b = np.asarray(cs.b, dtype=np.int64)
    pair = (b >= 0) & (b != a)
    q = np.arange(3)
    rows = [(3 * a[:, None] + q).ravel(), (3 * b[pair][:, None] + q).ravel()]
    cols = [np.repeat(np.arange(m), 3), np.repeat(np.flatnonzero(pair), 3)]
    vals = [(-u).ravel(), u[pair].ravel()]
    own = (b == a)
    vals[0] = np.where(np.repeat(own, 3), 0.0, vals[0])
    return sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                         shape=(3 * n_bubbles, m))


def coupled_jacobian(ev, n_bubbles: int, coupling, mu: float = 0.0, gap_turning=None):
    """Sparse J − μI = ∂r/∂X − μI for a law with contact coupling K = ∂F/∂d (m × m):
    J = A K (Aᵀ − T) + D, A = ∂r/∂F (:func:`_force_map`), D the terms of the pair
    directions turning, −(F/d)(I − u uᵀ) per bubble pair (the same as
    :func:`pairwise_jacobian` with K diagonal), and T (``gap_turning``, m × 3N, or None)
    the change of the law's contact displacements with the angles between a bubble's
    contacts at fixed forces (ContactLaw.gap_turning): from g = Σ R x − δ = 0,
    dF = K (dδ − T dX)."""
    import scipy.sparse as sp

    A = _force_map(ev, n_bubbles)
    K = sp.csr_matrix(coupling)
    zero = np.zeros(len(ev.contacts))
    turning = pairwise_jacobian(ev, n_bubbles, mu, stiffness=zero)
    gaps = A.T if gap_turning is None else A.T - sp.csr_matrix(gap_turning)
    return (A @ (K @ gaps) + turning).tocsc()


def _solve_sparse_or_dense(M, rhs):
    """M⁻¹ rhs: LAPACK below DENSE_BELOW unknowns (one BLAS thread), SuperLU above."""
    from scipy.sparse.linalg import spsolve

    if M.shape[0] <= DENSE_BELOW:
        # random 3D packings fill in almost completely under sparse LU: dense is faster
        with single_threaded_blas():
            return np.linalg.solve(M.toarray(), rhs)
    return spsolve(M, rhs)


def coupled_newton_step(ev, n_bubbles: int, coupling, mu: float,
                        gap_turning=None) -> np.ndarray:
    """dX (N, 3) solving (J − μI) dX = −r with J from the contact coupling
    (:func:`coupled_jacobian`)."""
    M = coupled_jacobian(ev, n_bubbles, coupling, mu, gap_turning)
    return np.asarray(_solve_sparse_or_dense(M, -ev.net.ravel())).reshape(n_bubbles, 3)


class KrylovSystem:
    r"""Newton–Krylov form of the MW step for systems too large to factor (> DENSE_BELOW).

    The bordered matrix of a random 3D packing fills in almost completely under sparse LU
    (measured: 1.8 M of 4.5 M entries at N = 300), so above DENSE_BELOW the step solves
    (J − μI) dX = −r by GMRES on the Schur complement, matrix-free:

        J v = D v − C (H_AA⁻¹ (B v)),   H_AA⁻¹ by Jacobi-preconditioned CG on −H_AA (SPD at
        a solution: a sum of the bubbles' negative definite ∇²Φ_b blocks),

    preconditioned by the radial, pairwise-like part P = D + B₀ᵀ diag(1/H_cc) B₀ (B₀: the
    ±u_e terms of B only; P has the sparsity of a pairwise stiffness matrix), factored
    once per evaluation by an incomplete LU (drop 1e-3, fill ≤ 5×; at N = 1000 about 55
    GMRES iterations per step, 0.3 s). Built once per evaluation and reused for every μ
    the Levenberg–Marquardt loop tries.
    """

    def __init__(self, ev, n_bubbles: int):
        import scipy.sparse as sp
        from scipy.sparse.linalg import spilu

        M, nA, active = mw_system(ev, 0.0)
        M = M.tocsr()
        self.n = 3 * n_bubbles
        self.nA = nA
        self.negH = (-M[:nA, :nA]).tocsr()
        self.B = M[:nA, nA:].tocsr()
        self.C = M[nA:, :nA].tocsr()
        self.D = M[nA:, nA:].tocsr()
        p = ev.state
        ia = -np.ones(p.n_contacts, np.int64)
        ia[active] = np.arange(nA)
        e = np.flatnonzero(ia[p.entry_contact] >= 0)
        rows = np.repeat(ia[p.entry_contact[e]], 3)
        cols = (3 * p.entry_bubble[e][:, None] + np.arange(3)).ravel()
        B0 = sp.csr_matrix((p.directions()[e].ravel(), (rows, cols)), shape=(nA, self.n))
        self.h_inv = 1.0 / self.negH.diagonal() if nA else np.zeros(0)
        P = self.D - B0.T @ sp.diags(self.h_inv) @ B0
        scale = float(np.abs(P.diagonal()).max()) if self.n else 1.0
        # a small shift keeps rattlers (empty rows) and the translation modes factorable
        P = (P - max(1e-10 * scale, 1e-300) * sp.identity(self.n)).tocsc()
        self.ilu = spilu(P, drop_tol=1e-3, fill_factor=5, permc_spec="MMD_AT_PLUS_A")
        self.gmres_iterations = 0

    def _h_solve(self, w, rtol):
        from scipy.sparse.linalg import cg

        if not np.any(w):
            return np.zeros_like(w)
        y, _info = cg(self.negH, w, rtol=rtol, maxiter=10 * self.nA + 100,
                      M=_diag_operator(self.h_inv))
        return y

    def solve(self, r, mu: float, rtol: float) -> np.ndarray:
        """dX with ‖(J − μI) dX + r‖ ≤ rtol ‖r‖ (GMRES; NaN where it breaks down)."""
        from scipy.sparse.linalg import LinearOperator, gmres

        inner_rtol = max(1e-13, 1e-3 * rtol)

        def jv(v):
            # H_AA y = B v  ⇔  (−H_AA) y = −B v
            return self.D @ v + self.C @ self._h_solve(self.B @ v, inner_rtol) - mu * v

        J = LinearOperator((self.n, self.n), matvec=jv, dtype=np.float64)
        Pinv = LinearOperator((self.n, self.n), matvec=self.ilu.solve, dtype=np.float64)
        count = [0]

        def tick(_rk):
            count[0] += 1

        dx, info = gmres(J, -r, M=Pinv, rtol=rtol, restart=80, maxiter=10, callback=tick,
                         callback_type="pr_norm")
        self.gmres_iterations += count[0]
        if info < 0:
            dx = np.full_like(r, np.nan)
        return dx


def _diag_operator(d):
    from scipy.sparse.linalg import LinearOperator

    return LinearOperator((d.shape[0], d.shape[0]), matvec=lambda v: d * v, dtype=np.float64)


def newton_step(ev, n_bubbles: int, mu: float, cache: dict | None = None) -> np.ndarray:
    """dX (N,3) solving (J − μI) dX = −r at ``ev``, by its law (ContactLaw.newton_step)."""
    return ev.law.newton_step(ev, n_bubbles, mu, cache)


def pairwise_newton_step(ev, n_bubbles: int, mu: float) -> np.ndarray:
    """dX for a pairwise law: its sparse J (:func:`pairwise_jacobian`), dense below
    DENSE_BELOW."""
    M = pairwise_jacobian(ev, n_bubbles, mu)
    return np.asarray(_solve_sparse_or_dense(M, -ev.net.ravel())).reshape(n_bubbles, 3)


def mw_newton_step(ev, n_bubbles: int, mu: float, cache: dict | None = None) -> np.ndarray:
    """dX for Morse-Witten: the bordered system densely up to DENSE_BELOW unknowns, above
    that :class:`KrylovSystem` (kept in ``cache`` for the evaluation ``ev`` so the μ
    trials of one iteration share it)."""
    r = ev.net.ravel()
    n_active = int(np.count_nonzero(ev.forces > 0))
    if n_active + 3 * n_bubbles > DENSE_BELOW:
        if cache is None:
            cache = {}
        if cache.get("ev") is not ev:
            cache["ev"], cache["system"] = ev, KrylovSystem(ev, n_bubbles)
        # forcing: quadratic convergence (η ~ 0.1 |r|), but no tighter than what lands
        # the next residual 100× below the caller's target (cache["target"])
        rnorm = float(np.linalg.norm(r))
        eta = 0.1 * float(ev.residual)
        if cache.get("target", 0.0) > 0.0 and rnorm > 0.0:
            eta = max(eta, 0.01 * cache["target"] / rnorm)
        rtol = min(1e-3, max(1e-12, eta))
        return cache["system"].solve(r, mu, rtol).reshape(n_bubbles, 3)
    M, nA, _ = mw_system(ev, mu)
    rhs = np.concatenate([np.zeros(nA), -r])
    sol = _solve_sparse_or_dense(M, rhs)
    return np.asarray(sol[nA:]).reshape(n_bubbles, 3)


@dataclass
class NewtonResult:
    """Outcome of :func:`newton_relax`: positions (N, 3) R0, converged, reason, Newton
    iterations, and the residual history (γR0, one value per accepted iterate)."""

    positions: np.ndarray
    converged: bool
    reason: str
    iterations: int
    history: list = field(default_factory=list)


def newton_relax(ff, positions, *, force_tol: float = 1e-10, max_iter: int = 60,
                 max_step: float = 0.05, observer=None, log_every: int = 1,
                 patience: int = 4) -> NewtonResult:
    """Newton–Levenberg-Marquardt iterations on the residual from ``positions``.

    Each iteration solves (J − μI) dX = −r; μ grows (×10) until every bubble's step is
    at most ``max_step`` (R0) — a trust region per bubble, so a floppy rattler-like mode
    cannot shrink the step of the whole packing — and until the step is a descent
    direction of the energy (r·dX > 0, r ≈ −∇U) that reduces ‖r‖₂ or U (Armijo; a short
    backtracking t = 1, ½, ¼). μ shrinks (÷10) after a full step. Gives up when the
    residual has not halved over ``patience`` iterations (outside Newton's basin: the
    caller goes back to FIRE). ``ff`` is a
    mwsim.engine.relax.ForceField. Returns converged False with a reason when the
    residual cannot be reduced or ``max_iter`` runs out.
    """
    x = np.array(positions, dtype=np.float64)
    n = x.shape[0]
    adaptive = getattr(ff, "adaptive_inner", False)
    ff.adaptive_inner = False          # Newton needs the exact implicit derivative
    try:
        return _newton_loop(ff, x, n, force_tol, max_iter, max_step, observer, log_every,
                            patience)
    finally:
        ff.adaptive_inner = adaptive


def _newton_loop(ff, x, n, force_tol, max_iter, max_step, observer, log_every, patience):
    ev = ff.evaluate(x)
    history = [ev.residual]
    mu = 1e-9
    for it in range(1, max_iter + 1):
        if ev.residual < force_tol:
            return NewtonResult(x, True, f"max |r| = {ev.residual:.3g} < force_tol = "
                                f"{force_tol:g} after {it - 1} Newton iterations", it - 1, history)
        norm0 = float(np.linalg.norm(ev.net))
        r0 = ev.net.ravel()
        U0 = ev.energy
        accepted = False
        cache: dict = {"target": force_tol}
        for _try in range(40):
            if mu > 1e12:
                break
            try:
                dx = newton_step(ev, n, mu, cache)
            except Exception as exc:   # singular factorisation: more damping
                log.debug("newton: factorisation failed (%s)", exc)
                mu = max(10.0 * mu, 1e-8)
                continue
            if not np.all(np.isfinite(dx)):
                mu = max(10.0 * mu, 1e-8)
                continue
            big = float(np.sqrt((dx * dx).sum(axis=1)).max()) if n else 0.0
            slope = float(r0 @ dx.ravel())        # −dU/dt along dx (r ≈ −∇U)
            if big > max_step or slope <= 0.0:
                mu = max(10.0 * mu, 1e-6)
                continue
            t = 1.0
            for _ls in range(3):
                trial = ff.evaluate(x + t * dx)
                if (np.linalg.norm(trial.net) < (1.0 - 1e-4 * t) * norm0
                        or trial.energy < U0 - 1e-4 * t * slope):
                    accepted = True
                    break
                t *= 0.5
            if accepted:
                break
            mu = max(10.0 * mu, 1e-6)
            ff.evaluate(x)            # restore the warm start at x
        if not accepted:
            return NewtonResult(x, False, f"Newton could not reduce the residual "
                                f"(max |r| = {ev.residual:.3g}, μ = {mu:.1g})", it - 1, history)
        x = x + t * dx
        ev = trial
        mu = max(1e-12, mu / 10.0) if t == 1.0 else mu
        history.append(ev.residual)
        if len(history) > patience and history[-1] > 0.5 * history[-1 - patience]:
            return NewtonResult(x, False, f"Newton is not converging quadratically (max |r| "
                                f"{history[-1 - patience]:.3g} → {history[-1]:.3g} in "
                                f"{patience} iterations)", it, history)
        if it % log_every == 0:
            log.info("newton iteration %d  energy %.12g  residual %.3e  step %.3g  mu %.1e",
                     it, ev.energy, ev.residual, t, mu)
        if observer is not None:
            observer(it, x, ev.residual)
    if ev.residual < force_tol:
        return NewtonResult(x, True, f"max |r| = {ev.residual:.3g} < force_tol = {force_tol:g} "
                            f"after {max_iter} Newton iterations", max_iter, history)
    return NewtonResult(x, False, f"Newton reached max_newton = {max_iter} with max |r| = "
                        f"{ev.residual:.3g}", max_iter, history)
