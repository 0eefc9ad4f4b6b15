r"""Symmetric one-bubble cells: the bubble between plates, the capillary cells, the cube,
the fcc and bcc Wigner-Seitz cells, and square and hexagonal monolayer cells between plates.

Each cell is one bubble (R0 = 1, volume 4π/3) confined by planes ``n·r ≤ d``: solid walls,
or the flat mid-planes of the films with the bubble's periodic images (zero contact angle,
docs/evolver.md). Every cell is mirror-symmetric about x = 0, y = 0 and z = 0, so the octant
mesh of mwsim.evolver.datafile applies unchanged.

Plane groups (moved together by the virtual work, so one force per group) are the planes
that the three mirrors map onto each other. Planes equivalent by a symmetry the octant mesh
does not enforce (the cube's three axes, fcc's three face orientations, the 60° rotation of a
hexagonal cell) are put in different groups: their forces are computed separately, and
their agreement is a check of the mesh.

Contact displacement x = d − 1 of each plane (R0), as in eq. interactionlaw. Lattice
geometry (nearest-neighbour distance D = 2(1 + x)):

* plates: two walls at ±(1 + x), gap 2(1 + x);
* capillary: four walls at ±confinement (W_C/2R0) along x and y; a unit cell adds the films
  with the neighbours at ±period/2 along z (period L_B/R0, eq. XB), without them the bubble
  is isolated in the capillary;
* cube: six walls at 1 + x (a simple-cubic cell, z = 6);
* fcc: the rhombic dodecahedron, 12 faces with normals (±1, ±1, 0)/√2 and permutations, at
  D/2 = 1 + x; cubic cell edge a = √2 D;
* bcc: the truncated octahedron, 8 hexagonal faces (±1, ±1, ±1)/√3 at D/2 = 1 + x (the
  nearest neighbours) and 6 square faces (±1, 0, 0), … at a/2 = (2/√3)(1 + x) (the second
  neighbours); cubic cell edge a = 2D/√3;
* square monolayer: plates at ±gap/2 and films at ±spacing/2 along x and y;
* hexagonal monolayer: plates at ±gap/2 and six films at spacing/2 with normals at 0°, 60°,
  …, 300° in the plane of the plates.
"""

from __future__ import annotations

import itertools
import math

from mwsim.errors import InputError
from mwsim.evolver.datafile import EvolverCell, Plane

SQRT2 = math.sqrt(2.0)
SQRT3 = math.sqrt(3.0)
#: level-0 subdivisions per octant edge of the bcc cell (64 facets per octant: the facet
#: count of level 1 of the other cells). With 4, a level-0 facet lies across the centre of
#: the octant's hexagonal face, and once it is pressed flat onto the face Evolver's
#: constraint projection no longer reaches the target volume.
BCC_DIVISIONS = 8


#: cell kinds of :func:`cell_of_kind` (``mwsim evolver cell KIND``) and their parameters
KIND_PARAMETERS = {"plates": ("x",), "cube": ("x",), "fcc": ("x",), "bcc": ("x",),
                   "square": ("gap", "spacing"), "hexagonal": ("gap", "spacing"),
                   "capillary": ("confinement", "period")}
#: parameters that may be left out (capillary without period: the isolated bubble)
OPTIONAL_PARAMETERS = {"period"}
#: what the parameters of a kind mean, keyed by its first one (the messages of cell_of_kind)
PARAMETER_MEANING = {"x": "contact displacement of each plane, R0",
                     "gap": "plate gap and lattice spacing, R0",
                     "confinement": "W_C/2R0, and L_B/R0 for a unit cell"}


def _displacement(x: float) -> float:
    x = float(x)
    if not (math.isfinite(x) and -0.5 < x < 0.5):
        raise InputError(f"x = {x!r}: allowed a contact displacement −0.5 < x < 0.5 (R0)")
    return x


def _length(name: str, value: float) -> float:
    value = float(value)
    if not (math.isfinite(value) and value > 0.0):
        raise InputError(f"{name} = {value!r}: allowed a finite length > 0 (R0)")
    return value


def plate_planes(gap: float) -> list[Plane]:
    """The two plates ``top``/``bottom`` at ±gap/2 along z (one group, ``plates``)."""
    half = _length("gap", gap) / 2.0
    return [Plane("top", (0.0, 0.0, 1.0), half, "plates"),
            Plane("bottom", (0.0, 0.0, -1.0), half, "plates")]


def plates_cell(x: float) -> EvolverCell:
    """One bubble between two plates at ±(1 + x): gap 2(1 + x) (R0)."""
    d = 1.0 + _displacement(x)
    return EvolverCell("plates", tuple(plate_planes(2.0 * d)), label=f"plates, x = {x:g}")


def capillary_cell(confinement: float, period: float | None = None) -> EvolverCell:
    """One bubble in a square capillary of half-width *confinement* = W_C/2R0: walls
    ``+x -x +y -y`` (one group, ``walls``); with *period* = L_B/R0 a unit cell of the
    train, films ``film+z``/``film-z`` with the neighbours at ±period/2 (group ``films z``,
    x_B = L_B/2R0 − 1, eq. XB); without it the bubble is isolated (free along z)."""
    half = _length("confinement", confinement)
    planes = [Plane("+x", (1.0, 0.0, 0.0), half, "walls"),
              Plane("-x", (-1.0, 0.0, 0.0), half, "walls"),
              Plane("+y", (0.0, 1.0, 0.0), half, "walls"),
              Plane("-y", (0.0, -1.0, 0.0), half, "walls")]
    if period is None:
        return EvolverCell("isolated_capillary", tuple(planes),
                           label=f"isolated capillary, W_C/2R0 = {half:g}")
    length = _length("period", period)
    planes += [Plane("film+z", (0.0, 0.0, 1.0), length / 2.0, "films z", "film"),
               Plane("film-z", (0.0, 0.0, -1.0), length / 2.0, "films z", "film")]
    return EvolverCell("capillary_unit_cell", tuple(planes),
                       label=f"capillary unit cell, W_C/2R0 = {half:g}, "
                             f"L_B/2R0 = {length / 2.0:g}")


def _axis_planes(distance: float, prefix: str, kind: str, axes=(0, 1, 2)) -> list[Plane]:
    planes = []
    for a in axes:
        for sign, tag in ((1.0, "+"), (-1.0, "-")):
            n = [0.0, 0.0, 0.0]
            n[a] = sign
            planes.append(Plane(f"{prefix}{tag}{'xyz'[a]}", tuple(n), distance,
                                f"{prefix} {'xyz'[a]}", kind))
    return planes


def cube_cell(x: float) -> EvolverCell:
    """One bubble in a cube of half-side 1 + x: six walls, one group per axis."""
    d = 1.0 + _displacement(x)
    return EvolverCell("cube", tuple(_axis_planes(d, "walls", "wall")),
                       label=f"cube, x = {x:g}")


def fcc_cell(x: float) -> EvolverCell:
    """One bubble of an fcc crystal in its Wigner-Seitz cell (rhombic dodecahedron): 12 film
    planes at 1 + x, in three groups by the axis their normal is perpendicular to."""
    d = 1.0 + _displacement(x)
    planes = []
    for zero_axis in (2, 1, 0):            # groups xy, xz, yz
        a, b = (k for k in range(3) if k != zero_axis)
        group = f"films {'xyz'[a]}{'xyz'[b]}"
        for sa, sb in itertools.product((1.0, -1.0), repeat=2):
            n = [0.0, 0.0, 0.0]
            n[a], n[b] = sa / SQRT2, sb / SQRT2
            name = f"{'+' if sa > 0 else '-'}{'xyz'[a]}{'+' if sb > 0 else '-'}{'xyz'[b]}"
            planes.append(Plane(name, tuple(n), d, group, "film"))
    return EvolverCell("fcc", tuple(planes), label=f"fcc Wigner-Seitz cell, x = {x:g}")


def bcc_cell(x: float) -> EvolverCell:
    """One bubble of a bcc crystal in its Wigner-Seitz cell (truncated octahedron): 8
    hexagonal film planes at 1 + x (nearest neighbours, one group) and 6 square ones at
    (2/√3)(1 + x) (second neighbours, one group per axis)."""
    d = 1.0 + _displacement(x)
    planes = []
    for sx, sy, sz in itertools.product((1.0, -1.0), repeat=3):
        name = "hex" + "".join("+" if s > 0 else "-" for s in (sx, sy, sz))
        planes.append(Plane(name, (sx / SQRT3, sy / SQRT3, sz / SQRT3), d, "films 111", "film"))
    planes += _axis_planes(2.0 * d / SQRT3, "films 100", "film")
    return EvolverCell("bcc", tuple(planes), label=f"bcc Wigner-Seitz cell, x = {x:g}",
                       divisions=BCC_DIVISIONS)


def square_monolayer_cell(gap: float, spacing: float) -> EvolverCell:
    """One bubble of a square monolayer between plates *gap* apart, lattice *spacing* (R0):
    plates at ±gap/2 (one group), films at ±spacing/2 along x and along y (a group each)."""
    gap, spacing = _length("gap", gap), _length("spacing", spacing)
    planes = [Plane("top", (0.0, 0.0, 1.0), gap / 2.0, "plates"),
              Plane("bottom", (0.0, 0.0, -1.0), gap / 2.0, "plates")]
    planes += _axis_planes(spacing / 2.0, "films", "film", axes=(0, 1))
    return EvolverCell("square_monolayer", tuple(planes),
                       label=f"square monolayer, gap = {gap:g}, spacing = {spacing:g}")


def hexagonal_monolayer_cell(gap: float, spacing: float) -> EvolverCell:
    """One bubble of a hexagonal monolayer between plates *gap* apart, nearest-neighbour
    *spacing* (R0): plates at ±gap/2, six films at spacing/2 with in-plane normals at
    0°, 60°, …, 300°; groups: the plates, the films at 0° and 180°, the four others."""
    gap, spacing = _length("gap", gap), _length("spacing", spacing)
    planes = [Plane("top", (0.0, 0.0, 1.0), gap / 2.0, "plates"),
              Plane("bottom", (0.0, 0.0, -1.0), gap / 2.0, "plates")]
    for k in range(6):
        angle = math.radians(60.0 * k)
        c, s = math.cos(angle), math.sin(angle)
        c, s = (0.0 if abs(c) < 1e-15 else c), (0.0 if abs(s) < 1e-15 else s)
        group = "films 0" if k in (0, 3) else "films 60"
        planes.append(Plane(f"film{60 * k}", (c, s, 0.0), spacing / 2.0, group, "film"))
    return EvolverCell("hexagonal_monolayer", tuple(planes),
                       label=f"hexagonal monolayer, gap = {gap:g}, spacing = {spacing:g}")


def cell_of_kind(kind: str, *, flag=str, **params) -> EvolverCell:
    """The cell *kind* (a key of KIND_PARAMETERS) with its parameters (R0): ``x`` for
    plates, cube, fcc and bcc; ``gap`` and ``spacing`` for the square and hexagonal
    monolayers; ``confinement`` (W_C/2R0) and optionally ``period`` (L_B/R0) for the
    capillary. A parameter that is None counts as absent. InputError names the kind, the
    parameter, its value and what is allowed; ``flag(name)`` is how a message names a
    parameter (``mwsim evolver cell``: its option, ``--name``)."""
    if kind not in KIND_PARAMETERS:
        raise InputError(f"cell kind {kind!r}: allowed {', '.join(KIND_PARAMETERS)}")
    allowed = KIND_PARAMETERS[kind]
    given = {k: v for k, v in params.items() if v is not None}
    for name in given:
        if name not in allowed:
            raise InputError(f"{kind}: {flag(name)} = {given[name]!r} does not apply: "
                             f"allowed {', '.join(flag(a) for a in allowed)}")
    required = [a for a in allowed if a not in OPTIONAL_PARAMETERS]
    missing = [flag(a) for a in required if a not in given]
    if missing:
        raise InputError(f"{kind}: {' and '.join(missing)} missing: {kind} needs "
                         f"{' and '.join(flag(a) for a in required)} "
                         f"({PARAMETER_MEANING[allowed[0]]})")
    builders = {"plates": plates_cell, "cube": cube_cell, "fcc": fcc_cell, "bcc": bcc_cell,
                "square": square_monolayer_cell, "hexagonal": hexagonal_monolayer_cell,
                "capillary": capillary_cell}
    try:
        return builders[kind](**given)
    except InputError as exc:
        # each builder's message names its parameter as ``name = value``
        about = next((a for a in allowed if f"{a} = " in str(exc)), allowed[0])
        raise InputError(f"{kind}: {flag(about)}: {exc}") from None
