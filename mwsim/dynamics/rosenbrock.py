r"""An L-stable linearly implicit step for the overdamped equations of motion (ROS2).

The explicit Heun–Euler pair (:mod:`mwsim.dynamics.integrator`) is limited near rest by
the fastest contact mode: its step stays at the stability bound h λ_max ≈ 2 and the
controller keeps that mode's amplitude near the tolerance, so a long run ends with a
residual of about stiffness × tolerance. The two-stage Rosenbrock method ROS2 (Verwer,
Spee, Blom and Hundsdorfer, SIAM J. Sci. Comput. 20, 1456 (1999), eq. 2.3) is L-stable:
a stiff mode is damped whatever the step, so the step grows as the motion slows and the
run ends at a static equilibrium to round-off. With dr/dt = v(r) and J ≈ ∂v/∂r,

    W k1 = v(r),   W k2 = v(r + h k1) − 2 k1,   W = I − γ h J,   γ = 1 + 1/√2,
    r ← r + (3/2) h k1 + (1/2) h k2                        (second order for any J)
    e = max_b |h (k1 + k2)_b| / 2                            (against r + h k1, R0)

Here v = A⁻¹ G, G = F + drag U the force (contact forces, buoyancy and the mean-field
drag of the imposed flow) and A the drag matrix of :func:`mwsim.dynamics.motion.
mobility_matrix`, piecewise constant in r (it changes only where a contact opens or
closes). With A frozen over a step, J = A⁻¹ ∂F/∂r, and multiplying by A,

    (A ⊗ I₃ − γ h ∂F/∂r) k1 = G(r),   (A ⊗ I₃ − γ h ∂F/∂r) k2 = A (v(r + h k1) − 2 k1),

one factorisation for both stages. ∂F/∂r is the law's Jacobian of the residual force, the
one Newton uses (:mod:`mwsim.engine.newton`: pairwise laws directly; Morse-Witten through
the bordered system [[H_AA, B], [C, D]] with the implicit derivative of the inner solve,
so that the stage matrix is [[H_AA, B], [−γh C, A ⊗ I₃ − γh D]] with right-hand side
[0; G]). The imposed flow's own gradient is left out of J (it is not stiff; ROS2 keeps
its order for any J). Held bubbles (not yet released) are left out of the unknowns.

The step controller, the release times, the retry of a step into a configuration the law
cannot solve and the counters are those of the Heun–Euler pair: the two schemes differ
only in the step itself. docs/dynamics.md "Time integration".
"""

from __future__ import annotations

import math

import numpy as np
import scipy.sparse as sp

from mwsim.dynamics.motion import Drag, loaded_pairs, mobility_matrix, wall_contact_counts

#: γ of ROS2: L-stable (R(∞) = 0)
GAMMA = 1.0 + 1.0 / math.sqrt(2.0)
#: stage systems up to this many unknowns are factorised densely (LAPACK), larger ones by
#: SuperLU: random 3D packings fill in almost completely under sparse LU
DENSE_BELOW = 3000


def _drag_blocks(ev, n: int, coeffs: Drag, free: np.ndarray):
    """A ⊗ I₃ over the free bubbles (3n_f × 3n_f scipy sparse, γτ)."""
    A = mobility_matrix(ev, n, coeffs, free)
    if isinstance(A, np.ndarray):
        return sp.diags(np.repeat(A, 3)).tocsc()
    return sp.kron(A, sp.identity(3), format="csc")


def _dense_drag(ev, n: int, coeffs: Drag, free: np.ndarray) -> np.ndarray:
    """A ⊗ I₃ over the free bubbles as a dense (3n_f, 3n_f) array (γτ): the matrix of
    :func:`mwsim.dynamics.motion.mobility_matrix` assembled without scipy's sparse
    constructors, whose overhead dominates the small systems of this path."""
    diag = coeffs.drag + coeffs.wall_drag * wall_contact_counts(ev, n)
    A = np.zeros((n, n))
    if coeffs.pair_drag != 0.0:
        a, b = loaded_pairs(ev)
        p = coeffs.pair_drag
        diag = diag + p * (np.bincount(a, minlength=n) + np.bincount(b, minlength=n))
        np.add.at(A, (a, b), -p)
        np.add.at(A, (b, a), -p)
    A[np.diag_indices(n)] += diag
    return np.kron(A[np.ix_(free, free)], np.eye(3))


def _dense_pairwise_jacobian(ev, n: int) -> np.ndarray:
    """∂F/∂r (3N × 3N dense, γ) of a pairwise evaluation: per contact
    K = k u uᵀ + (F/d)(I − u uᵀ) (k = dF/dd) on the (a, a) and (b, b) blocks, −K on
    (a, b) and (b, a), k u uᵀ for a wall; a bubble's contact with its own image adds
    nothing (the same matrix as :func:`mwsim.engine.newton.pairwise_jacobian`)."""
    cs = ev.contacts
    F = np.asarray(ev.forces, np.float64)
    k = np.asarray(ev.stiffness, np.float64)
    u = np.asarray(cs.normal, np.float64).reshape(-1, 3)
    d = np.asarray(cs.distance, np.float64)
    a, b = np.asarray(cs.a, np.int64), np.asarray(cs.b, np.int64)
    uu = u[:, :, None] * u[:, None, :]
    pair = (b >= 0) & (b != a)
    wall = np.asarray(cs.wall) >= 0
    K = k[:, None, None] * uu + (F / np.where(d > 0, d, 1.0))[:, None, None] * (np.eye(3) - uu)
    J = np.zeros((n, n, 3, 3))
    ap, bp, Kp = a[pair], b[pair], K[pair]
    np.add.at(J, (ap, ap), Kp)
    np.add.at(J, (bp, bp), Kp)
    np.add.at(J, (ap, bp), -Kp)
    np.add.at(J, (bp, ap), -Kp)
    np.add.at(J, (a[wall], a[wall]), k[wall][:, None, None] * uu[wall])
    return J.transpose(0, 2, 1, 3).reshape(3 * n, 3 * n)


def _free_columns(free: np.ndarray) -> np.ndarray:
    """The coordinate indices 3b + q of the free bubbles."""
    b = np.flatnonzero(free)
    return (3 * b[:, None] + np.arange(3)[None, :]).ravel()


class _Factor:
    """A factorised square matrix: dense LU below DENSE_BELOW unknowns, SuperLU above."""

    def __init__(self, M):
        from scipy.linalg import lu_factor
        from scipy.sparse.linalg import splu

        self.size = M.shape[0]
        if self.size <= DENSE_BELOW:
            dense = M if isinstance(M, np.ndarray) else M.toarray()
            self._lu = lu_factor(dense, check_finite=False)
            self._dense = True
        else:
            self._lu = splu(sp.csc_matrix(M))
            self._dense = False

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        if self._dense:
            from scipy.linalg import lu_solve
            return lu_solve(self._lu, rhs, check_finite=False)
        return self._lu.solve(rhs)


class StageMatrix:
    """W = A ⊗ I₃ − γ h ∂F/∂r at one evaluation, factorised once for the two stages.

    ``ev``: the evaluation at the start of the step; ``free`` (N,) bool the bubbles that
    move; ``gh`` = γ h (τ). :meth:`solve` takes forces (N, 3) on all bubbles (γR0) and
    returns the stage velocities (N, 3; R0/τ, zero on held bubbles).
    """

    def __init__(self, ev, coeffs: Drag, free: np.ndarray, gh: float):
        n = ev.positions.shape[0]
        self.n = n
        self.free = free
        self.cols = _free_columns(free)
        self._coeffs = coeffs
        self.A3 = None
        self.n_border = 0
        from mwsim.models.mw_law import MorseWittenLaw

        from mwsim.models.pairwise_law import PairwiseContactLaw

        if isinstance(ev.law, MorseWittenLaw):
            self._factor = self._bordered(ev, gh)
        elif isinstance(ev.law, PairwiseContactLaw) and 3 * n <= DENSE_BELOW:
            J = _dense_pairwise_jacobian(ev, n)[np.ix_(self.cols, self.cols)]
            self.A3 = _dense_drag(ev, n, coeffs, free)
            self._factor = _Factor(self.A3 - gh * J)
        else:
            J = law_jacobian(ev, n)[self.cols][:, self.cols]
            self.A3 = _drag_blocks(ev, n, coeffs, free)
            self._factor = _Factor((self.A3 - gh * J).tocsc())

    def _bordered(self, ev, gh: float) -> _Factor:
        """[[H_AA, B], [−γh C, A ⊗ I₃ − γh D]] over the free bubbles' coordinates."""
        from mwsim.engine.newton import mw_system

        M, nA, _ = mw_system(ev)
        self.n_border = nA
        keep = np.concatenate([np.arange(nA), nA + self.cols])
        if keep.size <= DENSE_BELOW:
            self.A3 = _dense_drag(ev, self.n, self._coeffs, self.free)
            W = M.toarray()[np.ix_(keep, keep)]
            W[nA:] *= -gh
            W[nA:, nA:] += self.A3
            return _Factor(W)
        self.A3 = _drag_blocks(ev, self.n, self._coeffs, self.free)
        M = sp.csr_matrix(M)[keep][:, keep]
        scale = np.ones(M.shape[0])
        scale[nA:] = -gh
        W = sp.diags(scale) @ M + sp.block_diag([sp.csr_matrix((nA, nA)), self.A3])
        return _Factor(sp.csc_matrix(W))

    def solve(self, forces: np.ndarray) -> np.ndarray:
        rhs = np.asarray(forces, np.float64)[self.free].ravel()
        if self.n_border:
            rhs = np.concatenate([np.zeros(self.n_border), rhs])
        sol = np.asarray(self._factor.solve(rhs))[self.n_border:]
        out = np.zeros((self.n, 3))
        out[self.free] = sol.reshape(-1, 3)
        return out

    def drag_times(self, v: np.ndarray) -> np.ndarray:
        """(A ⊗ I₃) v on the free bubbles, zero on held ones (N, 3; γR0)."""
        out = np.zeros((self.n, 3))
        out[self.free] = (self.A3 @ np.asarray(v, np.float64)[self.free].ravel()).reshape(-1, 3)
        return out


def law_jacobian(ev, n: int):
    """∂F/∂r (3N × 3N, scipy sparse, γ) of a law without an inner solve: the pairwise
    Jacobian, or A K (Aᵀ − T) + turning terms from the law's contact coupling
    (:mod:`mwsim.engine.newton`)."""
    from mwsim.engine.newton import coupled_jacobian, pairwise_jacobian
    from mwsim.models.pairwise_law import PairwiseContactLaw

    if isinstance(ev.law, PairwiseContactLaw):
        return pairwise_jacobian(ev, n).tocsr()
    return coupled_jacobian(ev, n, ev.law.contact_coupling(ev),
                            gap_turning=ev.law.gap_turning(ev, n)).tocsr()


def ros2_step(evaluate, rate, x: np.ndarray, t: float, ev, k1_explicit: np.ndarray,
              free: np.ndarray, h: float, coeffs: Drag):
    """One ROS2 step of length ``h`` (τ) from positions ``x`` at time ``t`` with evaluation
    ``ev`` and velocities ``k1_explicit`` = v(x) (R0/τ): returns (x_new, err), err the
    local error estimate (R0, module docstring). ``evaluate(positions, time)`` and
    ``rate(ev, free)`` are the integrator's (mwsim.dynamics.integrator.integrate_heun);
    the stage evaluation may raise ModelValidityError (the caller rejects the step)."""
    from mwsim.engine.newton import single_threaded_blas

    with single_threaded_blas():      # small dense solves: one BLAS thread (engine.newton)
        W = StageMatrix(ev, coeffs, free, GAMMA * h)
        k1 = W.solve(W.drag_times(k1_explicit))
    v2 = rate(evaluate(x + h * k1, t + h), free)
    with single_threaded_blas():
        k2 = W.solve(W.drag_times(v2 - 2.0 * k1))
    err = 0.5 * h * float(np.max(np.linalg.norm(k1 + k2, axis=1), initial=0.0))
    return x + 1.5 * h * k1 + 0.5 * h * k2, err
