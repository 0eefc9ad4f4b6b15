"""The simulation box: each axis periodic or open, orthorhombic or triclinic.

API
---
``Box(lengths, periodic, tilt=(0, 0, 0))`` (frozen dataclass)
    ``lengths`` (3,) float64, the edge lengths Lx, Ly, Lz (units R0, the reference bubble
    radius); ``lengths[k]`` is used only where ``periodic[k]`` is True (an open axis has
    length 0). ``tilt`` (3,) the tilt factors (xy, xz, yz) in R0, in the LAMMPS convention:
    the edge vectors are a = (Lx, 0, 0), b = (xy, Ly, 0), c = (xz, yz, Lz). A tilt factor
    couples two axes and needs both periodic (xy: x and y; xz: x and z; yz: y and z).
``Box.open()``                 no periodic axis (a free or walled scene).
``Box.periodic_cube(L)``       all three axes periodic with edge ``L``.
``Box.from_lengths(lengths)``  scenario form: a length 0 means "that axis is not periodic".
``Box.from_edges(edges)``      from the (3,3) edge matrix (rows a, b, c; zero row: open axis).
``box.edges``                  the (3,3) edge matrix h with rows a, b, c (zero rows on open axes).
``box.h``, ``box.h_inv``       the matrix whose columns are a, b, c (h = edges.T), and its
                               inverse (the open axes count as unit edges there).
``box.fractional(r)``          fractional coordinates u with r = u_a a + u_b b + u_c c.
``box.minimum_image(dr)``      the shortest dr + s·edges over integer s (any (..., 3) array).
``box.wrap(positions)``        positions mapped into the cell 0 ≤ u < 1 along the periodic axes.
``box.image_shift(dr)``        the integer shift s with minimum_image(dr) = dr + s·edges.
``box.image_vectors(s)``       s·edges, the displacement (units R0) of the images s (..., 3).
``box.volume``                 det h = Lx Ly Lz, or None unless all three axes are periodic.
``box.sheared(gamma)``         simple shear x += γ y of the box (xy += γ Ly), tilt re-wrapped.
``box.deformed(F)``            the box under the affine map r → F r, tilt re-wrapped.
``box.rewrapped()``            (box, M): the tilt brought into [−1/2, 1/2) of its edge by a
                               change of lattice basis, edges_new = M · edges_old.
``remap_shifts(shifts, M)``    image shifts in the re-wrapped basis (same image vectors).
``deform(scene_or_positions, F)``  the scene (box and centres) or the centres under r → F r.

A periodic image of bubble b sits at ``pos[b] + shift · box.edges`` (a row vector of integer
shifts times the edge matrix: shift_a a + shift_b b + shift_c c), for an integer ``shift``
that is zero on the open axes (see :mod:`mwsim.geometry.contacts`); in an orthorhombic box
that is ``pos[b] + shift * box.lengths``. docs/box.md explains the conventions.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mwsim.errors import InputError

AXES = "xyz"
#: the tilt factors (xy, xz, yz): (row of the edge matrix, column, the two axes it couples)
TILTS = (("xy", 1, 0), ("xz", 2, 0), ("yz", 2, 1))


def _as_lengths(lengths, name: str) -> np.ndarray:
    arr = np.asarray(lengths, dtype=np.float64)
    if arr.shape == ():
        arr = np.full(3, float(arr))
    if arr.shape != (3,):
        raise InputError(f"{name} must be 3 numbers (Lx, Ly, Lz), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{name} must be finite, got {arr.tolist()}")
    return arr


def _as_tilt(tilt, periodic) -> np.ndarray:
    arr = np.zeros(3) if tilt is None else np.asarray(tilt, dtype=np.float64)
    if arr.shape != (3,):
        raise InputError(f"box tilt must be 3 numbers (xy, xz, yz), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"box tilt must be finite, got {arr.tolist()}")
    for k, (name, row, col) in enumerate(TILTS):
        if arr[k] != 0.0 and not (periodic[row] and periodic[col]):
            raise InputError(f"box tilt {name} = {arr[k]} couples axes {AXES[col]} and "
                             f"{AXES[row]}: both must be periodic (a tilt needs a periodic "
                             f"box along the two axes it couples)")
    return arr


def _frozen(arr):
    arr = np.array(arr)
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class Box:
    """Periodic box; ``lengths[k]`` (units R0) used only where ``periodic[k]``; ``tilt``
    (xy, xz, yz) in R0 (LAMMPS convention: b = (xy, Ly, 0), c = (xz, yz, Lz))."""

    lengths: np.ndarray
    periodic: np.ndarray
    tilt: np.ndarray = None

    def __post_init__(self):
        lengths = _as_lengths(self.lengths, "box lengths")
        periodic = np.asarray(self.periodic, dtype=bool)
        if periodic.shape == ():
            periodic = np.full(3, bool(periodic))
        if periodic.shape != (3,):
            raise InputError(f"box periodic flags must be 3 booleans, got shape {periodic.shape}")
        for k in range(3):
            if periodic[k] and not lengths[k] > 0:
                raise InputError(f"box length along {AXES[k]} must be > 0 on a periodic axis, "
                                 f"got {lengths[k]}")
        lengths = np.where(periodic, lengths, 0.0)
        tilt = _as_tilt(self.tilt, periodic)
        object.__setattr__(self, "lengths", _frozen(lengths))
        object.__setattr__(self, "periodic", _frozen(periodic))
        object.__setattr__(self, "tilt", _frozen(tilt))
        edges = np.diag(lengths)
        for k, (_, row, col) in enumerate(TILTS):
            edges[row, col] = tilt[k]
        object.__setattr__(self, "_edges", _frozen(edges))
        # the edge matrix with unit rows on the open axes: invertible, and fractional
        # coordinates along an open axis are the coordinate itself
        frame = edges + np.diag(np.where(periodic, 0.0, 1.0))
        object.__setattr__(self, "_frame", _frozen(frame))
        object.__setattr__(self, "_frame_inv", _frozen(np.linalg.inv(frame)))

    # -- constructors -------------------------------------------------------------
    @classmethod
    def open(cls) -> "Box":
        """A box with no periodic axis."""
        return cls(np.zeros(3), np.zeros(3, dtype=bool))

    @classmethod
    def periodic_cube(cls, L) -> "Box":
        """A cube of edge ``L`` (units R0), periodic along x, y and z."""
        L = float(L)
        if not (math.isfinite(L) and L > 0):
            raise InputError(f"periodic cube edge L must be positive and finite, got {L}")
        return cls(np.full(3, L), np.ones(3, dtype=bool))

    @classmethod
    def from_lengths(cls, lengths, tilt=None) -> "Box":
        """Scenario form: (Lx, Ly, Lz) with 0 meaning "not periodic along that axis"."""
        arr = _as_lengths(lengths, "box lengths")
        if np.any(arr < 0):
            raise InputError(f"box lengths must be ≥ 0 (0: not periodic), got {arr.tolist()}")
        return cls(arr, arr > 0, tilt)

    @classmethod
    def from_edges(cls, edges) -> "Box":
        """From a (3,3) edge matrix, rows a = (Lx,0,0), b = (xy,Ly,0), c = (xz,yz,Lz) in R0
        (a zero row: that axis is not periodic), the layout of H5MD ``box/edges``; a (3,)
        array is read as the diagonal."""
        e = np.asarray(edges, dtype=np.float64)
        if e.shape == (3,):
            e = np.diag(e)
        if e.shape != (3, 3) or not np.all(np.isfinite(e)):
            raise InputError(f"box edges must be a finite (3,3) matrix, got shape {e.shape}")
        if e[0, 1] != 0 or e[0, 2] != 0 or e[1, 2] != 0:
            raise InputError("box edges must be lower triangular (a along x, b in the xy "
                             f"plane: the LAMMPS convention), got {e.tolist()}")
        return cls.from_lengths(np.diag(e).copy(), (e[1, 0], e[2, 0], e[2, 1]))

    # -- geometry -----------------------------------------------------------------
    @property
    def any_periodic(self) -> bool:
        """Whether at least one axis is periodic."""
        return bool(self.periodic.any())

    @property
    def is_triclinic(self) -> bool:
        """Whether some tilt factor is non-zero."""
        return bool(np.any(self.tilt != 0.0))

    @property
    def edges(self) -> np.ndarray:
        """(3,3) edge matrix (R0), rows a, b, c; zero rows on the open axes."""
        return self._edges

    @property
    def h(self) -> np.ndarray:
        """(3,3) matrix with columns a, b, c (r = h u for fractional u); unit columns on the
        open axes, so that it is invertible."""
        return self._frame.T

    @property
    def h_inv(self) -> np.ndarray:
        """Inverse of :attr:`h` (units 1/R0): u = h_inv r."""
        return self._frame_inv.T

    @property
    def heights(self) -> np.ndarray:
        """(3,) distance between the two faces of the cell across each periodic axis (R0):
        1/|row k of h_inv|; the edge length in an orthorhombic box, 0 on the open axes."""
        g = np.linalg.norm(self._frame_inv, axis=0)
        return np.where(self.periodic, 1.0 / g, 0.0)

    @property
    def image_matrix(self) -> np.ndarray:
        """What the numba kernels take for the image vectors: ``lengths`` (3,) in an
        orthorhombic box (image s at s * lengths), ``edges`` (3,3) in a triclinic one
        (image s at s · edges)."""
        return self.edges if self.is_triclinic else self.lengths

    @property
    def volume(self) -> float | None:
        """Box volume det h = Lx Ly Lz (units R0³), or None unless all three axes are periodic."""
        if not self.periodic.all():
            return None
        return float(np.prod(self.lengths))

    def fractional(self, r) -> np.ndarray:
        """Fractional coordinates u (..., 3) with r = u · edges (the coordinate itself on an
        open axis)."""
        return np.asarray(r, dtype=np.float64) @ self._frame_inv

    def image_vectors(self, shifts) -> np.ndarray:
        """s · edges (..., 3), R0: where the images s of a point lie relative to it."""
        s = np.asarray(shifts, dtype=np.float64)
        if not self.is_triclinic:
            return s * self.lengths
        return s @ self._edges

    def image_shift(self, dr) -> np.ndarray:
        """Integer shifts s (int64, same leading shape) with dr + s·edges the minimum image."""
        dr = np.asarray(dr, dtype=np.float64)
        if not self.is_triclinic:
            safe = np.where(self.periodic, self.lengths, 1.0)
            s = -np.rint(dr / safe)
            return np.where(self.periodic, s, 0.0).astype(np.int64)
        return self._triclinic_image_shift(dr)

    def _triclinic_image_shift(self, dr) -> np.ndarray:
        """Exact minimum image in a tilted cell: round the fractional coordinates, then
        search the shifts that can still shorten it. An image d0 + s·edges shorter than
        |d0| has |u_k(d0) + s_k| ≤ |d0| / height_k, hence |s_k| ≤ |d0|/height_k + 1/2."""
        shape = dr.shape
        d = dr.reshape(-1, 3)
        u = d @ self._frame_inv
        s0 = np.where(self.periodic, -np.rint(u), 0.0)
        d0 = d + s0 @ self._edges
        if d.shape[0] == 0:
            return s0.astype(np.int64).reshape(shape)
        rmax = float(np.sqrt((d0 * d0).sum(axis=1)).max())
        heights = np.where(self.periodic, self.heights, np.inf)
        reach = np.where(self.periodic, np.ceil(rmax / heights + 0.5), 0).astype(int)
        best = d0.copy()
        best2 = (d0 * d0).sum(axis=1)
        best_s = s0.copy()
        for i in range(-reach[0], reach[0] + 1):
            for j in range(-reach[1], reach[1] + 1):
                for k in range(-reach[2], reach[2] + 1):
                    if i == j == k == 0:
                        continue
                    t = np.array([i, j, k], dtype=np.float64)
                    cand = d0 + t @ self._edges
                    c2 = (cand * cand).sum(axis=1)
                    better = c2 < best2
                    best2 = np.where(better, c2, best2)
                    best_s = np.where(better[:, None], s0 + t, best_s)
                    best = np.where(better[:, None], cand, best)
        return best_s.astype(np.int64).reshape(shape)

    def minimum_image(self, dr) -> np.ndarray:
        """The shortest dr + s·edges over integer s on the periodic axes. Shape (..., 3)."""
        dr = np.asarray(dr, dtype=np.float64)
        if not self.is_triclinic:
            return dr + self.image_shift(dr) * self.lengths
        return dr + self.image_shift(dr) @ self._edges

    def wrap(self, positions) -> np.ndarray:
        """Positions mapped into the cell 0 ≤ u_k < 1 along the periodic axes (a new array);
        [0, L) in an orthorhombic box."""
        pos = np.array(positions, dtype=np.float64)
        if not self.any_periodic:
            return pos
        if self.is_triclinic:
            u = pos @ self._frame_inv
            shift = np.where(self.periodic, -np.floor(u), 0.0)
            return pos + shift @ self._edges
        safe = np.where(self.periodic, self.lengths, 1.0)
        wrapped = pos - np.floor(pos / safe) * safe
        # x − floor(x/L)·L can round up to exactly L: map it to 0
        wrapped = np.where(wrapped >= safe, wrapped - safe, wrapped)
        return np.where(self.periodic, wrapped, pos)

    # -- deformation --------------------------------------------------------------
    def rewrapped(self) -> tuple["Box", np.ndarray]:
        """(box, M): the same lattice with every tilt in [−1/2, 1/2) of the edge it tilts
        along (xy and xz against Lx, yz against Ly), as LAMMPS and HOOMD keep it; M is the
        integer unimodular matrix with new edges = M · old edges (identity: nothing to do).
        The images do not move; their shifts change: :func:`remap_shifts`."""
        e = self._edges.copy()
        M = np.eye(3, dtype=np.int64)
        L = self.lengths
        # yz first (it changes c by a multiple of b, hence xz), then xz and xy
        for row, col, base in ((2, 1, 1), (2, 0, 0), (1, 0, 0)):
            if not (self.periodic[row] and self.periodic[col]):
                continue
            n = math.floor(e[row, col] / L[base] + 0.5)
            if n:
                e[row] -= n * e[base]
                M[row] -= n * M[base]
        if np.array_equal(M, np.eye(3, dtype=np.int64)):
            return self, M
        return Box(L.copy(), self.periodic.copy(), (e[1, 0], e[2, 0], e[2, 1])), M

    def deformed(self, F, rewrap: bool = True) -> "Box":
        """The box under the affine map r → F r (F (3,3), dimensionless): new edges
        a' = F a, b' = F b, c' = F c on the periodic axes, tilt re-wrapped (``rewrap``).
        F must keep the LAMMPS form (a' along x, b' in the xy plane: F upper triangular
        on the periodic axes); x += γ y is F = [[1, γ, 0], [0, 1, 0], [0, 0, 1]]."""
        F = np.asarray(F, dtype=np.float64)
        if F.shape != (3, 3) or not np.all(np.isfinite(F)):
            raise InputError(f"deformation gradient F must be a finite (3,3) matrix, got "
                             f"shape {F.shape}")
        if not np.linalg.det(F) > 0:
            raise InputError(f"deformation gradient F must have det F > 0, got {F.tolist()}")
        new = self._edges @ F.T
        for row in range(3):
            if not self.periodic[row]:
                continue
            for col in range(row + 1, 3):
                if abs(new[row, col]) > 1e-12 * max(1.0, abs(new[row, row])):
                    raise InputError(
                        f"deformation F = {F.tolist()} turns box edge {'abc'[row]} out of the "
                        f"LAMMPS form (edge {'abc'[row]} must have zero {AXES[col]} "
                        "component): use an upper-triangular F (no rotation)")
        box = Box(np.diag(new).copy(), self.periodic.copy(),
                  (new[1, 0], new[2, 0], new[2, 1]))
        return box.rewrapped()[0] if rewrap else box

    def sheared(self, gamma, rewrap: bool = True) -> "Box":
        """The box after simple shear x += γ y (γ dimensionless): xy += γ Ly, tilt re-wrapped."""
        F = np.eye(3)
        F[0, 1] = float(gamma)
        return self.deformed(F, rewrap)

    def check_walls(self, normals) -> None:
        """Walls are planes: in a tilted box each periodic edge must lie in every wall's
        plane (n · e = 0), else the periodic images of a bubble sit at other distances
        from the wall and the scene is ill-defined; InputError naming the wall."""
        if not self.is_triclinic:
            return
        nrm = np.asarray(normals, dtype=np.float64).reshape(-1, 3)
        for w, n in enumerate(nrm):
            for k in range(3):
                if self.periodic[k] and abs(float(n @ self._edges[k])) > 1e-12 * self.lengths[k]:
                    raise InputError(
                        f"wall {w} (normal {n.tolist()}) is not parallel to box edge "
                        f"{'abc'[k]} = {self._edges[k].tolist()} of the tilted box {self!r}: "
                        "walls in a tilted box must contain every periodic edge")

    def __repr__(self) -> str:
        if not self.any_periodic:
            return "Box.open()"
        parts = [f"{AXES[k]}={self.lengths[k]:g}" if self.periodic[k] else f"{AXES[k]}=open"
                 for k in range(3)]
        if self.is_triclinic:
            parts += [f"{name}={self.tilt[k]:g}" for k, (name, _, _) in enumerate(TILTS)
                      if self.tilt[k] != 0]
        return f"Box({', '.join(parts)})"

    def __eq__(self, other) -> bool:
        return (isinstance(other, Box) and np.array_equal(self.lengths, other.lengths)
                and np.array_equal(self.periodic, other.periodic)
                and np.array_equal(self.tilt, other.tilt))

    def __hash__(self):
        return hash((tuple(self.lengths), tuple(self.periodic), tuple(self.tilt)))


def remap_shifts(shifts, M) -> np.ndarray:
    """Image shifts (..., 3) of the old basis expressed in the basis new edges = M · old
    edges (:meth:`Box.rewrapped`): s' = s · M⁻¹, the same image vectors s' · new = s · old."""
    s = np.asarray(shifts)
    Minv = np.rint(np.linalg.inv(np.asarray(M, dtype=np.float64))).astype(np.int64)
    return (s.astype(np.int64) @ Minv).astype(s.dtype)


def deform(scene_or_positions, F, rewrap: bool = True):
    """The affine map r → F r (F (3,3)): centres (N,3) → centres · Fᵀ; a scene → the same
    scene with its box :meth:`Box.deformed` and its centres mapped (radii unchanged)."""
    F = np.asarray(F, dtype=np.float64)
    if isinstance(scene_or_positions, np.ndarray) or not hasattr(scene_or_positions, "box"):
        pos = np.asarray(scene_or_positions, dtype=np.float64)
        return pos @ F.T
    import dataclasses
    sc = scene_or_positions
    box = sc.box.deformed(F, rewrap)
    return dataclasses.replace(sc, box=box, positions=np.asarray(sc.positions) @ F.T)
