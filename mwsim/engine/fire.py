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
(``list_origin``: where the fused path last built its neighbour list), so a run resumed from a
saved state is bit-identical to an uninterrupted one (given a deterministic force_fn).
``FireResult(state, converged, residual, steps, history, energies=None, info={})``: ``steps``
taken by this call, ``history`` the residual at each force evaluation (steps + 1 values),
``energies`` likewise when the force function returns energies.
``fire_relax(force_fn, state, params=None, force_tol=1e-10, max_steps=100_000, observer=None,
every=1)``: ``force_fn(positions) -> (forces (N,3), energy or None)``; ``observer(step, state,
residual)`` at every force evaluation whose global step is a multiple of ``every`` and at the
end (the state is live: copy what you keep).
``fire_relax_pairwise(positions, radii, box, law, walls=None, body_forces=None,
force_tol=1e-10, params=None, state=None, max_steps=100_000, skin=0.3, threads=1,
observer=None, every=1000, method="auto")``: the fast path for pairwise laws — neighbour list,
pair forces and FIRE update fused in one numba loop that returns to Python only to rebuild the
neighbour list (or to call the observer every ``every`` steps). At each list build the bubbles
are renumbered in cell order (partners close in memory); results come back in the caller's
order. ``threads`` = 1 (serial) or ≥ 2 (numba parallel: the pair list split into ``threads``
fixed chunks, each into its own force buffer, summed in a fixed order — deterministic for a
given thread count). Same FIRE algorithm as :func:`fire_relax` (the same kernels do the
update). ``info``: n_builds, build_steps, energy (γR0²), threads, method.
``pairwise_force_fn(radii, box, law, walls=None, body_forces=None, skin=0.3)``: the obvious
reference force function (find_contacts + PairwiseLaw), for :func:`fire_relax`.

Pairwise forces: contact c between a and b along the unit normal n_c (a → b) with magnitude
F_c = −dU/dd ≥ 0 pushes a by −F_c n_c and b by +F_c n_c; a wall contact (σ = R_a, the wall
as a mirror bubble) pushes a by +F_c along the wall normal. Body forces (N,3) are added.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit, prange, get_num_threads, set_num_threads

from mwsim.errors import ConvergenceError, InputError
from mwsim.models.pairwise import PairwiseLaw, pair_law

#: status codes of the fused loop
_CONVERGED = 0
_MAXSTEPS = 1
_REBUILD = 2

#: default Verlet skin of the pairwise fast path (units R0)
PAIRWISE_SKIN = 0.3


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
        return FireState(self.positions.copy(), self.velocities.copy(), float(self.dt),
                         float(self.alpha), int(self.n_since_negative), int(self.step),
                         None if self.list_origin is None else self.list_origin.copy())


@dataclass
class FireResult:
    """Outcome of a FIRE run; ``converged`` is False when max_steps ran out."""

    state: FireState
    converged: bool
    residual: float
    steps: int
    history: np.ndarray
    energies: np.ndarray | None = None
    info: dict = field(default_factory=dict)

    @property
    def positions(self) -> np.ndarray:
        return self.state.positions


# ---------------------------------------------------------------------------
# numba kernels (FIRE update and the fused pairwise loop live together here)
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

    Returns (dt, α, n₊, moved) with moved = some |x_i − ref_i| > half_skin after the step.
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


@njit(cache=True)
def _pair_forces_serial(x, radii, pi, pj, svec, law, p0, p1, wpts, wnrm, body, F):
    """F ← body + pair forces + wall forces; returns the energy U (γR0²)."""
    n = x.shape[0]
    for i in range(n):
        F[i, 0] = body[i, 0]
        F[i, 1] = body[i, 1]
        F[i, 2] = body[i, 2]
    U = _pair_range(x, radii, pi, pj, svec, law, p0, p1, 0, pi.shape[0], F)
    U += _wall_forces(x, radii, law, p0, p1, wpts, wnrm, F)
    return U


@njit(cache=True)
def _pair_range(x, radii, pi, pj, svec, law, p0, p1, lo, hi, F):
    """Add the forces of candidate pairs lo:hi to F (a on −, b on +); return their energy."""
    U = 0.0
    for c in range(lo, hi):
        i = pi[c]
        j = pj[c]
        d0 = x[j, 0] + svec[c, 0] - x[i, 0]
        d1 = x[j, 1] + svec[c, 1] - x[i, 1]
        d2 = x[j, 2] + svec[c, 2] - x[i, 2]
        sig = radii[i] + radii[j]
        r2 = d0 * d0 + d1 * d1 + d2 * d2
        if r2 < sig * sig:
            d = math.sqrt(r2)
            fc, uc, _ = pair_law(law, p0, p1, d, sig, 0.5 * sig)
            U += uc
            g = fc / d
            F[i, 0] -= g * d0
            F[i, 1] -= g * d1
            F[i, 2] -= g * d2
            F[j, 0] += g * d0
            F[j, 1] += g * d1
            F[j, 2] += g * d2
    return U


@njit(cache=True)
def _wall_forces(x, radii, law, p0, p1, wpts, wnrm, F):
    U = 0.0
    for w in range(wpts.shape[0]):
        for i in range(x.shape[0]):
            dist = ((x[i, 0] - wpts[w, 0]) * wnrm[w, 0] + (x[i, 1] - wpts[w, 1]) * wnrm[w, 1]
                    + (x[i, 2] - wpts[w, 2]) * wnrm[w, 2])
            if dist < radii[i]:
                fc, uc, _ = pair_law(law, p0, p1, dist, radii[i], radii[i])
                U += uc
                F[i, 0] += fc * wnrm[w, 0]
                F[i, 1] += fc * wnrm[w, 1]
                F[i, 2] += fc * wnrm[w, 2]
    return U


@njit(cache=True, parallel=True)
def _pair_forces_parallel(x, radii, pi, pj, svec, law, p0, p1, wpts, wnrm, body, F, Fbuf, Ubuf):
    """As :func:`_pair_forces_serial`, pairs split into Fbuf.shape[0] fixed chunks, one per
    thread, each into its own buffer, summed in a fixed order (deterministic)."""
    n = x.shape[0]
    nchunk = Fbuf.shape[0]
    m = pi.shape[0]
    for t in prange(nchunk):
        Ft = Fbuf[t]
        if t == 0:
            for i in range(n):
                Ft[i, 0] = body[i, 0]
                Ft[i, 1] = body[i, 1]
                Ft[i, 2] = body[i, 2]
        else:
            for i in range(n):
                Ft[i, 0] = 0.0
                Ft[i, 1] = 0.0
                Ft[i, 2] = 0.0
        lo = (m * t) // nchunk
        hi = (m * (t + 1)) // nchunk
        Ubuf[t] = _pair_range(x, radii, pi, pj, svec, law, p0, p1, lo, hi, Ft)
    U = 0.0
    for t in range(nchunk):
        U += Ubuf[t]
    for i in range(n):
        for k in range(3):
            s = Fbuf[0, i, k]
            for t in range(1, nchunk):
                s += Fbuf[t, i, k]
            F[i, k] = s
    U += _wall_forces(x, radii, law, p0, p1, wpts, wnrm, F)
    return U


@njit(cache=True)
def _fire_pairwise_loop(x, v, F, ref, half_skin, radii, pi, pj, svec, law, p0, p1, wpts, wnrm,
                        body, Fbuf, Ubuf, parallel, dt, alpha, npos, dt_max, max_step, n_min,
                        f_inc, f_dec, alpha_start, f_alpha, tol, max_steps, hist, ehist):
    """Fused FIRE: up to max_steps updates; stops at convergence or when the list needs a rebuild.

    hist/ehist receive the residual/energy of each force evaluation. Returns
    (status, steps taken, evaluations, dt, α, n₊).
    """
    steps = 0
    evals = 0
    while True:
        if parallel:
            U = _pair_forces_parallel(x, radii, pi, pj, svec, law, p0, p1, wpts, wnrm, body, F,
                                      Fbuf, Ubuf)
        else:
            U = _pair_forces_serial(x, radii, pi, pj, svec, law, p0, p1, wpts, wnrm, body, F)
        P, vv, ff, fmax2 = _fire_scalars(F, v)
        res = math.sqrt(fmax2)
        hist[evals] = res
        ehist[evals] = U
        evals += 1
        if not math.isfinite(ff):
            return -1, steps, evals, dt, alpha, npos
        if res < tol:
            return _CONVERGED, steps, evals, dt, alpha, npos
        if steps >= max_steps:
            return _MAXSTEPS, steps, evals, dt, alpha, npos
        dt, alpha, npos, moved = _fire_step(x, v, F, P, vv, ff, dt, alpha, npos, dt_max,
                                            max_step, n_min, f_inc, f_dec, alpha_start, f_alpha,
                                            ref, half_skin)
        steps += 1
        if moved:
            return _REBUILD, steps, evals, dt, alpha, npos


# ---------------------------------------------------------------------------
# generic FIRE
# ---------------------------------------------------------------------------
def _check_forces(forces, shape, step):
    F = np.ascontiguousarray(forces, dtype=np.float64)
    if F.shape != shape:
        raise InputError(f"force_fn returned forces of shape {F.shape}, expected {shape}")
    if not np.all(np.isfinite(F)):
        bad = int(np.flatnonzero(~np.isfinite(F).all(axis=1))[0])
        raise ConvergenceError(f"FIRE step {step}: force_fn returned non-finite forces "
                               f"(bubble {bad}: {F[bad].tolist()})")
    return F


def _check_run_args(force_tol, max_steps, every):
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

    ``state`` is not modified (the result holds a new one). See the module docstring.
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


# ---------------------------------------------------------------------------
# pairwise: reference force function and the fused fast path
# ---------------------------------------------------------------------------
def _as_law(law) -> PairwiseLaw:
    if isinstance(law, PairwiseLaw):
        return law
    if isinstance(law, str):
        return PairwiseLaw(law)
    raise InputError(f"law must be a PairwiseLaw or one of 'two-body', 'harmonic', 'hertz'; "
                     f"got {law!r}")


def _body_array(body_forces, n):
    if body_forces is None:
        return np.zeros((n, 3))
    body = np.asarray(body_forces, dtype=np.float64)
    if body.shape == (3,):
        body = np.broadcast_to(body, (n, 3))
    if body.shape != (n, 3) or not np.all(np.isfinite(body)):
        raise InputError(f"body_forces must be finite with shape ({n}, 3) or (3,), got "
                         f"shape {body.shape}")
    return np.ascontiguousarray(body)


def pairwise_force_fn(radii, box, law, walls=None, body_forces=None, skin=PAIRWISE_SKIN,
                      method="auto"):
    """force_fn(positions) -> (forces, energy) for :func:`fire_relax`: the obvious path.

    find_contacts on a NeighbourList's candidates, then PairwiseLaw.evaluate per contact
    (bubble pairs σ = R_a + R_b; walls σ = R_a), forces scattered with np.add.at.
    """
    from mwsim.geometry.contacts import find_contacts
    from mwsim.geometry.neighbours import NeighbourList
    from mwsim.geometry.walls import as_walls

    law = _as_law(law)
    rad = np.asarray(radii, dtype=np.float64)
    walls = as_walls(walls)
    body = _body_array(body_forces, rad.shape[0])
    nl = NeighbourList(box, cutoff=0.0, skin=skin, method=method)

    def force_fn(positions):
        nl.update(positions, rad)
        cs = find_contacts(positions, rad, box, walls, margin=0.0, pairs=nl.candidates)
        wall = cs.wall >= 0
        sigma = np.where(wall, rad[cs.a], rad[cs.a] + rad[np.maximum(cs.b, 0)])
        rbar = np.where(wall, rad[cs.a], 0.5 * sigma)
        Fc, Uc, _ = law.evaluate(cs.distance, sigma, rbar)
        F = body.copy()
        pair = ~wall
        np.add.at(F, cs.a[pair], -Fc[pair, None] * cs.normal[pair])
        np.add.at(F, cs.b[pair], Fc[pair, None] * cs.normal[pair])
        np.add.at(F, cs.a[wall], -Fc[wall, None] * cs.normal[wall])   # normal = −wall normal
        return F, float(Uc.sum())

    force_fn.neighbour_list = nl
    return force_fn


#: fixed chunks of the candidate pairs in :class:`FusedPairwiseForces` (a fixed number, not
#: the thread count, so the forces are the same bit for bit on any number of threads)
PAIR_CHUNKS = 8


@njit(cache=True, parallel=True)
def _pair_forces_chunked(x, radii, pi, pj, svec, law, p0, p1, wpts, wnrm, body, F, Fbuf,
                         Ubuf):
    """F ← body + pair forces + wall forces, returns U: the candidate pairs in
    Fbuf.shape[0] fixed chunks, each into its own buffer, then every bubble's chunk
    buffers summed in chunk order (both passes in parallel, neither depends on the thread
    count)."""
    n = x.shape[0]
    nchunk = Fbuf.shape[0]
    m = pi.shape[0]
    for t in prange(nchunk):
        Ft = Fbuf[t]
        for i in range(n):
            Ft[i, 0] = 0.0
            Ft[i, 1] = 0.0
            Ft[i, 2] = 0.0
        Ubuf[t] = _pair_range(x, radii, pi, pj, svec, law, p0, p1, (m * t) // nchunk,
                              (m * (t + 1)) // nchunk, Ft)
    for t in prange(nchunk):
        for i in range((n * t) // nchunk, (n * (t + 1)) // nchunk):
            for k in range(3):
                s = body[i, k]
                for u in range(nchunk):
                    s += Fbuf[u, i, k]
                F[i, k] = s
    U = 0.0
    for t in range(nchunk):
        U += Ubuf[t]
    U += _wall_forces(x, radii, law, p0, p1, wpts, wnrm, F)
    return U


class FusedPairwiseForces:
    """``forces(positions) -> (F (N, 3), U)`` for a pairwise law on the fused path: the
    candidate pairs of :func:`fire_relax_pairwise` (cell list in cell order, rebuilt when a
    bubble has moved more than skin/2 since the last build) and its pair kernel, in
    PAIR_CHUNKS fixed chunks (:func:`_pair_forces_chunked`). The same forces as
    :func:`pairwise_force_fn` up to round-off, at a fraction of the cost (no contact table):
    the force function of a pairwise L-BFGS (relax's ``prerelax`` stage).
    ``n_builds``: neighbour-list builds so far. Memory: the chunk buffers are
    PAIR_CHUNKS × 24 = 192 B per bubble, plus the renumbered copies (80 B) and the list."""

    def __init__(self, radii, box, law, walls=None, body_forces=None, skin=PAIRWISE_SKIN,
                 method="auto"):
        from mwsim.geometry.walls import as_walls
        law = _as_law(law)
        self.radii = np.ascontiguousarray(radii, dtype=np.float64)
        n = self.radii.shape[0]
        walls = as_walls(walls)
        self._wpts = np.ascontiguousarray(walls.points, np.float64).reshape(-1, 3)
        self._wnrm = np.ascontiguousarray(walls.normals, np.float64).reshape(-1, 3)
        self._body = _body_array(body_forces, n)
        self._law = (law.law_id, *law.params)
        self._half_skin = 0.5 * float(skin)
        self._builder = _PairBuilder(box, self.radii, float(skin), method)
        self._moved_more_than = self._builder.nb._moved_more_than
        self._ref = None
        self._list = None
        self._xs = np.empty((n, 3))
        self._Fs = np.empty((n, 3))
        self._rs = np.empty(n)
        self._bs = np.empty((n, 3))
        self._Fbuf = np.empty((PAIR_CHUNKS, n, 3))
        self._Ubuf = np.empty(PAIR_CHUNKS)

    @property
    def n_builds(self) -> int:
        return self._builder.n_builds

    def __call__(self, positions):
        x = np.ascontiguousarray(positions, dtype=np.float64)
        if self._ref is None or self._moved_more_than(x, self._ref, self._half_skin):
            self._ref = x.copy()
            self._list = self._builder.build(self._ref)
            perm = self._list[0]
            self._rs[:] = self.radii[perm]
            _gather_rows(self._body, perm, self._bs)
        perm, pi, pj, svec = self._list
        _gather_rows(x, perm, self._xs)
        law, p0, p1 = self._law
        U = _pair_forces_chunked(self._xs, self._rs, pi, pj, svec, law, p0, p1, self._wpts,
                                 self._wnrm, self._bs, self._Fs, self._Fbuf, self._Ubuf)
        F = np.empty_like(self._Fs)
        _scatter_rows(self._Fs, perm, F)
        if not (math.isfinite(U) and np.isfinite(F).all()):
            raise ConvergenceError("non-finite forces in the fused pairwise path")
        return F, float(U)


@njit(cache=True)
def _gather_rows(src, perm, dst):
    """dst[k] = src[perm[k]] for (N,3) arrays."""
    for k in range(perm.shape[0]):
        p = perm[k]
        dst[k, 0] = src[p, 0]
        dst[k, 1] = src[p, 1]
        dst[k, 2] = src[p, 2]


@njit(cache=True)
def _scatter_rows(src, perm, dst):
    """dst[perm[k]] = src[k] for (N,3) arrays."""
    for k in range(perm.shape[0]):
        p = perm[k]
        dst[p, 0] = src[k, 0]
        dst[p, 1] = src[k, 1]
        dst[p, 2] = src[k, 2]


@njit(cache=True)
def _relabel_pairs(pi, pj, inv, perm, qi, qj):
    """qi/qj = slot numbers of pi/pj (inv = inverse of perm, built here)."""
    for k in range(perm.shape[0]):
        inv[perm[k]] = k
    for c in range(pi.shape[0]):
        qi[c] = inv[pi[c]]
        qj[c] = inv[pj[c]]


class _PairBuilder:
    """Candidate pairs for the fused loop, rebuilt into reused buffers.

    With the cell list, bubbles are also renumbered in cell order (``perm``: slot → bubble) so
    that partners sit close in memory; the loop runs on the renumbered copies.
    """

    def __init__(self, box, radii, skin, method):
        from mwsim.geometry import neighbours as nb
        if method not in nb.METHODS:
            raise InputError(f"neighbour list method {method!r} not allowed; allowed: "
                             f"{nb.METHODS}")
        self.nb = nb
        self.box = box
        self.radii = radii
        self.skin = skin
        n = radii.shape[0]
        possible = nb.cells_possible(box, radii, skin)
        if method == "cells" and not possible:
            raise InputError("neighbour list method 'cells' needs every periodic box length ≥ "
                             f"3 × {nb.cell_range(radii, skin):g}; box is {box!r}")
        self.method_used = ("cells" if possible and (method == "cells" or (
            method == "auto" and n >= nb.BRUTE_BELOW)) else "brute")
        self.work = nb.CellWork()
        self.svec = np.empty((0, 3))
        self.qi = np.empty(0, np.int64)
        self.qj = np.empty(0, np.int64)
        self.inv = np.empty(n, np.int64)
        self.perm = np.arange(n, dtype=np.int64)
        self.n_builds = 0
        self.build_steps = []

    def build(self, x, step=0):
        """(perm, pi, pj, svec) with pair indices in slots (views into reused buffers)."""
        if self.method_used == "cells":
            m = self.nb.cell_candidates_into(x, self.radii, self.box, self.skin, self.work)
            pi, pj, sh = self.work.pi[:m], self.work.pj[:m], self.work.sh[:m]
            self.perm[:] = self.work.order
        else:
            pi, pj, sh = self.nb.brute_candidates(x, self.radii, self.box, self.skin)
            m = pi.shape[0]
        if self.svec.shape[0] < m:
            cap = int(1.25 * m) + 16
            self.svec = np.empty((cap, 3))
            self.qi = np.empty(cap, np.int64)
            self.qj = np.empty(cap, np.int64)
        svec = self.svec[:m]
        np.multiply(sh, self.box.lengths, out=svec)
        qi, qj = self.qi[:m], self.qj[:m]
        _relabel_pairs(pi, pj, self.inv, self.perm, qi, qj)
        self.n_builds += 1
        self.build_steps.append(int(step))
        return self.perm, qi, qj, svec


def fire_relax_pairwise(positions, radii, box, law, walls=None, body_forces=None,
                        force_tol: float = 1e-10, params: FireParams | None = None,
                        state: FireState | None = None, max_steps: int = 100_000,
                        skin: float = PAIRWISE_SKIN, threads: int = 1, observer=None,
                        every: int = 1000, method: str = "auto") -> FireResult:
    """FIRE for a pairwise law with neighbour list, forces and update fused in numba.

    ``positions`` starts a run from rest unless ``state`` (a FireState, e.g. from an earlier
    result) is given, in which case ``positions`` is ignored. ``threads``: 1 = serial kernel,
    ≥ 2 = parallel force kernel on that many fixed chunks (numba threads set for the call).
    ``observer(step, state, residual)`` is called every ``every`` steps and at the end.
    FireResult.info: {"n_builds", "energy", "threads", "method"}.
    """
    from mwsim.geometry.walls import as_walls, check_positions_radii

    params = params or FireParams()
    _check_run_args(force_tol, max_steps, every)
    law = _as_law(law)
    if not (isinstance(threads, (int, np.integer)) and threads >= 1):
        raise InputError(f"threads must be an integer ≥ 1, got {threads!r}")
    skin = float(skin)
    if not (math.isfinite(skin) and skin > 0):
        raise InputError(f"skin must be positive and finite, got {skin}")
    st = (state.copy() if state is not None else FireState.start(positions, params))
    x, rad = check_positions_radii(st.positions, radii)
    x = np.ascontiguousarray(x)
    st.positions = x
    v = np.ascontiguousarray(st.velocities, dtype=np.float64)
    st.velocities = v
    n = x.shape[0]
    walls = as_walls(walls)
    wpts = np.ascontiguousarray(walls.points)
    wnrm = np.ascontiguousarray(walls.normals)
    body = _body_array(body_forces, n)
    law_id = law.law_id
    p0, p1 = law.params
    dt_max, max_step, n_min, f_inc, f_dec, alpha_start, f_alpha = params.as_tuple()
    parallel = threads >= 2
    nchunk = threads if parallel else 1
    Fbuf = np.zeros((nchunk if parallel else 0, n, 3))
    Ubuf = np.zeros(nchunk)
    F = np.empty((n, 3))
    builder = _PairBuilder(box, rad, skin, method)
    hist = np.empty(min(max_steps + 1, 4096))      # grown on demand
    ehist = np.empty_like(hist)
    dt, alpha, npos = float(st.dt), float(st.alpha), int(st.n_since_negative)
    steps = 0
    evals = 0
    status = _REBUILD
    # renumbered working copies (slot order of the current list)
    xs, vs, bs, refs = (np.empty((n, 3)) for _ in range(4))
    rs = np.empty(n)
    origin = st.list_origin
    if origin is not None:
        origin = np.asarray(origin, dtype=np.float64)
        if origin.shape != x.shape or np.max(np.einsum("ij,ij->i", x - origin, x - origin),
                                             initial=0.0) > (0.5 * skin) ** 2:
            origin = None                   # not this run's list: build at the positions
    old_threads = get_num_threads()
    if parallel:
        set_num_threads(min(threads, old_threads) if old_threads else threads)
    try:
        while True:
            if status == _REBUILD:
                base = np.ascontiguousarray(origin) if origin is not None else x.copy()
                origin = None
                perm, pi, pj, svec = builder.build(base, st.step)
                st.list_origin = base
                _gather_rows(x, perm, xs)
                _gather_rows(v, perm, vs)
                _gather_rows(body, perm, bs)
                _gather_rows(base, perm, refs)
                rs[:] = rad[perm]
            if hist.shape[0] - evals < 2:
                grow = max(2, min(hist.shape[0], max_steps + 2 - hist.shape[0]))
                hist = np.concatenate([hist, np.empty(grow)])
                ehist = np.concatenate([ehist, np.empty(grow)])
            budget = min(max_steps - steps, hist.shape[0] - evals - 1)
            if observer is not None:
                budget = min(budget, every - st.step % every)
            status, k, e, dt, alpha, npos = _fire_pairwise_loop(
                xs, vs, F, refs, 0.5 * skin, rs, pi, pj, svec, law_id, p0, p1, wpts, wnrm, bs,
                Fbuf, Ubuf, parallel, dt, alpha, npos, dt_max, max_step, n_min, f_inc, f_dec,
                alpha_start, f_alpha, float(force_tol), budget, hist[evals:], ehist[evals:])
            _scatter_rows(xs, perm, x)
            _scatter_rows(vs, perm, v)
            steps += k
            st.step += k
            st.dt, st.alpha, st.n_since_negative = dt, alpha, npos
            if status == -1:
                raise ConvergenceError(f"FIRE step {st.step}: non-finite forces in the pairwise "
                                       f"fast path")
            evals += e
            finished = status == _CONVERGED or (status == _MAXSTEPS and steps >= max_steps)
            if observer is not None and (finished or st.step % every == 0):
                observer(st.step, st, float(hist[evals - 1]))
            if finished:
                break
            if status == _MAXSTEPS:       # a pause (observer, history buffer): re-entry
                evals -= 1                # evaluates these positions again
    finally:
        if parallel:
            set_num_threads(old_threads)
    # history: one entry per force evaluation at distinct positions
    res = float(hist[evals - 1])
    return FireResult(state=st, converged=status == _CONVERGED, residual=res, steps=steps,
                      history=hist[:evals].copy(), energies=ehist[:evals].copy(),
                      info={"n_builds": builder.n_builds, "build_steps": builder.build_steps, "energy": float(ehist[evals - 1]),
                            "threads": threads, "method": builder.method_used})
