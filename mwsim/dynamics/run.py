r"""``mwsim run`` of a scenario with a ``[dynamics]`` table (and no ``[protocol]``).

The scene is integrated in time (:func:`mwsim.dynamics.integrate`) instead of relaxed.
The trajectory gets a frame at the start, every ``[dynamics] every`` accepted steps
(``--every`` overrides it) and at the end; each frame's ``time`` is t in τ = η R0/γ
(``/parameters`` attrs ``time_unit`` and ``time_unit_definition``; ``step`` the accepted
step count). ``--json`` reports the final state as a relaxation's (bubbles, residual,
validity) plus ``"time"`` (τ), ``"steps"`` and ``"rejected_steps"``; ``"converged"`` is
true when the run reached ``duration`` (``"residual"`` tells whether it is at rest).
``--resume`` is refused: a dynamics run starts from its scene.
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


def _writer(path, scene, scenario, model, lock):
    """A TrajectoryWriter for the run, its /parameters naming the time unit."""
    from mwsim.io.h5md import TrajectoryWriter

    walls = scene.walls
    wtuple = ((), np.zeros((0, 3)), np.zeros((0, 3))) if walls is None or len(walls) == 0 \
        else (list(walls.names), walls.points, walls.normals)
    return TrajectoryWriter(path, scene.radii,
                            np.where(scene.box.periodic, scene.box.lengths, 0.0), wtuple,
                            scenario.text,
                            {"model": model, "kind": scenario.kind, "protocol": "dynamics",
                             "length_unit": scenario.unit_name,
                             "R0_in_length_unit": scenario.R0, "time_unit": TIME_UNIT,
                             "time_unit_definition": TIME_UNIT_DEFINITION}, lock=lock)


def run_dynamics(scenario, scene, law, force_field, path, lock, *, every=None,
                 resume=False, progress=False, t0=None):
    """Integrate the scenario's scene in time and record it (module docstring); returns
    the :class:`mwsim.runner.RunOutcome` with ``dynamics`` = {"time", "steps",
    "rejected_steps"}."""
    from mwsim.dynamics import integrate
    from mwsim.io.h5md import TrajectoryWriteError
    from mwsim.progress import Progress
    from mwsim.runner import RunInterrupted, RunOutcome, _frame_from

    if resume:
        raise InputError(f"{scenario.source}: --resume: a [dynamics] run cannot be resumed; "
                         f"run it again (with --force)")
    t0 = time.perf_counter() if t0 is None else t0
    dyn = dynamics_settings(scenario)
    every = int(every or dyn["every"])
    writer = _writer(path, scene, scenario, law.name, lock) if path else None
    notes = [lock.note] if lock is not None and lock.note else []
    bar = Progress(progress, unit="step", leave=False, mininterval=0.5, dynamic_ncols=True)
    last = {"step": None}

    def write(step, t, ev):
        if writer is not None:
            frame = _frame_from(step, None, ev, ev.residual, scene, force_field)
            writer.append(dataclasses.replace(frame, time=float(t)))
        last["step"] = int(step)

    def on_step(step, t, ev):
        bar.update_to(step, f"t = {t:.4g} / {dyn['duration']:.4g} τ")
        if step % every == 0 or t >= dyn["duration"]:
            write(step, t, ev)

    error, result, info, caught = None, None, None, []
    try:
        if writer is not None:
            write(0, 0.0, force_field.evaluate(scene.positions))
        with warnings.catch_warnings(record=True) as wlist:
            warnings.simplefilter("always")
            out = integrate(scene, law, drag=dyn["drag"], pair_drag=dyn["pair_drag"],
                            wall_drag=dyn["wall_drag"], duration=dyn["duration"],
                            tolerance=dyn["tolerance"], every=every,
                            release_interval=dyn["release_interval"],
                            force_field=force_field, on_step=on_step, scheme=dyn["scheme"])
        caught = [str(w.message) for w in wlist]
        result = out.final
        info = {"time": float(out.time), "steps": int(out.steps),
                "rejected_steps": int(out.rejected_steps)}
    except (ModelValidityError, ContactGeometryError, ConvergenceError) as exc:
        error = f"{type(exc).__name__}: {exc}"
    except TrajectoryWriteError as exc:
        raise TrajectoryWriteError(f"{exc}; run it again with --force once the disk has room",
                                   exc.path, exc.frames, exc.unclosed, exc.reason) from None
    except KeyboardInterrupt:
        bar.close()
        frames = writer.frames if writer is not None else None
        if writer is not None:
            writer.close()
        stop = RunInterrupted(last["step"], frames, path)
        stop.resumable = False
        raise stop from None
    finally:
        bar.close()
        frames = writer.frames if writer is not None else 0
        if writer is not None:
            writer.close()
    return RunOutcome(scenario, scene, law.name, result, time.perf_counter() - t0, error, path,
                      frames, notes + caught, law, dynamics=info)
