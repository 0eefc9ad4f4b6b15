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
``--resume`` is refused.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from mwsim.errors import ContactGeometryError, InputError, ModelValidityError

#: the keys of ``"flow"`` in ``mwsim run --json`` (a contract; docs/dynamics.md)
FLOW_KEYS = ("shear_rate", "stress", "stress_error", "herschel_bulkley",
             "quasistatic_yield_stress")


def _writer(path, scene, scenario, law, lock):
    """A TrajectoryWriter of the flow run, its /parameters naming the time unit."""
    from mwsim.dynamics.run import TIME_UNIT, TIME_UNIT_DEFINITION
    from mwsim.io.h5md import TrajectoryWriter
    from mwsim.runner import writer_walls

    return TrajectoryWriter(path, scene.radii, scene.box, writer_walls(scene.walls),
                            scenario.text,
                            {"model": law.name, "kind": scenario.kind, "protocol": "flow",
                             "length_unit": scenario.unit_name,
                             "R0_in_length_unit": scenario.R0, "time_unit": TIME_UNIT,
                             "time_unit_definition": TIME_UNIT_DEFINITION}, lock=lock)


def _frame(step, t, ev, scene):
    """The H5MD frame of one evaluation of the flow: positions, loaded contacts,
    observables, its time (τ) and its box (``scene.box``, the Lees-Edwards box of t)."""
    from mwsim.io.h5md import Frame
    from mwsim.runner import _loaded_contacts, scene_pressure

    contacts, maxf = _loaded_contacts(ev, scene.radii)
    return Frame(step=int(step), positions=ev.positions.copy(), contacts=contacts,
                 observables={"energy": float(ev.energy), "residual": float(ev.residual),
                              "pressure": scene_pressure(scene, ev.contacts, ev.forces),
                              "max_force": maxf},
                 time=float(t), box=np.array(scene.box.edges))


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
    from mwsim.runner import RunInterrupted, RunOutcome
    from mwsim.scenes.scenario import build_scene, scenario_law
    from mwsim.scenes.schema import ScenarioError

    if resume:
        raise InputError(f"{scenario.source}: --resume: a [protocol] kind = 'flow' run cannot "
                         f"be resumed; run it again (with --force)")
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
    writer = _writer(path, scene, scenario, law, lock) if path else None
    notes = [lock.note] if lock is not None and lock.note else []
    bar = Progress(progress, unit="step", leave=False, mininterval=0.5, dynamic_ncols=True)
    last = {"step": None}

    def on_frame(step, t, ev, box):
        bar.update_to(step, f"t = {t:.4g} τ")
        if writer is not None:
            writer.append(_frame(step, t, ev, dataclasses.replace(scene, box=box)))
        last["step"] = int(step)

    error, out = None, None
    options = _relax_options(cfg)
    try:
        qs = _quasistatic_yield_stress(scenario, scene, law, options)
        out = flow(scene, law, pr["shear_rate"], strain=pr.get("strain", (0.5, 1.0)),
                   drag=dyn["drag"], pair_drag=dyn["pair_drag"], wall_drag=dyn["wall_drag"],
                   tolerance=dyn["tolerance"], every=every, on_frame=on_frame,
                   options=options, quasistatic_yield_stress=qs, scheme=dyn["scheme"])
    except (ModelValidityError, ContactGeometryError) as exc:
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
