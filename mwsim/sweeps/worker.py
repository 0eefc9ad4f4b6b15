"""One sweep point on a worker: run it, write its files atomically, return its record."""

from __future__ import annotations

import json
import math
import os
import socket
import time
import traceback
import uuid
from dataclasses import dataclass

import numpy as np

from mwsim.errors import InputError
from mwsim.sweeps.points import PointSpec

#: outcomes of a point; only "failed" is retried
STATUSES = ("ok", "not-converged", "no-solution", "failed")
DONE_STATUSES = ("ok", "not-converged", "no-solution")
#: what is written per point: the whole H5MD trajectory, its final frame, or nothing
TRAJECTORY_MODES = ("full", "final", "none")
#: output columns, in order, after index, key and the varied keys
OUTPUT_COLUMNS = ("status", "converged", "residual", "iterations", "energy", "pressure",
                  "max_force", "mean_force", "contacts_above_1", "n_contacts",
                  "axial_length_min", "axial_length_mean", "axial_length_max",
                  "axial_lengths", "bubble_max_forces", "wall_s", "worker", "attempts",
                  "error", "trajectory")
PER_BUBBLE = ("axial_lengths", "bubble_max_forces")


@dataclass
class PointOutcome:
    """What running one point produced (see :func:`run_point`)."""

    scene: object
    result: object | None          # mwsim.engine.relax.RelaxResult or None
    error: str | None
    warnings: list
    frames: int
    length_scale: float = 1.0      # R0 in the scene's length unit


def run_point(scenario, trajectory: str | None = None, mode: str = "full") -> PointOutcome:
    """Relax one resolved ``scenario``; returns its :class:`PointOutcome`.

    The trajectory goes to ``trajectory`` (H5MD).

    ``mode``: "full" every frame (:func:`mwsim.runner.run_scenario`, interval
    ``[output] every``), "final" only the relaxed state, "none" nothing. The scenario's own
    ``[output] trajectory`` is ignored (every point would write to the same file). Model
    errors (no solution of the inner problem) are returned in ``error``, as ``mwsim run``
    does; anything else raises.
    """
    if mode not in TRAJECTORY_MODES:
        raise InputError(f"trajectory mode {mode!r} not allowed; allowed: {', '.join(TRAJECTORY_MODES)}")
    from mwsim.runner import run_scenario

    scenario = _without_trajectory(scenario)
    full = mode == "full" and trajectory is not None
    out = run_scenario(scenario, trajectory=trajectory if full else "")
    frames = out.frames
    if mode == "final" and trajectory and out.result is not None:
        frames = write_final_frame(trajectory, scenario, out.scene, out.result)
    return PointOutcome(out.scene, out.result, out.error, list(out.warnings), frames,
                        scenario.R0)


def _without_trajectory(scenario):
    """``scenario`` with ``[output] trajectory`` removed from its resolved config."""
    from dataclasses import replace

    out = scenario.config.get("output", {})
    if "trajectory" not in out:
        return scenario
    cfg = dict(scenario.config, output={k: v for k, v in out.items() if k != "trajectory"})
    return replace(scenario, config=cfg)


def write_final_frame(path: str, scenario, scene, result) -> int:
    """Write the relaxed state of ``result`` as a one-frame H5MD file; returns 1 (frames)."""
    from mwsim.io.h5md import Frame, TrajectoryWriter

    walls = scene.walls
    wtuple = ((), np.zeros((0, 3)), np.zeros((0, 3))) if walls is None or len(walls) == 0 \
        else (list(walls.names), walls.points, walls.normals)
    from mwsim.runner import frame_contacts

    contacts = frame_contacts(result.contacts)
    obs = {"energy": float(result.energy), "residual": float(result.residual),
           "pressure": _pressure(scene, result), "max_force": _validity(result.validity)[0]}
    with TrajectoryWriter(path, scene.radii, np.where(scene.box.periodic, scene.box.lengths, 0.0),
                          wtuple, scenario.text,
                          {"model": result.model, "kind": scenario.kind,
                           "length_unit": scenario.unit_name, "R0_in_length_unit": scenario.R0,
                           "frames_written": "final"}) as w:
        w.append(Frame(step=int(result.iterations), positions=result.positions,
                       contacts=contacts, observables=obs, restart={"step": int(result.iterations)}))
    return 1


def _pressure(scene, result):
    """Pressure (γ/R0) as ``mwsim run`` reports it (mwsim.runner.scene_pressure)."""
    from mwsim.runner import _ContactView, scene_pressure

    p = scene_pressure(scene, _ContactView(result.contacts), result.contacts.force)
    return None if p is None or not math.isfinite(p) else float(p)


def _validity(report) -> tuple[float, int]:
    """(largest f, contacts above f = 1) of the engine's ValidityReport."""
    return float(report.worst), int(report.n_above)


def _finite(v):
    if v is None:
        return None
    v = float(v)
    return v if math.isfinite(v) else None


def outcome_record(spec: PointSpec, outcome: PointOutcome) -> dict:
    """The record of a finished point (JSON-ready, no NaN): status and every output."""
    res = outcome.result
    rec = _empty_record(spec)
    rec["error"] = outcome.error
    rec["warnings"] = list(outcome.warnings)
    if res is None:
        rec["status"] = "no-solution"
        return rec
    t = res.contacts
    n = res.positions.shape[0]
    sides_f = np.concatenate([t.f_a, t.f_b[t.b >= 0]]) if len(t) else np.zeros(0)
    owner = np.concatenate([t.a, t.b[t.b >= 0]]) if len(t) else np.zeros(0, int)
    bubble_max = np.zeros(n)
    np.maximum.at(bubble_max, owner, sides_f)
    worst, above = _validity(res.validity)
    rec.update(status="ok" if res.converged else "not-converged", converged=bool(res.converged),
               reason=res.reason, residual=_finite(res.residual), iterations=int(res.iterations),
               energy=_finite(res.energy), pressure=_pressure(outcome.scene, res),
               max_force=_finite(worst),
               mean_force=_finite(sides_f.mean()) if sides_f.size else 0.0,
               contacts_above_1=above, n_contacts=int(len(t)),
               bubble_max_forces=[float(v) for v in bubble_max], frames=int(outcome.frames))
    if res.axial_length is not None:
        L = np.asarray(res.axial_length, float) * outcome.length_scale
        rec.update(axial_lengths=[float(v) for v in L], axial_length_min=float(L.min()),
                   axial_length_mean=float(L.mean()), axial_length_max=float(L.max()))
    return rec


def _empty_record(spec: PointSpec) -> dict:
    rec = {name: None for name in OUTPUT_COLUMNS}
    rec.update(key=spec.key, index=spec.index, inputs=dict(spec.overrides), status="failed",
               converged=False, axial_lengths=[], bubble_max_forces=[], attempts=1,
               scenario=spec.text, warnings=[], reason=None, frames=0)
    return rec


def _worker_name() -> str:
    try:
        from distributed import get_worker
        return get_worker().address
    except (ImportError, ValueError):
        return f"{socket.gethostname()}:pid{os.getpid()}"


def write_json_atomic(path: str, obj) -> None:
    """Write ``obj`` as JSON to ``path`` through a temporary file and os.replace."""
    tmp = f"{path}.tmp-{os.getpid()}-{uuid.uuid4().hex[:8]}"
    with open(tmp, "w") as fh:
        json.dump(obj, fh, indent=1, allow_nan=False)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def record_path(out_dir: str, key: str) -> str:
    """``DIR/points/<key>.json``: the record of point ``key``."""
    return os.path.join(out_dir, "points", f"{key}.json")


def trajectory_path(out_dir: str, key: str) -> str:
    """``DIR/points/<key>.h5``: the H5MD trajectory (or final frame) of point ``key``."""
    return os.path.join(out_dir, "points", f"{key}.h5")


def read_record(out_dir: str, key: str) -> dict | None:
    """The stored record of point ``key`` (None when absent or unreadable)."""
    try:
        with open(record_path(out_dir, key)) as fh:
            rec = json.load(fh)
    except (OSError, ValueError):
        return None
    return rec if rec.get("key") == key else None


def _point_task(spec: PointSpec, out_dir: str, mode: str, point_function=None,
                attempt: int = 1) -> dict:
    """The Dask task of one point: run it, write its files atomically, return its record.

    Never raises for a failing point: the exception is recorded (status "failed", with
    the last lines of its traceback). Returns the stored record when the point is done
    already (a task rescheduled after its worker died).
    """
    done = read_record(out_dir, spec.key)
    if done is not None and done.get("status") in DONE_STATUSES:
        return done
    from mwsim.scenes.schema import loads

    t0 = time.perf_counter()
    worker = _worker_name()
    traj = trajectory_path(out_dir, spec.key)
    tmp = f"{traj}.tmp-{os.getpid()}-{uuid.uuid4().hex[:8]}"
    try:
        os.makedirs(os.path.dirname(traj), exist_ok=True)
        scenario = spec.scenario if spec.scenario is not None else \
            loads(spec.text, source=spec.source, base_dir=spec.base_dir)
        fn = point_function or run_point
        outcome = fn(scenario, tmp if mode != "none" else None, mode)
        rec = outcome_record(spec, outcome)
        if os.path.exists(tmp):
            os.replace(tmp, traj)
            rec["trajectory"] = os.path.relpath(traj, out_dir)
    except Exception as exc:  # noqa: BLE001 - a failing point is a result, never a crash
        rec = _empty_record(spec)
        tb = traceback.format_exception(type(exc), exc, exc.__traceback__)
        rec["error"] = f"{type(exc).__name__}: {exc}"
        rec["traceback"] = "".join(tb[-3:])
        if os.path.exists(tmp):
            os.remove(tmp)
    rec.update(wall_s=time.perf_counter() - t0, worker=worker, attempts=attempt)
    try:
        write_json_atomic(record_path(out_dir, spec.key), rec)
    except OSError:             # the client writes it as well
        pass
    return rec

