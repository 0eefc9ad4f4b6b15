r"""Overdamped bubble dynamics for every contact law: Durian's bubble model in time.

``integrate(scene, model, drag=..., pair_drag=..., wall_drag=..., duration=...,
tolerance=...)`` moves the bubbles of a scene with the contact forces of the law
(through :class:`mwsim.engine.forcefield.ForceField`: for Morse-Witten a full inner
solve at every evaluation, warm-started from the one before) and buoyancy, balanced by
viscous drag (:mod:`mwsim.dynamics.motion`), with an error-controlled Heun–Euler step
(:mod:`mwsim.dynamics.integrator`). It returns a :class:`DynamicsResult`: the frame
times and positions, and the final state evaluated as :func:`mwsim.relax` reports one
(:class:`mwsim.engine.results.RelaxResult`, ``method = "dynamics"``).
:mod:`mwsim.dynamics.run` is the ``[dynamics]`` table of ``mwsim run``.

Units: lengths R0, forces γR0, time τ = η R0/γ (η the liquid's viscosity), velocities
R0/τ, drag coefficients γτ (multiples of η R0); docs/dynamics.md.
"""

from __future__ import annotations

import time as _time
from dataclasses import dataclass, field

import numpy as np

from mwsim.dynamics.integrator import StepStats, check_integration, integrate_heun
from mwsim.dynamics.motion import Drag, release_times, velocities
from mwsim.engine.results import (RelaxResult, axial_lengths, contact_table, table_validity,
                                  virial_pressure)
from mwsim.errors import InputError

__all__ = ["Drag", "DynamicsResult", "flow", "integrate", "release_times", "velocities"]


@dataclass
class DynamicsResult:
    """What :func:`integrate` returns (units R0, τ, γR0).

    ``times`` (F,) τ and ``positions`` (F, N, 3) R0 of the recorded frames (the start,
    every ``every`` accepted steps, and the end); ``final``: the last state as a
    RelaxResult (contacts, forces, residual; ``converged`` True: the run reached
    ``duration``); ``time`` the time reached (τ); ``steps``, ``rejected_steps``,
    ``evaluations``; ``residual_history`` max_b |F_b| (γR0) after each accepted step;
    ``release`` (N,) the bubbles' release times (τ).
    """

    times: np.ndarray
    positions: np.ndarray
    final: RelaxResult
    time: float
    steps: int
    rejected_steps: int
    evaluations: int
    residual_history: np.ndarray
    release: np.ndarray
    info: dict = field(default_factory=dict)

    @property
    def residual(self) -> float:
        """max_b |F_b| at the end (γR0): below force_tol at a static equilibrium."""
        return float(self.final.residual)

    def __repr__(self) -> str:
        return (f"DynamicsResult(model={self.final.model!r}, t={self.time:.6g} τ, "
                f"steps={self.steps}, rejected={self.rejected_steps}, "
                f"residual={self.residual:.3g})")


def _check_every(every) -> int:
    if isinstance(every, bool) or not isinstance(every, (int, np.integer)) or every < 1:
        raise InputError(f"dynamics: every = {every!r}: must be an integer ≥ 1 (accepted "
                         f"steps between frames)")
    return int(every)


def integrate(scene, model="morse-witten", *, drag: float = 1.0, pair_drag: float = 0.0,
              wall_drag: float = 0.0, duration: float, tolerance: float = 1e-6,
              every: int = 1, release_interval: float = 0.0, release=None, flow=None,
              force_field=None, inner_tol: float | None = None, neighbours: str = "auto",
              on_step=None, warn: bool = True, scheme: str = "heun") -> DynamicsResult:
    """Integrate ``scene`` under ``model`` in time from its positions over ``duration`` τ.

    Parameters
    ----------
    scene : :class:`mwsim.engine.state.Scene` (positions R0; its Bond number and gravity
        give the buoyancy, as in :func:`mwsim.relax`).
    model : a law name or a ContactLaw (as for :func:`mwsim.relax`).
    drag, pair_drag, wall_drag : the drag coefficients (γτ; drag > 0, the others ≥ 0),
        :mod:`mwsim.dynamics.motion`.
    duration : the time to integrate (τ, > 0).
    tolerance : the local error allowed per step (R0, > 0).
    every : accepted steps between recorded frames (≥ 1).
    release_interval : bubbles released in turn, the highest first, one every this many τ
        (:func:`release_times`); 0: all free from the start. ``release`` (N,) τ gives the
        release times directly instead.
    flow : None or u(positions) → (N, 3), the imposed flow (R0/τ) of the mean-field drag.
    force_field : a ForceField of this scene and law to use (default: a new one, with the
        law's fixed inner tolerance ``inner_tol``).
    on_step : ``on_step(step, t, evaluation)`` after each accepted step.
    scheme : "heun" (explicit Heun–Euler, :mod:`mwsim.dynamics.integrator`) or
        "rosenbrock" (L-stable linearly implicit ROS2, :mod:`mwsim.dynamics.rosenbrock`:
        ends at rest to round-off where the explicit step stalls at stiffness ×
        tolerance), both under the same error control.
    """
    from mwsim.engine.forcefield import ForceField
    from mwsim.models import get_law

    coeffs = Drag(drag, pair_drag, wall_drag)
    check_integration(duration, tolerance)
    every = _check_every(every)
    law = get_law(model).for_scene(scene)
    if release is None:
        release = release_times(scene, release_interval)
    release = np.asarray(release, np.float64)
    if release.shape != (scene.n_bubbles,) or not np.all(np.isfinite(release)):
        raise InputError(f"dynamics: release must hold one finite time per bubble "
                         f"({scene.n_bubbles}), got shape {release.shape}")
    ff = force_field or ForceField(scene, law, neighbours=neighbours, inner_tol=inner_tol)
    times, frames = [0.0], [scene.positions.copy()]

    def record(step, t, ev):
        if step % every == 0 or t >= duration:
            times.append(t)
            frames.append(ev.positions.copy())
        if on_step is not None:
            on_step(step, t, ev)

    t0 = _time.perf_counter()
    x, ev, stats = integrate_heun(ff, scene.positions, coeffs, float(duration),
                                  float(tolerance), release=release, flow=flow,
                                  on_step=record, scheme=scheme)
    if times[-1] < duration and stats.steps == 0:
        times.append(float(duration))
        frames.append(x.copy())
    final = final_result(scene, law, ev, stats, float(duration), warn,
                         _time.perf_counter() - t0, ff)
    return DynamicsResult(np.asarray(times), np.asarray(frames), final, float(duration),
                          stats.steps, stats.rejected_steps, stats.evaluations,
                          np.asarray(stats.history), release,
                          {"drag": coeffs.drag, "pair_drag": coeffs.pair_drag,
                           "wall_drag": coeffs.wall_drag, "tolerance": float(tolerance),
                           "scheme": scheme,
                           "last_step": stats.h})


def final_result(scene, law, ev, stats: StepStats, t: float, warn: bool, wall_s: float,
                 ff) -> RelaxResult:
    """The state at the end of an integration as :func:`mwsim.relax` reports one."""
    table = contact_table(scene, ev)
    positions = np.array(ev.positions)
    reason = (f"integrated to t = {t:.6g} τ in {stats.steps} steps ({stats.rejected_steps} "
              f"rejected); residual {float(ev.residual):.3e} γR0")
    return RelaxResult(
        positions=positions, radii=scene.radii.copy(), model=law.name, method="dynamics",
        contacts=table, bubble_energy=ev.bubble_energy, energy=float(ev.energy),
        residual_forces=ev.net, residual=float(ev.residual),
        residual_history=np.asarray(stats.history), converged=True, reason=reason,
        iterations=int(stats.steps), validity=table_validity(scene, table, law, warn),
        pressure=virial_pressure(scene, ev), axial_length=axial_lengths(scene, ev),
        scene=scene.with_positions(positions),
        info={"wall_s": wall_s, "evaluations": ff.n_evaluations,
              "inner_iterations": ff.inner_iterations, "rejected_steps": stats.rejected_steps},
        law=law)


from mwsim.dynamics.shear_flow import flow  # noqa: E402  (needs the names above)
