r"""``mwsim run`` of a scenario with a ``[protocol]`` table (called from mwsim.runner).

One H5MD frame per state (``[output] every`` counts states, default 1 here; ``--every``
overrides it): the state's relaxed positions, its box (a time-dependent box, one (3,3)
matrix per frame), its loaded contacts and the observables energy, residual, pressure and
max_force; ``step`` is the state's index in the protocol. Every state (written as a frame
or not) appends a row to /observables/states (mwsim.io.h5md.STATE_OBSERVABLES and the
force histogram, read back by :func:`mwsim.io.h5md.read_observables`). ``--resume``
continues after the last complete frame: its positions, box and contact forces (the warm
start) are those of that state (the state rows after it are dropped with the frames); the
states of the frames before are evaluated again from their frames (at equilibrium
already: ``iterations`` counts that evaluation), so that ``states`` lists the
whole protocol. The "pressure" and "jamming" kinds resume too
(:class:`mwsim.protocols.targets.Resume`): their states take the gas fraction and
pressure of their rows, on which the protocol decides again as the interrupted run did
(the jamming kind replays its bracket from them and keeps the frames up to the last state
its walk went on from); what follows is relaxed from that state's frame. The "moduli"
kind (one state) does not resume; a resumed walk measures the moduli of its earlier
states again. The ``--json`` object gains ``"states"`` (each with
:data:`mwsim.protocols.state.STATE_KEYS`, and ``moduli`` with ``[protocol] moduli =
true``), ``"stopped"``, for the jamming kind ``"jamming"`` and for the moduli kind
``"moduli"`` ({"G", "K", "C"} in γ/R0, docs/moduli.md: one state, relaxed at
gas_fraction[0], then strained by ±ε along each Voigt strain); ``bubbles`` hold the last
state. The "shear" kind (:mod:`mwsim.protocols.shear`) walks ``[protocol] strain`` at
one gas fraction, each frame holding its state's tilted box, and adds ``"shear"`` (yield
stress, peak, events; docs/shear.md). It resumes from one frame per state (``every`` 1):
the states of the frames are evaluated again at their strains, their contact keys taken
from the frames' stored contact tables (so the events across the cut count the swaps
the uninterrupted run counts), and the walk goes on from the last frame's positions,
tilted box (re-wrapped as stored) and contact forces, exactly the uninterrupted run's
next relaxation (:class:`mwsim.protocols.shear.ShearResume`). Ctrl-C raises
:class:`mwsim.runner.RunInterrupted` with the last framed state. The run is ``ok``
(exit 0) when it has states and ended at its stop value or where the law has no solution
(the jamming kind: when it found φ_J; the moduli kind: when it measured them).
"""

from __future__ import annotations

import time
from dataclasses import replace
from types import SimpleNamespace

import numpy as np

from mwsim.errors import ContactGeometryError, InputError, ModelValidityError
from mwsim.protocols.packing import gas_fraction
from mwsim.protocols.quasistatic import (_no_solution, _not_converged, gas_fraction_steps,
                                         measured_moduli, protocol_options, relax_warm, walk)
from mwsim.protocols.result import ProtocolResult, Stopped
from mwsim.protocols.state import observe
from mwsim.scenes.schema import ScenarioError

#: the keys of ``"shear"`` in ``mwsim run --json`` (a contract; docs/shear.md)
SHEAR_KEYS = ("yield_stress", "peak_stress", "peak_strain", "events")
#: ``stopped.reason`` values of a protocol that ended as it should (exit status 0)
CLEAN_ENDS = ("end", "no_solution", "pressure_reached", "jammed")


def ended_cleanly(protocol: ProtocolResult) -> bool:
    """Whether a protocol reached states and ended at its stop or at the law's limit (the
    moduli kind: measured them)."""
    if protocol.kind == "jamming" and (protocol.jamming or {}).get("gas_fraction") is None:
        return False
    if protocol.kind == "moduli" and (protocol.last is None or protocol.last.moduli is None
                                      or protocol.last.moduli.get("G") is None):
        return False
    return bool(protocol.states) and protocol.stopped is not None \
        and protocol.stopped.reason in CLEAN_ENDS


def protocol_json(protocol: ProtocolResult) -> dict:
    """The keys a protocol adds to ``mwsim run --json``: states, stopped (and jamming, or
    moduli: the moduli of the moduli kind's one state)."""
    out = protocol.to_dict()
    keys = {k: out[k] for k in ("states", "stopped", "jamming") if k in out}
    if protocol.kind == "moduli" and protocol.last is not None:
        keys["moduli"] = protocol.last.moduli
    if protocol.kind == "shear":
        summary = dict(getattr(protocol, "shear", None) or {})
        keys["shear"] = {k: summary.get(k) for k in SHEAR_KEYS}
        keys["shear"]["events"] = summary.get("events", [])
    return keys


def _state_every(scenario, every) -> int:
    """States per frame: ``--every``, else ``[output] every`` as written, else (absent or
    "auto") 1."""
    if every:
        return int(every)
    value = scenario.config.get("output", {}).get("every")
    return 1 if value in (None, "auto") else int(value)


def _frame(index, state, law):
    """The H5MD frame of state ``index``: positions, box matrix, contacts, observables."""
    from mwsim.io.h5md import Frame
    from mwsim.runner import frame_contacts

    res, scene = state.result, state.scene
    return Frame(step=int(index), positions=res.positions.copy(),
                 contacts=frame_contacts(res.contacts),
                 observables={"energy": float(res.energy), "residual": float(res.residual),
                              "pressure": state.pressure, "max_force": state.max_force},
                 box=np.array(scene.box.edges))


def state_row(state) -> dict:
    """The STATE_OBSERVABLES of a state, as /observables/states stores them (margin: the
    law's validity margin, None where the law reports none)."""
    return {"gas_fraction": state.gas_fraction, "pressure": state.pressure, "z": state.z,
            "z_nonrattler": state.z_nonrattler, "rattler_fraction": state.rattler_fraction,
            "max_force": state.max_force, "margin": (state.validity or {}).get("margin"),
            "converged": float(state.converged)}


def _frame_scene(scene, frame):
    """``scene`` with the positions and box of a trajectory frame, and the frame's
    contacts in the form :func:`relax_warm` warm-starts from."""
    from mwsim.io.h5md import frame_box

    at = replace(scene, positions=np.array(frame.positions), box=frame_box(frame))
    c = frame.contacts
    previous = SimpleNamespace(contacts=SimpleNamespace(a=c["a"], b=c["b"], wall=c["wall"],
                                                        shift=c["shift"], force=c["force"]))
    return at, previous


def _resumed(path, scenario, scene, law, options, lock, kind, moduli=False,
             moduli_strain=None, strains=None):
    """(writer after the frames kept, ProtocolResult of their states, the next state
    index, the last scene, its warm start, the :class:`mwsim.protocols.targets.Resume`
    of a "pressure" or "jamming" kind, the :class:`mwsim.protocols.shear.ShearResume` of
    a "shear" kind, or None) of ``--resume`` (``moduli``: each state's elastic constants
    measured again; ``strains``: the shear kind's strain of each state index)."""
    from mwsim.io.h5md import read_frame, truncate_copy

    from mwsim.runner import resume_static

    static = resume_static(path, scenario, "state")
    rows = _state_rows(path)
    keep = _frames_to_keep(path, static["frames"], kind, rows)
    out = ProtocolResult(kind, law.name)
    at, previous, index, framed, keys = scene, None, -1, {}, []
    for i in range(keep):
        frame = read_frame(path, i)
        at, previous = _frame_scene(scene, frame)
        # a state whose relaxation did not converge is evaluated where it stopped
        unconverged = not rows.get(int(frame.step), (None, None, True))[2]
        res = relax_warm(at, law, options.replace(max_steps=0) if unconverged else options,
                         previous)
        state = observe(res, res.scene, options.force_tol)
        if moduli:
            state.moduli = measured_moduli(res, law, options, moduli_strain)
        out.states.append(state)
        index = int(frame.step)
        framed[index] = out.states[-1]
        if strains is not None:
            keys.append(_shear_frame_keys(path, i, frame, at, scene, strains))
            state.strain = float(strains[index])
    writer = truncate_copy(path, keep, lock=lock)
    targeted = None
    if kind in ("pressure", "jamming"):
        targeted = _target_resume(framed, rows, index, at, previous)
    elif kind == "shear":
        from mwsim.protocols.shear import ShearResume
        targeted = ShearResume(out.states, keys, at, previous)
    return writer, out, index + 1, at, previous, targeted


def _shear_frame_keys(path, i, frame, at, scene, strains) -> set:
    """The :func:`mwsim.protocols.shear.contact_keys` of shear frame ``i`` from its stored
    contact table and box (those of the uninterrupted run, so that the plastic events
    across the resume count the same swaps); InputError unless frame ``i`` holds state
    ``i`` (a shear run resumes from one frame per state: its events compare consecutive
    states)."""
    from mwsim.protocols.shear import contact_keys

    if int(frame.step) != i or i >= len(strains):
        raise InputError(f"--resume: {path} frame {i} holds state {frame.step}: a "
                         f"[protocol] kind = 'shear' run resumes only from one frame per "
                         f"state ([output] every = 1), since its plastic events compare the "
                         f"contacts of consecutive states; run it again with --force")
    table = SimpleNamespace(**{k: frame.contacts[k] for k in ("a", "b", "shift", "force")})
    return contact_keys(table, at.box, scene.box.edges, float(strains[i]))


def _state_rows(path) -> dict:
    """{state index: (gas fraction, pressure, converged)} of the rows of
    /observables/states, as the run measured them (converged True where a file of an
    earlier version does not store it: those runs recorded no state that did not
    converge)."""
    from mwsim.io.h5md import read_observables

    obs = read_observables(path)
    if not obs:
        return {}
    return {int(k): (float(g), float(p), bool(np.isnan(c) or c)) for k, g, p, c in
            zip(obs["step"], obs["gas_fraction"], obs["pressure"], obs["converged"])}


def _frames_to_keep(path, frames: int, kind: str, rows: dict) -> int:
    """The complete frames a resumed ``kind`` protocol keeps: all of them, or for the
    jamming kind those up to the last frame of a state the walk went on from (the first
    state, or a converged one with Π > JAMMED_PRESSURE in its row): the bisection
    continues from that one."""
    from mwsim.io.h5md import read_frame
    from mwsim.protocols.targets import JAMMED_PRESSURE

    if kind != "jamming":
        return frames
    for i in range(frames - 1, -1, -1):
        step = int(read_frame(path, i).step)
        _, pressure, converged = rows.get(step, (None, 0.0, True))
        if step == 0 or (converged and pressure > JAMMED_PRESSURE):
            return i + 1
    raise InputError(f"--resume: {path} holds no state the jamming protocol went on from")


def _target_resume(framed: dict, rows: dict, last: int, at, previous):
    """The Resume of a "pressure" or "jamming" protocol: one entry per state up to
    ``last`` (its re-evaluated State where it has a frame, else its row), each with the
    gas fraction, pressure and convergence its row stores (those the protocol decided
    on)."""
    from mwsim.protocols.packing import sauter_radius
    from mwsim.protocols.targets import Resume

    entries = []
    for k in range(last + 1):
        state = framed.get(k)
        if k not in rows:           # a file without state rows: the re-evaluated state
            entries.append(state)
            continue
        phi, p, converged = rows[k]
        entries.append(SimpleNamespace(gas_fraction=phi, pressure=p, converged=converged)
                       if state is None else
                       replace(state, gas_fraction=phi, pressure=p, converged=converged,
                               pressure_R32=p * sauter_radius(state.scene)))
    return Resume(entries, at, previous)


def run_protocol(scenario, path, lock, *, every=None, resume=False, progress=False,
                 model=None, max_steps=None):
    """Run the scenario's ``[protocol]`` (module docstring); returns a
    :class:`mwsim.runner.RunOutcome` with ``protocol`` set."""
    from mwsim.io.h5md import TrajectoryWriter
    from mwsim.progress import Progress
    from mwsim.protocols.state import HISTOGRAM_EDGES
    from mwsim.runner import is_interrupt
    from mwsim.scenes.scenario import build_scene, scenario_law

    cfg = scenario.config
    pr, solver = cfg["protocol"], cfg["solver"]
    t0 = time.perf_counter()
    try:
        scene = build_scene(scenario)
    except InputError as exc:
        if isinstance(exc, ScenarioError):
            raise
        raise ScenarioError(f"{scenario.source}: {exc}") from None
    law = scenario_law(scenario, model).for_scene(scene)
    targeted = pr["kind"] not in ("compress", "decompress")
    if resume and pr["kind"] == "moduli":
        raise InputError("--resume: a [protocol] kind = 'moduli' run is one state and starts "
                         "again: run it without --resume")
    if resume and pr["kind"] == "shear" and _state_every(scenario, every) != 1:
        raise InputError("--resume: a [protocol] kind = 'shear' run resumes only with one "
                         "frame per state ([output] every = 1, no --every), since its plastic "
                         "events compare the contacts of consecutive states; run it again "
                         "with --force")
    targets = (gas_fraction_steps(pr["kind"], pr["gas_fraction"], pr["step"])
               if not targeted else None)
    options = protocol_options(method=solver["method"], force_tol=solver["force_tol"],
                               max_steps=int(max_steps or solver["max_steps"]))
    per_frame = _state_every(scenario, every)
    notes = [lock.note] if lock is not None and lock.note else []
    writer, start, previous, first, recorded = None, scene, None, 0, None
    result = ProtocolResult(pr["kind"], law.name)
    if resume:
        writer, result, first, start, previous, recorded = _resumed(
            path, scenario, scene, law, options, lock, pr["kind"], pr.get("moduli", False),
            pr.get("moduli_strain"), _shear_strains(pr))
    elif path:
        from mwsim.runner import writer_walls

        writer = TrajectoryWriter(path, scene.radii, scene.box, writer_walls(scene.walls),
                                  scenario.text, {"model": law.name, "kind": scenario.kind,
                                                  "protocol": pr["kind"],
                                                  "length_unit": scenario.unit_name,
                                                  "R0_in_length_unit": scenario.R0}, lock=lock,
                                  histogram_edges=HISTOGRAM_EDGES)
    bar = Progress(progress, total=None if targeted else len(targets), unit="state",
                   leave=False)
    count, framed = [first], [first - 1 if first > 0 else None]

    def observer(state):
        i = count[0]
        if writer is not None and writer.histogram_edges is not None:
            writer.append_state(i, state_row(state), state.force_histogram["counts"])
        if writer is not None and i % per_frame == 0:
            writer.append(_frame(i, state, law))
            framed[0] = i
        where = (f"γ {state.strain:.4f}  σxy {state.stress[0, 1]:.4g}"
                 if state.strain is not None else f"φ {state.gas_fraction:.4f}")
        bar.update_to(i + 1, f"{where}  Π {state.pressure:.4g}")
        count[0] += 1

    interrupted = False
    try:
        if targeted:
            result = _targeted(pr, scene, law, options, observer, recorded)
        else:
            walk(start, law, targets[first:], options, kind=pr["kind"], previous=previous,
                 observer=observer, result=result, stop=targets[-1],
                 moduli=pr.get("moduli", False), moduli_strain=pr.get("moduli_strain"))
    except BaseException as exc:
        if not is_interrupt(exc):
            raise
        interrupted = True
    finally:
        bar.close()
        frames = writer.frames if writer is not None else 0
        if writer is not None:
            writer.close()
    if interrupted:
        raise _interrupted(pr["kind"], framed[0], frames if writer is not None else None,
                           path) from None
    return protocol_outcome(scenario, scene, law, result, t0, path, frames, notes)


def _interrupted(kind, state, frames, path):
    """The RunInterrupted of a protocol stopped by Ctrl-C: the index of its last framed
    state, the complete frames of ``path``; not resumable for the moduli kind (one
    state)."""
    from mwsim.runner import RunInterrupted

    stop = RunInterrupted(state, frames, path)
    stop.unit = "state"
    if kind == "moduli":
        stop.resumable = False
        stop.what = "[protocol] kind = 'moduli'"
    return stop


def _moduli_protocol(pr, scene, law, options, observer) -> ProtocolResult:
    """The ProtocolResult of a "moduli" [protocol]: one state, the scene relaxed, with its
    elastic constants (mwsim.protocols.moduli); stopped "end" once they are measured,
    "no_solution" or "not_converged" where the reference or a strained relaxation
    fails."""
    from mwsim.protocols.moduli import check_moduli_scene

    check_moduli_scene(scene)
    out = ProtocolResult("moduli", law.name)
    phi = gas_fraction(scene)
    try:
        res = relax_warm(scene, law, options)
    except (ModelValidityError, ContactGeometryError) as exc:
        out.stopped = _no_solution(exc, phi, None, law)
        return out
    if not res.converged:
        out.stopped = _not_converged(res, phi, None)
        return out
    state = observe(res, res.scene, options.force_tol)
    state.moduli = measured_moduli(res, law, options, pr.get("moduli_strain"))
    out.states.append(state)
    observer(state)
    error = state.moduli.get("error")
    out.stopped = Stopped("end" if error is None else "not_converged", phi, None, (),
                          state.validity.get("margin"),
                          error or f"measured the elastic moduli at gas fraction {phi:.6g}")
    return out


def _shear_strains(pr):
    """The strain of each state of a "shear" [protocol] (None for the other kinds)."""
    from mwsim.protocols.shear import strain_steps

    return strain_steps(pr["strain"], pr["step"]) if pr["kind"] == "shear" else None


def _shear_protocol(pr, scene, law, options, observer, resume=None) -> ProtocolResult:
    """The ShearResult of a "shear" [protocol] (mwsim.protocols.shear): the scene, built at
    gas_fraction[0], sheared from strain[0] to strain[1] in steps of ``step``, going on
    after the states of ``resume`` (a ShearResume) where given."""
    from mwsim.protocols.shear import check_shear_scene, shear_walk

    check_shear_scene(scene)
    return shear_walk(scene, law, _shear_strains(pr), options, observer=observer,
                      resume=resume)


def _targeted(pr, scene, law, options, observer, resume=None):
    """The ProtocolResult of a "pressure", "jamming", "moduli" or "shear" [protocol]
    (mwsim.protocols.targets, :func:`_moduli_protocol`, :func:`_shear_protocol`), continuing after the recorded
    states of ``resume`` (a Resume) where given."""
    from mwsim.protocols.targets import at_pressure, jamming

    if pr["kind"] == "shear":
        return _shear_protocol(pr, scene, law, options, observer, resume)
    if pr["kind"] == "moduli":
        return _moduli_protocol(pr, scene, law, options, observer)
    if pr["kind"] == "pressure":
        return at_pressure(scene, law, pr["pressure"], pr["gas_fraction"], pr["step"],
                           options=options, observer=observer, resume=resume)
    return jamming(scene, law, pr["gas_fraction"], pr["step"], options=options,
                   observer=observer, resume=resume)


def protocol_outcome(scenario, scene, law, result, t0, path, frames, notes):
    """The RunOutcome of a protocol: the last state's result and scene (or the start scene
    and the stop message as the error when no state was reached)."""
    from mwsim.runner import RunOutcome

    last = result.last
    return RunOutcome(scenario, scene if last is None else last.scene, law.name,
                      None if last is None else last.result, time.perf_counter() - t0,
                      None if last is not None else result.stopped.message, path, frames,
                      notes, law, protocol=result)
