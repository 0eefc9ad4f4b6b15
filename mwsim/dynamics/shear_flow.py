r"""Steady simple shear flow in time: Lees-Edwards boundaries, the flow curve σ(γ̇) and its
Herschel–Bulkley fit.

The bubbles of a periodic 3D packing move by Durian's overdamped equations of motion
(:mod:`mwsim.dynamics.motion`) in the imposed simple shear flow

    u(r) = γ̇ y x̂                                   (R0/τ; γ̇ in 1/τ, τ = η R0/γ)

of the mean-field drag, while the periodic box deforms with the flow (Lees-Edwards
boundary conditions as a triclinic box, as LAMMPS ``fix deform`` with ``remap v`` and
HOOMD do): at time t the box tilt is

    xy(t) = xy(0) + γ̇ t L_y,

re-wrapped into [−L_x/2, L_x/2) whenever it leaves it (:meth:`mwsim.geometry.box.Box.
sheared`, docs/box.md). A periodic image pos + s·edges(t) of a bubble then moves with
v + s_b γ̇ L_y x̂, the flow at the image's own height: the images see the same flow as
the bubbles, and a bubble crossing the y boundary reappears with the Lees-Edwards velocity
jump −γ̇ L_y x̂. Durian's local drag of a contact through the sheared boundary acts on
the velocity relative to the partner's image, v_a − v_j − γ̇ s_b L_y x̂
(:func:`lees_edwards_velocities`). Bubble positions are never wrapped. Every force
evaluation is made in the box of its own time (Heun's k2 at t + h included,
:func:`mwsim.dynamics.integrator.integrate_heun` ``box_at``); at a tilt flip the force
field's warm-start contacts are renamed into the new lattice basis
(:meth:`mwsim.engine.forcefield.ForceField.set_box`), so a Morse-Witten warm start survives
it.

For each shear rate in turn (the first from the relaxed scene, each next from the end
state of the one before), :func:`flow` shears from strain 0 to ``strain[1]`` (time
strain[1]/γ̇) and reports:

* ``stress``: the contact (virial) Cauchy stress σ = −(1/V) Σ_c F_c ℓ_c n_c ⊗ n_c
  (γ/R0, tension positive, as the shear protocol's states), time-averaged over the
  strain window strain[0] ≤ γ̇ t ≤ strain[1] (the accepted steps' values joined linearly
  in time). The liquid's own viscous stress η γ̇ (γ̇ in the unit 1/τ: η γ̇ = γ̇ γ/R0 in
  stress units) is not included, nor the drag stresses of the films.
* ``stress_error``: its standard error from block averages: the window cut into ``blocks``
  equal time blocks, SE = sd(block means)/√blocks (valid while a block is longer than the
  stress's correlation time, a few plastic events).
* ``pressure`` −tr σ/3 and ``z`` (2 × loaded bubble–bubble contacts / N) averaged the same
  way.

The flow curve σ_xy(γ̇) is fitted by the Herschel–Bulkley law σ = σ_y + k γ̇ⁿ
(:func:`herschel_bulkley_fit`, at least MIN_FIT_RATES rates); its σ_y is the dynamic yield
stress, reported beside the quasi-static one (the AQS protocol's ``yield_stress``,
docs/shear.md) where that is given. docs/dynamics.md "Shear flow".
"""

from __future__ import annotations

import math
import time as _time
from dataclasses import dataclass, field

import numpy as np

from mwsim.dynamics.integrator import check_integration, integrate_heun, stepper
from mwsim.dynamics.motion import Drag
from mwsim.errors import ConvergenceError, InputError
from mwsim.protocols.result import ProtocolResult, Stopped

#: the default averaging window and end strain [start, stop] of each rate
DEFAULT_STRAIN = (0.5, 1.0)
#: time blocks of the standard error
BLOCKS = 10
#: the fewest rates a Herschel–Bulkley fit (three parameters) is made from
MIN_FIT_RATES = 3
#: the largest strain γ̇ h of one step: the box, and the bubbles with the flow, move by
#: at most this × L_y resp. × their separation in a step, so that no contact is stepped
#: over where the error control has nothing to go by (no contacts yet)
MAX_STRAIN_STEP = 0.01

__all__ = ["FlowRecord", "FlowRestart", "FlowResult", "FlowState", "RateSeries", "flow",
           "herschel_bulkley", "herschel_bulkley_fit", "lees_edwards_box", "shear_flow"]


# -- input ----------------------------------------------------------------------------
def check_flow_scene(scene) -> None:
    """InputError unless ``scene``'s box is periodic along x, y and z."""
    if not bool(np.all(scene.box.periodic)):
        raise InputError(f"flow: needs a box periodic along x, y and z; got {scene.box!r}")


def shear_rates(shear_rate) -> list[float]:
    """The rates (1/τ) of ``shear_rate`` (one number or a list), each a finite number > 0."""
    values = list(shear_rate) if isinstance(shear_rate, (list, tuple, np.ndarray)) \
        else [shear_rate]
    if not values:
        raise InputError("flow: shear_rate = []: give one rate or a list of rates, each > 0")
    for v in values:
        if isinstance(v, bool) or not isinstance(v, (int, float, np.floating)) \
                or not math.isfinite(v) or not v > 0:
            raise InputError(f"flow: shear_rate = {shear_rate!r}: each rate must be a finite "
                             f"number > 0 (1/τ, τ = η R0/γ)")
    return [float(v) for v in values]


def strain_window(strain) -> tuple[float, float]:
    """(start, stop) of the averaging window, 0 ≤ start < stop (dimensionless)."""
    try:
        start, stop = (float(v) for v in strain)
    except (TypeError, ValueError):
        raise InputError(f"flow: strain must be [start, stop], got {strain!r}") from None
    if not (math.isfinite(start) and math.isfinite(stop) and 0 <= start < stop):
        raise InputError(f"flow: strain = {list(strain)!r}: must be [start, stop] with "
                         f"0 ≤ start < stop (the averaging window; stop the end strain)")
    return start, stop


# -- the sheared box and flow ---------------------------------------------------------
def lees_edwards_box(box, gamma: float):
    """``box`` sheared by x += γ y (xy += γ L_y), its tilt re-wrapped into [−L_x/2, L_x/2):
    the Lees-Edwards box at strain γ = γ̇ t from ``box`` at strain 0."""
    return box.sheared(float(gamma))


def shear_flow(rate: float):
    """u(positions) = (γ̇ y, 0, 0) (R0/τ), the imposed flow of the mean-field drag."""
    rate = float(rate)

    def u(positions):
        p = np.asarray(positions, np.float64)
        out = np.zeros_like(p)
        out[:, 0] = rate * p[:, 1]
        return out

    return u


def image_drag_force(ev, pair_drag: float, rate: float, edges_y) -> np.ndarray:
    """(N, 3) γR0: the known part of the local drag across the sheared boundaries. The
    box edges move as d(edges)/dt = γ̇ (edges · ŷ) x̂ (the re-wraps subtract multiples of
    a, which has no y component), so the image pos_j + s·edges of a partner moves with
    v_j + γ̇ (s · edges_y) x̂, ``edges_y`` (3,) the y components of the edges (0, L_y,
    yz). The drag pair_drag (v_a − v_j − γ̇ (s · edges_y) x̂) of a loaded contact (a, j, s)
    then puts + pair_drag γ̇ (s · edges_y) x̂ on a's side of the equations of motion and
    its opposite on j's (zero for contacts within the cell)."""
    cs = ev.contacts
    n = ev.positions.shape[0]
    keep = (ev.forces > 0) & (cs.b >= 0) & (cs.a != cs.b)
    out = np.zeros((n, 3))
    if pair_drag == 0.0 or not keep.any():
        return out
    shift_y = np.asarray(cs.shift, np.float64).reshape(-1, 3)[keep] @ np.asarray(edges_y)
    push = pair_drag * rate * shift_y
    np.add.at(out[:, 0], np.asarray(cs.a)[keep].astype(np.int64), push)
    np.add.at(out[:, 0], np.asarray(cs.b)[keep].astype(np.int64), -push)
    return out


def lees_edwards_velocities(ev, coeffs, free, rate: float, edges_y) -> np.ndarray:
    """(N, 3) R0/τ: Durian's velocities (:func:`mwsim.dynamics.motion.velocities`) in the
    flow u = γ̇ y x̂ of a box sheared at γ̇, the local drag taken against each partner
    image's own velocity (:func:`image_drag_force`): in matrix form
    (drag I + pair_drag L) V = F + drag U + pair_drag Σ_c γ̇ (s_c · edges_y) x̂."""
    from mwsim.dynamics.motion import velocities

    u = shear_flow(rate)
    extra = image_drag_force(ev, coeffs.pair_drag, rate, edges_y)
    if not extra.any():
        return velocities(ev, coeffs, free, u)
    return velocities(ev, coeffs, free, lambda p: u(p) + extra / coeffs.drag)


# -- observables ----------------------------------------------------------------------
def contact_stress(ev, volume: float) -> np.ndarray:
    """σ = −(1/V) Σ_c F_c ℓ_c n_c ⊗ n_c (3×3, γ/R0) over the loaded contacts of an
    evaluation (ℓ_c the centre–centre distance, n_c the normal, V the cell volume R0³)."""
    keep = ev.forces > 0
    w = ev.forces[keep] * ev.contacts.distance[keep]
    n = ev.contacts.normal[keep]
    return -np.einsum("c,ci,cj->ij", w, n, n) / float(volume)


def loaded_coordination(ev, n_bubbles: int) -> float:
    """2 × (loaded bubble–bubble contacts) / N."""
    keep = (ev.forces > 0) & (ev.contacts.b >= 0)
    return 2.0 * float(np.count_nonzero(keep)) / max(int(n_bubbles), 1)


def time_average(t, y, a: float, b: float):
    """The mean over [a, b] of y(t) joined linearly between the samples (t increasing,
    y (n, ...)): ∫_a^b y dt / (b − a), the samples interpolated at a and b."""
    t = np.asarray(t, np.float64)
    y = np.asarray(y, np.float64)
    flat = y.reshape(t.size, -1)
    inside = (t > a) & (t < b)
    ts = np.concatenate([[a], t[inside], [b]])
    ys = np.vstack([[np.interp(a, t, col) for col in flat.T], flat[inside],
                    [np.interp(b, t, col) for col in flat.T]])
    mean = np.trapezoid(ys, ts, axis=0) / (b - a)
    return mean.reshape(y.shape[1:]) if y.ndim > 1 else float(mean[0])


def block_average(t, y, a: float, b: float, blocks: int = BLOCKS):
    """(mean, standard error) of y(t) over [a, b]: the means of ``blocks`` equal time
    blocks, their average and sd/√blocks (sd with ddof 1)."""
    edges = np.linspace(a, b, int(blocks) + 1)
    means = np.array([time_average(t, y, edges[i], edges[i + 1]) for i in range(blocks)])
    return means.mean(axis=0), means.std(axis=0, ddof=1) / math.sqrt(blocks)


# -- Herschel–Bulkley -----------------------------------------------------------------
def herschel_bulkley(rate, yield_stress, consistency, exponent):
    """σ = σ_y + k γ̇ⁿ (γ/R0; γ̇ in 1/τ, k in γ/R0 · τⁿ)."""
    return yield_stress + consistency * np.asarray(rate, np.float64) ** exponent


def herschel_bulkley_fit(rates, stresses, errors=None) -> dict:
    """Least-squares fit of σ = σ_y + k γ̇ⁿ to a flow curve (scipy.optimize.curve_fit).

    ``rates`` (1/τ, > 0), ``stresses`` σ_xy (γ/R0) and optionally ``errors`` (their
    standard errors, the weights, taken as absolute). Returns {"yield_stress",
    "consistency", "exponent"} and each one's standard error ("yield_stress_error", ...;
    None where the covariance is undefined: three rates without errors). InputError for
    fewer than MIN_FIT_RATES rates: three parameters need at least three points.
    """
    from scipy.optimize import curve_fit

    g = np.asarray(rates, np.float64)
    s = np.asarray(stresses, np.float64)
    if g.size < MIN_FIT_RATES:
        raise InputError(f"Herschel–Bulkley fit: needs at least {MIN_FIT_RATES} shear rates "
                         f"(three parameters σ_y, k, n), got {g.size}")
    if g.shape != s.shape or not np.all(g > 0) or not np.all(np.isfinite(s)):
        raise InputError("Herschel–Bulkley fit: rates must be > 0 and stresses finite, one "
                         "per rate")
    sigma = None
    if errors is not None:
        e = np.asarray(errors, np.float64)
        sigma = e if e.shape == s.shape and np.all(e > 0) and np.all(np.isfinite(e)) else None
    order = np.argsort(g)
    rise = float(s[order[-1]] - s[order[0]])
    n0 = 0.5
    span = float(g[order[-1]] ** n0 - g[order[0]] ** n0)
    k0 = max(rise / span, 1e-12) if span > 0 else 1.0
    p0 = (float(s[order[0]]) - k0 * float(g[order[0]]) ** n0, k0, n0)
    popt, pcov = curve_fit(herschel_bulkley, g, s, p0=p0, sigma=sigma,
                           absolute_sigma=sigma is not None,
                           bounds=([-np.inf, 0.0, 1e-3], [np.inf, np.inf, 10.0]),
                           max_nfev=20000)
    perr = np.sqrt(np.diag(pcov)) if np.all(np.isfinite(pcov)) else [math.nan] * 3
    out = {}
    for name, value, err in zip(("yield_stress", "consistency", "exponent"), popt, perr):
        out[name] = float(value)
        out[f"{name}_error"] = float(err) if math.isfinite(err) else None
    return out


# -- results --------------------------------------------------------------------------
@dataclass
class FlowState:
    """Steady shear at one rate (units γ/R0, τ).

    ``shear_rate`` γ̇ (1/τ); ``strain`` the end strain; ``stress``, ``stress_error`` (3×3)
    the time-averaged contact stress and its block standard error over the window;
    ``pressure``, ``pressure_error``, ``z``: the same for −tr σ/3 and the coordination;
    ``window`` the strain window; ``time`` the time sheared (τ); ``steps``,
    ``rejected_steps``; ``curve``: {"strain", "stress_xy", "pressure"} after each accepted
    step (strain 0 first); ``result``: the end state as a RelaxResult (method "dynamics");
    ``scene``: the end positions in the end box.
    """

    shear_rate: float
    strain: float
    stress: np.ndarray
    stress_error: np.ndarray
    pressure: float
    pressure_error: float
    z: float
    window: tuple
    time: float
    steps: int
    rejected_steps: int
    curve: dict
    result: object = field(default=None, repr=False)
    scene: object = field(default=None, repr=False)

    def to_dict(self) -> dict:
        """JSON-able form: shear_rate, strain, stress, stress_error, pressure,
        pressure_error, z, window, time, steps, rejected_steps."""
        return {"shear_rate": self.shear_rate, "strain": self.strain,
                "stress": np.asarray(self.stress).tolist(),
                "stress_error": np.asarray(self.stress_error).tolist(),
                "pressure": float(self.pressure), "pressure_error": float(self.pressure_error),
                "z": float(self.z), "window": list(self.window), "time": float(self.time),
                "steps": int(self.steps), "rejected_steps": int(self.rejected_steps)}


@dataclass
class FlowResult(ProtocolResult):
    """A ProtocolResult of kind "flow": one :class:`FlowState` per rate, and ``flow``, the
    flow curve (:func:`flow_summary`)."""

    flow: dict | None = None

    def to_dict(self) -> dict:
        """ProtocolResult's form and "flow"."""
        out = super().to_dict()
        out["flow"] = self.flow
        return out


def flow_summary(states, quasistatic_yield_stress=None) -> dict:
    """{"shear_rate", "stress" (σ_xy per rate), "stress_error", "herschel_bulkley" (the
    fit's dict, or None), "quasistatic_yield_stress", "note"} of the rates reached; "note"
    says why there is no fit."""
    rates = [s.shear_rate for s in states]
    sxy = [float(s.stress[0, 1]) for s in states]
    err = [float(s.stress_error[0, 1]) for s in states]
    fit, note = None, None
    if len(states) < MIN_FIT_RATES:
        note = (f"no Herschel–Bulkley fit: it needs at least {MIN_FIT_RATES} shear rates "
                f"(three parameters σ_y, k, n), got {len(states)}")
    else:
        try:
            fit = herschel_bulkley_fit(rates, sxy, err)
        except (RuntimeError, ValueError) as exc:
            note = f"no Herschel–Bulkley fit: the least-squares fit failed ({exc})"
    qs = None if quasistatic_yield_stress is None else float(quasistatic_yield_stress)
    return {"shear_rate": rates, "stress": sxy, "stress_error": err, "herschel_bulkley": fit,
            "quasistatic_yield_stress": qs, "note": note}


# -- the protocol ---------------------------------------------------------------------
def _relaxed_start(scene, law, options):
    """The scene relaxed as the shear protocol's strain-0 state (its positions; the scene
    itself where the relaxation does not converge: the flow relaxes it on the way)."""
    from mwsim.protocols.quasistatic import protocol_options, relax_warm

    res = relax_warm(scene, law, protocol_options(options), None)
    return res.scene if res.converged else scene


@dataclass
class FlowRecord:
    """One recorded frame of :func:`flow` (its ``on_record`` hook): ``step`` accepted steps
    since the first rate began, ``time`` (τ) since then, ``ev`` the evaluation and ``box``
    the Lees-Edwards box of that time, ``stats`` the rate's StepStats (its ``next_h`` and
    ``rejected_steps``; None at the start), ``force_field`` (its restart state is the one
    before ``ev``) and ``series``: the samples taken since the record before, this one's
    included ({"rate_index", "step", "time" (τ since the rate began), "stress" (n, 3, 3)
    γ/R0, "z"}, the rows of mwsim.io.h5md /series)."""

    step: int
    time: float
    ev: object
    box: object
    stats: object
    force_field: object
    series: dict


@dataclass
class RateSeries:
    """The samples of one rate: ``time`` (n,) τ since the rate began (its start first, then
    each accepted step), ``stress`` (n, 3, 3) γ/R0 and ``z`` (n,); ``rejected_steps`` of
    the rate; ``positions`` (N, 3) R0 at the last sample and ``force_field_state`` the
    force field's state before its evaluation
    (:meth:`mwsim.engine.forcefield.ForceField.restore`)."""

    time: np.ndarray
    stress: np.ndarray
    z: np.ndarray
    rejected_steps: int
    positions: np.ndarray
    force_field_state: object


@dataclass
class FlowRestart:
    """Where a resumed :func:`flow` goes on: the end of an accepted step of the rate
    ``rate_index`` (counted from 0), ``current`` that rate's samples up to it (its
    positions and force field state there), ``next_h`` the controller's next step (τ) and
    ``done`` the samples of each rate before (their states are computed from them again,
    their end evaluated again from their last sample's state)."""

    rate_index: int
    current: RateSeries
    next_h: float
    done: list


class _FlowRun:
    """One flow protocol's force field (its box the Lees-Edwards box of the current time),
    settings and clock (time since the first rate began, τ; accepted steps); ``box`` the
    box at strain 0 (its volume and y components are those of every sheared box)."""

    def __init__(self, ff, law, coeffs, window, tolerance, every, blocks, on_frame,
                 box, on_record=None):
        self.ff, self.law, self.coeffs, self.window = ff, law, coeffs, window
        self.tolerance, self.every, self.blocks, self.on_frame = (tolerance, every, blocks,
                                                                  on_frame)
        self.on_record = on_record
        self.volume = float(np.prod(box.lengths))
        self.edges_y = np.array(box.edges[:, 1])  # constant under x += γ y
        self.time, self.step = 0.0, 0
        self.scheme = "heun"
        self.rate_index = 0
        self.pending = []

    def record(self, t, ev, stats):
        """A recorded frame at the current step, ``t`` (τ) since the first rate began."""
        if self.on_frame is not None:
            self.on_frame(self.step, t, ev, self.ff.scene.box)
        if self.on_record is not None:
            rows, self.pending = self.pending, []
            series = {"rate_index": np.array([r[0] for r in rows], np.int64),
                      "step": np.array([r[1] for r in rows], np.int64),
                      "time": np.array([r[2] for r in rows], np.float64),
                      "stress": np.array([r[3] for r in rows], np.float64).reshape(-1, 3, 3),
                      "z": np.array([r[4] for r in rows], np.float64)}
            self.on_record(FlowRecord(self.step, t, ev, self.ff.scene.box, stats, self.ff,
                                      series))

    def shear_at(self, x, rate: float, *, first: bool, resume: RateSeries | None = None,
                 next_h: float | None = None, box0=None):
        """Shear from positions ``x`` (R0) in the force field's current box at ``rate``
        (1/τ) to the end strain: (end positions, :class:`FlowState`). ``first``: record
        the start as frame 0. ``resume``: go on from the last of these samples of this
        rate (the force field restored to it, ``x`` its positions, ``next_h`` the step
        that follows it, ``box0`` the box the rate began in)."""
        from mwsim.dynamics import final_result
        from mwsim.dynamics.integrator import StepStats

        ff, n = self.ff, self.ff.scene.n_bubbles
        duration = self.window[1] / rate
        box0 = ff.scene.box if box0 is None else box0
        if resume is None:
            times, sigmas, zs = [0.0], [], []
            stats, restart = StepStats(), {}
        else:
            times, sigmas, zs = list(resume.time), list(resume.stress), list(resume.z)
            stats = StepStats(steps=len(times) - 1, rejected_steps=resume.rejected_steps)
            restart = {"t0": float(times[-1]), "h0": float(next_h)}

        def observe(t, ev):
            sigma, z = contact_stress(ev, self.volume), loaded_coordination(ev, n)
            sigmas.append(sigma)
            zs.append(z)
            if self.on_record is not None:
                self.pending.append((self.rate_index, self.step, float(t), sigma, z))

        def on_step(step, t, ev):
            self.step += 1
            times.append(t)
            observe(t, ev)
            if step % self.every == 0 or t >= duration:
                self.record(self.time + t, ev, stats)

        if resume is None:
            ev0 = ff.evaluate(x)
            observe(0.0, ev0)
            if first:
                self.record(0.0, ev0, None)
        t0 = _time.perf_counter()
        x, ev, stats = integrate_heun(
            ff, x, self.coeffs, duration, self.tolerance, on_step=on_step,
            box_at=lambda t: lees_edwards_box(box0, rate * t),
            max_step=MAX_STRAIN_STEP / rate,
            velocity=lambda e, free: lees_edwards_velocities(e, self.coeffs, free, rate,
                                                             self.edges_y),
            scheme=self.scheme, stats=stats, **restart)
        self.time += duration
        self.rate_index += 1
        final = final_result(ff.scene, self.law, ev, stats, duration, False,
                             _time.perf_counter() - t0, ff)
        return x, self.steady_state(rate, np.asarray(times), np.asarray(sigmas),
                                    np.asarray(zs), stats.steps, stats.rejected_steps,
                                    final, final.scene)

    def steady_state(self, rate, t, sigmas, zs, steps, rejected_steps, final,
                     scene) -> FlowState:
        """The FlowState of one rate from its stress σ (n, 3, 3) and coordination z (n,)
        at the times t (n,) τ of its accepted steps (module docstring: the window's time
        averages and block standard errors), ``steps`` and ``rejected_steps`` its step
        counts, ``final`` its end state (a RelaxResult, or None) and ``scene`` the end
        positions in the end box."""
        a, b = self.window[0] / rate, self.window[1] / rate
        mean, se = block_average(t, sigmas, a, b, self.blocks)
        p = -np.trace(sigmas, axis1=1, axis2=2) / 3.0
        p_mean, p_se = block_average(t, p, a, b, self.blocks)
        curve = {"strain": rate * t, "stress_xy": sigmas[:, 0, 1].copy(), "pressure": p}
        return FlowState(rate, self.window[1], mean, se, float(p_mean) + 0.0, float(p_se),
                         float(time_average(t, zs, a, b)), self.window, float(t[-1]),
                         int(steps), int(rejected_steps), curve, final, scene)


def flow(scene, model="morse-witten", shear_rate=1e-3, *, strain=DEFAULT_STRAIN,
         drag: float = 1.0, pair_drag: float = 0.0, wall_drag: float = 0.0,
         tolerance: float = 1e-6, every: int = 10, blocks: int = BLOCKS,
         quasistatic_yield_stress=None, relax_first: bool = True, options=None,
         inner_tol: float | None = None, on_frame=None, scheme: str = "heun",
         on_record=None, restart: FlowRestart | None = None) -> FlowResult:
    """Steady simple shear x += γ̇ t y of ``scene`` (periodic along x, y and z) at each rate
    of ``shear_rate`` in turn (module docstring).

    ``model``: a law name or object; ``strain`` [start, stop]: the averaging window, stop
    also the end strain of each rate; ``drag``, ``pair_drag``, ``wall_drag`` (γτ) and
    ``tolerance`` (R0): the equations of motion and their step control, as
    :func:`mwsim.dynamics.integrate`; ``every``: accepted steps between recorded frames;
    ``blocks``: the time blocks of the standard error (≥ 2); ``quasistatic_yield_stress``:
    the AQS yield stress (γ/R0) to report beside the fit; ``relax_first``: start from the
    scene relaxed (``options``: its RelaxOptions), as the AQS protocol's strain 0;
    ``on_frame(step, t, ev, box)`` at each recorded frame (t the time since the first
    rate began, τ; ``box`` the box of that time); ``on_record(record)`` there too, with
    what a resumable trajectory stores (:class:`FlowRecord`); ``scheme``: the time step,
    as for :func:`mwsim.dynamics.integrate`. ``restart`` (a :class:`FlowRestart`): go on
    from a recorded frame of the same flow of ``scene`` (neither relaxed again nor
    recorded again; the rates before give their states from their samples and their ends
    evaluated again): the run then retraces the uninterrupted one bit for bit. Returns a
    :class:`FlowResult`; a rate whose step collapses (ConvergenceError) ends it, stopped
    "not_converged".
    """
    from mwsim.engine.forcefield import ForceField
    from mwsim.models import get_law
    from mwsim.protocols.packing import gas_fraction

    check_flow_scene(scene)
    rates = shear_rates(shear_rate)
    window = strain_window(strain)
    coeffs = Drag(drag, pair_drag, wall_drag)
    check_integration(1.0, tolerance)           # (the duration comes from each rate)
    stepper(scheme)                             # InputError for an unknown scheme
    if isinstance(every, bool) or not isinstance(every, (int, np.integer)) or every < 1:
        raise InputError(f"flow: every = {every!r}: must be an integer ≥ 1")
    if isinstance(blocks, bool) or not isinstance(blocks, (int, np.integer)) or blocks < 2:
        raise InputError(f"flow: blocks = {blocks!r}: must be an integer ≥ 2")
    law = get_law(model).for_scene(scene)
    if restart is None:
        start = _relaxed_start(scene, law, options) if relax_first else scene
        ff = ForceField(start, law, inner_tol=inner_tol)
    else:
        start = scene
        k, current = restart.rate_index, restart.current
        box = lees_edwards_box(rate_start_boxes(scene.box, rates, window)[k],
                               rates[k] * float(current.time[-1]))
        ff = _restored_force_field(scene, law, box, current, inner_tol)
    run = _FlowRun(ff, law, coeffs, window, float(tolerance), int(every), int(blocks),
                   on_frame, start.box, on_record)
    run.scheme = scheme
    out = FlowResult("flow", law.name)
    phi = gas_fraction(start)
    x = np.array(start.positions)
    resume = {}
    if restart is not None:
        out.states = _finished_states(run, scene, rates, restart.done, inner_tol)
        run.rate_index = restart.rate_index
        for rate in rates[:restart.rate_index]:
            run.time += window[1] / rate        # as each finished rate added its duration
        run.step = sum(len(d.time) - 1 for d in (*restart.done, restart.current))
        x = np.array(restart.current.positions)
        resume = {"resume": restart.current, "next_h": restart.next_h,
                  "box0": rate_start_boxes(scene.box, rates, window)[restart.rate_index]}
    for rate in rates[run.rate_index:]:
        try:
            x, state = run.shear_at(x, rate, first=not out.states, **resume)
        except ConvergenceError as exc:
            out.stopped = Stopped("not_converged", phi, None, (), None,
                                  f"the flow at shear rate {rate:g}/τ did not go on: {exc}")
            break
        resume = {}
        out.states.append(state)
    else:
        out.stopped = Stopped("end", phi, None, (), None,
                              f"sheared at {len(rates)} rate(s) to strain {window[1]:g} each")
    out.flow = flow_summary(out.states, quasistatic_yield_stress)
    return out


def rate_start_boxes(box, rates, window) -> list:
    """The box each rate begins in: ``box`` (strain 0) for the first, then the end box of
    the one before, lees_edwards_box(start, γ̇ · strain[1]/γ̇) (its last evaluation's box,
    computed as the run computes it)."""
    boxes = [box]
    for rate in rates[:-1]:
        boxes.append(lees_edwards_box(boxes[-1], rate * (window[1] / rate)))
    return boxes


def _restored_force_field(scene, law, box, series: RateSeries, inner_tol):
    """The force field at the last sample of ``series``: ``scene`` at its positions in
    ``box`` (the Lees-Edwards box of its time), its state restored, so that evaluating
    those positions again gives the recorded forces bit for bit."""
    import dataclasses

    from mwsim.engine.forcefield import ForceField

    at = dataclasses.replace(scene.with_positions(series.positions), box=box)
    ff = ForceField(at, law, inner_tol=inner_tol)
    ff.restore(series.force_field_state)
    return ff


def _finished_states(run, scene, rates, done, inner_tol) -> list:
    """The FlowStates of the rates a restart has finished, from their samples; each end
    state evaluated again at its last sample (the recorded forces; its residual history
    empty)."""
    from mwsim.dynamics import final_result
    from mwsim.dynamics.integrator import StepStats

    boxes = rate_start_boxes(scene.box, rates, run.window)
    states = []
    for j, series in enumerate(done):
        t = np.asarray(series.time)
        end_box = lees_edwards_box(boxes[j], rates[j] * float(t[-1]))
        ff = _restored_force_field(scene, run.law, end_box, series, inner_tol)
        stats = StepStats(steps=t.size - 1, rejected_steps=series.rejected_steps)
        final = final_result(ff.scene, run.law, ff.evaluate(ff.scene.positions), stats,
                             float(t[-1]), False, 0.0, ff)
        states.append(run.steady_state(rates[j], t, np.asarray(series.stress),
                                       np.asarray(series.z), stats.steps,
                                       stats.rejected_steps, final, final.scene))
    return states
