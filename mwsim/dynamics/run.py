r"""``mwsim run`` of a scenario with a ``[dynamics]`` table (and no ``[protocol]``).

The scene is integrated in time (:func:`mwsim.dynamics.integrate`) instead of relaxed.
The trajectory gets a frame at the start, every ``[dynamics] every`` accepted steps
(``--every`` overrides it) and at the end; each frame's ``time`` is t in τ = η R0/γ
(``/parameters`` attrs ``time_unit`` and ``time_unit_definition``; ``step`` the accepted
step count). ``--json`` reports the final state as a relaxation's (bubbles, residual,
validity) plus ``"time"`` (τ), ``"steps"`` and ``"rejected_steps"``; ``"converged"`` is
true when the run reached ``duration`` (``"residual"`` tells whether it is at rest).

``--resume`` continues from the last complete frame: its time, step count, positions,
the integrator's next step and rejected-step count (``/restart`` ``dt`` and
``rejected_steps``, kind "dynamics") and the force field's state before the frame's
evaluation (:meth:`mwsim.engine.forcefield.ForceField.restore`: the warm start, margins
and neighbour list), so that evaluating the frame again gives its forces bit for bit and
the resumed run retraces the uninterrupted one, its frames continuing the time axis. The
release times of held bubbles are those of the scenario (the same scene and
``release_interval``). A file written by another scenario is refused; a file whose last
frame is the first one starts again from the scene.
"""

from __future__ import annotations

import dataclasses
import time
import warnings

import numpy as np

from mwsim.errors import ContactGeometryError, ConvergenceError, InputError, ModelValidityError

#: what τ is, written to the trajectory's /parameters and the --json units
TIME_UNIT = "tau"
TIME_UNIT_DEFINITION = "tau = eta*R0/gamma (eta: viscosity of the liquid)"


def dynamics_settings(scenario) -> dict:
    """The validated ``[dynamics]`` table of ``scenario`` (mwsim.scenes.schema)."""
    return dict(scenario.config["dynamics"])


def trajectory_writer(path, scene, scenario, model: str, protocol: str, lock, *,
                      parameters=None, series: bool = False):
    """A TrajectoryWriter of a run in time (``protocol`` "dynamics" or "flow"), its
    /parameters naming the model, the units and the time unit τ (plus ``parameters``);
    ``series``: the file holds /series (mwsim.io.h5md)."""
    from mwsim.io.h5md import TrajectoryWriter
    from mwsim.runner import writer_walls

    return TrajectoryWriter(path, scene.radii, scene.box, writer_walls(scene.walls),
                            scenario.text,
                            {"model": model, "kind": scenario.kind, "protocol": protocol,
                             "length_unit": scenario.unit_name,
                             "R0_in_length_unit": scenario.R0, "time_unit": TIME_UNIT,
                             "time_unit_definition": TIME_UNIT_DEFINITION,
                             **(parameters or {})}, lock=lock, series=series)


@dataclasses.dataclass
class Restart:
    """Where a resumed dynamics run goes on: the end of accepted step ``steps`` at
    ``time`` (τ), ``positions`` (N, 3) R0, ``next_h`` the controller's next step (τ) and
    ``rejected_steps`` so far (the force field already restored to that frame)."""

    time: float
    steps: int
    positions: np.ndarray
    next_h: float
    rejected_steps: int


@dataclasses.dataclass
class ResumePoint:
    """The last complete frame of a trajectory that ``--resume`` continues: ``path``,
    ``static`` (:func:`mwsim.io.h5md.read_static`), ``frame`` and ``state`` its force
    field's state before the frame's evaluation (None for the first frame: the run starts
    again)."""

    path: str
    static: dict
    frame: object
    state: object

    def writer(self, lock):
        """The writer after the frames kept (none where the run starts again)."""
        from mwsim.io.h5md import truncate_copy

        kept = 0 if self.state is None else self.static["frames"]
        return truncate_copy(self.path, kept, lock=lock)


def resume_point(path, scenario, *, series: bool = False) -> ResumePoint:
    """The :class:`ResumePoint` of ``--resume`` of an integration in time: InputError for a
    file of another scenario, without a complete frame, whose last frame holds no
    integrator state or (``series``) no /series."""
    from mwsim.engine.forcefield import ForceFieldState
    from mwsim.io.h5md import RESTART_KINDS, read_frame
    from mwsim.runner import resume_static

    static = resume_static(path, scenario)
    if series and not static["series"]:
        raise InputError(f"--resume: {path} holds no /series of the flow to resume from; "
                         f"run it again with --force")
    frame = read_frame(path, static["frames"] - 1)
    if frame.step == 0:
        return ResumePoint(path, static, frame, None)
    r = frame.restart
    saved = ForceFieldState.from_record(r)
    if r.get("kind") != RESTART_KINDS["dynamics"] or saved is None:
        raise InputError(f"--resume: the last frame of {path} holds no state of a [dynamics] "
                         f"run to resume from; run it again with --force")
    return ResumePoint(path, static, frame, saved)


def _resumed(path, scenario, force_field, lock):
    """(writer after the frames kept, :class:`Restart` or None) of ``--resume``: the last
    complete frame restores ``force_field``; a file holding only the first frame starts
    again (None, the writer emptied)."""
    point = resume_point(path, scenario)
    if point.state is None:
        return point.writer(lock), None
    force_field.restore(point.state)
    frame, r = point.frame, point.frame.restart
    start = Restart(float(frame.time), int(frame.step), np.array(frame.positions),
                    float(r["dt"]), int(r["rejected_steps"] or 0))
    return point.writer(lock), start


def _integrate(scene, force_field, dyn, on_step, stats, start=None):
    """(final evaluation, wall s) of the scene integrated to ``duration``
    (:func:`mwsim.dynamics.integrator.integrate_heun`, the scenario's drag and release
    times) from the scene's positions, or from ``start`` (a Restart); ``stats`` (a
    StepStats, the counters of ``start``) is filled as it goes."""
    from mwsim.dynamics import Drag, release_times
    from mwsim.dynamics.integrator import check_integration, integrate_heun

    coeffs = Drag(dyn["drag"], dyn["pair_drag"], dyn["wall_drag"])
    check_integration(dyn["duration"], dyn["tolerance"])
    release = release_times(scene, dyn["release_interval"])
    resumed = {} if start is None else {"t0": start.time, "h0": start.next_h}
    x0 = scene.positions if start is None else start.positions
    wall = time.perf_counter()
    _, ev, _ = integrate_heun(force_field, x0, coeffs, float(dyn["duration"]),
                              float(dyn["tolerance"]), release=release, on_step=on_step,
                              stats=stats, scheme=dyn["scheme"], **resumed)
    return ev, time.perf_counter() - wall


def _frame(step, t, ev, scene, force_field, stats):
    """The trajectory frame of accepted step ``step`` at time ``t`` (τ) of an integration
    in time: positions, contacts, observables (in ``scene``'s box) and the restart of
    :func:`resume_point` (``stats``: the StepStats of its ``next_h`` and
    ``rejected_steps``; None: the first frame, no integrator state)."""
    from mwsim.io.h5md import RESTART_KINDS
    from mwsim.runner import _frame_from

    frame = _frame_from(step, None, ev, ev.residual, scene, force_field)
    if stats is not None:
        frame.restart.update({"kind": RESTART_KINDS["dynamics"], "dt": float(stats.next_h),
                              "rejected_steps": int(stats.rejected_steps)})
    return dataclasses.replace(frame, time=float(t))


def run_dynamics(scenario, scene, law, force_field, path, lock, *, every=None,
                 resume=False, progress=False, t0=None):
    """Integrate the scenario's scene in time and record it (module docstring); returns
    the :class:`mwsim.runner.RunOutcome` with ``dynamics`` = {"time", "steps",
    "rejected_steps"}."""
    from mwsim.dynamics import final_result
    from mwsim.dynamics.integrator import StepStats
    from mwsim.io.h5md import TrajectoryWriteError
    from mwsim.progress import Progress
    from mwsim.runner import RunInterrupted, RunOutcome, is_interrupt

    t0 = time.perf_counter() if t0 is None else t0
    dyn = dynamics_settings(scenario)
    every = int(every or dyn["every"])
    start = None
    if resume:
        writer, start = _resumed(path, scenario, force_field, lock)
    else:
        writer = (trajectory_writer(path, scene, scenario, law.name, "dynamics", lock)
                  if path else None)
    notes = [lock.note] if lock is not None and lock.note else []
    bar = Progress(progress, unit="step", leave=False, mininterval=0.5, dynamic_ncols=True)
    last = {"step": None if start is None else start.steps}
    stats = StepStats() if start is None else StepStats(steps=start.steps,
                                                        rejected_steps=start.rejected_steps)

    def write(step, t, ev, counts=None):
        if writer is not None:
            writer.append(_frame(step, t, ev, scene, force_field, counts))
        last["step"] = int(step)

    def on_step(step, t, ev):
        bar.update_to(step, f"t = {t:.4g} / {dyn['duration']:.4g} τ")
        if step % every == 0 or t >= dyn["duration"]:
            write(step, t, ev, stats)

    error, result, info, caught = None, None, None, []
    try:
        if writer is not None and start is None:
            write(0, 0.0, force_field.evaluate(scene.positions))
        with warnings.catch_warnings(record=True) as wlist:
            warnings.simplefilter("always")
            ev, wall = _integrate(scene, force_field, dyn, on_step, stats, start)
            result = final_result(scene, law, ev, stats, float(dyn["duration"]), True, wall,
                                  force_field)
        caught = [str(w.message) for w in wlist]
        info = {"time": float(dyn["duration"]), "steps": int(stats.steps),
                "rejected_steps": int(stats.rejected_steps)}
    except (ModelValidityError, ContactGeometryError, ConvergenceError) as exc:
        error = f"{type(exc).__name__}: {exc}"
    except TrajectoryWriteError as exc:
        hint = ("continue the run with --resume" if exc.frames
                else "run it again with --force")
        raise TrajectoryWriteError(f"{exc}; {hint} once the disk has room", exc.path,
                                   exc.frames, exc.unclosed, exc.reason) from None
    except BaseException as exc:
        if not is_interrupt(exc):
            raise
        bar.close()
        frames = writer.frames if writer is not None else None
        if writer is not None:
            writer.close()
        raise RunInterrupted(last["step"], frames, path) from None
    finally:
        bar.close()
        frames = writer.frames if writer is not None else 0
        if writer is not None:
            writer.close()
    return RunOutcome(scenario, scene, law.name, result, time.perf_counter() - t0, error, path,
                      frames, notes + caught, law, dynamics=info)
