"""H5MD trajectories (h5py): layout, crash-safe appending, reading back, restart data.

Layout (H5MD 1.1 where it has a place for the data, documented extensions elsewhere)::

    /h5md                      attrs version = [1, 1]
      author                   attrs name
      creator                  attrs name = "mwsim", version
    /particles/bubbles
      position/{value (T,N,3), step (T,), time (T,)}     scene length unit (R0 or [units])
      radius                   (N,) time-independent
      box                      attrs dimension = 3, boundary = ["periodic"|"none"] * 3
        edges                  (3,) periodic lengths; 0 on an axis that is not periodic
    /observables/<name>/{value (T,), step, time}   energy (γR0²), residual (γR0),
                               pressure (γ/R0; 0 with attr valid = 0 where undefined),
                               max_force (dimensionless f)
    /contacts                  (mwsim extension) every contact of every frame, flattened:
      start (T,), count (T,)   frame t's contacts are rows start[t]:start[t]+count[t] of
      a, b (M,)                bubble ids (b = -1 for a wall contact)
      wall (M,)                wall index into /walls/name, or -1
      shift (M,3)              periodic image of b: partner at position[b] + shift·edges
      force (M,)               contact force in γR0
      x_a, x_b (M,)            contact displacement on each side (units of that bubble's R)
      gap (M,)                 δ = d − R_a − R_b (wall: d − R_a), scene length unit
    /walls                     (mwsim extension) name (W,), point (W,3), normal (W,3)
    /restart                   (mwsim extension) what an exact restart needs, per frame:
      kind (T,)                0 FIRE, 1 L-BFGS, -1 none (the final frame)
      velocities (T,N,3), dt (T,), alpha (T,), n_since_negative (T,), step (T,)   FIRE
      margin (T,)              contact-candidate margin after the frame's evaluation (R0)
      inner_tol (T,)           tolerance of the inner solve that gave the frame's forces
      ff_* (T,), nl_* (T,)     the force field's state before the frame's evaluation:
                               ff_flags (which arrays are present: 1 gaps, 2 reach,
                               4 source, 8 origin), ff_margin, ff_last_residual,
                               ff_next_tol (NaN: none), ff_source_{size,generation,builds},
                               nl_cutoff, nl_builds, nl_generation
      lbfgs_* (T,)             the L-BFGS state: lbfgs_count, lbfgs_head, lbfgs_steps (in
                               a FIRE frame: the L-BFGS steps before FIRE took over),
                               lbfgs_best, lbfgs_best_step, lbfgs_low_energy (NaN: none),
                               lbfgs_low_step, lbfgs_cap_scale, lbfgs_cap_until, counters
      arrays/<name> (flat)     one run per frame, lengths in array_count (T, K) (attr
                               names: the K names in order): ff_keys, ff_forces, ff_gaps,
                               ff_source (previous contact table), ff_reach (N,),
                               nl_origin (N·3, as position), lbfgs_s, lbfgs_y (m·3N float32),
                               lbfgs_rho (m,)
    /parameters                attrs scenario (the TOML text), mwsim_version, model, ...

Frames are appended to chunked, resizable datasets and flushed one by one with HDF5's
single-writer/multiple-reader (SWMR) mode, whose ordered metadata writes keep the file
readable if the writer is killed (kill -9) mid-frame. ``/h5md`` attr ``frames`` is
written last in each frame: a frame is complete when its index is below it. A file that
was killed while open is read with ``swmr=True`` (the only way HDF5 opens it), and
:func:`truncate_copy` rewrites its complete frames into a fresh file to resume from.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np

H5MD_VERSION = (1, 1)
CONTACT_FIELDS = {"a": ("i8", ()), "b": ("i8", ()), "wall": ("i8", ()), "shift": ("i8", (3,)),
                  "force": ("f8", ()), "x_a": ("f8", ()), "x_b": ("f8", ()), "gap": ("f8", ())}
OBSERVABLES = ("energy", "residual", "pressure", "max_force")
RESTART_SCALARS = {"dt": "f8", "alpha": "f8", "n_since_negative": "i8", "step": "i8",
                   "margin": "f8", "inner_tol": "f8",
                   # which stage the frame restarts (RESTART_KINDS), the force field's and
                   # the L-BFGS state (mwsim.engine.forcefield.ForceFieldState,
                   # mwsim.engine.lbfgs.LbfgsState: ``as_record``)
                   "kind": "i8",
                   "ff_flags": "i8", "ff_margin": "f8", "ff_last_residual": "f8",
                   "ff_next_tol": "f8", "ff_source_size": "i8", "ff_source_generation": "i8",
                   "ff_source_builds": "i8", "nl_cutoff": "f8", "nl_builds": "i8",
                   "nl_generation": "i8",
                   "lbfgs_count": "i8", "lbfgs_head": "i8", "lbfgs_steps": "i8",
                   "lbfgs_best": "f8", "lbfgs_best_step": "i8", "lbfgs_low_energy": "f8",
                   "lbfgs_low_step": "i8", "lbfgs_cap_scale": "f8", "lbfgs_cap_until": "i8",
                   "lbfgs_resets": "i8", "lbfgs_recoveries": "i8", "lbfgs_evaluations": "i8",
                   "lbfgs_precon_iterations": "i8"}
#: restart arrays of varying length, one flat run per frame (lengths in restart/array_count)
RESTART_ARRAYS = {"ff_keys": "i8", "ff_forces": "f8", "ff_gaps": "f8", "ff_source": "i8",
                  "ff_reach": "f8", "nl_origin": "f8", "lbfgs_s": "f4", "lbfgs_y": "f4",
                  "lbfgs_rho": "f8"}
#: restart/kind: a FIRE state, an L-BFGS state, or none (the final frame: restart from an
#: earlier one)
RESTART_KINDS = {"fire": 0, "lbfgs": 1, "none": -1}


@dataclass
class Frame:
    """One frame: positions, contacts, observables and the optimizer state to restart from.

    ``contacts``: dict of arrays with the keys of CONTACT_FIELDS (same length);
    ``observables``: energy, residual, pressure (None where undefined), max_force;
    ``restart``: velocities (N,3), the RESTART_SCALARS and the RESTART_ARRAYS (flat;
    a name missing or None is written as 0 or empty; read back as None from a file
    without it).
    """

    step: int
    positions: np.ndarray
    contacts: dict
    observables: dict
    restart: dict = field(default_factory=dict)
    time: float | None = None


def _open_read(path):
    import h5py

    try:
        return h5py.File(path, "r", swmr=True, libver="latest")
    except OSError:
        return h5py.File(path, "r")


class TrajectoryWriter:
    """Create an H5MD file and append frames to it (crash-safe, see module doc).

    Parameters: ``radii`` (N,), ``box_edges`` (3,) with 0 for non-periodic axes, ``walls``
    as (names, points (W,3), normals (W,3)), ``scenario_text`` stored under /parameters,
    ``parameters`` extra attributes (str, numbers).
    """

    def __init__(self, path, radii, box_edges, walls=((), np.zeros((0, 3)), np.zeros((0, 3))),
                 scenario_text: str = "", parameters: dict | None = None,
                 author: str | None = None, chunk_frames: int = 16):
        import h5py

        from mwsim import __version__

        self.path = os.fspath(path)
        radii = np.asarray(radii, dtype=float)
        n = radii.shape[0]
        self.n = n
        f = h5py.File(self.path, "w", libver="latest")
        self.f = f
        h = f.create_group("h5md")
        h.attrs["version"] = np.array(H5MD_VERSION, dtype="i4")
        h.attrs["frames"] = 0
        h.create_group("author").attrs["name"] = author or os.environ.get("USER", "mwsim user")
        cr = h.create_group("creator")
        cr.attrs["name"] = "mwsim"
        cr.attrs["version"] = __version__
        p = f.create_group("particles/bubbles")
        pos = p.create_group("position")
        cf = max(1, chunk_frames)
        pos.create_dataset("value", shape=(0, n, 3), maxshape=(None, n, 3), dtype="f8",
                           chunks=(1, max(n, 1), 3))
        pos.create_dataset("step", shape=(0,), maxshape=(None,), dtype="i8", chunks=(cf,))
        pos.create_dataset("time", shape=(0,), maxshape=(None,), dtype="f8", chunks=(cf,))
        p.create_dataset("radius", data=radii)
        box = p.create_group("box")
        edges = np.asarray(box_edges, dtype=float)
        box.attrs["dimension"] = 3
        box.attrs["boundary"] = np.array([b"periodic" if e > 0 else b"none" for e in edges])
        box.create_dataset("edges", data=edges)
        obs = f.create_group("observables")
        for name in OBSERVABLES:
            g = obs.create_group(name)
            g.create_dataset("value", shape=(0,), maxshape=(None,), dtype="f8", chunks=(cf,))
            g.create_dataset("valid", shape=(0,), maxshape=(None,), dtype="i1", chunks=(cf,))
            g.create_dataset("step", shape=(0,), maxshape=(None,), dtype="i8", chunks=(cf,))
            g.create_dataset("time", shape=(0,), maxshape=(None,), dtype="f8", chunks=(cf,))
        c = f.create_group("contacts")
        c.attrs["doc"] = "frame t: rows start[t]:start[t]+count[t]; b = -1 and wall >= 0 for walls"
        for name in ("start", "count"):
            c.create_dataset(name, shape=(0,), maxshape=(None,), dtype="i8", chunks=(cf,))
        for name, (dt, tail) in CONTACT_FIELDS.items():
            c.create_dataset(name, shape=(0, *tail), maxshape=(None, *tail), dtype=dt,
                             chunks=(4096, *tail))
        names, points, normals = walls
        w = f.create_group("walls")
        w.create_dataset("name", data=np.array([s.encode() for s in names], dtype="S64"))
        w.create_dataset("point", data=np.asarray(points, dtype=float).reshape(-1, 3))
        w.create_dataset("normal", data=np.asarray(normals, dtype=float).reshape(-1, 3))
        r = f.create_group("restart")
        r.create_dataset("velocities", shape=(0, n, 3), maxshape=(None, n, 3), dtype="f8",
                         chunks=(1, max(n, 1), 3))
        for name, dt in RESTART_SCALARS.items():
            r.create_dataset(name, shape=(0,), maxshape=(None,), dtype=dt, chunks=(cf,))
        arrays = r.create_group("arrays")
        for name, dt in RESTART_ARRAYS.items():
            arrays.create_dataset(name, shape=(0,), maxshape=(None,), dtype=dt,
                                  chunks=(65536,))
        counts = r.create_dataset("array_count", shape=(0, len(RESTART_ARRAYS)),
                                  maxshape=(None, len(RESTART_ARRAYS)), dtype="i8",
                                  chunks=(cf, len(RESTART_ARRAYS)))
        counts.attrs["names"] = np.array([k.encode() for k in RESTART_ARRAYS])
        par = f.create_group("parameters")
        par.attrs["scenario"] = scenario_text
        par.attrs["mwsim_version"] = __version__
        for k, v in (parameters or {}).items():
            par.attrs[k] = v
        f.swmr_mode = True
        self.frames = 0
        self.contact_rows = 0

    @staticmethod
    def _append(ds, value):
        k = ds.shape[0]
        value = np.asarray(value)
        m = 1 if value.ndim == len(ds.shape) - 1 else value.shape[0]
        ds.resize((k + m, *ds.shape[1:]))
        ds[k:k + m] = value
        ds.flush()

    def append(self, frame: Frame) -> None:
        """Write one frame and flush it; the frame counts once ``/h5md`` frames is updated."""
        f = self.f
        t = float(frame.step if frame.time is None else frame.time)
        pos = np.asarray(frame.positions, dtype=float).reshape(self.n, 3)
        self._append(f["particles/bubbles/position/value"], pos)
        self._append(f["particles/bubbles/position/step"], frame.step)
        self._append(f["particles/bubbles/position/time"], t)
        for name in OBSERVABLES:
            v = frame.observables.get(name)
            g = f["observables"][name]
            ok = v is not None and np.isfinite(v)
            self._append(g["value"], float(v) if ok else 0.0)
            self._append(g["valid"], 1 if ok else 0)
            self._append(g["step"], frame.step)
            self._append(g["time"], t)
        c = f["contacts"]
        m = len(frame.contacts["a"]) if frame.contacts else 0
        for name, (dt, tail) in CONTACT_FIELDS.items():
            vals = np.asarray(frame.contacts[name] if m else np.zeros((0, *tail)), dtype=dt)
            vals = vals.reshape(m, *tail)
            ds = c[name]
            ds.resize((self.contact_rows + m, *tail))
            ds[self.contact_rows:self.contact_rows + m] = vals
            ds.flush()
        self._append(c["start"], self.contact_rows)
        self._append(c["count"], m)
        self.contact_rows += m
        r = f["restart"]
        vel = frame.restart.get("velocities")
        self._append(r["velocities"], np.zeros((self.n, 3)) if vel is None else
                     np.asarray(vel, dtype=float).reshape(self.n, 3))
        self._append_restart_arrays(r, frame.restart)
        for name, dt in RESTART_SCALARS.items():
            value = frame.restart.get(name)
            if value is None:
                value = frame.step if name == "step" else 0
                if name == "kind":      # a frame without a stage's state is no restart
                    value = RESTART_KINDS["fire" if vel is not None else "none"]
            self._append(r[name], np.asarray(value, dtype=dt))
        self.frames += 1
        f["h5md"].attrs["frames"] = self.frames
        f.flush()

    def _append_restart_arrays(self, r, restart: dict) -> None:
        """The frame's RESTART_ARRAYS, each appended flat, then their lengths (one row)."""
        counts = []
        for name, dt in RESTART_ARRAYS.items():
            value = restart.get(name)
            vals = np.zeros(0, dt) if value is None else np.asarray(value, dtype=dt).ravel()
            ds = r["arrays"][name]
            k = ds.shape[0]
            ds.resize((k + vals.shape[0],))
            ds[k:] = vals
            ds.flush()
            counts.append(vals.shape[0])
        self._append(r["array_count"], np.asarray(counts, np.int64))

    def close(self):
        """Close the file (the frames already appended stay complete); idempotent."""
        if self.f:
            self.f.close()
            self.f = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def complete_frames(f) -> int:
    """Number of complete frames of an open file (written last in each frame)."""
    n = int(f["h5md"].attrs.get("frames", 0))
    # a crash can leave a dataset longer than the counter but never shorter
    return min(n, f["particles/bubbles/position/value"].shape[0], f["contacts/count"].shape[0],
               f["restart/step"].shape[0])


def read_frame(path, index: int = -1) -> Frame:
    """Frame ``index`` (negative: from the end) of the complete frames of a trajectory.

    Positions in the scene's length unit, forces in γR0 (see the layout above).
    """
    with _open_read(path) as f:
        n = complete_frames(f)
        if n == 0:
            raise ValueError(f"{path}: no complete frame")
        i = index if index >= 0 else n + index
        if not 0 <= i < n:
            raise IndexError(f"{path}: frame {index} out of range (0..{n - 1})")
        pos = f["particles/bubbles/position/value"][i]
        step = int(f["particles/bubbles/position/step"][i])
        c = f["contacts"]
        s0, m = int(c["start"][i]), int(c["count"][i])
        contacts = {k: c[k][s0:s0 + m] for k in CONTACT_FIELDS}
        obs = {}
        for name in OBSERVABLES:
            g = f["observables"][name]
            obs[name] = float(g["value"][i]) if g["valid"][i] else None
        r = f["restart"]
        restart = {"velocities": r["velocities"][i]}
        restart.update({k: (r[k][i].item() if k in r else None) for k in RESTART_SCALARS})
        restart.update(_restart_arrays(r, i))
        return Frame(step=step, positions=pos, contacts=contacts, observables=obs,
                     restart=restart, time=float(f["particles/bubbles/position/time"][i]))


def _restart_arrays(r, i: int) -> dict:
    """Frame ``i``'s RESTART_ARRAYS (flat; None for a name the file does not hold)."""
    out = dict.fromkeys(RESTART_ARRAYS)
    if "array_count" not in r:
        return out
    names = [n.decode() for n in r["array_count"].attrs["names"]]
    counts = r["array_count"][:i + 1]
    starts = counts[:i].sum(axis=0)
    for k, name in enumerate(names):
        if name in out:
            s0 = int(starts[k])
            out[name] = r["arrays"][name][s0:s0 + int(counts[i, k])]
    return out


def last_restart_frame(path) -> int:
    """Index of the last complete frame that holds a restart state (RESTART_KINDS: not
    "none"); -1 when there is none. Files without ``restart/kind``: the last frame."""
    with _open_read(path) as f:
        n = complete_frames(f)
        if "kind" not in f["restart"]:
            return n - 1
        kinds = f["restart/kind"][:n]
        ok = np.flatnonzero(kinds != RESTART_KINDS["none"])
        return int(ok[-1]) if ok.size else -1


def read_static(path) -> dict:
    """Time-independent content as a dict: radii and box edges (scene length unit), walls,
    scenario text, parameters, number of complete frames, creator."""
    with _open_read(path) as f:
        w = f["walls"]
        return {
            "radii": f["particles/bubbles/radius"][()],
            "box_edges": f["particles/bubbles/box/edges"][()],
            "boundary": [b.decode() for b in f["particles/bubbles/box"].attrs["boundary"]],
            "walls": ([s.decode() for s in w["name"][()]], w["point"][()], w["normal"][()]),
            "scenario": str(f["parameters"].attrs.get("scenario", "")),
            "parameters": {k: (v.item() if hasattr(v, "item") else v)
                           for k, v in f["parameters"].attrs.items() if k != "scenario"},
            "frames": complete_frames(f),
            "creator": dict(f["h5md/creator"].attrs),
        }


def truncate_copy(path, frames: int | None = None) -> "TrajectoryWriter":
    """Rewrite the first ``frames`` complete frames of ``path`` into a fresh file at ``path``.

    Returns a writer positioned after them, ready to append (used by ``mwsim run --resume``,
    since HDF5 cannot reopen a file whose writer was killed for writing).
    """
    static = read_static(path)
    n = static["frames"] if frames is None else min(frames, static["frames"])
    kept = [read_frame(path, i) for i in range(n)]
    tmp = os.fspath(path) + ".resume-tmp"
    w = TrajectoryWriter(tmp, static["radii"], static["box_edges"], static["walls"],
                         static["scenario"], static["parameters"])
    for fr in kept:
        w.append(fr)
    w.close()
    os.replace(tmp, path)
    import h5py

    w.f = h5py.File(path, "r+", libver="latest")
    w.f.swmr_mode = True
    w.path = os.fspath(path)
    return w


def summarize(path) -> dict:
    """What ``mwsim info`` prints, as a dict: sizes, frames, box, walls, last observables.

    Observables in their units of the layout above (energy γR0², residual γR0, pressure γ/R0).
    """
    static = read_static(path)
    out = {"file": os.fspath(path), "creator": f"{static['creator'].get('name')} "
                                                f"{static['creator'].get('version')}",
           "bubbles": int(static["radii"].shape[0]), "frames": static["frames"],
           "boundary": static["boundary"], "box_edges": static["box_edges"].tolist(),
           "walls": static["walls"][0], "parameters": static["parameters"]}
    if static["frames"]:
        last = read_frame(path, -1)
        out["last_step"] = last.step
        out["last_observables"] = last.observables
        out["contacts_in_last_frame"] = int(len(last.contacts["a"]))
    return out
