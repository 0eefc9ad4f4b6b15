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

Everything a step depends on besides the force function is in an :class:`LbfgsState`
(the pairs, the cap's state, the stall test's bests and steps): a run continued from a
saved state, on a force field restored with it, retraces the uninterrupted one.

On Morse-Witten packings this is the fastest method, preconditioned the more so
(docs/engine.md "L-BFGS"; the figures are in docs/benchmarks.md).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from mwsim.engine.precondition import CG_RTOL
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
    less than the preconditioner's CG (``ContactLaw.lbfgs_params``).   precondition_rtol :
    the relative residual to which CG applies P, default CG_RTOL (0.2,
    :mod:`mwsim.engine.precondition`)."""

    memory: int = 10
    max_step: float = 0.1
    first_step: float = 0.01
    patience: int = 2000
    precondition: bool = False
    precondition_rtol: float = CG_RTOL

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
        r = self.precondition_rtol
        if not (isinstance(r, (int, float, np.floating, np.integer)) and 0 < r < 1):
            raise InputError(f"LbfgsParams.precondition_rtol must lie in (0, 1), got {r!r}")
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


@dataclass
class LbfgsState:
    """Everything L-BFGS carries from one step to the next (an exact restart).

    ``positions`` (N, 3) R0: the current point; ``step``: its step number in the run;
    ``steps``: accepted steps of this L-BFGS stage so far; ``memory``: the pairs (s, y)
    with ρ = 1/(s·y) (ring buffer, float32); ``best``, ``best_step``: the best residual
    (γR0) and the stage step it was reached at (the stall test); ``low_energy``,
    ``low_step``: likewise for the energy (γR0², None without one); ``cap_scale``,
    ``cap_until``: the step cap's reduction after a recovery and the stage step it lasts
    to; ``resets``, ``recoveries``, ``evaluations``, ``precon_iterations``: counts;
    ``preconditioned``: the stage is the preconditioned one that follows a stalled plain
    stage (:func:`mwsim.engine.relax.relax`; a restart must know which stage it is). The
    residual and energy at ``positions`` are not held: a restart evaluates them again
    (the same bits, given the force field restored to its ``restart_state`` of that
    point). :func:`lbfgs_relax` keeps the state it is given up to date, in place.
    """

    positions: np.ndarray
    step: int
    memory: "_Memory"
    steps: int = 0
    best: float = math.inf
    best_step: int = 0
    low_energy: float | None = None
    low_step: int = 0
    cap_scale: float = 1.0
    cap_until: int = -1
    resets: int = 0
    recoveries: int = 0
    evaluations: int = 0
    precon_iterations: int = 0
    preconditioned: bool = False

    @classmethod
    def start(cls, positions, params: LbfgsParams | None = None, step: int = 0) -> "LbfgsState":
        """A fresh stage at ``positions`` (empty memory), numbered from ``step``."""
        params = params or LbfgsParams()
        x = np.array(positions, dtype=np.float64)
        if x.ndim != 2 or x.shape[1] != 3:
            raise InputError(f"positions must have shape (N, 3), got {x.shape}")
        return cls(x, int(step), _Memory(int(params.memory), 3 * x.shape[0]))

    def begin_preconditioned_stage(self) -> None:
        """Turn this state, in place, into a fresh preconditioned stage at its current
        point and step: the memory emptied (its arrays reused: no second set of pairs is
        held), the counters and the stall test started again."""
        self.memory.reset()
        fresh = LbfgsState(self.positions, int(self.step), self.memory, preconditioned=True)
        for field in dataclasses.fields(LbfgsState):
            setattr(self, field.name, getattr(fresh, field.name))

    def copy(self) -> "LbfgsState":
        """An independent copy (the memory's arrays copied too)."""
        m = self.memory
        mem = _Memory(m.m, m.S.shape[1])
        mem.S[...], mem.Y[...], mem.rho[...] = m.S, m.Y, m.rho
        mem.count, mem.head = m.count, m.head
        return dataclasses.replace(self, positions=self.positions.copy(), memory=mem)

    #: ``as_record`` names: arrays (flattened) and scalars of a trajectory frame's restart
    RECORD_ARRAYS = ("lbfgs_s", "lbfgs_y", "lbfgs_rho")
    RECORD_SCALARS = ("lbfgs_count", "lbfgs_head", "lbfgs_steps", "lbfgs_best",
                      "lbfgs_best_step", "lbfgs_low_energy", "lbfgs_low_step",
                      "lbfgs_cap_scale", "lbfgs_cap_until", "lbfgs_resets",
                      "lbfgs_recoveries", "lbfgs_evaluations", "lbfgs_precon_iterations",
                      "lbfgs_preconditioned")

    def as_record(self) -> dict:
        """Flat arrays and scalars (``RECORD_ARRAYS``, ``RECORD_SCALARS``; positions and
        step are the frame's own) for a trajectory frame's restart group."""
        m = self.memory
        return {"lbfgs_s": m.S.ravel(), "lbfgs_y": m.Y.ravel(), "lbfgs_rho": m.rho,
                "lbfgs_count": int(m.count), "lbfgs_head": int(m.head),
                "lbfgs_steps": int(self.steps), "lbfgs_best": float(self.best),
                "lbfgs_best_step": int(self.best_step),
                "lbfgs_low_energy": math.nan if self.low_energy is None
                else float(self.low_energy),
                "lbfgs_low_step": int(self.low_step), "lbfgs_cap_scale": float(self.cap_scale),
                "lbfgs_cap_until": int(self.cap_until), "lbfgs_resets": int(self.resets),
                "lbfgs_recoveries": int(self.recoveries),
                "lbfgs_evaluations": int(self.evaluations),
                "lbfgs_precon_iterations": int(self.precon_iterations),
                "lbfgs_preconditioned": int(self.preconditioned)}

    @classmethod
    def from_record(cls, positions, step: int, record: dict) -> "LbfgsState":
        """The state :meth:`as_record` wrote, at the frame's ``positions`` and ``step``
        (a record without ``lbfgs_preconditioned``, from an older file: a plain stage)."""
        x = np.array(positions, dtype=np.float64)
        rho = np.array(record["lbfgs_rho"], np.float64)
        m = rho.shape[0]
        mem = _Memory(m, 3 * x.shape[0])
        mem.S[...] = np.asarray(record["lbfgs_s"], np.float32).reshape(m, -1)
        mem.Y[...] = np.asarray(record["lbfgs_y"], np.float32).reshape(m, -1)
        mem.rho[...] = rho
        mem.count, mem.head = int(record["lbfgs_count"]), int(record["lbfgs_head"])
        low = float(record["lbfgs_low_energy"])
        return cls(x, int(step), mem, int(record["lbfgs_steps"]), float(record["lbfgs_best"]),
                   int(record["lbfgs_best_step"]), None if math.isnan(low) else low,
                   int(record["lbfgs_low_step"]), float(record["lbfgs_cap_scale"]),
                   int(record["lbfgs_cap_until"]), int(record["lbfgs_resets"]),
                   int(record["lbfgs_recoveries"]), int(record["lbfgs_evaluations"]),
                   int(record["lbfgs_precon_iterations"]),
                   bool(record.get("lbfgs_preconditioned") or 0))


def lbfgs_relax(force_fn, positions, params: LbfgsParams | None = None, *,
                force_tol: float = 1e-10, max_steps: int = 100_000, observer=None,
                step0: int = 0, precondition=None, state: LbfgsState | None = None
                ) -> LbfgsResult:
    """Drive max_b |r_b| below ``force_tol`` (γR0) by L-BFGS (module docstring).

    ``force_fn(x) -> (r (N, 3), energy or None)``; ``observer(step, x, residual, energy)``
    after every accepted step and at the start; ``step0`` offsets the step numbers it sees
    (a continued run). ``state``: an :class:`LbfgsState` to continue from (a restart:
    ``positions`` and ``step0`` are then its own) and to keep up to date in place (what an
    observer saves for a restart); ``max_steps`` counts the steps of this call, the stall
    test and the ``reason`` the whole stage. ModelValidityError propagates after
    MAX_RECOVERIES take-backs.
    """
    params = params or LbfgsParams()
    st = LbfgsState.start(positions, params, step0) if state is None else state
    fresh = state is None or (st.steps == 0 and st.evaluations == 0)
    step0 = st.step - st.steps           # the run's step number of the stage's first point
    x = st.positions
    n = x.shape[0]
    mem = st.memory
    r, E = force_fn(x)
    res = _largest_row_norm(r)
    history = [res]
    if fresh:                   # a restart re-evaluates the point its state was saved at
        st.evaluations += 1
        st.best, st.best_step, st.low_energy, st.low_step = res, 0, E, 0
    taken = 0
    reason = ""
    converged = False
    if observer is not None:
        observer(st.step, x, res, E)
    while True:
        if res < force_tol:
            converged = True
            reason = (f"max |r| = {res:.3g} < force_tol = {force_tol:g} after {st.steps} "
                      f"L-BFGS steps")
            break
        if taken >= max_steps:
            reason = f"L-BFGS reached max_steps with max |r| = {res:.3g}"
            break
        if st.steps - max(st.best_step, st.low_step) > params.patience:
            reason = (f"L-BFGS stalled: max |r| did not halve in {params.patience} steps "
                      f"(best {st.best:.3g}, now {res:.3g})"
                      + (" nor did the energy fall" if E is not None else ""))
            break
        if st.steps >= st.cap_until:
            st.cap_scale = 1.0
        cap = params.max_step * st.cap_scale
        P = precondition() if precondition is not None else None
        p = mem.apply(r, P)
        if p is not None:
            p = p.reshape(n, 3)
            if not _dot(p.ravel(), np.ascontiguousarray(r).ravel()) > 0.0:
                mem.reset()
                st.resets += 1
                p = None
        if p is None:
            d = r if P is None else P.apply(r)
            p = d * (min(params.first_step, cap) / max(_largest_row_norm(d), 1e-300))
        if P is not None:
            st.precon_iterations += P.iterations
            P = None                # released before the next evaluation (peak memory)
        p = _capped(p, cap)
        xn = x + p
        try:
            rn, En = force_fn(xn)
        except ModelValidityError:
            st.recoveries += 1
            if st.recoveries > MAX_RECOVERIES:
                raise
            mem.reset()
            st.cap_scale *= 0.25
            st.cap_until = st.steps + max(1, params.patience // 10)
            force_fn(x)             # back to the last solvable configuration (warm start)
            st.evaluations += 2
            continue
        st.evaluations += 1
        resn = _largest_row_norm(rn)
        mem.push((xn - x).ravel(), (r - rn).ravel())
        x, r, E, res = xn, rn, En, resn
        st.steps += 1
        taken += 1
        st.positions, st.step = x, step0 + st.steps
        history.append(res)
        if res < 0.5 * st.best:
            st.best, st.best_step = res, st.steps
        if (E is not None and st.low_energy is not None
                and E < st.low_energy - ENERGY_PROGRESS * abs(st.low_energy)):
            st.low_energy, st.low_step = E, st.steps
        if observer is not None:
            observer(st.step, x, res, E)
    return LbfgsResult(x, converged, res, taken, st.evaluations, np.asarray(history), reason,
                       st.resets, st.recoveries, st.precon_iterations)
