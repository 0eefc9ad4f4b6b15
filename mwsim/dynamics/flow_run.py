r"""``mwsim run`` of a scenario with ``[protocol] kind = "flow"`` and a ``[dynamics]`` table.

The scene, built at ``[protocol] gas_fraction[0]`` and relaxed, is sheared in time at each
``[protocol] shear_rate`` in turn (:func:`mwsim.dynamics.shear_flow.flow`) with the drag,
tolerance and frame interval of ``[dynamics]``. The trajectory gets a frame at the start
and every ``[dynamics] every`` accepted steps (``--every`` overrides it), each with its
``time`` (τ = η R0/γ, counted from the start of the first rate; ``/parameters`` attrs
``time_unit``, ``time_unit_definition``), its ``step`` (accepted steps since the start) and
its own Lees-Edwards box (the time-dependent box of the protocols), so that ``mwsim render
--movie`` shows the box deforming. ``--json``: the end state as a relaxation's, ``"states"``
(one per rate: shear_rate, strain, stress, stress_error, pressure, z, ...), ``"stopped"``,
``"flow"`` (the flow curve and its Herschel–Bulkley fit) and ``"time"``, ``"steps"``,
``"rejected_steps"`` of the whole run. With ``[protocol] step`` written, the start packing
is also sheared quasi-statically (mwsim.protocols.shear, strain 0–1 in steps of ``step``)
and its yield stress is ``"flow"``'s ``quasistatic_yield_stress`` (null otherwise).

``--resume`` continues from the last complete frame, mid-rate, and retraces the
uninterrupted run bit for bit (docs/dynamics.md "A flow run stopped and resumed"). Each
frame after the first stores the integrator's state and the force field's
(:func:`mwsim.dynamics.run.resume_point`, as a ``[dynamics]`` frame), and with each frame
go the samples taken since the one before (``/series``: rate, step, time since the rate
began, σ, z; mwsim.io.h5md), from which the finished rates' states are made again and
the rate in progress goes on; its box is the Lees-Edwards box of its time, computed
again from the scenario. The quasi-static yield stress is stored as ``/parameters``
attr ``quasistatic_yield_stress`` and the relaxed start is frame 0's positions, so
neither is computed again. A file of another scenario, without a complete frame or
without ``/series`` is refused.
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np

from mwsim.dynamics.run import trajectory_writer
from mwsim.errors import ContactGeometryError, InputError, ModelValidityError

#: the keys of ``"flow"`` in ``mwsim run --json`` (a contract; docs/dynamics.md)
FLOW_KEYS = ("shear_rate", "stress", "stress_error", "herschel_bulkley",
             "quasistatic_yield_stress")


def _frame(record, scene):
    """The H5MD frame of one :class:`mwsim.dynamics.shear_flow.FlowRecord`: positions,
    loaded contacts and observables in the Lees-Edwards box of its time (``box``), its time
    (τ), the integrator's and the force field's restart state (the first frame: none) and
    the samples of /series taken since the frame before."""
    from mwsim.dynamics.run import _frame as integration_frame

    at = dataclasses.replace(scene, box=record.box)
    frame = integration_frame(record.step, record.time, record.ev, at, record.force_field,
                              record.stats)
    return dataclasses.replace(frame, box=np.array(record.box.edges), series=record.series)


def flow_json(result) -> dict:
    """The ``"flow"`` object of ``--json``: FLOW_KEYS of the result's flow summary."""
    summary = result.flow or {}
    return {k: summary.get(k) for k in FLOW_KEYS}


def run_flow(scenario, path, lock, *, every=None, resume=False, progress=False, model=None):
    """Run the scenario's flow protocol (module docstring); returns the
    :class:`mwsim.runner.RunOutcome` with ``protocol`` the FlowResult and ``dynamics``
    {"time", "steps", "rejected_steps", "flow"}."""
    from mwsim.dynamics.shear_flow import check_flow_scene, flow
    from mwsim.io.h5md import TrajectoryWriteError
    from mwsim.progress import Progress
    from mwsim.runner import RunInterrupted, RunOutcome, is_interrupt
    from mwsim.scenes.scenario import build_scene, scenario_law
    from mwsim.scenes.schema import ScenarioError

    t0 = time.perf_counter()
    cfg = scenario.config
    pr, dyn = cfg["protocol"], cfg["dynamics"]
    try:
        scene = build_scene(scenario)
        check_flow_scene(scene)
    except InputError as exc:
        if isinstance(exc, ScenarioError):
            raise
        raise ScenarioError(f"{scenario.source}: {exc}") from None
    law = scenario_law(scenario, model).for_scene(scene)
    every = int(every or dyn["every"])
    point = _resume_point(path, scenario) if resume else None
    notes = [lock.note] if lock is not None and lock.note else []
    bar = Progress(progress, unit="step", leave=False, mininterval=0.5, dynamic_ncols=True)
    last = {"step": None if point is None else int(point.frame.step)}
    writer = None

    def on_record(record):
        bar.update_to(record.step, f"t = {record.time:.4g} τ")
        if writer is not None:
            writer.append(_frame(record, scene))
        last["step"] = int(record.step)

    error, out = None, None
    options = _relax_options(cfg)
    try:
        if point is None:
            qs = _quasistatic_yield_stress(scenario, scene, law, options)
            start, begin = {}, scene
            if path:
                writer = trajectory_writer(path, scene, scenario, law.name, "flow", lock,
                                           parameters={QS_PARAMETER: _stored(qs)},
                                           series=True)
        else:
            qs = _read_back(point.static["parameters"].get(QS_PARAMETER))
            begin, start = _restart_of(point, scene, pr["shear_rate"])
            writer = point.writer(lock)
        out = flow(begin, law, pr["shear_rate"], strain=pr.get("strain", (0.5, 1.0)),
                   drag=dyn["drag"], pair_drag=dyn["pair_drag"], wall_drag=dyn["wall_drag"],
                   tolerance=dyn["tolerance"], every=every, on_record=on_record,
                   options=options, quasistatic_yield_stress=qs, scheme=dyn["scheme"],
                   **start)
    except (ModelValidityError, ContactGeometryError) as exc:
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
    if out is None:
        return RunOutcome(scenario, scene, law.name, None, time.perf_counter() - t0, error,
                          path, frames, notes, law)
    if out.flow.get("note"):
        notes.append(out.flow["note"])
    last_state = out.last
    info = {"time": float(sum(s.time for s in out.states)),
            "steps": int(sum(s.steps for s in out.states)),
            "rejected_steps": int(sum(s.rejected_steps for s in out.states)),
            "flow": flow_json(out)}
    return RunOutcome(scenario, scene if last_state is None else last_state.scene, law.name,
                      None if last_state is None else last_state.result,
                      time.perf_counter() - t0,
                      None if last_state is not None else out.stopped.message, path, frames,
                      notes, law, dynamics=info, protocol=out)


#: the /parameters attr of a flow trajectory holding its quasi-static yield stress (γ/R0;
#: NaN: none), so that a resumed run reports it without shearing quasi-statically again
QS_PARAMETER = "quasistatic_yield_stress"


def _stored(value) -> float:
    """A value that may be None as an HDF5 attr: None as NaN."""
    return math.nan if value is None else float(value)


def _read_back(value):
    """A :func:`_stored` value read back (NaN or missing: None)."""
    return None if value is None or math.isnan(float(value)) else float(value)


def _resume_point(path, scenario):
    """The :class:`mwsim.dynamics.run.ResumePoint` of ``--resume`` of a flow run: its last
    complete frame (InputError for a file of another scenario, without a complete frame
    or without the samples of /series)."""
    from mwsim.dynamics.run import resume_point

    return resume_point(path, scenario, series=True)


def _restart_of(point, scene, shear_rate) -> tuple:
    """(scene, arguments) of :func:`mwsim.dynamics.shear_flow.flow` that go on from
    ``point``: from its first frame, the relaxed start it recorded (not relaxed again);
    from a later one, a :class:`mwsim.dynamics.shear_flow.FlowRestart` of the samples of
    /series up to it (each finished rate's end frame giving its positions and rejected
    steps)."""
    from mwsim.dynamics.shear_flow import FlowRestart, RateSeries, shear_rates
    from mwsim.engine.forcefield import ForceFieldState
    from mwsim.io.h5md import read_frame, read_series

    if point.state is None:
        return scene.with_positions(point.frame.positions), {"relax_first": False}
    rows = read_series(point.path, point.static["frames"])
    ends = np.cumsum(rows["count"])          # frame i holds the rows before ends[i]
    k = int(rows["rate_index"][-1]) if rows["rate_index"].size else -1
    if not 0 <= k < len(shear_rates(shear_rate)) \
            or rows["step"].size - (k + 1) != point.frame.step:
        raise InputError(f"--resume: the samples in /series of {point.path} do not lead to "
                         f"its last frame; run it again with --force")

    def rate_series(j, frame):
        mine = rows["rate_index"] == j
        return RateSeries(rows["time"][mine], rows["stress"][mine], rows["z"][mine],
                          int(frame.restart["rejected_steps"] or 0),
                          np.array(frame.positions), ForceFieldState.from_record(frame.restart))

    done = []
    for j in range(k):
        last_row = int(np.flatnonzero(rows["rate_index"] == j)[-1])
        end = int(np.searchsorted(ends, last_row, side="right"))
        done.append(rate_series(j, read_frame(point.path, end)))
    r = point.frame.restart
    return scene, {"restart": FlowRestart(k, rate_series(k, point.frame), float(r["dt"]),
                                          done)}


def written_step(scenario) -> float | None:
    """``[protocol] step`` as the scenario file writes it (None where it is left out: the
    schema's default is a gas-fraction step, not a strain step)."""
    import tomllib

    written = tomllib.loads(scenario.text).get("protocol", {}) if scenario.text else {}
    step = written.get("step")
    return None if step is None else float(step)


def _quasistatic_yield_stress(scenario, scene, law, options):
    """With ``[protocol] step`` written: the AQS yield stress of the start packing (its
    quasi-static shear over strain 0–1 in steps of ``step``, mwsim.protocols.shear, the
    mean σ_xy over strain 0.5–1, γ/R0), the γ̇ → 0 limit reported beside the fit; None
    without ``step`` or where the AQS run stops before strain 0.5."""
    from mwsim.protocols.shear import YIELD_WINDOW, shear

    step = written_step(scenario)
    if step is None:
        return None
    return shear(scene, law, strain=(0.0, YIELD_WINDOW[1]), step=step,
                 options=options).shear["yield_stress"]


def _relax_options(cfg):
    """RelaxOptions of the relaxation the flow starts from (``[solver]``)."""
    from mwsim.protocols.quasistatic import protocol_options

    solver = cfg["solver"]
    return protocol_options(method=solver["method"], force_tol=solver["force_tol"],
                            max_steps=int(solver["max_steps"]))
