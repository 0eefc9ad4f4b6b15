"""H5MD trajectories (h5py): layout, crash-safe appending, reading back, restart data.

Layout (H5MD 1.1 where it has a place for the data, documented extensions elsewhere)::

    /h5md                      attrs version = [1, 1]
      author                   attrs name
      creator                  attrs name = "mwsim", version
    /particles/bubbles
      position/{value (T,N,3), step (T,), time (T,)}     length unit R0
      radius                   (N,) time-independent, R0
      box                      attrs dimension = 3, boundary = ["periodic"|"none"] * 3
        edges/{value (T,3,3), step (T,), time (T,)}   box matrix per frame, R0: row i is
                               the edge vector of axis i; a zero row on an axis that is
                               not periodic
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
      gap (M,)                 δ = d − R_a − R_b (wall: d − R_a), R0
    /walls                     (mwsim extension) name (W,), point (W,3), normal (W,3)
    /restart                   (mwsim extension) what an exact restart needs, per frame:
      velocities (T,N,3), dt (T,), alpha (T,), n_since_negative (T,), step (T,),
      margin (T,)              contact-candidate margin of the force field (R0)
      inner_tol (T,)           tolerance of the inner solve that gave the frame's forces
    /parameters                attrs scenario (the TOML text), mwsim_version, model,
                               box_edges (3,) (the box when the file was created), ...

Frames are appended to chunked, resizable datasets and flushed one by one with HDF5's
single-writer/multiple-reader (SWMR) mode, whose ordered metadata writes keep the file
readable if the writer is killed (kill -9) mid-frame. ``/h5md`` attr ``frames`` is
written last in each frame: a frame is complete when its index is below it. A file that
was killed while open is read with ``swmr=True`` (the only way HDF5 opens it), and
:func:`truncate_copy` rewrites its complete frames into a fresh file to resume from.

Units: lengths are in R0 and forces in γR0, which no H5MD unit string names; the files
carry no ``unit`` attributes (a reader such as MDAnalysis's, which rejects a length unit
it does not know, opens them with ``convert_units=False``). ``/parameters`` attrs
``length_unit`` and ``R0_in_length_unit`` give R0 in the scenario's ``[units] length``.
Time is the relaxation step (``time`` = ``step``).

Files written with a time-independent box (``box/edges`` a (3,) dataset of periodic
lengths) still read: their box is that diagonal in every frame.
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
                   "margin": "f8", "inner_tol": "f8"}


@dataclass
class Frame:
    """One frame: positions, contacts, observables and the optimizer state to restart from.

    ``contacts``: dict of arrays with the keys of CONTACT_FIELDS (same length);
    ``observables``: energy, residual, pressure (None where undefined), max_force;
    ``restart``: velocities (N,3) and dt, alpha, n_since_negative, step;
    ``box``: (3,3) box matrix in R0, rows the edge vectors (zero row: axis not periodic);
    None writes the writer's box.
    """

    step: int
    positions: np.ndarray
    contacts: dict
    observables: dict
    restart: dict = field(default_factory=dict)
    time: float | None = None
    box: np.ndarray | None = None


def _create_box(particles, edges, chunk_frames: int) -> None:
    """The H5MD box group of *particles*: ``edges`` a time series of (3,3) box matrices.

    *edges* (3,) periodic lengths in R0, 0 on an axis that is not periodic (its boundary
    is "none" and its row of the matrix zero).
    """
    box = particles.create_group("box")
    box.attrs["dimension"] = 3
    box.attrs["boundary"] = np.array([b"periodic" if e > 0 else b"none" for e in edges])
    g = box.create_group("edges")
    g.create_dataset("value", shape=(0, 3, 3), maxshape=(None, 3, 3), dtype="f8",
                     chunks=(chunk_frames, 3, 3))
    g.create_dataset("step", shape=(0,), maxshape=(None,), dtype="i8", chunks=(chunk_frames,))
    g.create_dataset("time", shape=(0,), maxshape=(None,), dtype="f8", chunks=(chunk_frames,))


def _is_static_box(f) -> bool:
    """True for a file whose ``box/edges`` is one (3,) dataset (the box of every frame)."""
    import h5py

    return isinstance(f["particles/bubbles/box/edges"], h5py.Dataset)


def _box_edges(f) -> np.ndarray:
    """The (3,) periodic lengths (R0) the file was created with, 0 on open axes."""
    if _is_static_box(f):
        return f["particles/bubbles/box/edges"][()]
    if "box_edges" in f["parameters"].attrs:
        return np.asarray(f["parameters"].attrs["box_edges"], dtype=float)
    value = f["particles/bubbles/box/edges/value"]        # a file from another H5MD writer
    return np.diag(value[0]) if value.shape[0] else np.zeros(3)


def _frame_box(f, i: int) -> np.ndarray:
    """Frame *i*'s (3,3) box matrix in R0 (rows the edge vectors)."""
    if _is_static_box(f):
        return np.diag(f["particles/bubbles/box/edges"][()])
    return f["particles/bubbles/box/edges/value"][i]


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
        edges = np.asarray(box_edges, dtype=float).reshape(3)
        self.box_matrix = np.diag(edges)
        _create_box(p, edges, cf)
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
        par = f.create_group("parameters")
        par.attrs["scenario"] = scenario_text
        par.attrs["mwsim_version"] = __version__
        par.attrs["box_edges"] = edges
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
        edges = f["particles/bubbles/box/edges"]
        box = self.box_matrix if frame.box is None else frame.box
        self._append(edges["value"], np.asarray(box, dtype=float).reshape(3, 3))
        self._append(edges["step"], frame.step)
        self._append(edges["time"], t)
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
        for name, dt in RESTART_SCALARS.items():
            default = frame.step if name == "step" else 0
            self._append(r[name], np.asarray(frame.restart.get(name, default), dtype=dt))
        self.frames += 1
        f["h5md"].attrs["frames"] = self.frames
        f.flush()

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
    lengths = [f["particles/bubbles/position/value"].shape[0], f["contacts/count"].shape[0],
               f["restart/step"].shape[0]]
    if not _is_static_box(f):
        lengths.append(f["particles/bubbles/box/edges/value"].shape[0])
    return min(n, *lengths)


def read_frame(path, index: int = -1) -> Frame:
    """Frame ``index`` (negative: from the end) of the complete frames of a trajectory.

    Positions and box in R0, forces in γR0 (see the layout above).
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
        return Frame(step=step, positions=pos, contacts=contacts, observables=obs,
                     restart=restart, time=float(f["particles/bubbles/position/time"][i]),
                     box=_frame_box(f, i))


def _attr_value(v):
    """An HDF5 attribute as a Python value: scalars as numbers, arrays as lists."""
    if isinstance(v, np.ndarray) and v.size != 1:
        return v.tolist()
    return v.item() if hasattr(v, "item") else v


def read_static(path) -> dict:
    """Time-independent content as a dict: radii and box edges (R0), walls,
    scenario text, parameters, number of complete frames, creator."""
    with _open_read(path) as f:
        w = f["walls"]
        return {
            "radii": f["particles/bubbles/radius"][()],
            "box_edges": _box_edges(f),
            "boundary": [b.decode() for b in f["particles/bubbles/box"].attrs["boundary"]],
            "walls": ([s.decode() for s in w["name"][()]], w["point"][()], w["normal"][()]),
            "scenario": str(f["parameters"].attrs.get("scenario", "")),
            "parameters": {k: _attr_value(v) for k, v in f["parameters"].attrs.items()
                           if k not in ("scenario", "box_edges")},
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
