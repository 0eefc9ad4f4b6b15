"""Run a scenario: build the scene, relax it, write the trajectory, report (``mwsim run``).

``run_scenario(scenario, trajectory=..., every=..., resume=False)`` returns a
:class:`RunOutcome`; ``outcome_json(outcome)`` is the JSON contract of ``mwsim run --json``
(keys are kept; new keys are added)::

    {"converged": bool, "residual": float, "iterations": int, "pressure": float | null,
     "method": the method that ran ("fire", "lbfgs", "newton"),
     "method_requested": [solver] method as written (default "auto"),
     "validity": {"max_force": float, "contacts_above_1": int, "bound": float,
                  "margin": float, ..., "model_error": float | null,
                  "model_error_uncalibrated": int},
     "bubbles": [{"id": int, "position": [x, y, z], "radius": float, "axial_length": float,
                  "contacts": [{"with": id | "wall:<name>", "force": float, "x": float,
                                "model_error": float | null}]}]}

Units: positions, radii and axial lengths in the scene's length unit (R0, or the unit of
``[units] length``); ``force`` is f = F/(γR) in units of γR of the bubble it is listed
under and ``x`` that bubble's contact displacement (its contact plane lies at R(1 + x));
``pressure`` in γ/R0: the virial Σ_c F_c d_c/(3V) for periodic 3D scenes; for monolayers
the in-plane mean of the virial stress, Σ_{bubble pairs} F_c d_∥,c / (2 A h) (A the periodic
cell area, h the plate gap, d_∥ the in-plane part of the centre distance); null elsewhere.
Every contact is listed under both of its bubbles (a self-image contact twice under its
bubble, once per side). ``axial_length`` is null outside capillary scenes.
``model_error`` is the contact's estimated relative force error against Surface Evolver
for the bubble it is listed under (:mod:`mwsim.models.model_error`, docs/model-error.md;
null for the harmonic and Hertz laws and beyond the calibrated range), and under
``validity`` the scene's largest, with the contact sides beyond that range.

Every outcome prints one such object. Without a result (bad input, a trajectory that
cannot be written, no solution of the model, Ctrl-C) it holds ``"error"`` (the message),
``converged`` false, ``residual`` and ``pressure`` null, ``iterations`` 0, no bubbles and
``validity`` {"max_force": null, "contacts_above_1": 0, "bound": the law's bound or null,
"margin": null, the other keys null or []}: ``validity`` is an object in every outcome.

Exactness of ``--resume``: each frame stores the FIRE state (positions, velocities, dt, α,
steps since P < 0), the contact forces (the inner solve's warm start) and the contact
margin and the inner tolerance, so a resumed FIRE run retraces the uninterrupted one (to
round-off; tested to 1e-10 after kill -9).
Exactness of ``--resume``: each frame stores the state of its stage (FIRE: velocities,
dt, α, steps since P < 0; L-BFGS: its pairs (s, y), step cap and stall counters) and the
force field's state before the frame's evaluation (warm start, margins, inner tolerance,
the neighbour list's origin and build count), so that a resumed FIRE or L-BFGS run
evaluates the frame again bit for bit and retraces the uninterrupted one
(docs/trajectories.md, "--resume").
"""

from __future__ import annotations

import math
import os
import sys
import time
import warnings
from dataclasses import dataclass, field

import numpy as np

from mwsim.errors import ContactGeometryError, ConvergenceError, InputError, ModelValidityError
from mwsim.scenes.schema import Scenario, ScenarioError


@dataclass
class RunOutcome:
    """What a run produced: the result (None when the model had no solution) and context."""

    scenario: Scenario
    scene: object
    model: str
    result: object | None
    wall_s: float
    error: str | None = None
    trajectory: str | None = None
    frames: int = 0
    warnings: list = field(default_factory=list)
    law: object | None = None
    dynamics: dict | None = None     # a [dynamics] run: time (τ), steps, rejected_steps
    protocol: object | None = None      # a scenario's [protocol]: mwsim.protocols.ProtocolResult

    @property
    def ok(self) -> bool:
        if self.protocol is not None:
            from mwsim.protocols.run import ended_cleanly
            return self.error is None and ended_cleanly(self.protocol)
        return self.error is None and self.result is not None and self.result.converged


def _trajectory_path(scenario: Scenario, override) -> str | None:
    """The H5MD path a run writes: ``override`` (a path), else ``[output] trajectory``.

    ``override`` None uses ``[output] trajectory``; "" or False: no trajectory. A relative
    path is relative to the current directory, as for every output of the command line
    (the scenario file's folder is only where its inputs, such as a custom CSV, are read).
    """
    if override is False or override == "":
        return None
    path = override or scenario.config.get("output", {}).get("trajectory")
    return os.fspath(path) if path else None


def resume_static(path, scenario, unit: str = "frame") -> dict:
    """The static part of trajectory ``path`` (:func:`mwsim.io.h5md.read_static`) that
    ``--resume`` of ``scenario`` continues: InputError where the file was written by another
    scenario or holds no complete ``unit`` (frame, or state for protocols)."""
    from mwsim.io.h5md import read_static

    try:
        static = read_static(path)
    except (OSError, KeyError) as exc:      # not HDF5, or HDF5 without mwsim's groups
        raise InputError(f"--resume: {path} is not an mwsim trajectory to resume from "
                         f"({' '.join(str(exc).split())}); run it again with --force") from None
    if static["scenario"].strip() != scenario.text.strip():
        raise InputError(f"--resume: {path} was written by a different scenario; "
                         f"run it with the scenario stored in the file")
    if static["frames"] == 0:
        raise InputError(f"--resume: {path} holds no complete {unit} to resume from; "
                         f"run it again with --force")
    return static


def writer_walls(walls) -> tuple:
    """``walls`` (a Walls or None) as TrajectoryWriter takes them: (names, points (W,3),
    normals (W,3)), empty for a scene without walls."""
    if walls is None or len(walls) == 0:
        return (), np.zeros((0, 3)), np.zeros((0, 3))
    return list(walls.names), walls.points, walls.normals


def frame_contacts(table) -> dict:
    """The per-frame contact arrays of mwsim.io.h5md from an engine ContactTable."""
    return {"a": table.a, "b": table.b, "wall": table.wall, "shift": table.shift,
            "force": table.force, "x_a": table.x_a, "x_b": table.x_b, "gap": table.gap}


#: ``[output] every = "auto"`` (the default of a relaxation): the frames' share of the run
FRAME_SHARE = 0.01
#: ... and the outer iterations between the points where a frame may be written
AUTO_EVERY = 10


class FrameThrottle:
    """When a relaxation's next frame is due under ``[output] every = "auto"``: once the
    time since the last frame was written is at least (1 − FRAME_SHARE)/FRAME_SHARE times
    what writing it took, so that frames take at most FRAME_SHARE of the run whatever the
    scene's size and the law's cost per step (a frame is bytes on disk, megabytes for a
    large packing; a pairwise step is microseconds). The first frame is always due; the
    final one is written whatever the throttle says. ``clock``: seconds (injectable for
    tests)."""

    def __init__(self, share: float = FRAME_SHARE, clock=time.perf_counter):
        self.ratio = (1.0 - share) / share
        self.clock = clock
        self.next_due = None            # clock time of the next due frame; None: no frame yet

    def due(self) -> bool:
        return self.next_due is None or self.clock() >= self.next_due

    def wrote(self, seconds: float) -> None:
        """A frame was written, taking ``seconds``. The first frame's time is not a
        frame's cost (it also lays out the file and loads the writer's code): the second
        is due at the next point, and from there each frame's own time sets the wait."""
        first = self.next_due is None
        self.next_due = self.clock() + (0.0 if first else self.ratio * max(float(seconds), 0.0))


def frame_interval(scenario, every=None):
    """(outer iterations between frame points, a FrameThrottle or None) of a relaxation:
    ``every`` (``--every``) or ``[output] every`` as written gives a fixed interval;
    absent or "auto", frames every AUTO_EVERY iterations at most, as the throttle lets
    them (docs/scenarios.md, ``[output]``)."""
    written = every if every is not None else scenario.config.get("output", {}).get("every")
    if written is None or written == "auto":
        return AUTO_EVERY, FrameThrottle()
    return int(written), None


def _frame_from(step, state, ev, residual, scene, ff, lbfgs_steps=0):
    """A trajectory frame (mwsim.io.h5md.Frame) of one evaluation, with its restart data:
    the stage's state (``state``: FireState, LbfgsState, or None at the end), the force
    field's state before this evaluation and, in a FIRE frame of an L-BFGS run, the
    ``lbfgs_steps`` taken before FIRE took over (docs/trajectories.md, "--resume")."""
    from mwsim.io.h5md import Frame

    contacts, maxf, pressure = _frame_contacts_of(ev, scene)
    restart = {"step": step, "margin": ff.margin, "inner_tol": ff.last_inner_tol,
               **ff.restart_state().as_record(), **_stage_record(state, lbfgs_steps)}
    return Frame(step=int(step), positions=ev.positions.copy(), contacts=contacts,
                 observables={"energy": float(ev.energy), "residual": float(residual),
                              "pressure": pressure, "max_force": maxf},
                 restart=restart)


def _frame_contacts_of(ev, scene):
    """(the frame's contact arrays, the largest f = F/R over both sides, the pressure) of
    an evaluation: from the loaded contacts that a fused pairwise stage recorded on its own
    list where ``ev`` gives them (``loaded_contacts``), else from the evaluation's contact
    table."""
    loaded_of = getattr(ev, "loaded_contacts", None)
    if loaded_of is None:
        contacts, maxf = _loaded_contacts(ev, scene.radii)
        return contacts, maxf, scene_pressure(scene, ev.contacts, ev.forces)
    c = loaded_of(scene)
    contacts = {"a": c.a, "b": c.b, "wall": c.wall, "shift": c.shift, "force": c.force,
                "x_a": c.x_a, "x_b": c.x_b, "gap": c.gap}
    return contacts, float(c.max_f), scene_pressure(scene, c, c.force, virial=c.virial)


def _loaded_contacts(ev, radii):
    """The frame's contact arrays (mwsim.io.h5md: the loaded contacts, x on each side) of
    an evaluation and the largest f = F/R over both sides of its contacts, from one numba
    pass (mwsim.geometry.contact_table.loaded_contact_rows)."""
    from mwsim.geometry.contact_table import loaded_contact_rows

    cs = ev.contacts
    a, b, wall, shift, F, gap, xa, xb, fmax = loaded_contact_rows(
        np.ascontiguousarray(ev.forces, np.float64), np.ascontiguousarray(cs.a),
        np.ascontiguousarray(cs.b), np.ascontiguousarray(cs.wall),
        np.ascontiguousarray(cs.shift), np.ascontiguousarray(cs.gap, np.float64),
        np.ascontiguousarray(ev.entry_contact), np.ascontiguousarray(ev.entry_sign),
        np.ascontiguousarray(ev.x_entries, np.float64), np.ascontiguousarray(radii, np.float64))
    return ({"a": a, "b": b, "wall": wall, "shift": shift, "force": F, "x_a": xa, "x_b": xb,
             "gap": gap}, float(fmax))


def _stage_record(state, lbfgs_steps) -> dict:
    """The restart entries of the stage a frame was written in (mwsim.io.h5md
    RESTART_KINDS): FIRE's state, L-BFGS's, or none (the final frame)."""
    from mwsim.engine.lbfgs import LbfgsState
    from mwsim.io.h5md import RESTART_KINDS

    if state is None:
        return {"kind": RESTART_KINDS["none"], "velocities": None, "dt": 0.0, "alpha": 0.0,
                "n_since_negative": 0}
    if isinstance(state, LbfgsState):
        return {"kind": RESTART_KINDS["lbfgs"], "velocities": None, "dt": 0.0, "alpha": 0.0,
                "n_since_negative": 0, **state.as_record()}
    return {"kind": RESTART_KINDS["fire"], "velocities": state.velocities, "dt": state.dt,
            "alpha": state.alpha, "n_since_negative": state.n_since_negative,
            "lbfgs_steps": int(lbfgs_steps)}


def _restart_options(frame, method, ff) -> dict:
    """relax's restart options (fire_state, lbfgs_state, lbfgs_steps) from a trajectory
    frame, with ``ff`` put back into the state the frame saved (or, from a file without
    it, warm-started from the frame's forces)."""
    from mwsim.engine.fire import FireState
    from mwsim.engine.forcefield import ForceFieldState
    from mwsim.engine.lbfgs import LbfgsState
    from mwsim.io.h5md import RESTART_KINDS

    r = frame.restart
    saved = ForceFieldState.from_record(r)
    if saved is not None:
        ff.restore(saved)
    else:
        c = frame.contacts
        ff.seed_warm_start(c["a"], c["b"], c["wall"], c["shift"], c["force"],
                           margin=r.get("margin"), inner_tol=r.get("inner_tol"))
    if method == "lbfgs" and r.get("kind") == RESTART_KINDS["lbfgs"]:
        return {"lbfgs_state": LbfgsState.from_record(frame.positions, int(r["step"]), r)}
    fire_state = FireState(np.array(frame.positions), np.array(r["velocities"]),
                           float(r["dt"]), float(r["alpha"]), int(r["n_since_negative"]),
                           int(r["step"]))
    lbfgs_steps = r.get("lbfgs_steps") if method == "lbfgs" else None
    return {"fire_state": fire_state, "lbfgs_steps": int(lbfgs_steps) if lbfgs_steps else None}


def scene_pressure(scene, contacts, forces, virial=None) -> float | None:
    """Pressure in γ/R0 (module docstring): 3D virial, monolayer in-plane virial, or None.
    ``virial``: Σ_c F_c d_c (γR0²) where already summed (a fused frame's)."""
    box = scene.box
    volume = box.volume
    if volume is not None:
        if virial is None:
            virial = np.sum(forces * contacts.distance)
        return float(virial / (3.0 * volume))
    walls = scene.walls
    if (walls is not None and len(walls) == 2 and set(walls.names) == {"bottom", "top"}
            and bool(box.periodic[0]) and bool(box.periodic[1])):
        gap = float(abs((walls.points[1] - walls.points[0]) @ walls.normals[0]))
        area = float(box.lengths[0] * box.lengths[1])
        pair = contacts.b >= 0
        d_par = contacts.distance[pair] * np.linalg.norm(contacts.normal[pair][:, :2], axis=1)
        return float(np.sum(forces[pair] * d_par) / (2.0 * area * gap))
    return None


def is_interrupt(exc: BaseException) -> bool:
    """True for a Ctrl-C: a KeyboardInterrupt, or an exception it caused on its way out.
    numba turns one raised while it loads a cached kernel into a SystemError whose cause
    is the KeyboardInterrupt; that is still the user's Ctrl-C, not a crash."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, KeyboardInterrupt):
            return True
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return False


class RunInterrupted(KeyboardInterrupt):
    """Ctrl-C during :func:`run_scenario`: how far the run got, for the one-line report.

    ``step``: optimizer step of the last frame written (None before the first),
    ``frames``: complete frames in ``trajectory`` (None when no trajectory is written).
    """

    def __init__(self, step, frames, trajectory):
        super().__init__(step, frames, trajectory)
        self.step = step
        self.frames = frames
        self.trajectory = trajectory


def run_scenario(scenario: Scenario, *, trajectory: str | None = None, every: int | None = None,
                 resume: bool = False, progress: bool = False, model: str | None = None,
                 max_steps: int | None = None, overwrite: bool = True) -> RunOutcome:
    """Build, relax and record ``scenario`` (see the module docstring).

    ``trajectory``: H5MD path (default None: ``[output] trajectory``; a relative path is
    relative to the current directory; "" or False: no trajectory); ``every``: frame
    interval in outer iterations (default ``[output] every``);
    ``resume``: continue the trajectory from its last complete frame; ``model``: override
    ``[model] name`` (used by ``mwsim compare``); ``overwrite``: False refuses an existing
    trajectory (``mwsim run`` without ``--force``).

    The trajectory is checked (writable, not a directory) and locked against a second
    writer before any work. Raises InputError for a path that cannot be written, a
    trajectory that exists (with ``overwrite=False``) or is being written by another
    process; TrajectoryWriteError when a frame cannot be written (the complete frames are
    kept and resumable); RunInterrupted on Ctrl-C (the trajectory closed with its complete
    frames).
    """
    from mwsim.io.h5md import TrajectoryLock
    from mwsim.io.paths import check_output_path

    path = _trajectory_path(scenario, trajectory)
    if resume and not path:
        raise InputError("--resume needs a trajectory to continue (-o or [output] trajectory)")
    lock = None
    if path:
        check_output_path(path, "--resume: trajectory" if resume else "trajectory",
                          must_exist=resume)
        lock = TrajectoryLock(path).acquire()
    try:
        if path and not resume and not overwrite and os.path.exists(path):
            raise InputError(f"trajectory {path!r} exists: pass --force to overwrite it or "
                             f"--resume to continue it")
        return _run_locked(scenario, path, lock, every=every, resume=resume,
                           progress=progress, model=model, max_steps=max_steps)
    finally:
        if lock is not None:
            lock.release()      # a no-op once the writer has closed it


def _run_locked(scenario, path, lock, *, every, resume, progress, model, max_steps):
    """:func:`run_scenario` once ``path`` is checked and ``lock`` (its TrajectoryLock) held."""
    if scenario.config.get("protocol", {}).get("kind") == "flow":   # shear flow in time
        from mwsim.dynamics.flow_run import run_flow
        return run_flow(scenario, path, lock, every=every, resume=resume, progress=progress,
                        model=model)
    if "protocol" in scenario.config:           # a walk across gas fraction: mwsim.protocols
        from mwsim.protocols.run import run_protocol
        return run_protocol(scenario, path, lock, every=every, resume=resume,
                            progress=progress, model=model, max_steps=max_steps)
    from mwsim.engine.lbfgs import LbfgsState
    from mwsim.engine.relax import ForceField, relax, resolve_method
    from mwsim.io.h5md import (TrajectoryWriteError, TrajectoryWriter, last_restart_frame,
                               read_frame, truncate_copy)
    from mwsim.progress import Progress
    from mwsim.scenes.scenario import build_scene, scenario_law

    cfg = scenario.config
    solver = cfg["solver"]
    every_given = every
    every, throttle = frame_interval(scenario, every)
    t0 = time.perf_counter()
    try:
        scene = build_scene(scenario)
    except InputError as exc:                   # name the file once (schema errors do)
        if isinstance(exc, ScenarioError):
            raise
        raise ScenarioError(f"{scenario.source}: {exc}") from None
    law = scenario_law(scenario, model).for_scene(scene)
    model = law.name
    ff = ForceField(scene, law)
    if "dynamics" in cfg and "protocol" not in cfg:     # integrate in time, not relax
        from mwsim.dynamics.run import run_dynamics
        return run_dynamics(scenario, scene, law, ff, path, lock, every=every_given,
                            resume=resume, progress=progress, t0=t0)
    # the method a fresh run of this scenario resolves to, for its restarts too
    method = resolve_method(solver["method"], law, scene)
    restart = {}
    writer = None
    notes = [lock.note] if lock is not None and lock.note else []
    if resume:
        resume_static(path, scenario)
        index = last_restart_frame(path)
        if index < 0:
            raise InputError(f"--resume: {path} holds no frame with a restart state")
        restart = _restart_options(read_frame(path, index), method, ff)
        writer = truncate_copy(path, index, lock=lock)     # that frame and the ones after are re-written
    elif path:
        writer = TrajectoryWriter(path, scene.radii, scene.box,
                                  writer_walls(scene.walls), scenario.text,
                                  {"model": model, "kind": scenario.kind,
                                   "length_unit": scenario.unit_name,
                                   "R0_in_length_unit": scenario.R0}, lock=lock)
    bar = Progress(progress, unit="step", leave=False, mininterval=0.5, dynamic_ncols=True)
    last_step = [None]
    stage = {"lbfgs_steps": restart.get("lbfgs_steps") or 0, "lbfgs": None}

    interrupted = _catch_sigint()

    def frame_observer(step, state, ev, residual):
        if interrupted.is_set():
            raise KeyboardInterrupt     # a Ctrl-C that arrived inside a cleanup callback
        bar.update_to(step, f"residual {residual:.2e} → {solver['force_tol']:.0e}")
        if isinstance(state, LbfgsState):
            stage["lbfgs"] = state          # live: its steps count on to the stage's end
        elif stage["lbfgs"] is not None:      # L-BFGS began at step 0: its steps in all
            stage["lbfgs_steps"] = stage["lbfgs"].step
            stage["lbfgs"] = None           # the stage is over: its (s, y) pairs are not kept
        if writer is not None and (state is None or throttle is None or throttle.due()):
            started = time.perf_counter()
            writer.append(_frame_from(step, state, ev, residual, scene, ff,
                                      stage["lbfgs_steps"]))
            if throttle is not None:
                throttle.wrote(time.perf_counter() - started)
        last_step[0] = int(step)

    error = None
    result = None
    caught = []
    try:
        with warnings.catch_warnings(record=True) as wlist:
            warnings.simplefilter("always")
            result = relax(scene, law, method=method, force_tol=solver["force_tol"],
                           max_steps=int(max_steps or solver["max_steps"]), every=every,
                           force_field=ff, frame_observer=frame_observer, **restart,
                           # a resumed run continues its main stage: no second pre-stage
                           prerelax=solver.get("prerelax") if not restart else None)
        caught = [str(w.message) for w in wlist]
    except (ModelValidityError, ContactGeometryError, ConvergenceError) as exc:
        error = f"{type(exc).__name__}: {exc}"
    except TrajectoryWriteError as exc:
        hint = ("; continue the run with --resume once the disk has room" if exc.frames
                else "; run it again with --force once the disk has room")
        raise TrajectoryWriteError(f"{exc}{hint}", exc.path, exc.frames, exc.unclosed,
                                   exc.reason) from None
    except BaseException as exc:
        if not is_interrupt(exc):
            raise
        bar.close()
        frames = writer.frames if writer is not None else None
        if writer is not None:
            writer.close()
        raise RunInterrupted(last_step[0], frames, path) from None
    finally:
        interrupted.restore()
        bar.close()
        frames = writer.frames if writer is not None else 0
        if writer is not None:
            writer.close()
    return RunOutcome(scenario, scene, model, result, time.perf_counter() - t0, error, path,
                      frames, notes + caught, law)


class _SigintCatch:
    """Ctrl-C during a run: the handler raises KeyboardInterrupt as Python's does and also
    records it, so that one delivered while a cleanup callback runs (where Python reports
    the exception as ignored and goes on) still stops the run at its next frame."""

    def __init__(self):
        import signal
        import threading

        self._flag = threading.Event()
        self._old = None
        self._old_hook = None
        if threading.current_thread() is threading.main_thread():
            self._old = signal.signal(signal.SIGINT, self._handler)
            self._old_hook = sys.unraisablehook
            sys.unraisablehook = self._unraisable

    def _handler(self, signum, frame):
        self._flag.set()
        raise KeyboardInterrupt

    def _unraisable(self, unraisable):
        """A KeyboardInterrupt Python could not raise (inside a cleanup callback) is not
        printed: the flag stops the run at its next frame instead."""
        if isinstance(unraisable.exc_value, KeyboardInterrupt):
            return
        self._old_hook(unraisable)

    def is_set(self) -> bool:
        """True once Ctrl-C arrived during the run."""
        return self._flag.is_set()

    def restore(self) -> None:
        """Put the previous SIGINT handler back."""
        import signal

        if self._old is not None:
            signal.signal(signal.SIGINT, self._old)
            self._old = None
        if self._old_hook is not None:
            sys.unraisablehook = self._old_hook
            self._old_hook = None


def _catch_sigint() -> _SigintCatch:
    """A :class:`_SigintCatch` installed for the current run (main thread only)."""
    return _SigintCatch()


def _per_side(table, errors=None):
    """(bubble, partner-label, f, x, model error) rows: every contact under both of its
    bubbles; ``errors``: the (side a, side b) estimates of
    :func:`mwsim.models.model_error.contact_model_errors` (None: no error model). The
    columns go to Python lists in one call each (a large packing has ~10⁵ contacts)."""
    m = len(table)
    ea, eb = errors if errors is not None else (None, None)
    none = [None] * m
    err_a = none if ea is None else [_finite(v) for v in np.asarray(ea).tolist()]
    err_b = none if eb is None else [_finite(v) for v in np.asarray(eb).tolist()]
    a, b = table.a.tolist(), table.b.tolist()
    f_a, f_b, x_a, x_b = (table.f_a.tolist(), table.f_b.tolist(), table.x_a.tolist(),
                          table.x_b.tolist())
    rows = []
    for c in range(m):
        if b[c] < 0:
            rows.append((a[c], f"wall:{table.wall_name[c]}", f_a[c], x_a[c], err_a[c]))
        else:
            rows.append((a[c], b[c], f_a[c], x_a[c], err_a[c]))
            rows.append((b[c], a[c], f_b[c], x_b[c], err_b[c]))
    return rows


def outcome_json(outcome: RunOutcome) -> dict:
    """The ``mwsim run --json`` object (see the module docstring); never holds NaN. A
    protocol adds its states and where it stopped (mwsim.protocols.run.protocol_json)."""
    out = _result_json(outcome)
    if outcome.protocol is not None:
        from mwsim.protocols.run import protocol_json
        out.update(protocol_json(outcome.protocol))
    return out


def json_text(obj: dict) -> str:
    """The printed form of a ``mwsim run --json`` object: indented, one bubble of
    ``"bubbles"`` per line. Python's json module encodes in C only without indentation,
    so the bubbles go through the C encoder in one call and only the few top-level keys
    through the indenting one (a large packing's object prints in a fraction of the
    time); each bubble then starts a line: ``{"id": `` opens a bubble and nothing else
    (inside a string a quote is always escaped). NaN is refused, as the contract
    promises none."""
    import json

    bubbles = obj.get("bubbles")
    if not bubbles:
        return json.dumps(obj, indent=1, allow_nan=False)
    marker = "@bubbles@"
    head = json.dumps({**obj, "bubbles": marker}, indent=1, allow_nan=False)
    if head.count(json.dumps(marker)) != 1:     # the marker is some other value too
        return json.dumps(obj, indent=1, allow_nan=False)
    rows = json.dumps(bubbles, allow_nan=False)[1:-1].replace(', {"id": ', ',\n  {"id": ')
    return head.replace(json.dumps(marker), "[\n  " + rows + "\n ]")


def _result_json(outcome: RunOutcome) -> dict:
    """outcome_json without a protocol's keys."""
    res = outcome.result
    sc = outcome.scenario
    scale = sc.R0
    if res is None:
        out = error_json(outcome.error, getattr(outcome.law, "validity_bound", None))
        out["model"] = outcome.model
        return out
    from mwsim.models.model_error import contact_model_errors

    n = res.positions.shape[0]
    per = {}
    errors = contact_model_errors(res.law, res.contacts, n)
    for bubble, partner, f, x, e in _per_side(res.contacts, errors):
        per.setdefault(bubble, []).append({"with": partner, "force": f, "x": x,
                                           "model_error": e})
    L = res.axial_length
    pressure = scene_pressure(outcome.scene, _ContactView(res.contacts), res.contacts.force)
    positions = (np.asarray(res.positions, dtype=np.float64) * scale).tolist()
    radii = (np.asarray(res.radii, dtype=np.float64) * scale).tolist()
    axial = [None] * n if L is None else (np.asarray(L, dtype=np.float64) * scale).tolist()
    bubbles = [{"id": i, "position": positions[i], "radius": radii[i],
                "axial_length": axial[i], "contacts": per.get(i, [])} for i in range(n)]
    out = {"converged": bool(res.converged), "residual": _finite(res.residual),
           "iterations": int(res.iterations), "pressure": _finite(pressure),
           "validity": res.validity.to_dict(),
           "bubbles": bubbles}
    out["model"] = outcome.model
    out["method"] = res.method
    out["method_requested"] = outcome.scenario.config["solver"]["method"]
    if res.law is not None:
        out["law"] = res.law.describe()
    out["reason"] = res.reason
    out["wall_s"] = outcome.wall_s
    out["units"] = {"length": sc.unit_name, "force": "gamma*R of the listed bubble",
                    "pressure": "gamma/R0"}
    if outcome.trajectory:
        out["trajectory"] = outcome.trajectory
    if outcome.dynamics is not None:
        out.update(outcome.dynamics)
        out["units"]["time"] = "tau = eta*R0/gamma"
    return out


def error_json(message: str, bound: float | None = None) -> dict:
    """The ``mwsim run --json`` object of an outcome without a result (module docstring):
    bad input, an unwritable trajectory, no solution of the model, an interrupted run."""
    return {"converged": False, "residual": None, "iterations": 0, "pressure": None,
            "validity": {"max_force": None, "contacts_above_1": 0,
                         "bound": None if bound is None else float(bound), "margin": None,
                         "max_overlap": None, "overlap_bound": None,
                         "definiteness_margin": None, "definiteness_bubble": None,
                         "definiteness_contacts": [], "model_error": None,
                         "model_error_uncalibrated": 0},
            "bubbles": [], "error": message}


class _ContactView:
    """ContactTable seen through the ContactSet fields scene_pressure reads."""

    def __init__(self, table):
        self.b = table.b
        self.distance = table.distance
        self.normal = table.normal


def _finite(v):
    if v is None:
        return None
    v = float(v)
    return v if math.isfinite(v) else None


def summary_text(outcome: RunOutcome) -> str:
    """The human summary printed at the end of ``mwsim run``."""
    res = outcome.result
    lines = [f"scenario   {outcome.scenario.source} ({outcome.scenario.kind}, "
             f"{outcome.scene.n_bubbles} bubbles, model {outcome.model})"]
    if res is None:
        lines.append(f"no result  {outcome.error}")
    else:
        lines.append(f"converged  {'yes' if res.converged else 'NO'} — {res.reason}")
        lines.append(f"residual   {res.residual:.3e} γR0 after {res.iterations} iterations")
        if outcome.dynamics is not None:
            lines.append(f"time       {outcome.dynamics['time']:.6g} τ in "
                         f"{outcome.dynamics['steps']} steps "
                         f"({outcome.dynamics['rejected_steps']} rejected)")
        v = res.validity
        lines.append(f"max force  f = {v.worst:.4g}"
                     + ("" if v.ok else f"  ({v}: outside the {outcome.model} law's range)"))
        p = scene_pressure(outcome.scene, _ContactView(res.contacts), res.contacts.force)
        if p is not None:
            lines.append(f"pressure   {p:.6g} γ/R0")
    if outcome.protocol is not None:
        lines.append(f"protocol   {len(outcome.protocol.states)} states; "
                     f"{outcome.protocol.stopped.message}")
    for w in outcome.warnings:
        lines.append(f"warning    {w}")
    if outcome.trajectory:
        lines.append(f"trajectory {outcome.trajectory} ({outcome.frames} frames)")
    lines.append(f"wall time  {outcome.wall_s:.2f} s")
    return "\n".join(lines)
