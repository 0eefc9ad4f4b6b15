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
                               the edge vector of axis i (a tilted box: rows (Lx,0,0),
                               (xy,Ly,0), (xz,yz,Lz)); a zero row on an axis that is
                               not periodic
    /observables/<name>/{value (T,), step, time}   energy (γR0²), residual (γR0),
                               pressure (γ/R0; 0 with attr valid = 0 where undefined),
                               max_force (dimensionless f)
    /observables/states        (protocol runs) one row per protocol state, attr states (the
                               number of complete rows, written last in each row):
      <name>/{value (S,), step (S,), time (S,)}   STATE_OBSERVABLES: gas_fraction,
                               pressure (γ/R0), z, z_nonrattler, rattler_fraction,
                               max_force, margin, converged (1 or 0; NaN where
                               undefined, and converged NaN in files written before
                               it was stored); step = time = the state's index in the
                               protocol
      force_histogram/{value (S,B), step, time, edges (B+1,)}   counts of F/⟨F⟩ per
                               bin, and the bin edges (time-independent; inside the
                               element group, where H5MD readers such as MDAnalysis's,
                               which read every member of /observables/states as an
                               element, leave it)
    /contacts                  (mwsim extension) every contact of every frame, flattened:
      start (T,), count (T,)   frame t's contacts are rows start[t]:start[t]+count[t] of
      a, b (M,)                bubble ids (b = -1 for a wall contact)
      wall (M,)                wall index into /walls/name, or -1
      shift (M,3)              periodic image of b: partner at position[b] + shift·edges
      force (M,)               contact force in γR0
      x_a, x_b (M,)            contact displacement on each side (units of that bubble's R)
      gap (M,)                 δ = d − R_a − R_b (wall: d − R_a), R0
    /walls                     (mwsim extension) name (W,), point (W,3), normal (W,3)
    /series                    (mwsim extension; a flow run) one row per sample between
                               frames, the samples its time averages are made of:
      start (T,), count (T,)   frame t's samples are rows start[t]:start[t]+count[t] (those
                               taken after frame t−1, up to and including frame t's own)
      rate_index (M,)          the shear rate the sample belongs to ([protocol] shear_rate,
                               counted from 0)
      step (M,)                accepted steps since the run began
      time (M,)                time since that rate began (τ)
      stress (M,3,3)           contact stress σ (γ/R0, tension positive)
      z (M,)                   coordination 2 × loaded bubble–bubble contacts / N
    /restart                   (mwsim extension) what an exact restart needs, per frame:
      kind (T,)                0 FIRE, 1 L-BFGS, 2 dynamics, -1 none (the final frame
                               of a relaxation, the first of a [dynamics] run)
      velocities (T,N,3), dt (T,), alpha (T,), n_since_negative (T,), step (T,)   FIRE;
                               in a dynamics frame dt is the integrator's next step (τ)
      rejected_steps (T,)      dynamics: the steps rejected up to the frame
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
                               lbfgs_low_step, lbfgs_cap_scale, lbfgs_cap_until, counters,
                               lbfgs_preconditioned (1: the preconditioned stage after
                               a stall)
      arrays/<name> (flat)     one run per frame, lengths in array_count (T, K) (attr
                               names: the K names in order): ff_keys, ff_forces, ff_gaps,
                               ff_source (previous contact table), ff_reach (N,),
                               nl_origin (N·3, as position), lbfgs_s, lbfgs_y (m·3N float32),
                               lbfgs_rho (m,)
    /parameters                attrs scenario (the TOML text), mwsim_version, model,
                               box_edges (3,) (the box when the file was created), ...

Frames are appended to chunked, resizable datasets and flushed frame by frame with HDF5's
single-writer/multiple-reader (SWMR) mode, whose ordered metadata writes keep the file
readable if the writer is killed (kill -9) mid-frame. ``/h5md`` attr ``frames`` is
written last in each frame: a frame is complete when its index is below it. A file that
was killed while open is read with ``swmr=True`` (the only way HDF5 opens it), and
:func:`truncate_copy` rewrites its complete frames into a fresh file to resume from.

Units: lengths are in R0 and forces in γR0, which no H5MD unit string names; the files
carry no ``unit`` attributes (a reader such as MDAnalysis's, which rejects a length unit
it does not know, opens them with ``convert_units=False``). ``/parameters`` attrs
``length_unit`` and ``R0_in_length_unit`` give R0 in the scenario's ``[units] length``.
Time is the relaxation step (``time`` = ``step``); in a ``[dynamics]`` run (mwsim.dynamics)
it is t in τ = ηR0/γ (``/parameters`` attrs ``time_unit``, ``time_unit_definition``) and
``step`` the accepted integration step.

Files written with a time-independent box (``box/edges`` a (3,) dataset of periodic
lengths) still read: their box is that diagonal in every frame.
One writer per file: a writer holds ``<path>.lock`` (:class:`TrajectoryLock`, the pid and
host of its process, created atomically) from before it opens the file until it closes
it, so a second writer is refused (:class:`TrajectoryLockedError`) instead of mixing one
run's ``/parameters`` with another's frames. A lock left by a process that no longer runs
on this host (kill -9) is taken over, with a note. A frame whose writing fails (full
disk, I/O error) raises :class:`TrajectoryWriteError`: the writer lets go of the file
without writing anything more, so the frames completed before stay readable and
resumable, as after kill -9.
"""

from __future__ import annotations

import contextlib
import errno as _errno
import io
import os
import re
import socket
import sys
import threading
from dataclasses import dataclass, field

import numpy as np

from mwsim.errors import InputError, MwsimError

H5MD_VERSION = (1, 1)
CONTACT_FIELDS = {"a": ("i8", ()), "b": ("i8", ()), "wall": ("i8", ()), "shift": ("i8", (3,)),
                  "force": ("f8", ()), "x_a": ("f8", ()), "x_b": ("f8", ()), "gap": ("f8", ())}
OBSERVABLES = ("energy", "residual", "pressure", "max_force")
#: the per-sample rows of /series (a flow run): name → (dtype, shape of one row)
SERIES_FIELDS = {"rate_index": ("i8", ()), "step": ("i8", ()), "time": ("f8", ()),
                 "stress": ("f8", (3, 3)), "z": ("f8", ())}
#: the scalar observables of a protocol state, one row per state under /observables/states
#: (gas fraction φ, Π in γ/R0, coordinations z, rattler fraction, largest f, validity
#: margin, 1 where the state's relaxation converged and 0 where it did not)
STATE_OBSERVABLES = ("gas_fraction", "pressure", "z", "z_nonrattler", "rattler_fraction",
                     "max_force", "margin", "converged")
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
                   "lbfgs_precon_iterations": "i8", "lbfgs_preconditioned": "i8",
                   # a [dynamics] frame (mwsim.dynamics.run): the rejected steps so far
                   "rejected_steps": "i8"}
#: restart arrays of varying length, one flat run per frame (lengths in restart/array_count)
RESTART_ARRAYS = {"ff_keys": "i8", "ff_forces": "f8", "ff_gaps": "f8", "ff_source": "i8",
                  "ff_reach": "f8", "nl_origin": "f8", "lbfgs_s": "f4", "lbfgs_y": "f4",
                  "lbfgs_rho": "f8"}
#: restart/kind: a FIRE state, an L-BFGS state, the integrator's state of a [dynamics] run
#: (time, next step, step counts), or none (the final frame: restart from an earlier one)
RESTART_KINDS = {"fire": 0, "lbfgs": 1, "dynamics": 2, "none": -1}


@dataclass
class Frame:
    """One frame: positions, contacts, observables and the optimizer state to restart from.

    ``contacts``: dict of arrays with the keys of CONTACT_FIELDS (same length);
    ``observables``: energy, residual, pressure (None where undefined), max_force;
    ``restart``: velocities (N,3), the RESTART_SCALARS and the RESTART_ARRAYS (flat;
    a name missing or None is written as 0 or empty; read back as None from a file
    without it).
    ``box``: (3,3) box matrix in R0, rows the edge vectors (zero row: axis not periodic),
    tilt included (:attr:`mwsim.geometry.Box.edges`; :func:`frame_box` reads it back as a
    Box); None writes the writer's box.
    ``series``: the /series rows of the frame (a dict of arrays with the keys of
    SERIES_FIELDS, one length), for a writer created with ``series=True``; None: no rows.
    """

    step: int
    positions: np.ndarray
    contacts: dict
    observables: dict
    restart: dict = field(default_factory=dict)
    time: float | None = None
    box: np.ndarray | None = None
    series: dict | None = None


def _box_matrix(box) -> np.ndarray:
    """The (3,3) box matrix (R0, rows the edge vectors a, b, c, tilt included) of a
    :class:`mwsim.geometry.Box`, a (3,3) matrix or (3,) periodic lengths (0: open axis)."""
    if hasattr(box, "edges"):
        return np.array(box.edges, dtype=float)
    arr = np.asarray(box, dtype=float)
    return arr.reshape(3, 3).copy() if arr.size == 9 else np.diag(arr.reshape(3))


def frame_box(frame: "Frame"):
    """The :class:`mwsim.geometry.Box` of a frame read back (tilt included): its (3,3) box
    matrix, rows a = (Lx,0,0), b = (xy,Ly,0), c = (xz,yz,Lz), a zero row on an open axis."""
    from mwsim.geometry.box import Box
    return Box.from_edges(frame.box)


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


class TrajectoryLockedError(InputError):
    """The trajectory is being written by another process (named in the message)."""


class TrajectoryWriteError(MwsimError, OSError):
    """A frame could not be written; ``frames`` complete frames of ``path`` are kept.

    ``reason``: the system's words for the failure (e.g. "No space left on device").
    ``unclosed``: HDF5 could not close the file (it holds chunks it cannot write, e.g. on
    a full disk). The file on disk is complete up to ``frames`` (flushed frame by frame),
    but HDF5 retries the close when the process ends and may crash there: a process that
    sees ``unclosed`` should leave with ``os._exit`` (the ``mwsim`` command does).
    """

    def __init__(self, message: str, path: str, frames: int, unclosed: bool = False,
                 reason: str = ""):
        super().__init__(message)
        self.path = path
        self.frames = frames
        self.unclosed = unclosed
        self.reason = reason


def _pid_running(pid: int) -> bool:
    """Whether process ``pid`` exists on this host (signal 0 probes without signalling)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


class TrajectoryLock:
    """``<path>.lock``: one writer per trajectory, across processes and hosts.

    The lock file is created with O_CREAT|O_EXCL (atomic on local and NFSv3+ file
    systems) and holds ``pid host``. :meth:`acquire` raises TrajectoryLockedError naming
    the holder; a lock whose holder no longer runs on this host is taken over and
    :attr:`note` says so. :meth:`release` removes the file if it is still this lock's.
    """

    def __init__(self, path):
        self.path = os.fspath(path)
        self.lock_path = self.path + ".lock"
        self.token = f"{os.getpid()} {socket.gethostname()}\n"
        self.held = False
        self.note = None

    def _create(self) -> bool:
        try:
            fd = os.open(self.lock_path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            return False
        except OSError as exc:
            raise InputError(f"cannot create the lock {self.lock_path!r} of trajectory "
                             f"{self.path!r}: {exc.strerror}") from None
        with os.fdopen(fd, "w") as fh:
            fh.write(self.token)
        return True

    def _holder(self):
        """(pid, host) written in the lock file, or None when it cannot be read."""
        try:
            with open(self.lock_path) as fh:
                pid, host = fh.read().split()
            return int(pid), host
        except (OSError, ValueError):
            return None

    def acquire(self) -> "TrajectoryLock":
        """Take the lock (see the class docstring); returns self."""
        if self._create():
            self.held = True
            return self
        holder = self._holder()
        if holder is not None and holder[1] == socket.gethostname() \
                and not _pid_running(holder[0]):
            # remove the stale lock only if it is still that one (another process may have
            # taken it over meanwhile), then create ours exclusively as for a free lock
            if self._holder() == holder:
                try:
                    os.unlink(self.lock_path)
                except FileNotFoundError:
                    pass
            if self._create():
                self.held = True
                self.note = (f"took over the lock {self.lock_path} of process {holder[0]} "
                             f"on {holder[1]}, which no longer runs")
                return self
            holder = self._holder()
        who = (f"process {holder[0]} on host {holder[1]}" if holder is not None
               else "another process")
        raise TrajectoryLockedError(
            f"trajectory {self.path!r} is being written by {who} (lock {self.lock_path}); "
            f"wait for it to end or write to another file (remove the lock if that "
            f"process is gone)")

    def release(self) -> None:
        """Remove the lock file if this lock holds it; idempotent."""
        if not self.held:
            return
        self.held = False
        try:
            with open(self.lock_path) as fh:
                mine = fh.read() == self.token
            if mine:
                os.unlink(self.lock_path)
        except OSError:
            pass

    def __enter__(self):
        return self.acquire()

    def __exit__(self, *exc):
        self.release()


def _io_reason(exc: BaseException) -> str:
    """A short reason of an h5py write error (its errno's text), e.g. 'No space left'."""
    code = exc.errno if isinstance(exc, OSError) and exc.errno else None
    m = re.search(r"errno = (\d+)", str(exc))
    if code is None and m:
        code = int(m.group(1))
    if code is not None:
        return f"{os.strerror(code)} [errno {_errno.errorcode.get(code, code)}]"
    return str(exc).split("\n")[0]


_STDERR_SWAP = threading.RLock()


@contextlib.contextmanager
def _quiet_h5py_dealloc():
    """Hold back h5py's reports of objects it fails to free (their chunks cannot be
    written, e.g. on a full disk), which Cython prints on sys.stderr and passes to
    sys.unraisablehook. Yields a list: set its first item to True to drop what was held
    back (a TrajectoryWriteError says what happened); otherwise it is printed. Writers
    in several threads take turns here (h5py serialises their writes anyway)."""
    with _STDERR_SWAP:
        previous_hook, previous_err = sys.unraisablehook, sys.stderr
        held, drop = [], [False]

        def hook(unraisable):
            held.append(unraisable)
        sys.unraisablehook = hook
        sys.stderr = io.StringIO()
        try:
            yield drop
        finally:
            text, sys.stderr = sys.stderr.getvalue(), previous_err
            sys.unraisablehook = previous_hook
            if not drop[0]:
                sys.stderr.write(text)
                for u in held:
                    previous_hook(u)


def _open_read(path):
    import h5py

    try:
        return h5py.File(path, "r", swmr=True, libver="latest")
    except OSError:
        return h5py.File(path, "r")


class TrajectoryWriter:
    """Create an H5MD file and append frames to it (crash-safe, see module doc).

    Parameters: ``radii`` (N,), ``box_edges`` (3,) with 0 for non-periodic axes, or the
    (3,3) box matrix or a Box (a tilted box: its edge matrix, every frame's default), ``walls``
    as (names, points (W,3), normals (W,3)), ``scenario_text`` stored under /parameters,
    ``parameters`` extra attributes (str, numbers). ``lock``: True takes ``<path>.lock``
    (:class:`TrajectoryLock`) before the file is opened, a held TrajectoryLock is taken
    over, False writes without one; the lock is released by :meth:`close`.
    ``histogram_edges``: the force-histogram bin edges of a protocol run; when given, the
    file holds /observables/states, appended by :meth:`append_state`. ``series``: the file
    holds /series, each frame's :attr:`Frame.series` rows appended with it.
    """

    def __init__(self, path, radii, box_edges, walls=((), np.zeros((0, 3)), np.zeros((0, 3))),
                 scenario_text: str = "", parameters: dict | None = None,
                 author: str | None = None, chunk_frames: int = 16, lock=True,
                 histogram_edges=None, series: bool = False):
        self.path = os.fspath(path)
        self.series = bool(series)
        self.histogram_edges = None if histogram_edges is None else \
            np.asarray(histogram_edges, dtype=float).ravel()
        self.f = None
        self._handles = {}      # path → (dataset id, dtype): :meth:`_dataset`
        self.frames = 0
        self.lock = TrajectoryLock(self.path).acquire() if lock is True else (lock or None)
        try:
            with _quiet_h5py_dealloc() as drop:
                try:
                    self._create(radii, box_edges, walls, scenario_text, parameters, author,
                                 chunk_frames)
                    return
                except (OSError, RuntimeError) as exc:     # h5py's I/O errors
                    reason = _io_reason(exc)
                    exc.__traceback__ = None
                drop[0] = True
                closed = self._let_go()
        except BaseException:
            self._let_go()
            raise
        raise TrajectoryWriteError(f"cannot create trajectory {self.path!r} ({reason})",
                                   self.path, 0, not closed, reason)

    def _create(self, radii, box_edges, walls, scenario_text, parameters, author, chunk_frames):
        import h5py

        from mwsim import __version__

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
        self.box_matrix = _box_matrix(box_edges)
        edges = np.diag(self.box_matrix).copy()
        _create_box(p, edges, cf)
        obs = f.create_group("observables")
        for name in OBSERVABLES:
            g = obs.create_group(name)
            g.create_dataset("value", shape=(0,), maxshape=(None,), dtype="f8", chunks=(cf,))
            g.create_dataset("valid", shape=(0,), maxshape=(None,), dtype="i1", chunks=(cf,))
            g.create_dataset("step", shape=(0,), maxshape=(None,), dtype="i8", chunks=(cf,))
            g.create_dataset("time", shape=(0,), maxshape=(None,), dtype="f8", chunks=(cf,))
        if self.histogram_edges is not None:
            _create_state_observables(obs, self.histogram_edges, cf)
        c = f.create_group("contacts")
        c.attrs["doc"] = "frame t: rows start[t]:start[t]+count[t]; b = -1 and wall >= 0 for walls"
        for name in ("start", "count"):
            c.create_dataset(name, shape=(0,), maxshape=(None,), dtype="i8", chunks=(cf,))
        for name, (dt, tail) in CONTACT_FIELDS.items():
            c.create_dataset(name, shape=(0, *tail), maxshape=(None, *tail), dtype=dt,
                             chunks=(4096, *tail))
        if self.series:
            _create_series(f, cf)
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
        par.attrs["box_edges"] = edges
        for k, v in (parameters or {}).items():
            par.attrs[k] = v
        f.swmr_mode = True
        self.frames = 0
        self.contact_rows = 0
        self.series_rows = 0
        self.states = 0

    def _dataset(self, path):
        """(the low-level dataset id, its dtype) of the dataset at ``path``, opened once:
        looking a dataset up by path costs more than appending a frame's row to it."""
        found = self._handles.get(path)
        if found is None:
            dsid = self.f[path].id
            found = self._handles[path] = (dsid, dsid.dtype)
        return found

    def _append(self, path, value) -> None:
        """Append ``value`` to the dataset at ``path``: one row (its shape the dataset's
        row shape) or rows along its first axis (possibly none). Not flushed: the frame or
        state is flushed whole before its counter (module docstring). HDF5's low-level
        calls: the high-level indexing costs several times the write for rows this
        small."""
        import h5py

        dsid, dtype = self._dataset(path)
        shape = dsid.shape
        value = np.ascontiguousarray(value, dtype=dtype)
        m = 1 if value.ndim == len(shape) - 1 else value.shape[0]
        if m:
            rows = (m, *shape[1:])
            dsid.set_extent((shape[0] + m, *shape[1:]))
            space = dsid.get_space()
            space.select_hyperslab((shape[0],) + (0,) * (len(shape) - 1), rows)
            dsid.write(h5py.h5s.create_simple(rows), space, value.reshape(rows))

    def append(self, frame: Frame) -> None:
        """Write one frame and flush it; the frame counts once ``/h5md`` frames is updated.

        A failed write (full disk, I/O error) closes the writer and raises
        TrajectoryWriteError; the frames completed before stay in the file.
        """
        with _quiet_h5py_dealloc() as drop:
            try:
                self._write(frame)
                return
            except (OSError, RuntimeError) as exc:     # h5py's I/O errors
                reason = _io_reason(exc)
                exc.__traceback__ = None    # drop _write's frame and the h5py objects it holds
            drop[0] = True
            closed = self._let_go()
            # HDF5 still holds a file it could not close: reading it back would read that
            kept = self._frames_on_disk() if closed else self.frames
            self.frames = kept
        kept_text = (f"its {kept} complete frame(s) are kept" if kept
                     else "it holds no complete frame")
        raise TrajectoryWriteError(
            f"writing frame {kept} of trajectory {self.path!r} failed ({reason}); "
            f"{kept_text}", self.path, kept, not closed, reason)

    def _frames_on_disk(self) -> int:
        """Complete frames of the closed file, read back (the counter of the file itself)."""
        try:
            return int(read_static(self.path)["frames"])
        except Exception:
            return 0

    def _write(self, frame: Frame) -> None:
        t = float(frame.step if frame.time is None else frame.time)
        pos = np.asarray(frame.positions, dtype=float).reshape(self.n, 3)
        put = self._append
        put("particles/bubbles/position/value", pos)
        put("particles/bubbles/position/step", frame.step)
        put("particles/bubbles/position/time", t)
        box = self.box_matrix if frame.box is None else frame.box
        put("particles/bubbles/box/edges/value", np.asarray(box, dtype=float).reshape(3, 3))
        put("particles/bubbles/box/edges/step", frame.step)
        put("particles/bubbles/box/edges/time", t)
        for name in OBSERVABLES:
            v = frame.observables.get(name)
            ok = v is not None and np.isfinite(v)
            put(f"observables/{name}/value", float(v) if ok else 0.0)
            put(f"observables/{name}/valid", 1 if ok else 0)
            put(f"observables/{name}/step", frame.step)
            put(f"observables/{name}/time", t)
        m = len(frame.contacts["a"]) if frame.contacts else 0
        for name, (dt, tail) in CONTACT_FIELDS.items():
            vals = np.asarray(frame.contacts[name] if m else np.zeros((0, *tail)), dtype=dt)
            put(f"contacts/{name}", vals.reshape(m, *tail))
        put("contacts/start", self.contact_rows)
        put("contacts/count", m)
        self.contact_rows += m
        if self.series:
            self._write_series(frame.series)
        vel = frame.restart.get("velocities")
        put("restart/velocities", np.zeros((self.n, 3)) if vel is None else
            np.asarray(vel, dtype=float).reshape(self.n, 3))
        self._append_restart_arrays(frame.restart)
        for name, dt in RESTART_SCALARS.items():
            value = frame.restart.get(name)
            if value is None:
                value = frame.step if name == "step" else 0
                if name == "kind":      # a frame without a stage's state is no restart
                    value = RESTART_KINDS["fire" if vel is not None else "none"]
            put(f"restart/{name}", np.asarray(value, dtype=dt))
        self.f.flush()                  # the frame's data reaches the file before its counter
        self.f["h5md"].attrs["frames"] = self.frames + 1
        self.f.flush()
        self.frames += 1

    def _write_series(self, rows) -> None:
        """The frame's /series rows (``rows``: SERIES_FIELDS arrays, or None: none), then
        their start and count."""
        m = 0 if not rows else len(rows["step"])
        for name, (dt, tail) in SERIES_FIELDS.items():
            vals = np.asarray(rows[name] if m else np.zeros((0, *tail)), dtype=dt)
            self._append(f"series/{name}", vals.reshape(m, *tail))
        self._append("series/start", self.series_rows)
        self._append("series/count", m)
        self.series_rows += m

    def append_state(self, step: int, observables: dict, histogram_counts) -> None:
        """Append one protocol state's row to /observables/states (a writer created with
        ``histogram_edges``): the STATE_OBSERVABLES from ``observables`` (None: NaN) and the
        force-histogram counts; the row counts once the group's attr ``states`` is updated.
        A failed write closes the writer and raises TrajectoryWriteError, as for frames."""
        if self.histogram_edges is None:
            raise ValueError(f"{self.path}: a writer without histogram_edges holds no states")
        with _quiet_h5py_dealloc() as drop:
            try:
                self._write_state(int(step), observables, histogram_counts)
                return
            except (OSError, RuntimeError) as exc:     # h5py's I/O errors
                reason = _io_reason(exc)
                exc.__traceback__ = None
            drop[0] = True
            closed = self._let_go()
        raise TrajectoryWriteError(
            f"writing state {self.states} of trajectory {self.path!r} failed ({reason}); "
            f"its complete frames are kept", self.path, self.frames, not closed, reason)

    def _write_state(self, step: int, observables: dict, histogram_counts) -> None:
        counts = np.asarray(histogram_counts, dtype=np.int64).ravel()
        if counts.size != self.histogram_edges.size - 1:
            raise ValueError(f"force histogram of {counts.size} bins, the file's edges "
                             f"have {self.histogram_edges.size - 1}")
        values = {name: observables.get(name) for name in STATE_OBSERVABLES}
        for name, v in values.items():
            self._append(f"observables/states/{name}/value", np.nan if v is None else float(v))
        self._append("observables/states/force_histogram/value", counts)
        for name in (*STATE_OBSERVABLES, "force_histogram"):
            self._append(f"observables/states/{name}/step", step)
            self._append(f"observables/states/{name}/time", float(step))
        self.f.flush()                  # the state's row reaches the file before its counter
        self.f["observables/states"].attrs["states"] = self.states + 1
        self.f.flush()
        self.states += 1

    def _append_restart_arrays(self, restart: dict) -> None:
        """The frame's RESTART_ARRAYS, each appended flat, then their lengths (one row)."""
        counts = []
        for name, dt in RESTART_ARRAYS.items():
            value = restart.get(name)
            vals = np.zeros(0, dt) if value is None else np.asarray(value, dtype=dt).ravel()
            self._append(f"restart/arrays/{name}", vals)
            counts.append(vals.shape[0])
        self._append("restart/array_count", np.asarray(counts, np.int64))

    def close(self):
        """Close the file (the frames already appended stay complete) and release the
        lock; idempotent."""
        try:
            if self.f:
                f, self.f = self.f, None
                self._handles = {}
                f.close()
        finally:
            if self.lock is not None:
                self.lock.release()
                self.lock = None

    def _let_go(self) -> bool:
        """Close after a failure: errors of the close itself are dropped (the file on disk
        keeps its last flushed, complete frames) and the lock is released. Returns whether
        HDF5 closed the file."""
        import gc

        try:
            self.close()
        except Exception:
            return False
        finally:
            gc.collect()
        return True

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _create_state_observables(obs, edges: np.ndarray, cf: int) -> None:
    """/observables/states (module docstring): the element groups of STATE_OBSERVABLES and
    of the force histogram with its bin edges, empty and resizable along the states."""
    g = obs.create_group("states")
    g.attrs["states"] = 0
    nb = edges.size - 1
    for name in (*STATE_OBSERVABLES, "force_histogram"):
        e = g.create_group(name)
        shape, dt = ((0, nb), "i8") if name == "force_histogram" else ((0,), "f8")
        e.create_dataset("value", shape=shape, maxshape=(None, *shape[1:]), dtype=dt,
                         chunks=(cf, *shape[1:]))
        e.create_dataset("step", shape=(0,), maxshape=(None,), dtype="i8", chunks=(cf,))
        e.create_dataset("time", shape=(0,), maxshape=(None,), dtype="f8", chunks=(cf,))
    g["force_histogram"].create_dataset("edges", data=edges)


def _create_series(f, cf: int) -> None:
    """/series (module docstring): start, count and the SERIES_FIELDS, empty and
    resizable."""
    g = f.create_group("series")
    g.attrs["doc"] = "frame t: rows start[t]:start[t]+count[t], the samples after frame t-1"
    for name in ("start", "count"):
        g.create_dataset(name, shape=(0,), maxshape=(None,), dtype="i8", chunks=(cf,))
    for name, (dt, tail) in SERIES_FIELDS.items():
        g.create_dataset(name, shape=(0, *tail), maxshape=(None, *tail), dtype=dt,
                         chunks=(1024, *tail))


def _series_rows(f, i0: int, i1: int) -> dict:
    """The /series rows of frames i0..i1−1 of an open file (SERIES_FIELDS arrays)."""
    g = f["series"]
    if i1 <= i0:
        return {name: np.zeros((0, *tail), dt) for name, (dt, tail) in SERIES_FIELDS.items()}
    s0 = int(g["start"][i0])
    s1 = int(g["start"][i1 - 1] + g["count"][i1 - 1])
    return {name: g[name][s0:s1] for name in SERIES_FIELDS}


def read_series(path, frames: int | None = None) -> dict | None:
    """The /series rows of the first ``frames`` complete frames (all of them: None), as
    SERIES_FIELDS arrays plus ``count`` (frames,), the rows each frame holds; None for a
    file without /series."""
    with _open_read(path) as f:
        if "series" not in f:
            return None
        n = complete_frames(f) if frames is None else min(int(frames), complete_frames(f))
        out = _series_rows(f, 0, n)
        out["count"] = f["series/count"][:n]
        return out


def complete_states(f) -> int:
    """Number of complete protocol-state rows of an open file (0 without /observables/states)."""
    if "observables/states" not in f:
        return 0
    g = f["observables/states"]
    lengths = [g[name][k].shape[0] for name in (*STATE_OBSERVABLES, "force_histogram")
               if name in g for k in ("value", "step", "time")]
    return min(int(g.attrs.get("states", 0)), *lengths)


def read_observables(path) -> dict:
    """The protocol states of a trajectory (/observables/states), one entry per complete
    state: ``step`` (S,) the state's index, each of STATE_OBSERVABLES as (S,) floats (NaN
    where undefined, and for a member the file lacks, as converged in files written before
    it was stored; gas_fraction φ, pressure Π in γ/R0, max_force f dimensionless,
    converged 1 or 0) and
    ``force_histogram`` {"edges" (B+1,), "counts" (S, B)} of F/⟨F⟩. An empty dict for a
    file that holds no protocol states."""
    with _open_read(path) as f:
        if "observables/states" not in f:
            return {}
        g = f["observables/states"]
        n = complete_states(f)
        out = {"step": g["gas_fraction/step"][:n]}
        out.update({name: g[name]["value"][:n] if name in g else np.full(n, np.nan)
                    for name in STATE_OBSERVABLES})
        out["force_histogram"] = {"edges": g["force_histogram/edges"][()],
                                  "counts": g["force_histogram/value"][:n]}
        return out


def complete_frames(f) -> int:
    """Number of complete frames of an open file (written last in each frame)."""
    n = int(f["h5md"].attrs.get("frames", 0))
    # a crash can leave a dataset longer than the counter but never shorter
    lengths = [f["particles/bubbles/position/value"].shape[0], f["contacts/count"].shape[0],
               f["restart/step"].shape[0]]
    if not _is_static_box(f):
        lengths.append(f["particles/bubbles/box/edges/value"].shape[0])
    if "series" in f:
        lengths.append(f["series/count"].shape[0])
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
        restart.update(_restart_arrays(r, i))
        return Frame(step=step, positions=pos, contacts=contacts, observables=obs,
                     restart=restart, time=float(f["particles/bubbles/position/time"][i]),
                     box=_frame_box(f, i),
                     series=_series_rows(f, i, i + 1) if "series" in f else None)


def _attr_value(v):
    """An HDF5 attribute as a Python value: scalars as numbers, arrays as lists."""
    if isinstance(v, np.ndarray) and v.size != 1:
        return v.tolist()
    return v.item() if hasattr(v, "item") else v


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
    """Time-independent content as a dict: radii and box edges (R0), walls,
    scenario text, parameters, number of complete frames, creator, and ``series``: whether
    the file holds /series."""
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
            "series": "series" in f,
        }


def truncate_copy(path, frames: int | None = None, lock=True) -> "TrajectoryWriter":
    """Rewrite the first ``frames`` complete frames of ``path`` into a fresh file at ``path``.

    Returns a writer positioned after them, ready to append (used by ``mwsim run --resume``,
    since HDF5 cannot reopen a file whose writer was killed for writing). ``lock`` as for
    :class:`TrajectoryWriter`: the lock of ``path`` is held from before the file is read
    and passes to the returned writer. The file at ``path`` is replaced only once the copy
    is complete (a failed copy leaves it as it was).
    """
    import h5py

    held = TrajectoryLock(path).acquire() if lock is True else (lock or None)
    tmp = os.fspath(path) + ".resume-tmp"
    try:
        static = read_static(path)
        n = static["frames"] if frames is None else min(frames, static["frames"])
        kept = [read_frame(path, i) for i in range(n)]
        states = _states_up_to(read_observables(path), kept[-1].step if kept else None)
        try:
            w = TrajectoryWriter(tmp, static["radii"], static["box_edges"], static["walls"],
                                 static["scenario"], static["parameters"], lock=False,
                                 histogram_edges=states.get("edges"),
                                 series=static["series"])
            for fr in kept:
                w.append(fr)
            for step, values, counts in states.get("rows", ()):
                w.append_state(step, values, counts)
            w.close()
        except TrajectoryWriteError as exc:
            raise TrajectoryWriteError(
                f"cannot rewrite trajectory {os.fspath(path)!r} to resume it ({exc.reason}); "
                f"the file is unchanged", os.fspath(path), n, exc.unclosed, exc.reason) from None
        os.replace(tmp, path)
        w.path = os.fspath(path)
        w.f = h5py.File(path, "r+", libver="latest")
        w.f.swmr_mode = True
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        if held is not None:
            held.release()
        raise
    w.lock = held
    return w


def _states_up_to(observables: dict, last_step) -> dict:
    """The protocol-state rows of ``observables`` (:func:`read_observables`) with a step up
    to ``last_step`` (the last kept frame's; None keeps none), as {"edges", "rows":
    [(step, values, counts)]}; an empty dict for a file without states."""
    if not observables:
        return {}
    steps = observables["step"]
    keep = np.flatnonzero(steps <= last_step) if last_step is not None else []
    counts = observables["force_histogram"]["counts"]
    rows = [(int(steps[i]), {name: _nan_none(observables[name][i])
                             for name in STATE_OBSERVABLES}, counts[i]) for i in keep]
    return {"edges": observables["force_histogram"]["edges"], "rows": rows}


def _nan_none(v):
    """A stored float back as a Python float, NaN as None."""
    v = float(v)
    return None if np.isnan(v) else v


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
