r"""Relaxation of a scene under any contact law: the driver of FIRE, L-BFGS and Newton.

``relax(scene, model="morse-witten", method="fire", force_tol=1e-10)`` drives the
largest per-bubble force residual

    r_b = Σ_c (−F_c u_{b,c}) + F_buoy,b          (units γR0)

(u_{b,c}: unit vector from b's centre toward contact c; contact forces are radial and push
b away from its contacts; docs/theory.md "An energy for the engine") below ``force_tol``.
The law (a name or a :class:`mwsim.models.law.ContactLaw`) gives the forces through one
:class:`mwsim.engine.forcefield.ForceField`; the driver never asks which law it is.

Methods: ``"auto"`` (the default: L-BFGS for packings, FIRE elsewhere, :func:`resolve_method`),
``"fire"`` (:func:`mwsim.engine.fire.fire_relax` with a per-bubble step cap; for a pairwise
law the fused kernels of :mod:`mwsim.engine.fused_pairwise`),
``"newton"`` (FIRE down to ``newton_start`` then Newton on the residual with the law's
linearisation, :mod:`mwsim.engine.newton`) and ``"lbfgs"`` (L-BFGS on the radial residual
with a per-bubble step cap, :mod:`mwsim.engine.lbfgs`; FIRE takes over if it stalls).
Non-convergence is a result (``converged=False`` with ``reason``), never silent; a log
line every ``log_every`` steps goes to the ``mwsim.engine`` logger; ``observer(step,
positions, residual)`` is called every ``every`` steps. Every keyword of :func:`relax`
is a field of :class:`RelaxOptions`.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
from dataclasses import dataclass

import numpy as np

from mwsim.engine.forcefield import (FIRE_INNER_FRACTION, FIRE_INNER_TOL_MAX,  # noqa: F401
                                     REACH_SAFETY, Evaluation, ForceField)
from mwsim.engine.heap import retain_freed_memory
from mwsim.engine.lbfgs import LbfgsState
from mwsim.engine.precondition import preconditioner_for
from mwsim.engine.results import (ContactTable, RelaxResult, axial_lengths,  # noqa: F401
                                  contact_table, in_scene_numbering, table_validity,
                                  virial_pressure)
from mwsim.engine.state import Scene
from mwsim.errors import InputError, ModelValidityError, MwsimError
from mwsim.geometry.order import spatial_order
from mwsim.models import get_law, pairwise_model_names

log = logging.getLogger("mwsim.engine")

METHODS = ("auto", "fire", "newton", "lbfgs")


@dataclass
class RelaxOptions:
    """Every setting of :func:`relax` but the scene and the law (see relax for each).

    Units: ``force_tol``, ``newton_start`` γR0; ``inner_tol`` R0. ``options.replace(**kw)``
    gives a copy with some fields changed; the fields are checked when the options are
    made (InputError naming the field, its value and what is allowed).
    """

    method: str = "auto"
    force_tol: float = 1e-10
    max_steps: int = 100_000
    fire: object = None
    lbfgs: object = None
    every: int = 1
    log_every: int = 500
    neighbours: str = "auto"
    inner_tol: float | None = None
    newton_start: float = 1e-3
    max_newton: int = 60
    warn: bool = True
    observer: object = None
    force_field: object = None
    fire_state: object = None
    frame_observer: object = None
    prerelax: object = None
    reorder: bool | None = None
    retain_heap: bool = True
    lbfgs_state: object = None
    lbfgs_steps: int | None = None

    def __post_init__(self):
        _check_args(self.force_tol, self.max_steps, self.method, self.every, self.log_every)

    def replace(self, **changes) -> "RelaxOptions":
        """A copy with ``changes`` applied (unknown names: InputError listing the fields)."""
        return _options(self, changes)


def _options(base: RelaxOptions | None, changes: dict) -> RelaxOptions:
    """``base`` (default RelaxOptions()) with ``changes``; unknown keywords are an
    InputError naming them and every field allowed."""
    names = [f.name for f in dataclasses.fields(RelaxOptions)]
    unknown = sorted(set(changes) - set(names))
    if unknown:
        raise InputError(f"relax: unknown keyword(s) {', '.join(unknown)}; allowed: "
                         f"{', '.join(names)}")
    if base is None:
        return RelaxOptions(**changes)
    if not isinstance(base, RelaxOptions):
        raise InputError(f"options must be a RelaxOptions, got {type(base).__name__}")
    return dataclasses.replace(base, **changes)


def default_fire_params(model):
    """FireParams relax uses for ``model`` (a name or a law): the law's own
    (``ContactLaw.fire_params``)."""
    return get_law(model).fire_params()


def default_lbfgs_params(model):
    """LbfgsParams relax uses for ``model`` (a name or a law): the law's own
    (``ContactLaw.lbfgs_params``)."""
    return get_law(model).lbfgs_params()


def relax(scene: Scene, model="morse-witten", options: RelaxOptions | None = None,
          **kwargs) -> RelaxResult:
    """Relax ``scene`` under ``model`` until max_b |r_b| < ``force_tol`` (γR0, default 1e-10).

    Parameters
    ----------
    scene : the :class:`mwsim.engine.state.Scene` to relax (positions R0).
    model : a law name — "morse-witten" (alias "mw"), "two-body", "harmonic", "hertz" or any
        registered law (``mwsim.models.LAWS``) — or a law object with its parameters,
        e.g. ``mwsim.models.get_law("harmonic", k=2.0)`` (docs/models.md).
    options : a :class:`RelaxOptions` holding every keyword below; keywords given as well
        override its fields.

    Other Parameters
    ----------------
    method : "auto" (default), "fire", "newton" or "lbfgs". "auto": "lbfgs" for packings
        (periodic in x, y and z, no walls, at least AUTO_PACKING_MIN = 64 bubbles), "fire"
        for every other scene (:func:`resolve_method`); ``RelaxResult.method`` is the one
        that ran, ``info["method_requested"]`` the one asked for. "fire" on a pairwise law
        runs the fused kernels (:class:`mwsim.engine.fused_pairwise.FusedFire`, the
        benchmark's loop), stopping only for the observers and log lines; on one numba
        thread it takes the steps of ``fire_relax_pairwise`` bit for bit
        (:func:`fused_chunks`). "newton": FIRE to ``newton_start``
        (γR0, default 1e-3), then Newton; when Newton does not converge quadratically, FIRE
        resumes to a 100× tighter stage and Newton is tried again (at most ``max_newton``
        iterations in all). "lbfgs": L-BFGS on the radial residual
        (:mod:`mwsim.engine.lbfgs`) to ``force_tol``; if it stalls without the
        contact-stiffness preconditioner (a pairwise law's default), a preconditioned
        stage goes on from where it stopped, and if that stalls, FIRE. For MW packings
        "lbfgs" is the fastest (docs/engine.md).
    max_steps : FIRE + L-BFGS step budget (default 100 000); ``max_newton`` Newton iterations.
    fire : mwsim.engine.fire.FireParams (default: the law's, ``ContactLaw.fire_params``).
    lbfgs : mwsim.engine.lbfgs.LbfgsParams (default: the law's, ``ContactLaw.lbfgs_params``).
    observer : callable(step, positions, residual), every ``every`` steps.
    neighbours : neighbour-list method, "auto" | "cells" | "brute".
    inner_tol : tolerance of an iterative law's solve (length; default 1e-13 · max R).
    warn : emit a ValidityWarning when contacts exceed the law's bound (f = 1).
    force_field : a :class:`ForceField` of this scene and model to use (e.g. one
        put back into the state saved with a trajectory frame by ``restore``); default a
        new one.
    fire_state : mwsim.engine.fire.FireState to continue from (a restart; its ``step``
        counts against ``max_steps``); default at rest at ``scene.positions``. With
        ``method="lbfgs"`` L-BFGS starts afresh there, unless ``lbfgs_steps`` is given.
    lbfgs_state : mwsim.engine.lbfgs.LbfgsState to continue an L-BFGS stage from
        (``method="lbfgs"``, not with ``fire_state``; its ``step`` counts against
        ``max_steps``): with ``force_field`` restored to the state saved with it
        (:meth:`ForceField.restore`), the run retraces the uninterrupted one.
    lbfgs_steps : with ``method="lbfgs"`` and ``fire_state``: the L-BFGS steps taken
        before FIRE took over at a stall (a restart of that FIRE stage: L-BFGS is not run
        again, and ``reason`` and ``info`` count its steps).
    frame_observer : callable(step, state, evaluation, residual) every ``every`` steps
        (what a trajectory frame and an exact restart need): ``state`` is the FireState
        during FIRE, the LbfgsState during L-BFGS (live objects: copy what you keep);
        once at the end with ``state`` None and the final evaluation. A restart from a
        frame needs ``force_field.restart_state()`` taken in the same call.
    prerelax : None (default) or a pairwise model ("two-body", "harmonic", "hertz") relaxed
        first, by L-BFGS to max |r| < PRERELAX_TOL = 1e-3 γR0, from whose positions
        ``model`` then relaxes to ``force_tol`` as usual: a continuation through a cheaper
        model. Its use: scenes that start far outside MW validity (random positions, large
        overlaps) — relaxed directly, such a start meets loaded contacts closer than 15°
        (ContactGeometryError) or no inner solution; ``prerelax="two-body"`` relaxes it in
        one call. From a relaxed harmonic packing it also saves MW steps at large N
        (docs/engine.md, "The two-body continuation"). The stage runs
        on :class:`mwsim.engine.fire.FusedPairwiseForces` (see :func:`_prerelax`). The
        final state is an equilibrium of ``model``,
        in general another local minimum than without the stage. ``info["prerelax"]``
        holds its model, steps, seconds and residual; the stage has its own budget of
        ``max_steps``. Not with ``fire_state`` (a restart continues the main stage).

    reorder : number the bubbles along a space-filling curve for the run
        (:func:`mwsim.geometry.order.spatial_order`; the result, the observer's positions,
        log lines and messages stay in the scene's own numbering): None (default) does so
        for scenes of at least SPATIAL_ORDER_MIN = 8192 bubbles relaxed without
        ``force_field``, ``fire_state`` or ``frame_observer`` (a run that writes
        trajectory frames, or continues from one, keeps the scene's numbering, so that its
        frames and restarts stay exact); True always (not with those three), False never.
        Only the rounding changes: the per-bubble gathers of every step stay in cache
        (docs/engine.md, "Threads, memory order and the heap").
        Should the reordered run raise, relax runs again in the scene's numbering, whose
        error then names the scene's bubbles.
    retain_heap : keep the memory each step frees for the next (glibc malloc settings,
        process-wide, :func:`mwsim.engine.heap.retain_freed_memory`; default True, the
        environment variable ``MWSIM_RETAIN_HEAP=0`` turns it off).

    Notes
    -----
    Raises ModelValidityError / ContactGeometryError when the law has no
    solution at some configuration (e.g. a crystal compressed past its turning point).
    Returns a :class:`RelaxResult`; ``converged`` False (with ``reason``) when the budget
    runs out.
    """
    if not isinstance(scene, Scene):
        raise InputError(f"scene must be a mwsim.Scene, got {type(scene).__name__}")
    opts = _options(options, kwargs)
    law = get_law(model).for_scene(scene)   # an unknown model fails here, not in a rerun
    requested = opts.method
    opts = opts.replace(method=resolve_method(requested, law, scene, opts))
    if opts.retain_heap:
        retain_freed_memory()
    observer, warn = opts.observer, opts.warn
    restart = opts.fire_state if opts.fire_state is not None else opts.lbfgs_state
    if not _reorders(opts.reorder, scene, opts.force_field, restart, opts.frame_observer):
        return _requested(_relax(scene, law, opts, observer, warn), requested)
    order = spatial_order(scene.positions, scene.box)
    back = np.empty_like(order)                 # scene bubble j is bubble back[j] of the run
    back[order] = np.arange(order.shape[0])
    inner_observer = None
    if observer is not None:
        def inner_observer(step, positions, residual):
            observer(step, positions[back], residual)
    try:
        res = _relax(scene.permuted(order), law, opts, inner_observer, False, bubble_ids=order,
                     judge=False)
    except MwsimError:
        log.info("relax: the reordered run raised; running again in the scene's numbering")
        return _requested(_relax(scene, law, opts, observer, warn), requested)
    return _requested(in_scene_numbering(res, scene, order, back, law, warn), requested)


def _requested(res: RelaxResult, method: str) -> RelaxResult:
    """``res`` with the method asked for in ``info["method_requested"]`` (``res.method``
    is the one that ran)."""
    res.info["method_requested"] = method
    return res


#: bubbles from which "auto" relaxes a packing (periodic in x, y and z, no walls) by L-BFGS
AUTO_PACKING_MIN = 64


def resolve_method(method: str, law, scene: Scene, options: "RelaxOptions | None" = None) -> str:
    """The method relax runs when asked for ``method``: itself, or for "auto" the rule of
    docs/engine.md ("Which method: auto").

    "auto": "lbfgs" for a packing (a box periodic in x, y and z, no walls, at least
    AUTO_PACKING_MIN bubbles), whatever the law: L-BFGS reaches 1e-10 in a fraction of
    FIRE's steps and in less time (preconditioned for Morse-Witten); "fire" for every
    other scene (trains, plates, single bubbles, small cells: confined or small scenes,
    where FIRE is as fast and recovers from a step into a configuration without a
    Morse-Witten solution). A restart continues the stage its state belongs to: an
    ``lbfgs_state``, or a ``fire_state`` with ``lbfgs_steps`` (the FIRE that took over from
    L-BFGS), is "lbfgs"; a ``fire_state`` alone is "fire"."""
    if method != "auto":
        return method
    opts = options or RelaxOptions()
    if opts.lbfgs_state is not None or (opts.fire_state is not None
                                        and opts.lbfgs_steps is not None):
        return "lbfgs"
    if opts.fire_state is not None:
        return "fire"
    return "lbfgs" if is_packing(scene) else "fire"


def is_packing(scene: Scene) -> bool:
    """A scene "auto" relaxes by L-BFGS: periodic in x, y and z, no walls, at least
    AUTO_PACKING_MIN bubbles."""
    return (bool(np.all(scene.box.periodic)) and len(scene.walls) == 0
            and scene.n_bubbles >= AUTO_PACKING_MIN)


def _check_args(force_tol, max_steps, method, every, log_every):
    """InputError for a relax argument outside its range (what is allowed in the message)."""
    if not (isinstance(force_tol, (int, float)) and math.isfinite(force_tol) and force_tol > 0):
        raise InputError(f"force_tol must be positive and finite (γR0), got {force_tol!r}")
    if not (isinstance(max_steps, (int, np.integer)) and max_steps >= 0):
        raise InputError(f"max_steps must be an integer ≥ 0, got {max_steps!r}")
    if method not in METHODS:
        raise InputError(f"method {method!r} not allowed; allowed: {', '.join(METHODS)}")
    for name, v in (("every", every), ("log_every", log_every)):
        if not (isinstance(v, (int, np.integer)) and v >= 1):
            raise InputError(f"{name} must be an integer ≥ 1, got {v!r}")


def _residual_note(scene: Scene, ev: Evaluation, bubble_ids=None) -> str:
    """Suffix of a non-converged ``reason``: the bubble with the largest residual (named
    by ``bubble_ids[b]`` when given), and why when it touches nothing while a body force
    acts on it (it rises for ever: there is no equilibrium to converge to)."""
    if not scene.n_bubbles:
        return ""
    mag = np.sqrt((ev.net * ev.net).sum(axis=1))
    b = int(np.argmax(mag))
    name = b if bubble_ids is None else int(bubble_ids[b])
    note = f"; largest residual {mag[b]:.3g} γR0 at bubble {name}"
    cs = ev.contacts
    touching = (ev.forces > 0) & ((cs.a == b) | (cs.b == b))
    if not touching.any() and np.abs(ev.net[b] - scene.body_forces()[b]).max() == 0.0 \
            and mag[b] > 0:
        note += (", which touches nothing: no contact balances its buoyancy (no "
                 "equilibrium; close the scene, e.g. a cap above a capillary train)")
    return note


def _check_centres_inside_walls(scene: Scene, ev: Evaluation, model: str) -> None:
    """ModelValidityError naming the bubble whose relaxed centre lies on or behind a wall.

    A pairwise law with a finite force at zero centre–wall distance (harmonic: k/R_a) cannot
    hold a bubble pushed harder than that: its "equilibrium" lies behind the wall. Without
    this check the result's Scene would reject those positions with an InputError blaming
    the user's input (a vertical train at large Bond number under the harmonic law).
    """
    if not len(scene.walls) or not scene.n_bubbles:
        return
    dist = scene.walls.distances(ev.positions)
    b, w = np.unravel_index(np.argmin(dist), dist.shape)
    if dist[b, w] > 0:
        return
    F = ev.forces[(ev.contacts.a == b) & (ev.contacts.wall == w)]
    raise ModelValidityError(
        f"bubble {int(b)}: its centre was driven to the far side of wall "
        f"{scene.walls.names[w]!r} (signed distance {dist[b, w]:.4g} R0, wall force "
        f"{float(F.sum()):.4g} γR0): the {model} law cannot hold it inside the confined region",
        bubble=int(b), contacts=tuple(int(c) for c in np.flatnonzero(
            (ev.contacts.a == b) & (ev.contacts.wall == w) & (ev.forces > 0))))


#: FIRE restarts allowed after a step into a configuration where the law has no solution
MAX_RECOVERIES = 40



#: relax's ``reorder=None`` numbers the bubbles along a space-filling curve from this many
#: bubbles on (below it the per-bubble arrays fit the caches and the order gains nothing)
SPATIAL_ORDER_MIN = 8192


def _reorders(reorder, scene, force_field, fire_state, frame_observer) -> bool:
    """Whether relax runs in the space-filling-curve numbering (see ``reorder``)."""
    if reorder is None:
        return (scene.n_bubbles >= SPATIAL_ORDER_MIN and force_field is None
                and fire_state is None and frame_observer is None)
    if not isinstance(reorder, (bool, np.bool_)):
        raise InputError(f"reorder must be None, True or False, got {reorder!r}")
    if reorder and not (force_field is None and fire_state is None and frame_observer is None):
        raise InputError("reorder=True cannot be combined with force_field, fire_state or "
                         "frame_observer (they are in the scene's own numbering)")
    return bool(reorder)


def _relax(scene: Scene, law, opts: "RelaxOptions", observer, warn: bool,
           bubble_ids=None, judge: bool = True) -> RelaxResult:
    """:func:`relax` in the scene's numbering as given; ``bubble_ids`` (N,): the number of
    each bubble in the messages (default its index). ``judge`` False leaves the result's
    validity None, for a caller that judges the result in another numbering (a
    definiteness margin costs an eigenvalue problem per loaded bubble)."""
    from mwsim.engine.fire import FireState, fire_relax

    method, force_tol, max_steps = opts.method, opts.force_tol, opts.max_steps
    every, log_every, neighbours = opts.every, opts.log_every, opts.neighbours
    newton_start, max_newton = opts.newton_start, opts.max_newton
    frame_observer, fire_state = opts.frame_observer, opts.fire_state
    params = opts.fire or law.fire_params()
    if opts.force_field is not None:
        if opts.force_field.scene is not scene or opts.force_field.law != law:
            raise InputError("force_field must belong to the same scene and model")
        ff = opts.force_field
        ff.adaptive_inner = True
    else:
        ff = ForceField(scene, law, neighbours=neighbours, inner_tol=opts.inner_tol,
                        adaptive_inner=True)
    t0 = time.perf_counter()
    start, pre_info = scene.positions, None
    if opts.prerelax is not None:
        start, pre_info = _prerelax(scene, law, opts.prerelax, max_steps, neighbours, fire_state)
    last = {}

    def force_fn(x):
        last.pop("ev", None)        # not kept alive while the next one is built (peak memory)
        ev = ff.evaluate(x)
        last["ev"] = ev
        return ev.net, ev.energy

    good = {}

    def fire_observer(step, state, residual):
        good["state"] = state.copy()            # the last configuration the model could solve
        good["history"].append(residual)
        if step % log_every == 0:
            log.info("fire step %d  energy %.12g  residual %.3e", step,
                     last["ev"].energy, residual)
        if step % every == 0:
            if observer is not None:
                observer(step, state.positions, residual)
            if frame_observer is not None:
                frame_observer(step, state, last["ev"], residual)

    lbfgs_state, lbfgs_done = _lbfgs_restart(method, fire_state, opts.lbfgs_state,
                                             opts.lbfgs_steps)
    final_list = None           # the fused stage that ran last: its list for the final evaluation
    if lbfgs_state is not None:
        state = FireState.start(lbfgs_state.positions, params, lbfgs_state.step)
        before = int(lbfgs_state.step) - int(lbfgs_state.steps)    # steps before the stage
    else:
        state = FireState.start(start, params) if fire_state is None else fire_state.copy()
        before = int(state.step)
    history: list = []
    iterations = int(state.step)        # a restart continues the count (and the budget)
    fire_steps = before - (lbfgs_done or 0)
    n_newton = 0
    stage_tol = force_tol if method != "newton" else max(force_tol, newton_start)
    reason = ""
    converged = False
    recoveries = 0
    lbfgs_steps = lbfgs_done or 0
    lbfgs_recoveries = lbfgs_precon = 0
    positions = state.positions.copy()
    if method == "lbfgs" and lbfgs_done is None:
        lparams = opts.lbfgs or law.lbfgs_params()
        resumed_lbfgs = lbfgs_state is not None
        if lbfgs_state is None:
            lbfgs_state = LbfgsState.start(state.positions, lparams, int(state.step))
        elif lbfgs_state.preconditioned:
            fire_steps = 0      # the steps before a preconditioned stage are plain L-BFGS's
        state = positions = start = None     # the stage runs on lbfgs_state's copy (peak memory)
        lr, final_list = _lbfgs_stages(scene, law, ff, lbfgs_state, resumed_lbfgs, lparams,
                                       force_fn, force_tol, max_steps, log_every, every,
                                       observer, frame_observer, last)
        history.extend(lr.history)
        lbfgs_steps = lr.steps              # one budget (max_steps) for L-BFGS and FIRE
        iterations = lr.steps
        lbfgs_recoveries = lr.recoveries
        lbfgs_precon = lr.precon_iterations
        positions = lr.positions
        state = FireState.start(lr.positions, params, lr.steps)
        if lr.converged:
            converged = True
            reason = lr.reason
        elif fire_steps + lbfgs_steps >= max_steps:
            reason = lr.reason + f" (max_steps = {max_steps}, force_tol = {force_tol:g})"
        else:
            log.info("%s; FIRE goes on from there", lr.reason)
        lbfgs_state = lr = None     # its (s, y) pairs are not held from here on (peak memory)
    skip_fire = converged or (method == "lbfgs" and fire_steps + lbfgs_steps >= max_steps)
    fused = (_FusedFireStage(scene, law, ff, params, every, log_every, observer,
                             frame_observer) if _runs_fused(law, method, scene) else None)
    while not skip_fire:
        good["state"], good["history"] = None, []
        try:
            if fused is not None:
                fr = fused.run(state, stage_tol, max_steps - fire_steps - lbfgs_steps,
                               resumed=opts.fire_state is not None)
                final_list = fused
            else:
                fr = fire_relax(force_fn, state, params, force_tol=stage_tol,
                                max_steps=max_steps - fire_steps - lbfgs_steps,
                                observer=fire_observer, every=1)
        except ModelValidityError:
            # FIRE's momentum can carry bubbles past the point where the MW inner problem
            # has a solution although the relaxed state has one (soft contacts at onset):
            # go back to the last solvable configuration, at rest, with a 4× smaller step.
            # A scene that truly has no solution keeps failing and raises after
            # MAX_RECOVERIES (or when dt has shrunk to nothing).
            g = good["state"]
            if g is None or recoveries >= MAX_RECOVERIES or g.dt < 1e-9:
                raise
            recoveries += 1
            history.extend(good["history"])
            fire_steps += g.step - state.step
            iterations += g.step - state.step
            log.info("fire: no MW solution after step %d; restarting it at rest with dt %.3g",
                     g.step, 0.25 * g.dt)
            state = FireState(g.positions.copy(), np.zeros_like(g.velocities), 0.25 * g.dt,
                              float(params.alpha_start), 0, g.step)
            continue
        state = fr.state
        history.extend(fr.history)
        fire_steps += fr.steps
        iterations += fr.steps
        positions = state.positions.copy()
        if not fr.converged:
            reason = (f"FIRE reached max_steps = {max_steps} with max |r| = {fr.residual:.3g} "
                      f"(force_tol = {force_tol:g})")
            break
        if fr.residual < force_tol:
            converged = True
            reason = (f"max |r| = {fr.residual:.3g} < force_tol = {force_tol:g} after "
                      + (f"{lbfgs_steps} L-BFGS steps and " if lbfgs_steps else "")
                      + f"{fire_steps} FIRE steps" + (f" and {n_newton} Newton iterations"
                                                      if n_newton else ""))
            break
        from mwsim.engine.newton import newton_relax
        nr = newton_relax(ff, positions, force_tol=force_tol,
                          max_iter=max(1, max_newton - n_newton), observer=observer)
        history.extend(nr.history[1:])
        n_newton += nr.iterations
        iterations += nr.iterations
        if nr.converged:
            positions = nr.positions
            converged = True
            reason = (f"max |r| = {nr.history[-1]:.3g} < force_tol = {force_tol:g} after "
                      f"{fire_steps} FIRE steps and {n_newton} Newton iterations")
            break
        log.info("newton: %s; back to FIRE", nr.reason)
        if min(nr.history) < fr.residual:
            state = FireState.start(nr.positions, params)
        stage_tol = max(force_tol, 1e-2 * stage_tol)
        if n_newton >= max_newton:
            stage_tol = force_tol
    ff.adaptive_inner = False
    last.clear()
    good.clear()
    if final_list is not None and final_list.origin is not None:
        ff.follow_list(final_list.origin, final_list.skin)
    ev = ff.evaluate(positions)
    if not converged:
        reason += _residual_note(scene, ev, bubble_ids)
    if frame_observer is not None:
        frame_observer(int(iterations), None, ev, float(ev.residual))
    wall_s = time.perf_counter() - t0
    if not converged:
        log.warning("relax did not converge: %s", reason)
    else:
        log.info("relax converged: %s", reason)
    _check_centres_inside_walls(scene, ev, law.name)
    table = contact_table(scene, ev)
    validity = table_validity(scene, table, law, warn) if judge else None
    return RelaxResult(
        positions=positions, radii=scene.radii.copy(), model=law.name, method=method,
        contacts=table, bubble_energy=ev.bubble_energy, energy=float(ev.energy),
        residual_forces=ev.net, residual=float(ev.residual),
        residual_history=np.asarray(history), converged=bool(converged), reason=reason,
        iterations=int(iterations), validity=validity, pressure=virial_pressure(scene, ev),
        axial_length=axial_lengths(scene, ev), scene=scene.with_positions(positions),
        info={"wall_s": wall_s, "evaluations": ff.n_evaluations,
              "inner_iterations": ff.inner_iterations, "fire_steps": fire_steps,
              "newton_iterations": n_newton, "fire_recoveries": recoveries,
              "lbfgs_steps": lbfgs_steps, "lbfgs_recoveries": lbfgs_recoveries,
              "lbfgs_precon_iterations": lbfgs_precon,
              **({"prerelax": pre_info} if pre_info is not None else {})},
        law=law)


def _runs_fused(law, method, scene) -> bool:
    """Whether relax's FIRE stage runs on the fused pairwise kernels: a pairwise law (one
    whose contact force is the kernels' ``pair_law``, ``kernel_law``) under "fire" or
    "lbfgs" (whose FIRE takes over at a stall), on a scene with bubbles; Newton's stages
    keep the general path."""
    return hasattr(law, "kernel_law") and method in ("fire", "lbfgs") and scene.n_bubbles > 0


def fused_chunks() -> int:
    """Pair chunks of relax's fused FIRE stage: 1 (the serial loop of the one-thread
    yardstick, :func:`mwsim.engine.fused_pairwise.fire_relax_pairwise` bit for bit) when numba
    runs one thread, else FUSED_CHUNKS fixed chunks (with a chunk of their own for the body
    forces): the bits are the same on any number of threads from two on. Fixed chunks on
    one thread would cost a third more per step (the chunks' buffers are summed at every
    step)."""
    from numba import get_num_threads
    return 1 if get_num_threads() == 1 else FUSED_CHUNKS


#: pair chunks of relax's fused FIRE stage on two or more numba threads (a fixed number,
#: not the thread count: the same bits on any number of them)
FUSED_CHUNKS = 8


class _FrameEvaluation:
    """The Evaluation at a frame of a fused pairwise stage, from the fused kernels' own
    state at that step: ``positions`` (R0), ``energy`` (γR0²) and ``residual`` (γR0) as the
    step computed them, and :meth:`loaded_contacts`, the loaded contacts that step's
    evaluation recorded on the stage's list (no list rebuild and no second evaluation of
    the forces; a frame observer that writes no trajectory, a progress bar, reads none).
    Any other attribute is the force field's Evaluation on that list
    (:meth:`ForceField.follow_list`), made on first use.

    ``loaded``: a callable giving the :class:`mwsim.engine.fused_pairwise.LoadedContacts`
    of that configuration, or None once the stage has moved on (they then come from the
    force field's Evaluation)."""

    def __init__(self, positions, energy, residual, loaded, make):
        self.positions = positions
        self.energy = float(energy)
        self.residual = float(residual)
        self._loaded = loaded
        self._make = make
        self._ev = None

    def loaded_contacts(self, scene):
        """The loaded contacts (LoadedContacts: the rows and values of
        :func:`mwsim.engine.results.contact_table` of the force field's Evaluation)."""
        from mwsim.engine.fused_pairwise import LoadedContacts

        loaded = self._loaded()
        if loaded is not None:
            return loaded
        t = contact_table(scene, self._evaluation())
        return LoadedContacts(t.a, t.b, t.wall, t.shift, t.normal, t.distance, t.gap,
                              t.force, t.x_a, t.x_b,
                              max(float(t.f_a.max(initial=0.0)), float(t.f_b.max(initial=0.0))),
                              float(np.sum(t.force * t.distance)))

    def _evaluation(self) -> Evaluation:
        if self._ev is None:
            self._ev = self._make()
        return self._ev

    def __getattr__(self, name):
        if name.startswith("_"):
            raise AttributeError(name)
        return getattr(self._evaluation(), name)


class _FusedFireStage:
    """relax's FIRE stage for a pairwise law on the fused kernels
    (:class:`mwsim.engine.fused_pairwise.FusedFire`: neighbour list, pair forces of
    ``pair_law`` and the FIRE update in one numba loop), stopping only where relax has
    something to do: every ``every`` steps for the observers, every ``log_every`` for the
    log line. A frame comes from the fused run's own state (:class:`_FrameEvaluation`: the
    contacts its evaluation at that step recorded), and the force field follows the fused
    list (:meth:`ForceField.follow_list`), so a trajectory frame stores that list's origin
    and a run resumed from it (``resumed``) builds its list there: it retraces the
    uninterrupted run bit for bit."""

    def __init__(self, scene, law, ff, params, every, log_every, observer, frame_observer):
        from mwsim.engine.fused_pairwise import PAIRWISE_SKIN
        self.scene, self.ff, self.params = scene, ff, params
        self.kernel = law.kernel_law()
        self.skin = PAIRWISE_SKIN
        self.every, self.log_every = every, log_every
        self.observer, self.frame_observer = observer, frame_observer
        self.origin = None

    def _frame_evaluation(self, run):
        """The frame's :class:`_FrameEvaluation` at the step ``run`` (the FusedFire) stopped
        at; the force field follows the run's list, which the frame's restart state names."""
        st = run.state
        positions, origin, evaluations = st.positions.copy(), st.list_origin, run.evaluations
        self.ff.follow_list(origin, self.skin)

        def loaded():
            return run.loaded_contacts() if run.evaluations == evaluations else None

        def make():
            self.ff.follow_list(origin, self.skin)
            return self.ff.evaluate(positions)
        return _FrameEvaluation(positions, run.energy, run.residual, loaded, make)

    def _observe(self, run):
        st = run.state
        step = int(st.step)
        if step % self.log_every == 0:
            log.info("fire step %d  energy %.12g  residual %.3e", step, run.energy,
                     run.residual)
        if step % self.every:
            return
        if self.observer is not None:
            self.observer(step, st.positions, run.residual)
        if self.frame_observer is not None:
            self.frame_observer(step, st, self._frame_evaluation(run), run.residual)

    def run(self, state, force_tol, max_steps, resumed):
        """FIRE from ``state`` to max|r| < ``force_tol`` (γR0) or ``max_steps`` steps; a
        FireResult. ``resumed``: ``state`` is a trajectory frame's, whose list origin the
        force field was restored with."""
        from mwsim.engine.fire import FireResult
        from mwsim.engine.fused_pairwise import FusedFire

        sc = self.scene
        if resumed and state.list_origin is None and self.ff.nl.origin is not None:
            state = state.copy()
            state.list_origin = self.ff.nl.origin
        run = FusedFire(state, sc.radii, sc.box, self.kernel, sc.walls, sc.body_forces(),
                        force_tol, self.params, self.skin, fused_chunks(), self.ff.neighbours,
                        fixed_body_chunk=True, max_steps=max_steps)
        pause = self.observer is not None or self.frame_observer is not None
        frames = self.frame_observer is not None
        steps = 0
        # the forces at the start (recorded where a frame is written there)
        run.advance(0, record=frames and int(run.state.step) % self.every == 0)
        while True:
            self._observe(run)
            if run.converged or steps >= max_steps:
                break
            step = int(run.state.step)
            budget = min(max_steps - steps, self.log_every - step % self.log_every)
            if pause:
                budget = min(budget, self.every - step % self.every)
            # a pause at a frame records the contacts of its evaluation for the frame
            steps += run.advance(budget, record=frames and (step + budget) % self.every == 0)
        self.origin = run.state.list_origin
        return FireResult(state=run.state, converged=run.converged, residual=run.residual,
                          steps=steps, history=run.history, energies=run.energies,
                          info={"n_builds": run.builder.n_builds})


#: residual (γR0) to which relax's ``prerelax`` stage takes its pairwise model: near a
#: minimum of it is enough, the model's own stage rearranges from a residual of ~5e-2
#: either way (docs/engine.md "The two-body continuation")
PRERELAX_TOL = 1e-3


def _prerelax(scene, law, prerelax, max_steps, neighbours, fire_state):
    """relax's continuation stage: ``scene`` relaxed under the pairwise law ``prerelax``
    (a name or a law object) by L-BFGS to PRERELAX_TOL; returns (its positions, info dict).

    The stage runs on the fused pairwise forces (:class:`mwsim.engine.fire.
    FusedPairwiseForces`: no contact table), with the pairwise law's L-BFGS parameters;
    should L-BFGS stall, the fused pairwise FIRE goes on from there, as relax does."""
    from mwsim.engine.fused_pairwise import FusedPairwiseForces, fire_relax_pairwise
    from mwsim.engine.lbfgs import lbfgs_relax

    pre = get_law(prerelax).for_scene(scene)
    law = get_law(law)
    if not hasattr(pre, "kernel_law"):
        raise InputError(f"prerelax must be None or a pairwise model "
                         f"({', '.join(pairwise_model_names())}), got {prerelax!r}")
    if pre.name == law.name:
        raise InputError(f"prerelax {pre.name!r} is the model itself: nothing to continue from")
    if fire_state is not None:
        raise InputError("prerelax cannot be combined with fire_state (a restart continues "
                         "the main stage from its saved state)")
    t0 = time.perf_counter()
    kernel = pre.kernel_law()
    body = scene.body_forces()
    forces = FusedPairwiseForces(scene.radii, scene.box, kernel, scene.walls, body,
                                 method=neighbours)
    lr = lbfgs_relax(forces, scene.positions, pre.lbfgs_params(),
                     force_tol=PRERELAX_TOL, max_steps=max_steps)
    positions, steps, residual, converged = lr.positions, lr.steps, lr.residual, lr.converged
    if not converged and steps < max_steps:
        log.info("prerelax: %s; FIRE goes on from there", lr.reason)
        fr = fire_relax_pairwise(positions, scene.radii, scene.box, kernel, scene.walls, body,
                                 force_tol=PRERELAX_TOL, max_steps=max_steps - steps,
                                 method=neighbours)
        positions, steps = fr.state.positions, steps + fr.steps
        residual, converged = fr.residual, fr.converged
    info = {"model": pre.name, "steps": int(steps), "seconds": time.perf_counter() - t0,
            "residual": float(residual), "converged": bool(converged)}
    log.info("prerelax (%s): %d steps, max |r| = %.3g", pre.name, steps, residual)
    return positions, info


def _lbfgs_restart(method, fire_state, lbfgs_state, lbfgs_steps):
    """(the L-BFGS state to continue, the L-BFGS steps of a stage already over or None)
    from relax's restart options; InputError for a combination that does not fit."""
    if lbfgs_state is not None:
        if not isinstance(lbfgs_state, LbfgsState):
            raise InputError(f"lbfgs_state must be a mwsim.engine.lbfgs.LbfgsState, got "
                             f"{type(lbfgs_state).__name__}")
        if method != "lbfgs" or fire_state is not None or lbfgs_steps is not None:
            raise InputError("lbfgs_state continues an L-BFGS stage: only with method="
                             "'lbfgs', without fire_state and lbfgs_steps")
        return lbfgs_state.copy(), None
    if lbfgs_steps is None:
        return None, None
    if not (isinstance(lbfgs_steps, (int, np.integer)) and lbfgs_steps >= 0):
        raise InputError(f"lbfgs_steps must be None or an integer ≥ 0, got {lbfgs_steps!r}")
    if method != "lbfgs" or fire_state is None or lbfgs_steps > fire_state.step:
        raise InputError("lbfgs_steps counts the L-BFGS steps before fire_state: only with "
                         "method='lbfgs' and a fire_state of at least that many steps")
    return None, int(lbfgs_steps)


class _FusedLbfgsForces:
    """The force function of relax's L-BFGS stage under a pairwise law: the fused pairwise
    forces (:class:`mwsim.engine.fused_pairwise.FusedPairwiseForces`, the chunks of
    :func:`fused_chunks`) instead of the force field's evaluation. Frames take their loaded
    contacts from this list, which the force field follows (:meth:`ForceField.follow_list`)
    and a frame then stores; a resumed stage (``resumed``) builds its list at the restored force
    field's origin, so it sums its pairs as the uninterrupted run did."""

    def __init__(self, scene, law, ff, positions, resumed):
        from mwsim.engine.fused_pairwise import (PAIRWISE_SKIN, FusedPairwiseForces,
                                                 _resumed_origin)
        self.ff = ff
        self.skin = PAIRWISE_SKIN
        self.forces = FusedPairwiseForces(scene.radii, scene.box, law.kernel_law(),
                                          scene.walls, scene.body_forces(), self.skin,
                                          method=ff.neighbours, chunks=fused_chunks())
        origin = _resumed_origin(ff.nl.origin, np.asarray(positions, np.float64),
                                 self.skin) if resumed else None
        if origin is not None:
            self.forces.start_at(origin)

    @property
    def origin(self):
        """Where the fused list was last built (None before the first call)."""
        return self.forces.origin

    def __call__(self, x):
        return self.forces(x)

    def frame_evaluation(self, positions, energy, residual):
        """The frame's :class:`_FrameEvaluation` at ``positions`` (R0; ``energy`` γR0²,
        ``residual`` γR0, the stage's own): its loaded contacts found on this list (one
        pass of the pair kernel, no rebuild), the force field's Evaluation on it made on
        first use. The force field follows this list, which the frame's restart state
        names."""
        positions = np.array(positions, dtype=np.float64)
        origin, builds = self.origin, self.forces.n_builds
        self.ff.follow_list(origin, self.skin)

        def loaded():
            return (self.forces.loaded_contacts(positions)
                    if self.forces.n_builds == builds else None)

        def make():
            self.ff.follow_list(origin, self.skin)
            return self.ff.evaluate(positions)
        return _FrameEvaluation(positions, energy, residual, loaded, make)


@dataclass
class _LbfgsStages:
    """What relax's L-BFGS stages leave together: the last stage's positions, outcome and
    reason, the residual history of both, ``steps`` the L-BFGS steps in all (the run's
    step number at the end), and the counts summed over the stages."""

    positions: np.ndarray
    converged: bool
    reason: str
    history: list
    steps: int
    recoveries: int
    precon_iterations: int


def _lbfgs_stages(scene, law, ff, lbfgs_state, resumed, lparams, force_fn, force_tol,
                  max_steps, log_every, every, observer, frame_observer, last):
    """relax's L-BFGS from ``lbfgs_state`` (fresh, or a restart: ``resumed``): the stage
    as configured (``lparams``); where that stage stops unconverged without the
    contact-stiffness preconditioner and steps are left, a preconditioned stage goes on
    from its last point, in the same state object and memory (emptied; peak memory)
    (docs/engine.md, "The stiffness preconditioner").

    Just above jamming the stiffness of a packing spans many decades (floppy modes,
    contacts of vanishing overlap): plain L-BFGS, and FIRE after it, can stall some way
    above force_tol there, where the preconditioned iteration, close to Newton's,
    converges. It costs a few times more per step, so it is the fallback rather than a
    pairwise law's first stage. A restart of the preconditioned stage
    (``lbfgs_state.preconditioned``) continues it. Returns (:class:`_LbfgsStages`, the
    fused force list that ran last or None)."""
    st = lbfgs_state
    first = 0 if st.preconditioned else int(st.step) - int(st.steps)   # L-BFGS's first step
    plain = fused = None
    if not st.preconditioned:
        if _runs_fused(law, "lbfgs", scene) and not lparams.precondition:
            fused = _FusedLbfgsForces(scene, law, ff, st.positions, resumed)
        plain = _lbfgs_stage(fused or force_fn, st, lparams, force_tol, max_steps,
                             log_every, every, observer, frame_observer, last, ff, fused)
        if plain.converged or lparams.precondition or int(st.step) >= max_steps:
            return _LbfgsStages(plain.positions, plain.converged, plain.reason,
                                list(plain.history), int(st.step) - first,
                                plain.recoveries, plain.precon_iterations), fused
        log.info("%s; preconditioned L-BFGS goes on from there", plain.reason)
        if fused is not None and fused.origin is not None:
            ff.follow_list(fused.origin, fused.skin)    # the same list with frames or without
        st.begin_preconditioned_stage()
    pre = _lbfgs_stage(force_fn, st, dataclasses.replace(lparams, precondition=True),
                       force_tol, max_steps, log_every, every, observer, frame_observer,
                       last, ff)
    before = int(st.step) - int(st.steps) - first
    history = ([] if plain is None else list(plain.history)) + list(pre.history[1:])
    return _LbfgsStages(
        pre.positions, pre.converged,
        f"{pre.reason} with the preconditioner, after {before} L-BFGS steps without it",
        history, int(st.step) - first,
        pre.recoveries + (plain.recoveries if plain is not None else 0),
        pre.precon_iterations), None


def _lbfgs_stage(force_fn, lstate, lparams, force_tol, max_steps, log_every, every,
                 observer, frame_observer, last, ff, fused=None):
    """relax's L-BFGS stage from ``lstate`` (an :class:`LbfgsState`, fresh or restored),
    kept up to date in place; the frame observer sees it (all a restart needs, with the
    force field's restart state). With ``lparams.precondition`` the contact-stiffness
    preconditioner is built at every step from the last evaluation (``last["ev"]``).
    ``fused``: the stage's :class:`_FusedLbfgsForces` (``force_fn`` itself), whose frames
    evaluate the force field on demand."""
    from mwsim.engine.lbfgs import lbfgs_relax

    precondition = None
    if lparams.precondition:
        def precondition():
            ev = last["ev"]
            k = ff.law.contact_stiffness(ev)
            ff.keep_stiffness(k)            # the next evaluation's predictor needs it too
            return preconditioner_for(ev, k=k, rtol=lparams.precondition_rtol)

    def lbfgs_observer(step, x, residual, energy):
        if step % log_every == 0:
            log.info("lbfgs step %d  energy %.12g  residual %.3e", step, energy, residual)
        if step % every == 0:
            if observer is not None:
                observer(step, x, residual)
            if frame_observer is not None:
                ev = (last["ev"] if fused is None
                      else fused.frame_evaluation(x, energy, residual))
                frame_observer(step, lstate, ev, residual)

    return lbfgs_relax(force_fn, lstate.positions, lparams, force_tol=force_tol,
                       max_steps=max(0, max_steps - int(lstate.step)),
                       observer=lbfgs_observer, precondition=precondition, state=lstate)