r"""FIRE relaxation (Bitzek et al., PRL 97, 170201 (2006)) with a per-bubble step cap.

Units: lengths in R0, forces in γR0, energies in γR0²; FIRE's fictitious dynamics uses a unit
mass per bubble, so time is in units of τ = √(m R0/γ) with m = 1 (dt is dimensionless).

One FIRE step from (x, v, dt, α, n₊), with F = F(x) (Bitzek et al. 2006; semi-implicit Euler)::

    P = Σ_i F_i·v_i
    P ≥ 0:  v ← (1−α) v + α |v| F/|F|                (|·| over the whole system)
            if n₊ > n_min: dt ← min(f_inc dt, dt_max), α ← f_α α
            n₊ ← n₊ + 1
    P < 0:  v ← 0, dt ← f_dec dt, α ← α_start, n₊ ← 0
    v ← v + dt F
    Δx_i = dt v_i, scaled to |Δx_i| ≤ max_step for EACH bubble i
    x ← x + Δx

(P = 0 at a start from rest counts as "downhill", so the first step does not halve dt.) The
cap acts per bubble, not on the global norm (which would shrink as 1/√N, as in ASE).

Convergence: the residual is max_i |F_i| (γR0); FIRE stops when it is < ``force_tol``
(default 1e-10). A run that exhausts ``max_steps`` returns ``converged=False`` with the
residual at its final positions — never a silent return.

API
---
``FireParams(dt_start=0.1, dt_max=0.5, max_step=0.1, n_min=5, f_inc=1.1, f_dec=0.5,
alpha_start=0.1, f_alpha=0.99)``   (dt in τ, max_step in R0)
``FireState(positions, velocities, dt, alpha, n_since_negative=0, step=0, list_origin=None)``;
``FireState.start(positions, params)`` starts from rest. Everything FIRE needs is in the state
(``list_origin``: where the fused pairwise path last built its neighbour list), so a run
resumed from a saved state is bit-identical to an uninterrupted one (given a deterministic
force_fn).
``FireResult(state, converged, residual, steps, history, energies=None, info={})``: ``steps``
taken by this call, ``history`` the residual at each force evaluation (steps + 1 values),
``energies`` likewise when the force function returns energies.
``fire_relax(force_fn, state, params=None, force_tol=1e-10, max_steps=100_000, observer=None,
every=1)``: ``force_fn(positions) -> (forces (N,3), energy or None)``; ``observer(step, state,
residual)`` at every force evaluation whose global step is a multiple of ``every`` and at the
end (the state is live: copy what you keep).

The fused pairwise path (neighbour list, pair forces and this FIRE update in one numba loop:
``fire_relax_pairwise``, ``FusedPairwiseForces``, ``pairwise_force_fn``, ``PAIRWISE_SKIN``,
``PAIR_CHUNKS``) lives in :mod:`mwsim.engine.fused_pairwise`; those names are importable from
here too. Its loop runs the kernels of this module (:func:`_fire_scalars`, :func:`_fire_step`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from mwsim._lazy import lazy_getattr
from mwsim.errors import ConvergenceError, InputError

#: names of the fused pairwise path, importable from this module (resolved on first use:
#: mwsim.engine.fused_pairwise imports this module)
_FUSED_PAIRWISE_NAMES = ("FusedPairwiseForces", "PAIR_CHUNKS", "PAIRWISE_SKIN",
                         "fire_relax_pairwise", "pairwise_force_fn")
__getattr__ = lazy_getattr(__name__, dict.fromkeys(_FUSED_PAIRWISE_NAMES,
                                                   "mwsim.engine.fused_pairwise"))


@dataclass
class FireParams:
    """FIRE parameters (Bitzek et al. 2006 defaults for n_min, f_inc, f_dec, α_start, f_α).

    dt_start : initial time step (τ), default 0.1.   dt_max : largest time step (τ), default 0.5.
    max_step : largest displacement of any one bubble in one step (R0), default 0.1.
    n_min : downhill steps before dt grows, default 5.   f_inc : dt growth factor, 1.1.
    f_dec : dt reduction on an uphill step, 0.5.   alpha_start : initial mixing α, 0.1.
    f_alpha : α decay factor, 0.99.
    """

    dt_start: float = 0.1
    dt_max: float = 0.5
    max_step: float = 0.1
    n_min: int = 5
    f_inc: float = 1.1
    f_dec: float = 0.5
    alpha_start: float = 0.1
    f_alpha: float = 0.99

    def __post_init__(self):
        def positive(name):
            value = getattr(self, name)
            if not (isinstance(value, (int, float, np.floating, np.integer))
                    and math.isfinite(value) and value > 0):
                raise InputError(f"FireParams.{name} must be positive and finite, got {value!r}")
        for name in ("dt_start", "dt_max", "max_step", "f_inc", "alpha_start"):
            positive(name)
        if self.dt_start > self.dt_max:
            raise InputError(f"FireParams.dt_start = {self.dt_start} exceeds dt_max = {self.dt_max}")
        if not (isinstance(self.n_min, (int, np.integer)) and self.n_min >= 0):
            raise InputError(f"FireParams.n_min must be an integer ≥ 0, got {self.n_min!r}")
        if not self.f_inc >= 1:
            raise InputError(f"FireParams.f_inc must be ≥ 1, got {self.f_inc}")
        for name in ("f_dec", "f_alpha"):
            value = getattr(self, name)
            if not 0 < value < 1:
                raise InputError(f"FireParams.{name} must lie in (0, 1), got {value}")
        if not self.alpha_start < 1:
            raise InputError(f"FireParams.alpha_start must lie in (0, 1), got {self.alpha_start}")

    def as_tuple(self):
        """(dt_max τ, max_step R0, n_min, f_inc, f_dec, alpha_start, f_alpha): the order in
        which the numba kernels (:func:`_fire_step`) take them."""
        return (float(self.dt_max), float(self.max_step), int(self.n_min), float(self.f_inc),
                float(self.f_dec), float(self.alpha_start), float(self.f_alpha))


@dataclass
class FireState:
    """Everything FIRE carries from one step to the next (exact restarts).

    ``list_origin`` (fused pairwise path only, else None): the positions at which the
    neighbour list was last built. The fused path rebuilds its list from them on a restart,
    so that the pair order — hence every floating-point sum — is the one the uninterrupted
    run used (same ``skin`` required).
    """

    positions: np.ndarray
    velocities: np.ndarray
    dt: float
    alpha: float
    n_since_negative: int = 0
    step: int = 0
    list_origin: np.ndarray | None = None

    @classmethod
    def start(cls, positions, params: FireParams | None = None, step: int = 0) -> "FireState":
        """At rest at ``positions`` with dt = dt_start, α = alpha_start (``step``: the step
        count it continues, e.g. after another method's stage)."""
        params = params or FireParams()
        pos = np.array(positions, dtype=np.float64)
        if pos.ndim != 2 or pos.shape[1] != 3:
            raise InputError(f"positions must have shape (N, 3), got {pos.shape}")
        return cls(pos, np.zeros_like(pos), float(params.dt_start), float(params.alpha_start), 0,
                   int(step))

    def copy(self) -> "FireState":
        """An independent copy (arrays copied)."""
        return FireState(self.positions.copy(), self.velocities.copy(), float(self.dt),
                         float(self.alpha), int(self.n_since_negative), int(self.step),
                         None if self.list_origin is None else self.list_origin.copy())


@dataclass
class FireResult:
    """Outcome of a FIRE run; ``converged`` is False when max_steps ran out.

    state : the FireState at the end.   residual : max_i |F_i| there (γR0).
    steps : FIRE updates taken by this call.   history : max_i |F_i| (γR0) at each force
    evaluation (steps + 1 values).   energies : the energy (γR0²) at each evaluation, or
    None when the force function gives none.   info : path-specific details.
    """

    state: FireState
    converged: bool
    residual: float
    steps: int
    history: np.ndarray
    energies: np.ndarray | None = None
    info: dict = field(default_factory=dict)

    @property
    def positions(self) -> np.ndarray:
        """The final positions (N, 3), R0."""
        return self.state.positions


# ---------------------------------------------------------------------------
# numba kernels of the FIRE update (also run by the fused pairwise loop)
# ---------------------------------------------------------------------------
@njit(cache=True)
def _fire_scalars(F, v):
    """(P = F·v, |v|², |F|², max_i |F_i|²) over the whole system."""
    P = 0.0
    vv = 0.0
    ff = 0.0
    fmax2 = 0.0
    for i in range(F.shape[0]):
        f0 = F[i, 0]
        f1 = F[i, 1]
        f2 = F[i, 2]
        q = f0 * f0 + f1 * f1 + f2 * f2
        P += f0 * v[i, 0] + f1 * v[i, 1] + f2 * v[i, 2]
        vv += v[i, 0] * v[i, 0] + v[i, 1] * v[i, 1] + v[i, 2] * v[i, 2]
        ff += q
        if q > fmax2:
            fmax2 = q
    return P, vv, ff, fmax2


@njit(cache=True)
def _fire_step(x, v, F, P, vv, ff, dt, alpha, npos, dt_max, max_step, n_min, f_inc, f_dec,
               alpha_start, f_alpha, ref, half_skin):
    """One FIRE step in place on x, v (module docstring), given the scalars of _fire_scalars.

    Returns (dt, α, n₊, moved) with moved = some |x_i − ref_i| > half_skin (R0) after the
    step (the fused pairwise loop's list check; ``half_skin = inf`` never triggers it).
    """
    n = x.shape[0]
    if P >= 0.0:
        if ff > 0.0:
            mix = alpha * math.sqrt(vv) / math.sqrt(ff)
        else:
            mix = 0.0
        keep = 1.0 - alpha
        if npos > n_min:
            dt = min(dt * f_inc, dt_max)
            alpha = alpha * f_alpha
        npos += 1
    else:
        mix = 0.0
        keep = 0.0
        dt = dt * f_dec
        alpha = alpha_start
        npos = 0
    cap2 = max_step * max_step
    h2 = half_skin * half_skin
    moved = False
    for i in range(n):
        v0 = keep * v[i, 0] + mix * F[i, 0] + dt * F[i, 0]
        v1 = keep * v[i, 1] + mix * F[i, 1] + dt * F[i, 1]
        v2 = keep * v[i, 2] + mix * F[i, 2] + dt * F[i, 2]
        v[i, 0] = v0
        v[i, 1] = v1
        v[i, 2] = v2
        d0 = dt * v0
        d1 = dt * v1
        d2 = dt * v2
        d2sum = d0 * d0 + d1 * d1 + d2 * d2
        if d2sum > cap2:
            scale = max_step / math.sqrt(d2sum)
            d0 *= scale
            d1 *= scale
            d2 *= scale
        x0 = x[i, 0] + d0
        x1 = x[i, 1] + d1
        x2 = x[i, 2] + d2
        x[i, 0] = x0
        x[i, 1] = x1
        x[i, 2] = x2
        e0 = x0 - ref[i, 0]
        e1 = x1 - ref[i, 1]
        e2 = x2 - ref[i, 2]
        if e0 * e0 + e1 * e1 + e2 * e2 > h2:
            moved = True
    return dt, alpha, npos, moved


# ---------------------------------------------------------------------------
# generic FIRE
# ---------------------------------------------------------------------------
def _check_forces(forces, shape, step):
    """``forces`` as a float64 array of ``shape``; InputError if the shape is wrong,
    ConvergenceError if any entry is not finite."""
    F = np.ascontiguousarray(forces, dtype=np.float64)
    if F.shape != shape:
        raise InputError(f"force_fn returned forces of shape {F.shape}, expected {shape}")
    if not np.all(np.isfinite(F)):
        bad = int(np.flatnonzero(~np.isfinite(F).all(axis=1))[0])
        raise ConvergenceError(f"FIRE step {step}: force_fn returned non-finite forces "
                               f"(bubble {bad}: {F[bad].tolist()})")
    return F


def _check_run_args(force_tol, max_steps, every):
    """InputError unless force_tol > 0 (γR0), max_steps ≥ 0 and every ≥ 1 (integers)."""
    if not (math.isfinite(force_tol) and force_tol > 0):
        raise InputError(f"force_tol must be positive and finite, got {force_tol}")
    if not (isinstance(max_steps, (int, np.integer)) and max_steps >= 0):
        raise InputError(f"max_steps must be an integer ≥ 0, got {max_steps!r}")
    if not (isinstance(every, (int, np.integer)) and every >= 1):
        raise InputError(f"every must be an integer ≥ 1, got {every!r}")


def fire_relax(force_fn, state: FireState, params: FireParams | None = None,
               force_tol: float = 1e-10, max_steps: int = 100_000, observer=None,
               every: int = 1) -> FireResult:
    """Relax with FIRE until max_i |F_i| < force_tol (γR0) or ``max_steps`` updates.

    force_fn : ``force_fn(positions (N,3), R0) -> (forces (N,3) γR0, energy γR0² or None)``
        (forces alone also accepted).
    state : the FireState to start from; not modified (the result holds a new one).
    params : FireParams (default ``FireParams()``).
    observer : ``observer(step, state, residual γR0)`` at every force evaluation whose global
        step is a multiple of ``every``, and at the end.
    See the module docstring for the step itself.
    """
    params = params or FireParams()
    _check_run_args(force_tol, max_steps, every)
    st = state.copy()
    st.list_origin = None                 # only the fused pairwise path uses it
    x, v = st.positions, st.velocities
    if v.shape != x.shape:
        raise InputError(f"FireState velocities shape {v.shape} differs from positions {x.shape}")
    dt, alpha, npos = float(st.dt), float(st.alpha), int(st.n_since_negative)
    pars = params.as_tuple()
    history = []
    energies = []
    have_energy = True
    steps = 0
    converged = False
    while True:
        out = force_fn(x)
        forces, energy = out if isinstance(out, tuple) else (out, None)
        F = _check_forces(forces, x.shape, st.step)
        P, vv, ff, fmax2 = _fire_scalars(F, v)
        res = math.sqrt(fmax2)
        history.append(res)
        if energy is None:
            have_energy = False
        else:
            energies.append(float(energy))
        st.dt, st.alpha, st.n_since_negative = dt, alpha, npos
        converged = res < force_tol
        done = converged or steps >= max_steps
        if observer is not None and (done or st.step % every == 0):
            observer(st.step, st, res)
        if done:
            break
        dt, alpha, npos, _ = _fire_step(x, v, F, P, vv, ff, dt, alpha, npos, *pars, x, math.inf)
        steps += 1
        st.step += 1
    return FireResult(state=st, converged=bool(converged), residual=res, steps=steps,
                      history=np.asarray(history),
                      energies=np.asarray(energies) if have_energy else None)
