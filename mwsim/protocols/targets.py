r"""Protocols toward a target: a packing at a given osmotic pressure, the jamming point.

* ``at_pressure`` (kind "pressure"): for each target Π* in turn the box adjusts, as
  LAMMPS's ``fix box/relax`` does: from the last state the gas fraction steps toward Π*
  (compressing while Π < Π*, decompressing while Π > Π*) until Π brackets Π*, then
  regula falsi (Illinois) on φ ↦ Π(φ) − Π* (each trial an affine map of the last
  relaxed state and its relaxation, warm-started) to |Π − Π*| ≤ PRESSURE_RTOL Π*. One state per
  target, the relaxed packing at the φ found.
* ``jamming`` (kind "jamming"): decompression by ``step`` from the start until the
  pressure vanishes (Π ≤ JAMMED_PRESSURE), then bisection between the last jammed and
  the first unjammed gas fraction down to a width JAMMING_WIDTH, each trial relaxed from
  the last jammed state: φ_J is the middle of the final bracket and its uncertainty half
  its width (the protocol of O'Hern, Silbert, Liu and Nagel, PRE 68, 011306 (2003),
  whose φ_J depends on how the packing was made: a random start quenched by energy
  minimisation, as :func:`mwsim.scenes.builders.random_packing` does). Every relaxed
  state, of the steps and of the bisection, is kept.

  Near φ_J the relaxation slows without bound (critical slowing down: the softest modes
  of the packing lose their stiffness there), and in packings of a few thousand bubbles
  a trial within ~1e-5 of φ_J can outlast the step budget. Such a trial is undecided:
  it is kept as a state with ``converged`` false, its gas fraction listed in
  ``jamming["undecided"]``, and it decides nothing. The bracket holds converged trials
  only; in place of an undecided middle the search tries mid ∓ δ, δ = w/8, w/4 of the
  bracket width w, and goes on from the first of them that converges. Where none does,
  the search ends on the bracket it has (wider than ``width``), so that φ_J ±
  uncertainty is always a bracket of two converged states, one jammed, one not.

Both resume (``mwsim run --resume``, :class:`Resume`): the pressure kind continues from
its last state with the targets after it; the jamming kind replays its decisions on the
recorded gas fractions, pressures and convergence (each state says by Π > JAMMED_PRESSURE
and ``converged`` whether the walk went on from it, which rebuilds the bracket) and
relaxes anew only after them.

Pressures γ/R0; gas fractions as in :mod:`mwsim.protocols.packing` (φ₂ for monolayers).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from mwsim.errors import ContactGeometryError, InputError, ModelValidityError
from mwsim.models import get_law
from mwsim.protocols.packing import check_protocol_scene, rescaled
from mwsim.protocols.packing import gas_fraction as packing_fraction
from mwsim.protocols.quasistatic import (_no_solution, _not_converged, protocol_options,
                                         relax_warm)
from mwsim.protocols.result import ProtocolResult, Stopped
from mwsim.protocols.state import State, observe

#: relative tolerance on the pressure of a "pressure" state
PRESSURE_RTOL = 1e-6
#: a packing is jammed while its pressure exceeds this (γ/R0)
JAMMED_PRESSURE = 1e-7
#: the jamming bisection stops at this bracket width in gas fraction
JAMMING_WIDTH = 2e-4


class _Stop(Exception):
    """A protocol ends (carries its Stopped)."""

    def __init__(self, stopped: Stopped):
        super().__init__(stopped.message)
        self.stopped = stopped


@dataclass
class Resume:
    """The recorded states a resumed "pressure" or "jamming" protocol continues after
    (``mwsim run --resume``, :mod:`mwsim.protocols.run`).

    ``states``: one entry per recorded state, in protocol order: a :class:`State` whose
    ``gas_fraction``, ``pressure`` (γ/R0) and ``converged`` are those the interrupted run
    measured (the rows of /observables/states), or, for a state written without a frame,
    any object with just these three; the last entry has a frame and is a state the
    protocol went on from. ``scene`` and ``previous``: that last state's packing and its
    contact forces as its frame stores them (``previous.contacts``: the warm start of
    what follows).
    """

    states: list
    scene: object
    previous: object


class _Walker:
    """Relaxes the last accepted state mapped to a gas fraction; raises _Stop where the
    law has no solution or the relaxation does not converge. With ``resume`` (a
    :class:`Resume`) its trials first hand out the recorded states in turn (recorded
    again without calling the observer), then relax from the last of them."""

    def __init__(self, scene, law, options, out: ProtocolResult, observer=None, resume=None):
        self.law, self.options, self.out, self.observer = law, options, out, observer
        self.scene, self.previous = scene, None
        self.replay = list(resume.states) if resume is not None else []
        self.replayed = {id(s) for s in self.replay}
        self.resume = resume

    def trial(self, phi, undecided_ok: bool = False):
        """The State at gas fraction ``phi`` from the last accepted state (not accepted).
        A relaxation that does not converge ends the protocol, unless ``undecided_ok``:
        its State is then returned with ``converged`` false."""
        if self.replay:
            return self.replay.pop(0)
        if self.resume is not None:         # the recorded states are used up: go on live
            self.scene, self.previous = self.resume.scene, self.resume.previous
            self.resume = None
        try:
            res = relax_warm(rescaled(self.scene, phi), self.law, self.options, self.previous)
        except (ModelValidityError, ContactGeometryError) as exc:
            raise _Stop(_no_solution(exc, float(phi), self.out.last, self.law)) from None
        if not (res.converged or undecided_ok):
            raise _Stop(_not_converged(res, float(phi), self.out.last))
        return observe(res, res.scene, self.options.force_tol)

    def accept(self, state, keep: bool = True):
        """Continue from ``state``; record it among the protocol's states when ``keep``."""
        if id(state) not in self.replayed:
            self.scene, self.previous = state.scene, state.result
        if keep:
            self.record(state)

    def record(self, state):
        """Append ``state`` to the protocol's states and tell the observer (a recorded
        state of a resumed run: appended where it is a State, the observer not called)."""
        if id(state) in self.replayed:
            if isinstance(state, State):
                self.out.states.append(state)
            return
        self.out.states.append(state)
        if self.observer is not None:
            self.observer(state)


def _check_interval(kind, gas_fraction, step):
    try:
        lo, hi = sorted(float(v) for v in gas_fraction)
    except (TypeError, ValueError):
        raise InputError(f"{kind}: gas_fraction must be [start, stop], got "
                         f"{gas_fraction!r}") from None
    if not (0 < lo and hi < 1):
        raise InputError(f"{kind}: gas_fraction = {list(gas_fraction)} must lie in (0, 1)")
    step = float(step)
    if not (math.isfinite(step) and step > 0):
        raise InputError(f"{kind}: step = {step!r} must be > 0")
    return lo, hi, step


def _toward(walker, state, target, lo, hi, step):
    """Step from ``state`` toward pressure ``target`` until Π brackets it: returns the two
    bracketing states (None when the interval [lo, hi] ends first)."""
    sign = 1.0 if state.pressure < target else -1.0
    while True:
        phi = min(hi, max(lo, state.gas_fraction + sign * step))
        if phi == state.gas_fraction:
            return None
        nxt = walker.trial(phi)
        walker.accept(nxt, keep=False)
        if (nxt.pressure - target) * sign >= 0:
            return state, nxt
        state = nxt


def at_pressure(scene, model="morse-witten", pressure=(0.1,), gas_fraction=(0.7, 0.9),
                step=0.01, *, options=None, observer=None, resume=None) -> ProtocolResult:
    """The packing at each target osmotic pressure of ``pressure`` (γ/R0, > 0) in turn
    (module docstring), searched within ``gas_fraction`` = [start, stop] from the state
    at start; ``step`` the stride of the bracketing. Returns a ProtocolResult (kind
    "pressure"), one state per target reached; ``stopped.reason`` "pressure_reached" when
    every target was reached, "outside_interval" when a target lies beyond ``gas_fraction``.
    ``resume``: a :class:`Resume` of the first targets' states; the search goes on from
    the last of them with the targets after them."""
    check_protocol_scene(scene)
    lo, hi, step = _check_interval("pressure", gas_fraction, step)
    targets = [float(p) for p in pressure]
    if not targets or any(not (math.isfinite(p) and p > 0) for p in targets):
        raise InputError(f"pressure: targets = {targets} must be > 0 (γ/R0)")
    law = get_law(model).for_scene(scene)
    opts = protocol_options(options)
    out = ProtocolResult("pressure", law.name)
    walker = _Walker(scene, law, opts, out, observer)
    try:
        if resume is None:
            state = walker.trial(float(gas_fraction[0]))
            walker.accept(state, keep=False)
            done = 0
        else:
            state, done = _resumed_pressure(walker, resume)
        for target in targets[done:]:
            state = _reach_pressure(walker, state, target, lo, hi, step)
            if state is None:
                out.stopped = Stopped(
                    "outside_interval", packing_fraction(walker.scene), None, (),
                    out.last and out.last.validity["margin"],
                    f"pressure {target:g} γ/R0 lies outside the gas fractions "
                    f"[{lo:g}, {hi:g}]")
                return out
            walker.accept(state)
    except _Stop as stop:
        out.stopped = stop.stopped
        return out
    out.stopped = Stopped("pressure_reached", out.last.gas_fraction, None, (),
                          out.last.validity["margin"],
                          f"reached every target pressure ({len(targets)})")
    return out


def _resumed_pressure(walker, resume: Resume):
    """(the state to go on from, the number of targets reached) of a resumed pressure
    protocol: the recorded states become the protocol's, the walker continues from the
    last one's frame."""
    walker.out.states.extend(s for s in resume.states if isinstance(s, State))
    walker.scene, walker.previous = resume.scene, resume.previous
    return resume.states[-1], len(resume.states)


def _reach_pressure(walker, state, target, lo, hi, step):
    """The State at pressure ``target`` from ``state`` (None: outside [lo, hi])."""
    if abs(state.pressure - target) <= PRESSURE_RTOL * target:
        return state
    bracket = _toward(walker, state, target, lo, hi, step)
    if bracket is None:
        return None
    a, b = bracket
    return _illinois(walker, a, b, target)


#: most trials of the pressure search between two bracketing states
MAX_PRESSURE_TRIALS = 60


def _illinois(walker, a, b, target):
    """The State with |Π − target| ≤ PRESSURE_RTOL target between the bracketing states
    ``a`` and ``b`` (regula falsi with the Illinois modification, bisection where the
    secant leaves the bracket; the last state found when the trials run out)."""
    fa, fb = a.pressure - target, b.pressure - target
    best = min((a, b), key=lambda st: abs(st.pressure - target))
    for _ in range(MAX_PRESSURE_TRIALS):
        if abs(best.pressure - target) <= PRESSURE_RTOL * target:
            break
        pa, pb = a.gas_fraction, b.gas_fraction
        phi = pb - fb * (pb - pa) / (fb - fa) if fb != fa else 0.5 * (pa + pb)
        if not min(pa, pb) < phi < max(pa, pb):
            phi = 0.5 * (pa + pb)
        s = walker.trial(phi)
        fs = s.pressure - target
        if abs(fs) < abs(best.pressure - target):
            best = s
        if (fs > 0) == (fb > 0):
            b, fb = s, fs
            fa *= 0.5
        else:
            a, fa = b, fb
            b, fb = s, fs
    return best


def jamming(scene, model="harmonic", gas_fraction=(0.70, 0.55), step=0.01, *,
            options=None, observer=None, width=JAMMING_WIDTH, resume=None) -> ProtocolResult:
    """The jamming point of ``scene`` by decompression from ``gas_fraction[0]`` toward
    ``gas_fraction[1]`` (module docstring). ``result.jamming`` = {"gas_fraction": φ_J,
    "uncertainty": half the final bracket, "undecided": the gas fractions of the trials
    that did not converge}; φ_J and its uncertainty None when the packing is still jammed
    at the stop value (``stopped.reason`` "end") or was not jammed at the start.
    ``resume``: a :class:`Resume` whose states the protocol's first trials replay (the
    last a state the walk went on from: the first one, or a converged one with
    Π > JAMMED_PRESSURE)."""
    check_protocol_scene(scene)
    start, stop = (float(v) for v in gas_fraction)
    _check_interval("jamming", gas_fraction, step)
    if not stop < start:
        raise InputError(f"jamming: gas_fraction = [{start}, {stop}]: the stop must be "
                         f"below the start (a decompression)")
    law = get_law(model).for_scene(scene)
    opts = protocol_options(options)
    out = ProtocolResult("jamming", law.name)
    undecided = []
    out.jamming = {"gas_fraction": None, "uncertainty": None, "undecided": undecided}
    walker = _Walker(scene, law, opts, out, observer, resume)
    try:
        hi = _decompress_to_unjamming(walker, start, stop, step, undecided)
        if hi is None:
            return out
        jammed, lo = hi
        while jammed.gas_fraction - lo > width:
            decided = _decided_trial(walker, lo, jammed.gas_fraction, undecided)
            if decided is None:
                break
            s, phi = decided
            if _is_jammed(s):
                walker.accept(s)
                jammed = s
            else:
                walker.record(s)
                lo = phi
    except _Stop as stopped:
        out.stopped = stopped.stopped
        return out
    phi_j = 0.5 * (jammed.gas_fraction + lo)
    uncertainty = 0.5 * (jammed.gas_fraction - lo)
    out.jamming.update(gas_fraction=phi_j, uncertainty=uncertainty)
    out.stopped = Stopped("jammed", phi_j, None, (), jammed.validity["margin"],
                          f"jamming point φ_J = {phi_j:.5f} ± {uncertainty:.1e} (Π ≤ "
                          f"{JAMMED_PRESSURE:g} γ/R0 below it){_undecided_note(undecided)}")
    return out


#: the first probes beside an undecided middle lie this fraction of the bracket from it
PROBE_FRACTION = 1 / 8


def _is_jammed(state) -> bool:
    return state.pressure > JAMMED_PRESSURE


def _bracket_probes(lo, hi):
    """The trials for one bisection step of the bracket (lo, hi): its middle, then
    mid ∓ δ for δ = PROBE_FRACTION w, doubling while inside the bracket."""
    mid, w = 0.5 * (lo + hi), hi - lo
    yield mid
    delta = PROBE_FRACTION * w
    while delta < 0.5 * w:
        yield mid - delta
        yield mid + delta
        delta *= 2.0


def _decided_trial(walker, lo, hi, undecided):
    """(the first converged trial of :func:`_bracket_probes` (lo, hi), the gas fraction
    it was asked at), or None when none converges; each undecided trial is recorded and
    its gas fraction appended to ``undecided``."""
    for phi in _bracket_probes(lo, hi):
        s = walker.trial(phi, undecided_ok=True)
        if s.converged:
            return s, phi
        walker.record(s)
        undecided.append(float(s.gas_fraction))
    return None


def _undecided_note(undecided) -> str:
    if not undecided:
        return ""
    return (f"; {len(undecided)} trial(s) near it did not converge within the step budget "
            f"(critical slowing down) and decided nothing: "
            f"{', '.join(f'{phi:.6f}' for phi in undecided)}")


def _decompress_to_unjamming(walker, start, stop, step, undecided):
    """Decompress from ``start`` by ``step``: (the last jammed state, the first unjammed
    gas fraction), or None with ``stopped`` set (not jammed at start, or still at stop).
    The start must converge; a step that does not is recorded, listed in ``undecided``,
    and the decompression goes on from the state before it."""
    out = walker.out
    state = walker.trial(start)
    walker.accept(state)
    if state.pressure <= JAMMED_PRESSURE:
        out.stopped = Stopped("end", start, None, (), state.validity["margin"],
                              f"not jammed at the start gas fraction {start:g} (Π = "
                              f"{state.pressure:.3g} γ/R0): start from a denser packing")
        return None
    phi, s = start, state
    while phi > stop:
        phi = max(stop, phi - step)
        s = walker.trial(phi, undecided_ok=True)
        if not s.converged:
            walker.record(s)
            undecided.append(float(s.gas_fraction))
            continue
        if not _is_jammed(s):
            walker.record(s)
            return state, phi
        walker.accept(s)
        state = s
    at_stop = (f"still jammed at the stop gas fraction {stop:g} (Π = {state.pressure:.3g} "
               f"γ/R0)" if s.converged else
               f"the relaxation at the stop gas fraction {stop:g} did not converge "
               f"(last jammed state at {state.gas_fraction:g}, Π = {state.pressure:.3g} "
               f"γ/R0)")
    out.stopped = Stopped("end", stop, None, (), state.validity["margin"], at_stop)
    return None
