r"""L-BFGS on the radial-force residual, with a per-bubble step cap (no line search).

The Morse-Witten radial residual r(X) (docs/energy.md "Radial-force equilibrium") is not
the gradient of any energy: −∂U/∂X also holds the terms of G(θ_ij) moving, a few per cent
of the forces in a packing. It is close to one, though, and that is all a quasi-Newton
method needs. Each step (Nocedal & Wright, Numerical Optimization, Algorithm 7.4):

    p = H_k r_k                      two-loop recursion over the last m pairs
    s_k = x_{k+1} − x_k,  y_k = r_k − r_{k+1}      (r plays −∇U)
    H_k⁰ = γ_k I,  γ_k = s·y / y·y of the newest pair (first step: |p_b| ≤ first_step)

with every bubble's displacement capped at ``max_step`` (the whole step scaled, so its
direction is kept) and no line search: r has no energy to search on, and the cap plays
the trust region, as in ASE's LBFGS. A pair with s·y ≤ 1e-12 |s||y| (no positive
curvature) is not stored. Safeguards:

* p·r ≤ 0 (the model would go uphill against the forces): the memory is dropped and the
  step is a capped steepest-descent one;
* a configuration where the force function raises ModelValidityError (MW inner problem
  without solution) is taken back, the memory dropped and the cap divided by four (again
  at each failure) until ``patience // 10`` steps have passed without one; after
  MAX_RECOVERIES the error propagates (a scene that truly has no solution);
* no progress over ``patience`` steps ends the run with converged False and the reason
  ("stalled"): the caller goes on with FIRE. Progress is the best residual halving OR
  the energy (when force_fn gives one) reaching a new low by more than ENERGY_PROGRESS
  (relative): a large glassy packing rearranges for thousands of steps with its residual
  wandering around 1e-2 while its energy keeps falling, which is progress the residual
  alone does not see (handing such a run to FIRE would lose it).

With ``precondition`` the recursion starts from H₀ = γ P instead of γ I, P ≈ (K + M)⁻¹ the
contact-stiffness preconditioner of :mod:`mwsim.engine.precondition` (M = diag(μ_b) its
regulariser; built by the caller for the current point, applied as ``P.apply(v)``, or to
the two vectors of a step at once by ``P.apply_many(y, q)`` where it has one) and
γ = sᵀy / yᵀ P y from the newest pair
(Nocedal & Wright eq. 7.20 with H₀ = P); the first step (and the one after a memory reset)
goes along P r.

On Morse-Witten packings this is the fastest method, preconditioned the more so
(docs/engine.md "L-BFGS"; the figures are in docs/benchmarks.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from mwsim.errors import InputError, ModelValidityError

#: ModelValidityError recoveries (step taken back, cap divided by four) before re-raising
MAX_RECOVERIES = 8
#: a new energy low counts as progress (against a stall) when it is below the previous low
#: by more than this fraction of |E|
ENERGY_PROGRESS = 1e-6


@dataclass
class LbfgsParams:
    """memory : pairs (s, y) kept, default 10.   max_step : largest displacement of any one
    bubble in one step (R0), default 0.1.   first_step : the largest displacement of the
    first step (and after a memory reset), default 0.01 R0.   patience : steps without
    progress (the best residual halving or a new energy low, module docstring) before the
    run is declared stalled, default 2000.   precondition : H₀ = γ P with the
    contact-stiffness preconditioner P ≈ (K + M)⁻¹ of :mod:`mwsim.engine.precondition`
    (relax builds it at every step from the last evaluation), default False here; relax's
    default is True for morse-witten, False for the pairwise laws, whose evaluation costs
    less than the preconditioner's CG (``ContactLaw.lbfgs_params``)."""

    memory: int = 10
    max_step: float = 0.1
    first_step: float = 0.01
    patience: int = 2000
    precondition: bool = False

    def __post_init__(self):
        for name in ("memory", "patience"):
            v = getattr(self, name)
            if not (isinstance(v, (int, np.integer)) and v >= 1):
                raise InputError(f"LbfgsParams.{name} must be an integer ≥ 1, got {v!r}")
        for name in ("max_step", "first_step"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float, np.floating, np.integer)) and math.isfinite(v)
                    and v > 0):
                raise InputError(f"LbfgsParams.{name} must be positive and finite, got {v!r}")
        if not isinstance(self.precondition, (bool, np.bool_)):
            raise InputError(f"LbfgsParams.precondition must be True or False, got "
                             f"{self.precondition!r}")


@dataclass
class LbfgsResult:
    """Outcome of :func:`lbfgs_relax`; ``converged`` False with ``reason`` when the step
    budget ran out or the residual stalled. ``history``: residual at each accepted point
    (steps + 1 values)."""

    positions: np.ndarray
    converged: bool
    residual: float
    steps: int
    evaluations: int
    history: np.ndarray
    reason: str
    resets: int
    recoveries: int
    precon_iterations: int = 0      # CG iterations spent applying the preconditioner


@njit(cache=True)
def _dot(a, b):
    """a·b by a plain loop: no BLAS call, whose spinning threads would slow numba's
    parallel kernels on a machine with few cores."""
    t = 0.0
    for i in range(a.shape[0]):
        t += np.float64(a[i]) * np.float64(b[i])     # float32 pairs: products in float64
    return t


@njit(cache=True)
def _axpy(a, x, y):
    """y += a x in place."""
    for i in range(y.shape[0]):
        y[i] += a * x[i]


@njit(cache=True)
def _two_loop_first(S, Y, rho, order, count, q, alpha):
    """First loop of the two-loop recursion (newest pair first): q ← (∏ V) q, α stored."""
    for k in range(count - 1, -1, -1):
        i = order[k]
        a = rho[i] * _dot(S[i], q)
        alpha[k] = a
        _axpy(-a, Y[i], q)


@njit(cache=True)
def _two_loop_second(S, Y, rho, order, count, q, alpha):
    """Second loop (oldest pair first), after q ← H₀ q."""
    for k in range(count):
        i = order[k]
        b = rho[i] * _dot(Y[i], q)
        _axpy(alpha[k] - b, S[i], q)


@njit(cache=True)
def _two_loop(S, Y, rho, order, count, q, gamma):
    """H q by the L-BFGS two-loop recursion over pairs order[0..count) (oldest first),
    H₀ = γ I."""
    alpha = np.empty(count)
    _two_loop_first(S, Y, rho, order, count, q, alpha)
    for j in range(q.shape[0]):
        q[j] *= gamma
    _two_loop_second(S, Y, rho, order, count, q, alpha)
    return q


@njit(cache=True)
def _largest_row_norm(p):
    """max_b |p_b| over (N, 3) rows: the largest bubble step, or the residual max_b |r_b|."""
    m = 0.0
    for b in range(p.shape[0]):
        v = p[b, 0] * p[b, 0] + p[b, 1] * p[b, 1] + p[b, 2] * p[b, 2]
        if v > m:
            m = v
    return math.sqrt(m)


class _Memory:
    """The last ``m`` pairs (s, y) as a ring buffer of flat float32 arrays.

    Single precision halves the history (240 instead of 480 B per bubble at m = 10): the
    pairs only shape the search direction, the residual that decides convergence stays in
    float64, and ρ = 1/(s·y) is taken from the stored (rounded) pair, so the two-loop
    matrix stays positive definite exactly as with float64 pairs."""

    def __init__(self, m: int, size: int):
        self.S = np.zeros((m, size), np.float32)
        self.Y = np.zeros((m, size), np.float32)
        self.rho = np.zeros(m)
        self.m = m
        self.count = 0
        self.head = 0            # next slot to write

    def reset(self):
        self.count = 0
        self.head = 0

    def push(self, s, y) -> bool:
        i = self.head
        s32 = s.astype(np.float32)
        y32 = y.astype(np.float32)
        sy = _dot(s32, y32)
        if not sy > 1e-12 * math.sqrt(_dot(s32, s32) * _dot(y32, y32)):
            return False
        self.S[i] = s32
        self.Y[i] = y32
        self.rho[i] = 1.0 / sy
        self.head = (i + 1) % self.m
        self.count = min(self.count + 1, self.m)
        return True

    def apply(self, r, precon=None):
        """H r (a new array); None while the memory is empty. H₀ = γ I, or γ P with
        ``precon.apply`` (P v) and γ = sᵀy / yᵀ P y from the newest pair."""
        if self.count == 0:
            return None
        order = (np.arange(self.head - self.count, self.head) % self.m).astype(np.int64)
        newest = order[-1]
        y = self.Y[newest]
        q = r.ravel().copy()
        if precon is None:
            gamma = 1.0 / (self.rho[newest] * _dot(y, y))
            return _two_loop(self.S, self.Y, self.rho, order, self.count, q, gamma)
        y64 = y.astype(np.float64)
        alpha = np.empty(self.count)
        _two_loop_first(self.S, self.Y, self.rho, order, self.count, q, alpha)
        if hasattr(precon, "apply_many"):
            py, q = precon.apply_many(y64, q)   # one CG run for both (shared passes)
        else:
            py, q = precon.apply(y64), precon.apply(q)
        ypy = _dot(y64, py)
        if not ypy > 0.0:
            return None
        gamma = 1.0 / (self.rho[newest] * ypy)
        q *= gamma
        _two_loop_second(self.S, self.Y, self.rho, order, self.count, q, alpha)
        return q


def _capped(p, cap):
    big = _largest_row_norm(p)
    return p * (cap / big) if big > cap else p


def lbfgs_relax(force_fn, positions, params: LbfgsParams | None = None, *,
                force_tol: float = 1e-10, max_steps: int = 100_000, observer=None,
                step0: int = 0, precondition=None) -> LbfgsResult:
    """Drive max_b |r_b| below ``force_tol`` (γR0) by L-BFGS (module docstring).

    ``force_fn(x) -> (r (N, 3), energy or None)``; ``observer(step, x, residual, energy)``
    after every accepted step and at the start; ``step0`` offsets the step numbers it sees
    (a continued run). ModelValidityError propagates after MAX_RECOVERIES take-backs.
    """
    params = params or LbfgsParams()
    x = np.array(positions, dtype=np.float64)
    n = x.shape[0]
    mem = _Memory(int(params.memory), 3 * n)
    r, E = force_fn(x)
    res = _largest_row_norm(r)
    history = [res]
    evaluations = 1
    best, best_step = res, 0
    low_E, low_step = E, 0
    resets = recoveries = precon_iterations = 0
    cap_until = -1
    cap_scale = 1.0
    steps = 0
    reason = ""
    converged = False
    if observer is not None:
        observer(step0, x, res, E)
    while True:
        if res < force_tol:
            converged = True
            reason = f"max |r| = {res:.3g} < force_tol = {force_tol:g} after {steps} L-BFGS steps"
            break
        if steps >= max_steps:
            reason = f"L-BFGS reached max_steps with max |r| = {res:.3g}"
            break
        if steps - max(best_step, low_step) > params.patience:
            reason = (f"L-BFGS stalled: max |r| did not halve in {params.patience} steps "
                      f"(best {best:.3g}, now {res:.3g})"
                      + (" nor did the energy fall" if E is not None else ""))
            break
        if steps >= cap_until:
            cap_scale = 1.0
        cap = params.max_step * cap_scale
        P = precondition() if precondition is not None else None
        p = mem.apply(r, P)
        if p is not None:
            p = p.reshape(n, 3)
            if not _dot(p.ravel(), np.ascontiguousarray(r).ravel()) > 0.0:
                mem.reset()
                resets += 1
                p = None
        if p is None:
            d = r if P is None else P.apply(r)
            p = d * (min(params.first_step, cap) / max(_largest_row_norm(d), 1e-300))
        if P is not None:
            precon_iterations += P.iterations
            P = None                # released before the next evaluation (peak memory)
        p = _capped(p, cap)
        xn = x + p
        try:
            rn, En = force_fn(xn)
        except ModelValidityError:
            recoveries += 1
            if recoveries > MAX_RECOVERIES:
                raise
            mem.reset()
            cap_scale *= 0.25
            cap_until = steps + max(1, params.patience // 10)
            force_fn(x)             # back to the last solvable configuration (warm start)
            evaluations += 2
            continue
        evaluations += 1
        resn = _largest_row_norm(rn)
        mem.push((xn - x).ravel(), (r - rn).ravel())
        x, r, E, res = xn, rn, En, resn
        steps += 1
        history.append(res)
        if res < 0.5 * best:
            best, best_step = res, steps
        if E is not None and low_E is not None and E < low_E - ENERGY_PROGRESS * abs(low_E):
            low_E, low_step = E, steps
        if observer is not None:
            observer(step0 + steps, x, res, E)
    return LbfgsResult(x, converged, res, steps, evaluations, np.asarray(history), reason,
                       resets, recoveries, precon_iterations)
