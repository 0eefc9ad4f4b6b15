"""One trajectory frame arranged for drawing: contact directions, per-bubble contacts.

:func:`load_frame` reads a frame of an H5MD trajectory (:mod:`mwsim.io.h5md`) and returns
a :class:`FrameView`; :func:`frame_view` builds one from arrays. Conventions (those of
the trajectory):

* contact c joins bubble a and bubble b's periodic image at pos[b] + shift·edges, or
  bubble a and wall w (b = −1); its direction from a is n = (pos_b' − pos_a)/|…|, or
  −normal[w] for a wall (wall normals point to the bubbles' side);
* ``force`` F is dimensional (γR0); on bubble a's side f = F/R_a (units γR_a);
* per-bubble **pressure** is the virial (contact-stress) pressure
  Π_b = Σ_c F_c d_c / (3 V_b), d_c = R_b(1 + x) the centroid–contact-plane distance
  and V_b = 4πR_b³/3, in γ/R0 — the per-bubble share of the scene's virial pressure;
* **max_force** of a bubble is its largest f = F/R_b (γR_b): compare with the MW
  validity bound f < 1.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from mwsim.errors import InputError

COLOR_BY = ("pressure", "max_force", "none")


@dataclass
class FrameView:
    """A frame ready to draw (all lengths in the scene unit, forces in γR0).

    Per bubble: ``positions`` (N,3), ``radii`` (N,), ``pressure`` (N,), ``max_force`` (N,).
    Per contact (the trajectory's rows, kept in order): ``a``, ``b``, ``wall``, ``force``,
    ``direction`` (M,3) from a, ``point_a`` (M,3) the contact centre seen from a
    (pos_a + R_a(1+x_a) n), ``point_b`` the one seen from b (pos_b − R_b(1+x_b) n; for walls
    the wall point), ``x_a``, ``x_b``, ``gap``.
    Per bubble side of a contact (CSR): ``offsets`` (N+1,), ``entry_dir`` (m,3) from the
    bubble, ``entry_f`` (m,) dimensionless f = F/R_bubble, ``entry_contact`` (m,) row index.
    Scene: ``box_edges`` (3,) the periodic lengths (0: open axis), ``box_tilt`` (3,) the
    tilt factors (xy, xz, yz) of a triclinic box (zeros: orthorhombic; ``box_matrix`` the
    (3,3) edge matrix, rows a = (Lx,0,0), b = (xy,Ly,0), c = (xz,yz,Lz)), ``walls`` (names,
    points, normals), ``step``, ``observables``, ``gravity`` the unit vector ĝ and ``bond``
    Bo = Δρ g R0²/γ (None and 0 without gravity).
    """

    positions: np.ndarray
    radii: np.ndarray
    a: np.ndarray
    b: np.ndarray
    wall: np.ndarray
    force: np.ndarray
    direction: np.ndarray
    point_a: np.ndarray
    point_b: np.ndarray
    x_a: np.ndarray
    x_b: np.ndarray
    gap: np.ndarray
    offsets: np.ndarray
    entry_dir: np.ndarray
    entry_f: np.ndarray
    entry_contact: np.ndarray
    pressure: np.ndarray
    max_force: np.ndarray
    box_edges: np.ndarray
    walls: tuple
    step: int = 0
    observables: dict | None = None
    gravity: np.ndarray | None = None
    bond: float = 0.0
    box_tilt: np.ndarray = field(default_factory=lambda: np.zeros(3))

    @property
    def box_matrix(self) -> np.ndarray:
        """(3,3) edge matrix of the box, rows a, b, c (zero rows on open axes)."""
        m = np.diag(np.asarray(self.box_edges, dtype=np.float64))
        m[1, 0], m[2, 0], m[2, 1] = self.box_tilt
        return m

    @property
    def is_triclinic(self) -> bool:
        """Whether the box has a non-zero tilt factor."""
        return bool(np.any(np.asarray(self.box_tilt) != 0))

    @property
    def has_gravity(self) -> bool:
        """True when buoyancy acts (Bo > 0 and a gravity direction is known)."""
        return self.gravity is not None and self.bond > 0

    @property
    def n_bubbles(self) -> int:
        """Number of bubbles N."""
        return int(self.positions.shape[0])

    def color_values(self, color_by: str) -> tuple[np.ndarray | None, str]:
        """(per-bubble values, colour-bar title) for ``color_by`` in COLOR_BY."""
        if color_by == "pressure":
            return self.pressure, "pressure (gamma/R0)"
        if color_by == "max_force":
            return self.max_force, "max force f (gamma R)"
        if color_by == "none":
            return None, ""
        raise InputError(f"color_by must be one of {', '.join(COLOR_BY)}, got {color_by!r}")


def _contacts_dict(contacts, m):
    def get(name, shape, dtype):
        v = contacts.get(name) if contacts else None
        if v is None:
            return np.zeros((m, *shape), dtype=dtype)
        return np.asarray(v, dtype=dtype).reshape(m, *shape)
    return get


def frame_view(positions, radii, contacts: dict, box_edges=(0.0, 0.0, 0.0),
               walls=((), np.zeros((0, 3)), np.zeros((0, 3))), step: int = 0,
               observables: dict | None = None, gravity=None, bond: float = 0.0) -> FrameView:
    """Build a :class:`FrameView` from arrays in the H5MD layout (see module docstring).

    ``contacts`` holds a, b, wall, shift, force and optionally x_a, x_b, gap (0 when
    missing: contact centres then sit at R from the centroid). The drawn shapes do not use
    the stored x: they take x from the forces with the MW law (mwsim.views.shapes).
    ``gravity``: direction ĝ (normalised here), ``bond``: Bo; both only for drawing.
    """
    pos = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    radii = np.asarray(radii, dtype=np.float64).ravel()
    n = pos.shape[0]
    if radii.shape[0] != n:
        raise InputError(f"radii has {radii.shape[0]} values for {n} bubbles")
    m = len(contacts["a"]) if contacts and "a" in contacts else 0
    get = _contacts_dict(contacts, m)
    a = get("a", (), np.int64)
    b = get("b", (), np.int64)
    wall = get("wall", (), np.int64)
    shift = get("shift", (3,), np.float64)
    force = get("force", (), np.float64)
    x_a = get("x_a", (), np.float64)
    x_b = get("x_b", (), np.float64)
    gap = get("gap", (), np.float64)
    matrix = _box_matrix(box_edges)
    edges = np.diag(matrix).copy()
    tilt = np.array([matrix[1, 0], matrix[2, 0], matrix[2, 1]])
    names, wpts, wnrm = walls
    wpts = np.asarray(wpts, dtype=np.float64).reshape(-1, 3)
    wnrm = np.asarray(wnrm, dtype=np.float64).reshape(-1, 3)
    if m:
        if a.min() < 0 or a.max() >= n or b.max() >= n:
            raise InputError(f"contacts: bubble index out of range 0..{n - 1}")
        if np.any((b < 0) & ((wall < 0) | (wall >= len(wpts)))):
            raise InputError(f"contacts: a wall contact names wall index outside 0..{len(wpts) - 1}")
        if not np.all(np.isfinite(force)) or force.min() < 0:
            raise InputError("contacts: force must be finite and ≥ 0")
    is_wall = b < 0
    images = shift @ matrix if np.any(tilt != 0) else shift * edges
    partner = pos[np.maximum(b, 0)] + images
    d = np.where(is_wall[:, None], -wnrm[np.maximum(wall, 0)] if len(wnrm) else 0.0, partner - pos[a])
    norm = np.linalg.norm(d, axis=1)
    if m and np.any(norm == 0):
        bad = int(np.flatnonzero(norm == 0)[0])
        raise InputError(f"contact {bad}: bubbles {a[bad]} and {b[bad]} coincide (no direction)")
    u = d / np.where(norm > 0, norm, 1.0)[:, None]
    ra = radii[a]
    rb = np.where(is_wall, 1.0, radii[np.maximum(b, 0)])
    point_a = pos[a] + (ra * (1.0 + x_a))[:, None] * u
    point_b = np.where(is_wall[:, None], point_a, pos[np.maximum(b, 0)] - (rb * (1.0 + x_b))[:, None] * u)
    # per bubble side entries (CSR)
    owner = np.concatenate([a, b[~is_wall]])
    e_dir = np.concatenate([u, -u[~is_wall]])
    e_f = np.concatenate([force / ra, force[~is_wall] / rb[~is_wall]])
    e_c = np.concatenate([np.arange(m), np.flatnonzero(~is_wall)])
    e_x = np.concatenate([x_a, x_b[~is_wall]])
    order = np.argsort(owner, kind="stable")
    owner, e_dir, e_f, e_c, e_x = owner[order], e_dir[order], e_f[order], e_c[order], e_x[order]
    offsets = np.zeros(n + 1, dtype=np.int64)
    np.add.at(offsets, owner + 1, 1)
    offsets = np.cumsum(offsets)
    e_F = force[e_c]
    dist = radii[owner] * (1.0 + e_x)
    vol = 4.0 * math.pi * radii ** 3 / 3.0
    pressure = np.zeros(n)
    np.add.at(pressure, owner, e_F * dist)
    pressure /= 3.0 * vol
    max_force = np.zeros(n)
    np.maximum.at(max_force, owner, e_f)
    g = None
    if gravity is not None:
        g = np.asarray(gravity, dtype=np.float64).reshape(3)
        if not (np.all(np.isfinite(g)) and np.linalg.norm(g) > 0):
            raise InputError(f"gravity must be a non-zero finite 3-vector, got {gravity!r}")
        g = g / np.linalg.norm(g)
    return FrameView(pos, radii, a, b, wall, force, u, point_a, point_b, x_a, x_b, gap,
                     offsets, np.ascontiguousarray(e_dir), e_f, e_c, pressure, max_force,
                     edges, (list(names), wpts, wnrm), int(step), observables, g, float(bond),
                     tilt)


def _box_matrix(box_edges) -> np.ndarray:
    """(3,3) edge matrix from (3,) periodic lengths or a (3,3) matrix (rows a, b, c)."""
    arr = np.asarray(box_edges, dtype=np.float64)
    if arr.size == 9:
        return arr.reshape(3, 3).copy()
    return np.diag(arr.reshape(3))


def _read(path, what, *args):
    """Call an h5md reader, turning unreadable files and bad indices into InputError."""
    import os

    if not os.path.exists(os.fspath(path)):
        raise InputError(f"trajectory {os.fspath(path)!r} does not exist")
    try:
        return what(path, *args)
    except IndexError as exc:
        raise InputError(f"frame: {exc}") from exc
    except ValueError as exc:                     # e.g. no complete frame
        raise InputError(f"trajectory: {exc}") from exc
    except (OSError, KeyError) as exc:            # not HDF5, or not an mwsim H5MD layout
        raise InputError(f"trajectory {os.fspath(path)!r} is not an mwsim H5MD file "
                         f"({exc})") from exc


def load_frame(path, index: int = -1) -> FrameView:
    """Frame ``index`` (negative: from the end) of an H5MD trajectory as a FrameView."""
    from mwsim.io.h5md import read_frame, read_static

    static = _read(path, read_static)
    fr = _read(path, read_frame, index)
    gravity, bond = scene_gravity(static)
    box = static["box_edges"] if fr.box is None else fr.box      # the frame's own box
    return frame_view(fr.positions, static["radii"], fr.contacts, box,
                      static["walls"], fr.step, fr.observables, gravity, bond)


def scene_gravity(static: dict) -> tuple[np.ndarray | None, float]:
    """(ĝ, Bo) of a trajectory's scene from its ``read_static`` dict; (None, 0.0) if unknown.

    ``/parameters`` attrs ``gravity`` (3,) and ``bond`` where the writer stored them, else
    the stored scenario: a capillary train's ĝ = (−cos β, 0, −sin β) for its tilt β
    (mwsim.engine.state.gravity_from_tilt), other scenes ``[gravity] direction``; Bo from
    ``[gravity] bond`` or ``[units]``.
    """
    par = static.get("parameters", {})
    if "gravity" in par:
        return np.asarray(par["gravity"], dtype=float), float(par.get("bond", 0.0))
    text = static.get("scenario", "")
    if not text.strip():
        return None, 0.0
    from mwsim.engine.state import gravity_from_tilt
    from mwsim.errors import MwsimError
    from mwsim.scenes.schema import loads

    try:
        cfg = loads(text, source="<trajectory scenario>").config
    except (MwsimError, OSError, ValueError):     # e.g. a custom scene whose table is elsewhere
        return None, 0.0
    grav = cfg.get("gravity", {})
    if cfg["scene"]["kind"] == "capillary_train":
        g = gravity_from_tilt(cfg["capillary"]["tilt_deg"])
    else:
        g = np.asarray(grav.get("direction", (0.0, 0.0, -1.0)), dtype=float)
    return g, float(grav.get("bond", 0.0))


def frame_count(path) -> int:
    """Number of complete frames of a trajectory."""
    from mwsim.io.h5md import read_static

    return int(_read(path, read_static)["frames"])
