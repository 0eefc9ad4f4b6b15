"""Surface Evolver datafiles for one bubble confined by planes (docs/evolver.md).

The bubble is a closed surface of volume 4π/3 (R0 = 1), every facet at tension γ = 1, held
by one-sided plane constraints ``n·r ≤ d`` (zero contact angle: a facet pressed onto a plane
keeps the full tension γ, it is the gas–liquid interface pressed flat on a wetting film;
lowering its tension would give a finite contact angle, Princen — paper, section "Surface
Evolver simulations"). A bubble–bubble film in a periodic cell is a plane too: by symmetry
its mid-plane is flat and each bubble's contact face carries γ.

Every scene handled here is symmetric under the three mirrors x → −x, y → −y, z → −z about
the cell centre, so by default only the octant x, y, z ≥ 0 is meshed (8× cheaper); the three
mirror planes are two-sided constraints on the open boundary of the octant. The octant's
volume needs no correction: the default content integral ∫ z dx dy vanishes on the mirror
planes (z = 0 there, or n_z = 0).

Units: lengths in R0, tension γ, energies γR0², forces γR0, pressures γ/R0.
"""

from __future__ import annotations

import math
import os
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from mwsim.errors import InputError

#: volume of the bubble, 4π/3 (R0 = 1)
BUBBLE_VOLUME = 4.0 * math.pi / 3.0
#: subdivisions per octant edge of the initial mesh (16 facets per octant: level 0)
BASE_DIVISIONS = 4

CELL_KINDS = ("capillary_unit_cell", "isolated_capillary", "plates", "cuboid", "cube", "fcc",
              "bcc", "square_monolayer", "hexagonal_monolayer")


@dataclass(frozen=True)
class Plane:
    """One confining plane ``normal · r ≤ distance`` (cell centre at the origin).

    normal : unit vector from the bubble towards the plane (outward).
    distance : distance of the plane from the cell centre, in R0; x = distance − 1 is the
        contact displacement of the Morse-Witten law (paper eq. interactionlaw).
    group : planes that a virtual-work displacement moves together (mirror images of
        each other, so they carry equal forces).
    kind : "wall" (a solid wetted wall) or "film" (mid-plane of the film with the
        bubble's periodic image).
    """

    name: str
    normal: tuple[float, float, float]
    distance: float
    group: str
    kind: str = "wall"

    @property
    def x(self) -> float:
        """Morse-Witten contact displacement x = distance/R0 − 1."""
        return self.distance - 1.0


@dataclass(frozen=True)
class EvolverCell:
    """A single bubble (R0 = 1, volume 4π/3, tension 1) confined by planes.

    The cell is mirror-symmetric about x = 0, y = 0 and z = 0 (checked on construction).
    ``divisions``: subdivisions per octant edge of the level-0 mesh (BASE_DIVISIONS = 4:
    16 facets per octant; level L has divisions²·4^L facets per octant).
    """

    kind: str
    planes: tuple[Plane, ...]
    label: str = ""
    source: str = ""
    volume: float = BUBBLE_VOLUME
    tension: float = 1.0
    divisions: int = BASE_DIVISIONS

    def __post_init__(self):
        if self.kind not in CELL_KINDS:
            raise InputError(f"cell kind {self.kind!r}: allowed {', '.join(CELL_KINDS)}")
        names = [p.name for p in self.planes]
        if len(set(names)) != len(names):
            raise InputError(f"plane names must be unique, got {names}")
        for p in self.planes:
            n = np.asarray(p.normal, dtype=float)
            if n.shape != (3,) or not np.isclose(np.linalg.norm(n), 1.0, atol=1e-12):
                raise InputError(f"plane {p.name!r}: normal {p.normal} must be a unit 3-vector")
            if not (math.isfinite(p.distance) and p.distance > 0.0):
                raise InputError(f"plane {p.name!r}: distance {p.distance} from the cell "
                                 f"centre must be > 0 (the bubble centre lies inside the cell)")
        self._check_mirror_symmetry()

    def _check_mirror_symmetry(self):
        for axis in range(3):
            for p in self.planes:
                image = np.array(p.normal)
                image[axis] = -image[axis]
                if not any(np.allclose(image, q.normal, atol=1e-9)
                           and math.isclose(p.distance, q.distance, rel_tol=1e-9)
                           and q.group == p.group for q in self.planes):
                    raise InputError(
                        f"plane {p.name!r} has no mirror image in the same group about "
                        f"{'xyz'[axis]} = 0: the octant mesh needs a cell symmetric about its "
                        f"centre (opposite walls at equal distances)")

    @property
    def groups(self) -> dict[str, tuple[Plane, ...]]:
        """Planes by group, in order of first appearance."""
        out: dict[str, list[Plane]] = {}
        for p in self.planes:
            out.setdefault(p.group, []).append(p)
        return {g: tuple(ps) for g, ps in out.items()}


# --------------------------------------------------------------------------- scenarios

def _err(src, table, key, value, allowed):
    return InputError(f"{src}: [{table}] {key} = {value!r}: {allowed}")


def _number(src, table, key, value, positive=True):
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise _err(src, table, key, value, "allowed: a finite number")
    if positive and value <= 0:
        raise _err(src, table, key, value, "allowed: a number > 0")
    return float(value)


def _axis_pair(name_plus, name_minus, axis, half, group, kind="wall"):
    n = [0.0, 0.0, 0.0]
    n[axis] = 1.0
    m = [0.0, 0.0, 0.0]
    m[axis] = -1.0
    return (Plane(name_plus, tuple(n), half, group, kind),
            Plane(name_minus, tuple(m), half, group, kind))


def cell_from_scenario(scenario) -> EvolverCell:
    """The Evolver cell of a single-bubble scenario (path to a TOML file, or its dict).

    The four scenario forms (docs/scenarios.md) that describe one bubble without gravity:

    * capillary unit cell: ``kind = "capillary_train"``, ``[bubbles] count = 1``,
      ``[capillary] confinement`` (W_C/2R0) or ``width`` (W_C), ``period`` (the bubble's
      length L_B: planes ``film+z``/``film-z`` at ±period/2, x_B = L_B/2R0 − 1, eq. XB);
    * isolated bubble in a capillary: the same without ``period`` (and no ``end_cap``:
      without buoyancy a cap would carry no force);
    * a bubble between plates: ``kind = "monolayer"``, ``[lattice] cells = [1, 1]``,
      ``[plates] gap`` (planes ``bottom``/``top`` at ±gap/2); a square lattice's image films
      ``film±x``/``film±y`` at ±spacing/2 are planes too, a hexagonal one must not touch;
    * a bubble in a cuboid cell: ``kind = "custom"``, six ``[[walls]]`` in opposite
      axis-aligned pairs around the bubble of ``[bubbles] file``.

    Lengths are divided by the bubble radius (R0 = 1 in the cell). Anything else raises
    InputError naming the file, the table, the key, the value and what is allowed. Only
    this single-bubble subset of the scenario format is read here.
    """
    if isinstance(scenario, dict):
        data, src, base = scenario, "<scenario>", Path.cwd()
    else:
        path = Path(os.fspath(scenario))
        if not path.is_file():
            raise InputError(f"scenario file {str(path)!r} does not exist")
        try:
            data = tomllib.loads(path.read_text())
        except tomllib.TOMLDecodeError as exc:
            raise InputError(f"{path}: not valid TOML: {exc}") from None
        src, base = str(path), path.parent
    scene = data.get("scene", {})
    kind = scene.get("kind")
    grav = data.get("gravity", {})
    bond = grav.get("bond", 0.0)
    if _number(src, "gravity", "bond", bond, positive=False) != 0.0:
        raise _err(src, "gravity", "bond", bond,
                   "allowed: 0 (the Evolver cross-check has no gravity)")
    builders = {"capillary_train": _capillary_cell, "monolayer": _plates_cell,
                "custom": _cuboid_cell}
    if kind not in builders:
        raise _err(src, "scene", "kind", kind,
                   f"allowed for an Evolver cell: {', '.join(builders)}")
    cell = builders[kind](data, src, base)
    return EvolverCell(cell.kind, cell.planes, label=str(scene.get("name", "")), source=src)


def _radius(data, src):
    return _number(src, "bubbles", "radius", data.get("bubbles", {}).get("radius", 1.0))


def _capillary_cell(data, src, base):
    from mwsim.evolver.cells import capillary_cell

    bubbles = data.get("bubbles", {})
    count = bubbles.get("count")
    if count != 1:
        raise _err(src, "bubbles", "count", count, "allowed: 1 (one bubble per Evolver cell)")
    r = _radius(data, src)
    cap = data.get("capillary", {})
    if ("confinement" in cap) == ("width" in cap):
        raise InputError(f"{src}: [capillary] give exactly one of confinement (W_C/2R0) or "
                         f"width (W_C)")
    if "confinement" in cap:
        half = _number(src, "capillary", "confinement", cap["confinement"])
    else:
        half = _number(src, "capillary", "width", cap["width"]) / (2.0 * r)
    if cap.get("end_cap", False) is not False:
        raise _err(src, "capillary", "end_cap", cap["end_cap"],
                   "allowed: false or absent (no gravity here, so a cap carries no force)")
    period = None
    if "period" in cap:
        period = _number(src, "capillary", "period", cap["period"]) / r
    return capillary_cell(half, period)


def _plates_cell(data, src, base):
    from mwsim.evolver.cells import plate_planes

    r = _radius(data, src)
    lat = data.get("lattice")
    if not isinstance(lat, dict):
        raise InputError(f"{src}: [lattice] is missing: a single bubble between plates is a "
                         f"one-cell lattice (cells = [1, 1])")
    if lat.get("cells") != [1, 1]:
        raise _err(src, "lattice", "cells", lat.get("cells"), "allowed: [1, 1] (one bubble)")
    ltype = lat.get("type")
    if ltype not in ("square", "hexagonal"):
        raise _err(src, "lattice", "type", ltype, "allowed: square, hexagonal")
    spacing = _number(src, "lattice", "spacing", lat.get("spacing")) / r
    plates = data.get("plates", {})
    gap = _number(src, "plates", "gap", plates.get("gap")) / r
    planes = plate_planes(gap)
    # lateral reach of the bubble between the plates: about the radius of the cylinder of
    # the same volume and height gap (at least R0), with a 25 % margin for the rounded rim
    reach = 1.25 * max(1.0, math.sqrt(BUBBLE_VOLUME / (math.pi * gap)))
    if ltype == "square":
        planes += [*_axis_pair("film+x", "film-x", 0, spacing / 2.0, "films", "film"),
                   *_axis_pair("film+y", "film-y", 1, spacing / 2.0, "films", "film")]
    elif spacing / 2.0 <= reach:
        raise _err(src, "lattice", "spacing", lat.get("spacing"),
                   f"allowed for a hexagonal cell: > {2 * reach * r:.4g} (the bubble must not "
                   f"touch its images; use a square lattice for films with the images)")
    return EvolverCell("plates", tuple(planes))


def _vec3(src, table, key, value):
    if (not isinstance(value, list) or len(value) != 3
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)):
        raise _err(src, table, key, value, "allowed: three numbers [x, y, z]")
    return np.asarray(value, dtype=float)


def _cuboid_cell(data, src, base):
    box = data.get("box", {})
    if any(float(v) != 0.0 for v in box.get("periodic", [0, 0, 0])):
        raise _err(src, "box", "periodic", box["periodic"],
                   "allowed: [0, 0, 0] or absent (a cuboid cell of six walls)")
    bubbles = data.get("bubbles", {})
    if "file" not in bubbles:
        raise InputError(f"{src}: [bubbles] file is missing (CSV with header x,y,z,radius)")
    centre, r = _single_bubble_csv(src, base / bubbles["file"])
    walls = data.get("walls", [])
    if not isinstance(walls, list) or len(walls) != 6:
        raise InputError(f"{src}: [[walls]] has {len(walls) if isinstance(walls, list) else 0} "
                         f"walls: allowed 6, in opposite axis-aligned pairs (a cuboid cell)")
    found: dict[tuple[int, float], tuple[str, float]] = {}
    for k, wall in enumerate(walls):
        name = wall.get("name", f"wall{k}")
        point = _vec3(src, f"walls #{k + 1}", "point", wall.get("point"))
        normal = _vec3(src, f"walls #{k + 1}", "normal", wall.get("normal"))
        nn = np.linalg.norm(normal)
        axis = int(np.argmax(np.abs(normal)))
        if nn == 0 or not np.allclose(np.delete(normal, axis), 0.0):
            raise _err(src, f"walls #{k + 1}", "normal", wall.get("normal"),
                       "allowed: along ±x, ±y or ±z (a cuboid cell)")
        sign = float(np.sign(normal[axis]))
        # the wall's coordinate along its axis; the bubble lies on the side sign points to
        found[(axis, sign)] = (str(name), float(point[axis]))
    for axis in range(3):
        for sign in (1.0, -1.0):
            if (axis, sign) not in found:
                raise InputError(f"{src}: [[walls]] no wall with normal {'+' if sign > 0 else '-'}"
                                 f"{'xyz'[axis]}: a cuboid cell needs one wall on each side of "
                                 f"each axis")
    planes = []
    for axis in range(3):
        name_lo, lo = found[(axis, 1.0)]    # bubbles above it: the low wall
        name_hi, hi = found[(axis, -1.0)]
        if not lo < centre[axis] < hi:
            raise InputError(f"{src}: the bubble at {'xyz'[axis]} = {centre[axis]:g} is not "
                             f"between walls {name_lo!r} ({lo:g}) and {name_hi!r} ({hi:g})")
        half = (hi - lo) / (2.0 * r)
        planes += _axis_pair(name_hi, name_lo, axis, half, f"walls {'xyz'[axis]}")
    return EvolverCell("cuboid", tuple(planes))


def _single_bubble_csv(src, path):
    if not path.is_file():
        raise InputError(f"{src}: [bubbles] file = {str(path)!r} does not exist")
    try:
        rows = np.genfromtxt(path, delimiter=",", names=True, dtype=float, ndmin=1)
    except ValueError as exc:
        raise InputError(f"{path}: cannot read CSV ({exc})") from None
    names = rows.dtype.names or ()
    if set(names) != {"x", "y", "z", "radius"}:
        raise InputError(f"{path}: header {','.join(names)}: allowed x,y,z,radius")
    if rows.shape[0] != 1:
        raise InputError(f"{path}: {rows.shape[0]} bubbles: allowed 1 (one bubble per cell)")
    row = rows[0]
    r = float(row["radius"])
    if not (math.isfinite(r) and r > 0):
        raise InputError(f"{path}: radius = {r}: allowed > 0")
    return np.array([row["x"], row["y"], row["z"]], dtype=float), r


# --------------------------------------------------------------------------- mesh

@dataclass
class Mesh:
    """Triangulated initial surface: vertices (n, 3), triangles (m, 3) outward-oriented."""

    vertices: np.ndarray
    triangles: np.ndarray
    mirrors: list = field(default_factory=list)   # per vertex: set of mirror axes it lies on


def initial_mesh(cell: EvolverCell, octant: bool = True,
                 divisions: int | None = None) -> Mesh:
    """Unit sphere (R0 = 1) as a subdivided octahedron, pushed inside the planes: a :class:`Mesh`.

    ``divisions`` subdivisions per octant edge (default: the cell's); the octant mesh holds
    the face x, y, z ≥ 0 only.
    """
    if divisions is None:
        divisions = cell.divisions
    if int(divisions) < 1:
        raise InputError(f"divisions = {divisions}: allowed an integer ≥ 1")
    n = int(divisions)
    signs = [(1, 1, 1)] if octant else [(sx, sy, sz) for sx in (1, -1) for sy in (1, -1)
                                         for sz in (1, -1)]
    index: dict[tuple[int, int, int], int] = {}
    verts: list[np.ndarray] = []

    def vid(key):
        if key not in index:
            p = np.asarray(key, dtype=float)
            index[key] = len(verts)
            verts.append(p / np.linalg.norm(p))
        return index[key]

    tris = []
    for sx, sy, sz in signs:
        def key(i, j):
            return (sx * i, sy * j, sz * (n - i - j))
        for i in range(n):
            for j in range(n - i):
                tris.append((vid(key(i, j)), vid(key(i + 1, j)), vid(key(i, j + 1))))
                if i + j < n - 1:
                    tris.append((vid(key(i + 1, j)), vid(key(i + 1, j + 1)), vid(key(i, j + 1))))
    v = np.array(verts)
    t = np.array(tris, dtype=np.int64)
    centroid = v[t].mean(axis=1)
    normal = np.cross(v[t[:, 1]] - v[t[:, 0]], v[t[:, 2]] - v[t[:, 0]])
    flip = np.einsum("ij,ij->i", normal, centroid) < 0
    t[flip] = t[flip][:, [0, 2, 1]]
    mirrors = [{a for a in range(3) if v[k, a] == 0.0} if octant else set()
               for k in range(len(v))]
    v = _push_inside(v, cell.planes, mirrors)
    return Mesh(v, t, mirrors)


def _push_inside(v, planes, mirrors, sweeps=200):
    """Alternating projections onto the planes' half-spaces (staying on mirror planes)."""
    v = v.copy()
    for _ in range(sweeps):
        moved = 0.0
        for p in planes:
            n = np.asarray(p.normal)
            over = v @ n - p.distance
            hit = over > 0
            if not np.any(hit):
                continue
            for k in np.flatnonzero(hit):
                nk = n.copy()
                for a in mirrors[k]:
                    nk[a] = 0.0
                den = nk @ n
                if den <= 1e-12:
                    continue
                v[k] -= over[k] / den * nk
            moved = max(moved, float(over[hit].max()))
        if moved < 1e-15:
            break
    return v


# --------------------------------------------------------------------------- datafile

def _reaches_octant(plane: Plane) -> bool:
    """Whether *plane* can bound the octant x, y, z ≥ 0: a plane whose normal has a negative
    component is implied there by its mirror image with that component positive
    (n·r ≤ n'·r ≤ d), and attaching both would make the constraints degenerate on the
    mirror planes, where the two coincide."""
    return all(c >= 0.0 for c in plane.normal)


def group_parameter(index: int) -> str:
    """Evolver parameter name of plane group ``index`` (its distance from the centre)."""
    return f"mw_d{index + 1}"


def write_datafile(cell: EvolverCell, path=None, *, octant: bool = True,
                   divisions: int | None = None, **schedule) -> str:
    """Text of the Evolver datafile for ``cell`` (lengths in R0; written to ``path`` if given).

    Constraints 1..P are the planes (one-sided, NONPOSITIVE: ``n·r − d ≤ 0``, with d the
    parameter of the plane's group), P+1..P+3 the mirror planes x = 0, y = 0, z = 0 (octant
    only). All vertices, edges and facets carry every plane constraint that can bound the
    mesh (in the octant, the planes whose normal has no negative component; the others are
    implied there by their mirror images), so that vertices created by refinement stay
    inside the cell. The ``read`` section defines the refinement
    schedule as Evolver procedures (see mwsim.evolver.run): ``mw_run(levels)`` runs it;
    ``schedule`` holds its options (tol, max_chunks, eps, polish; see
    mwsim.evolver.run.schedule_procedures).
    """
    from mwsim.evolver.run import schedule_procedures

    mesh = initial_mesh(cell, octant=octant, divisions=divisions)
    scale = 8 if octant else 1
    groups = list(cell.groups)
    nplanes = len(cell.planes)
    attached = [k for k, p in enumerate(cell.planes) if not octant or _reaches_octant(p)]
    plane_ids = ",".join(str(k + 1) for k in attached)
    mirror_id = {a: nplanes + 1 + a for a in range(3)}

    out = [f"// mwsim Surface Evolver datafile: {cell.kind}"
           + (f" ({cell.label})" if cell.label else ""),
           f"// source: {cell.source or 'API'}",
           f"// {'octant x,y,z >= 0 with mirror planes' if octant else 'full bubble'}; "
           f"R0 = 1, tension 1, volume 4pi/3, zero contact angle on every plane",
           "// planes: " + "; ".join(f"{k + 1}={p.name} (group {p.group})"
                                       for k, p in enumerate(cell.planes)),
           ""]
    for g, name in enumerate(groups):
        d = float(cell.groups[name][0].distance)
        out.append(f"parameter {group_parameter(g)} = {d!r}  // group {name!r}")
    out.append(f"parameter mw_scale = {scale}  // copies of the mesh in the whole bubble")
    out.append(f"parameter mw_tension = {cell.tension!r}")
    out.append("")
    for k, p in enumerate(cell.planes):
        g = groups.index(p.group)
        nx, ny, nz = (repr(float(c)) for c in p.normal)
        out.append(f"constraint {k + 1} nonpositive  // {p.kind} {p.name!r}")
        out.append(f"formula: ({nx})*x + ({ny})*y + ({nz})*z = {group_parameter(g)}")
    if octant:
        for a in range(3):
            out.append(f"constraint {mirror_id[a]}  // mirror plane {'xyz'[a]} = 0")
            out.append(f"formula: {'xyz'[a]} = 0")
    out.append("")

    def cons(mirror_axes):
        ids = plane_ids.split(",") if attached else []
        ids += [str(mirror_id[a]) for a in sorted(mirror_axes)]
        return f" constraints {','.join(ids)}" if ids else ""

    out.append("vertices")
    for k, p in enumerate(mesh.vertices):
        x, y, z = (float(c) for c in p)
        out.append(f"{k + 1} {x!r} {y!r} {z!r}{cons(mesh.mirrors[k])}")
    edges: dict[tuple[int, int], int] = {}
    elist = []

    def edge(a, b):
        if (b, a) in edges:
            return -edges[(b, a)]
        if (a, b) not in edges:
            elist.append((a, b))
            edges[(a, b)] = len(elist)
        return edges[(a, b)]

    faces = [(edge(a, b), edge(b, c), edge(c, a)) for a, b, c in mesh.triangles]
    out.append("")
    out.append("edges")
    for k, (a, b) in enumerate(elist):
        out.append(f"{k + 1} {a + 1} {b + 1}{cons(mesh.mirrors[a] & mesh.mirrors[b])}")
    out.append("")
    out.append("faces")
    for k, f in enumerate(faces):
        extra = f" constraints {plane_ids}" if attached else ""
        out.append(f"{k + 1} {f[0]} {f[1]} {f[2]} tension {cell.tension!r}{extra}")
    out.append("")
    out.append("bodies")
    out.append(f"1 {' '.join(str(k + 1) for k in range(len(faces)))} "
               f"volume {cell.volume / scale!r}")
    out.append("")
    out.append("read")
    out.append(schedule_procedures(cell, octant=octant, **schedule))
    text = "\n".join(out) + "\n"
    if path is not None:
        Path(path).write_text(text)
    return text
