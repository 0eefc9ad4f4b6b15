r"""Time integration of the overdamped equations of motion with an error-controlled step.

dr_b/dt = v_b(r), v from :func:`mwsim.dynamics.motion.velocities` (units R0/τ), is
integrated by the embedded Heun–Euler pair: with k1 = v(r), k2 = v(r + h k1),

    r ← r + h (k1 + k2)/2              (Heun, second order)
    e = max_b |h (k2 − k1)_b| / 2      (Heun − Euler: the local error, R0)

A step is accepted when e ≤ ``tolerance`` (R0), and the next step is
h · min(GROW_MAX, max(SHRINK_MIN, SAFETY (tolerance/e)^(1/2))) (the error of the Euler
member is O(h²)); after a rejection h does not grow. Each accepted step costs two force
evaluations, a rejected one one more. Steps end exactly at the release times of held
bubbles and at ``duration``, so a bubble's release never falls inside a step; a step cut
short to land there does not shrink the next one. A step
into a configuration where the law has no solution (a ModelValidityError, e.g. a
Morse-Witten contact loaded past F_TURN) is rejected and retried with a quarter of it.

For the stiff late stage of a relaxation, where the fastest contact mode decays in
drag/stiffness, the controller keeps h near Heun's stability bound h λ_max ≤ 2 by itself
(an unstable step shows a growing error and is cut). The same controller drives the
L-stable ROS2 step of :mod:`mwsim.dynamics.rosenbrock` (``scheme = "rosenbrock"``), which
has no such bound.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from mwsim.dynamics.motion import Drag, velocities
from mwsim.errors import ConvergenceError, InputError, ModelValidityError

#: factor on the optimal step of the error controller
SAFETY = 0.9
#: bounds of the step ratio between two steps
GROW_MAX = 5.0
SHRINK_MIN = 0.2
#: step factor after a step the law could not solve
FAILED_STEP_FACTOR = 0.25
#: a step below this fraction of max(1, t) (τ) ends the run (ConvergenceError)
MIN_STEP_FRACTION = 1e-14


@dataclass
class StepStats:
    """Counters of an integration: accepted ``steps``, ``rejected_steps`` (error too large
    or no solution of the law), force ``evaluations``, the last step size ``h`` (τ),
    ``next_h`` the step the controller takes next (τ; what a restart continues with) and
    ``history``, the residual max_b |F_b| (γR0) after each accepted step."""

    steps: int = 0
    rejected_steps: int = 0
    evaluations: int = 0
    h: float = 0.0
    next_h: float = 0.0
    history: list = field(default_factory=list)


def check_integration(duration, tolerance) -> None:
    """InputError for a duration (τ) or tolerance (R0) that is not a finite number > 0."""
    for name, value, unit in (("duration", duration, "τ"), ("tolerance", tolerance, "R0")):
        if isinstance(value, bool) or not isinstance(value, (int, float, np.floating)) \
                or not math.isfinite(value) or not value > 0:
            raise InputError(f"dynamics: {name} = {value!r}: must be a finite number > 0 "
                             f"({unit})")


def next_stop(t: float, duration: float, release: np.ndarray) -> float:
    """The next time a step must end at: the first release time after ``t``, else
    ``duration``."""
    later = release[release > t]
    return float(min(duration, later.min())) if later.size else float(duration)


def step_factor(err: float, tolerance: float) -> float:
    """h_next/h from the local error of the step just taken (module docstring)."""
    if err <= 0.0:
        return GROW_MAX
    return min(GROW_MAX, max(SHRINK_MIN, SAFETY * math.sqrt(tolerance / err)))


def first_step(v: np.ndarray, tolerance: float, span: float) -> float:
    """A first step (τ): the time the fastest bubble needs to move ``tolerance``, at most
    ``span``."""
    vmax = float(np.max(np.linalg.norm(v, axis=1))) if v.size else 0.0
    return span if vmax <= 0.0 else min(span, tolerance / vmax)


def heun_step(evaluate, rate, x: np.ndarray, t: float, ev, k1: np.ndarray,
              free: np.ndarray, h: float, coeffs: Drag):
    """One Heun step of length ``h`` (τ) from ``x`` at time ``t`` with velocities ``k1`` =
    v(x): returns (x_new, err), err the Heun − Euler local error (R0, module docstring).
    ``evaluate(positions, time)`` and ``rate(ev, free)`` are the integrator's; the stage
    evaluation may raise ModelValidityError (the caller rejects the step)."""
    k2 = rate(evaluate(x + h * k1, t + h), free)
    err = 0.5 * h * float(np.max(np.linalg.norm(k2 - k1, axis=1), initial=0.0))
    return x + 0.5 * h * (k1 + k2), err


#: the steps :func:`integrate_heun` takes, by the name ``integrate(scheme=...)`` uses
SCHEMES = ("heun", "rosenbrock")


def stepper(scheme: str):
    """The one-step function of ``scheme`` ("heun": :func:`heun_step`; "rosenbrock":
    :func:`mwsim.dynamics.rosenbrock.ros2_step`)."""
    if scheme == "heun":
        return heun_step
    if scheme == "rosenbrock":
        from mwsim.dynamics.rosenbrock import ros2_step
        return ros2_step
    raise InputError(f"dynamics: scheme = {scheme!r}: allowed are "
                     f"{', '.join(repr(s) for s in SCHEMES)}")


def integrate_heun(force_field, x0: np.ndarray, coeffs: Drag, duration: float,
                   tolerance: float, *, release: np.ndarray | None = None, flow=None,
                   on_step=None, box_at=None, max_step: float | None = None,
                   velocity=None, scheme: str = "heun", t0: float = 0.0,
                   h0: float | None = None,
                   stats: StepStats | None = None) -> tuple[np.ndarray, object, StepStats]:
    """Integrate from positions ``x0`` (N, 3; R0) at time ``t0`` to ``duration`` (τ).

    ``force_field``: the scene's :class:`mwsim.engine.forcefield.ForceField` (its warm
    starts carry from one evaluation to the next); ``release`` (N,) τ: bubble b moves from
    release[b] on (default 0: all free); ``on_step(step, t, ev)`` after each accepted step
    with the evaluation at its end (``stats`` then holds the step counts and ``next_h``);
    ``box_at(t)``: the periodic box at time t (τ), for a
    box that deforms in time (Lees-Edwards shear, docs/dynamics.md "Shear flow"): every
    evaluation, Heun's k2 at t + h included, is made in the box of its own time
    (:meth:`mwsim.engine.forcefield.ForceField.set_box`); ``max_step``: the longest step
    (τ; None: no bound), for a box that must not deform by much within one step;
    ``velocity(ev, free)`` → (N, 3): the velocities at an evaluation, in place of
    :func:`mwsim.dynamics.motion.velocities` with ``coeffs`` and ``flow`` (the shear flow's
    equations with the Lees-Edwards velocities of the images); ``scheme``: the step
    (:data:`SCHEMES`), both under the same error control. A restart from the end of an
    accepted step: ``t0`` its time, ``h0`` the step the controller proposed there (its
    ``next_h``; default: :func:`first_step`), ``stats`` the counters reached, carried on.
    Returns (final positions, final evaluation, stats).
    """
    take_step = stepper(scheme)
    n = x0.shape[0]
    release = np.zeros(n) if release is None else np.asarray(release, np.float64)
    stats = StepStats() if stats is None else stats
    x = np.array(x0, dtype=np.float64)
    t = float(t0)

    def rate(ev, free):
        stats.evaluations += 1
        if velocity is not None:
            return velocity(ev, free)
        return velocities(ev, coeffs, free, flow)

    def evaluate(positions, time):
        if box_at is not None:
            force_field.set_box(box_at(time))
        return force_field.evaluate(positions)

    ev = evaluate(x, t)
    free = release <= t
    k1 = rate(ev, free)
    h = first_step(k1, tolerance, next_stop(t, duration, release)) if h0 is None else float(h0)
    grow = True
    while t < duration:
        stop = next_stop(t, duration, release)
        if max_step is not None:
            h = min(h, max_step)
        planned = h                       # a step cut to land on ``stop`` is not a guide
        h = min(h, stop - t)
        if h < MIN_STEP_FRACTION * max(1.0, t):
            raise ConvergenceError(f"dynamics: the step fell to {h:.3g} τ at t = {t:.6g} τ "
                                   f"(tolerance {tolerance:g} R0)")
        try:
            x_new, err = take_step(evaluate, rate, x, t, ev, k1, free, h, coeffs)
        except ModelValidityError:
            stats.rejected_steps += 1
            h *= FAILED_STEP_FACTOR
            grow = False
            continue
        if err > tolerance:
            stats.rejected_steps += 1
            h *= step_factor(err, tolerance)
            grow = False
            continue
        t_new = stop if stop - (t + h) <= 1e-12 * max(1.0, stop) else t + h
        try:
            ev_new = evaluate(x_new, t_new)
        except ModelValidityError:
            stats.rejected_steps += 1
            h *= FAILED_STEP_FACTOR
            grow = False
            continue
        t = t_new
        x, ev = x_new, ev_new
        free = release <= t
        k1 = rate(ev, free)
        stats.steps += 1
        stats.h = h
        stats.history.append(float(ev.residual))
        factor = step_factor(err, tolerance)
        proposed = h * (factor if grow else min(1.0, factor))
        h = max(planned, proposed) if h < planned else proposed
        stats.next_h = h
        grow = True
        if on_step is not None:
            on_step(stats.steps, t, ev)
    return x, ev, stats
