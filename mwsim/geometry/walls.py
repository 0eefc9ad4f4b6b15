"""Walls as geometry: planes with a unit normal pointing to the side the bubbles are on.

Walls carry no law; the model applied at a wall contact is the engine's choice
(a Morse-Witten contact R_a x_{a,c} = δ_c, or a pairwise law with σ = R_a).

API
---
``Wall(name, point, normal)`` (frozen dataclass)
    ``point`` (3,) any point of the plane, ``normal`` (3,) unit (normalised on creation),
    pointing into the region where the bubble centres are.
    ``wall.distance(positions)`` → signed centre–plane distance (N,), > 0 on the bubbles' side.
``Walls(walls=())``
    Ordered collection: ``.points`` (W,3), ``.normals`` (W,3), ``.names`` (tuple), ``len()``,
    ``walls["+x"]`` or ``walls[0]`` → Wall, ``walls.index("+x")`` → int, iteration,
    ``walls + other`` (concatenation), ``walls.distances(positions)`` → (N, W).
``capillary_walls(width, cap_z=None)``
    Square capillary along z of inner side ``width`` (units R0), centred on the z axis:
    walls "+x" (x = +width/2, normal −x), "-x" (x = −width/2, normal +x), "+y", "-y";
    optional end cap "cap" at z = cap_z with normal −z (bubbles below it).
``plates(gap, z0=0.0)``
    "bottom" at z = z0 (normal +z) and "top" at z = z0 + gap (normal −z).
``validate_walls(walls, positions, radii, box)``
    InputError naming the wall/bubble for: a wall normal with a component along a periodic
    axis (its images would cut the box), two antiparallel walls facing away from each other or
    coinciding (no centre fits between them), two parallel walls facing the same side
    (coincident or one hidden behind the other), a bubble centre on the wrong side of (or
    on) a wall.
    Also checks positions (N,3) and radii (N,) are finite and radii positive.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from mwsim.errors import InputError

#: |n_k| below which a wall normal counts as orthogonal to axis k.
ORTHOGONAL_TOL = 1e-12
#: |n_a · n_b + 1| below which two walls count as antiparallel.
ANTIPARALLEL_TOL = 1e-9


def _vector3(value, name: str) -> np.ndarray:
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape != (3,):
        raise InputError(f"{name} must be a 3-vector, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{name} must be finite, got {arr.tolist()}")
    return arr


@dataclass(frozen=True, eq=False)
class Wall:
    """A plane through ``point`` with unit ``normal`` pointing to the bubbles' side."""

    name: str
    point: np.ndarray
    normal: np.ndarray

    def __post_init__(self):
        if not isinstance(self.name, str) or not self.name:
            raise InputError(f"wall name must be a non-empty string, got {self.name!r}")
        point = _vector3(self.point, f"wall {self.name!r} point")
        normal = _vector3(self.normal, f"wall {self.name!r} normal")
        norm = float(np.linalg.norm(normal))
        if not norm > 0:
            raise InputError(f"wall {self.name!r} normal must be non-zero, got {normal.tolist()}")
        normal = normal / norm
        point.setflags(write=False)
        normal.setflags(write=False)
        object.__setattr__(self, "point", point)
        object.__setattr__(self, "normal", normal)

    def distance(self, positions) -> np.ndarray:
        """Signed distance (r − point)·normal of each centre (units R0), > 0 on the bubbles' side."""
        pos = np.asarray(positions, dtype=np.float64)
        return (pos - self.point) @ self.normal

    def __repr__(self) -> str:
        return (f"Wall({self.name!r}, point={self.point.tolist()}, "
                f"normal={self.normal.tolist()})")


@dataclass(frozen=True, eq=False)
class Walls:
    """Ordered collection of :class:`Wall` with array views for the kernels."""

    walls: tuple = ()
    points: np.ndarray = field(init=False, repr=False)
    normals: np.ndarray = field(init=False, repr=False)
    names: tuple = field(init=False)

    def __post_init__(self):
        walls = tuple(self.walls)
        for w in walls:
            if not isinstance(w, Wall):
                raise InputError(f"Walls takes Wall objects, got {type(w).__name__}")
        names = tuple(w.name for w in walls)
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise InputError(f"wall names must be unique, repeated: {dup}")
        points = np.array([w.point for w in walls], dtype=np.float64).reshape(-1, 3)
        normals = np.array([w.normal for w in walls], dtype=np.float64).reshape(-1, 3)
        points.setflags(write=False)
        normals.setflags(write=False)
        object.__setattr__(self, "walls", walls)
        object.__setattr__(self, "names", names)
        object.__setattr__(self, "points", points)
        object.__setattr__(self, "normals", normals)

    def __len__(self) -> int:
        return len(self.walls)

    def __iter__(self):
        return iter(self.walls)

    def index(self, name: str) -> int:
        """Position of the wall called ``name``; InputError listing the names if there is none."""
        try:
            return self.names.index(name)
        except ValueError:
            raise InputError(f"no wall named {name!r}; walls: {list(self.names)}") from None

    def __getitem__(self, key) -> Wall:
        if isinstance(key, str):
            return self.walls[self.index(key)]
        return self.walls[key]

    def __add__(self, other: "Walls") -> "Walls":
        return Walls(self.walls + tuple(other))

    def distances(self, positions) -> np.ndarray:
        """(N, W) signed centre–plane distances (units R0)."""
        pos = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
        return np.einsum("iwk,wk->iw", pos[:, None, :] - self.points[None, :, :], self.normals)


def as_walls(walls) -> Walls:
    """A :class:`Walls` from None (no walls), a Walls (itself), a Wall or a sequence of Wall."""
    if walls is None:
        return Walls(())
    if isinstance(walls, Walls):
        return walls
    if isinstance(walls, Wall):
        return Walls((walls,))
    return Walls(tuple(walls))


def capillary_walls(width, cap_z=None) -> Walls:
    """Square capillary along z of inner side ``width`` (units R0), walls normal to ±x, ±y.

    Walls "+x" at x = +width/2 (normal −x), "-x" at −width/2 (normal +x), likewise "+y",
    "-y"; an optional end cap "cap" at z = ``cap_z`` with normal −z (bubbles below it,
    buoyancy pushing them up against it).
    """
    width = float(width)
    if not (math.isfinite(width) and width > 0):
        raise InputError(f"capillary width must be positive and finite, got {width}")
    h = 0.5 * width
    walls = [Wall("+x", [h, 0.0, 0.0], [-1.0, 0.0, 0.0]),
             Wall("-x", [-h, 0.0, 0.0], [1.0, 0.0, 0.0]),
             Wall("+y", [0.0, h, 0.0], [0.0, -1.0, 0.0]),
             Wall("-y", [0.0, -h, 0.0], [0.0, 1.0, 0.0])]
    if cap_z is not None:
        cap_z = float(cap_z)
        if not math.isfinite(cap_z):
            raise InputError(f"capillary cap_z must be finite or None, got {cap_z}")
        walls.append(Wall("cap", [0.0, 0.0, cap_z], [0.0, 0.0, -1.0]))
    return Walls(tuple(walls))


def plates(gap, z0=0.0) -> Walls:
    """Two parallel plates: "bottom" at z = z0 (normal +z), "top" at z0 + gap (normal −z)."""
    gap = float(gap)
    z0 = float(z0)
    if not (math.isfinite(gap) and gap > 0):
        raise InputError(f"plate gap must be positive and finite, got {gap}")
    if not math.isfinite(z0):
        raise InputError(f"plate position z0 must be finite, got {z0}")
    return Walls((Wall("bottom", [0.0, 0.0, z0], [0.0, 0.0, 1.0]),
                  Wall("top", [0.0, 0.0, z0 + gap], [0.0, 0.0, -1.0])))


def check_positions_radii(positions, radii) -> tuple[np.ndarray, np.ndarray]:
    """Validated float64 copies: positions (N,3) finite, radii (N,) finite and > 0."""
    pos = np.asarray(positions, dtype=np.float64)
    if pos.ndim != 2 or pos.shape[1] != 3:
        raise InputError(f"positions must have shape (N, 3), got {pos.shape}")
    bad = np.flatnonzero(~np.isfinite(pos).all(axis=1))
    if bad.size:
        raise InputError(f"positions must be finite; bubble {int(bad[0])} has "
                         f"{pos[bad[0]].tolist()}")
    rad = np.asarray(radii, dtype=np.float64)
    if rad.shape == ():
        rad = np.full(pos.shape[0], float(rad))
    if rad.shape != (pos.shape[0],):
        raise InputError(f"radii must have shape ({pos.shape[0]},) to match positions, "
                         f"got {rad.shape}")
    bad = np.flatnonzero(~(np.isfinite(rad) & (rad > 0)))
    if bad.size:
        raise InputError(f"radii must be positive and finite; bubble {int(bad[0])} has "
                         f"radius {rad[bad[0]]}")
    return pos, rad


def validate_walls(walls, positions, radii, box) -> None:
    """Raise InputError for a wall set that makes no sense with these bubbles and box.

    Checks, in order: positions/radii shapes and values; each wall normal orthogonal to
    every periodic axis; antiparallel wall pairs leave room between them (their planes face
    each other and do not coincide); no two walls parallel and facing the same side; every
    bubble centre strictly on the bubbles' side of every wall (a centre on or behind a wall
    is outside the confined region). Returns None.
    """
    walls = as_walls(walls)
    pos, _ = check_positions_radii(positions, radii)
    for w in walls:
        for k in range(3):
            if box.periodic[k] and abs(w.normal[k]) > ORTHOGONAL_TOL:
                raise InputError(
                    f"wall {w.name!r}: normal {w.normal.tolist()} has a component along the "
                    f"periodic axis {'xyz'[k]}; a wall must be parallel to every periodic axis")
    for i, wi in enumerate(walls):
        for wj in list(walls)[i + 1:]:
            if abs(float(wi.normal @ wj.normal) - 1.0) < ANTIPARALLEL_TOL:
                # Parallel walls facing the same side: one lies behind the other (it bounds
                # nothing) or they coincide. A bubble would feel the same plane twice: under
                # a pairwise law a duplicated floor pushes twice (a silent wrong answer).
                separation = float((wj.point - wi.point) @ wi.normal)
                how = ("coincide" if abs(separation) <= 1e-12 * max(1.0, float(np.abs(wi.point).max()))
                       else f"are parallel and face the same side ({separation:g} apart): the "
                            f"one behind bounds nothing")
                raise InputError(
                    f"walls {wi.name!r} and {wj.name!r} {how}; a bubble touching both would "
                    f"feel one plane twice. Remove one of them")
            if abs(float(wi.normal @ wj.normal) + 1.0) < ANTIPARALLEL_TOL:
                separation = float((wj.point - wi.point) @ wi.normal)
                if separation <= 0:
                    how = "coincide" if separation == 0 else "face away from each other"
                    raise InputError(
                        f"walls {wi.name!r} and {wj.name!r} {how} (separation "
                        f"{separation:g} along {wi.normal.tolist()}): no bubble fits between them")
    if len(walls) and pos.shape[0]:
        dist = walls.distances(pos)
        b, w = np.unravel_index(np.argmin(dist), dist.shape)
        if dist[b, w] <= 0:
            raise InputError(
                f"bubble {int(b)} at {pos[b].tolist()} is on the wrong side of wall "
                f"{walls.names[w]!r} (signed distance {dist[b, w]:g}; the wall normal "
                f"{walls.normals[w].tolist()} points to the bubbles' side)")
