"""The simulation box: orthorhombic, each axis periodic or open.

API
---
``Box(lengths, periodic)`` (frozen dataclass)
    ``lengths`` (3,) float64, the edge lengths (units R0, the reference bubble radius);
    ``lengths[k]`` is used only where ``periodic[k]`` is True (an open axis has length 0).
``Box.open()``                 no periodic axis (a free or walled scene).
``Box.periodic_cube(L)``       all three axes periodic with edge ``L``.
``Box.from_lengths(lengths)``  scenario form: a length 0 means "that axis is not periodic".
``box.minimum_image(dr)``      dr − L·round(dr/L) on the periodic axes (any (..., 3) array).
``box.wrap(positions)``        positions mapped into [0, L) on the periodic axes.
``box.image_shift(dr)``        the integer shift s with minimum_image(dr) = dr + s·L.
``box.volume``                 L_x L_y L_z, or None unless all three axes are periodic.

A periodic image of bubble b sits at ``pos[b] + shift * box.lengths`` for an integer
vector ``shift`` that is zero on the open axes (see :mod:`mwsim.geometry.contacts`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mwsim.errors import InputError

AXES = "xyz"


def _as_lengths(lengths, name: str) -> np.ndarray:
    arr = np.asarray(lengths, dtype=np.float64)
    if arr.shape == ():
        arr = np.full(3, float(arr))
    if arr.shape != (3,):
        raise InputError(f"{name} must be 3 numbers (Lx, Ly, Lz), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{name} must be finite, got {arr.tolist()}")
    return arr


@dataclass(frozen=True, eq=False)
class Box:
    """Orthorhombic box; ``lengths[k]`` (units R0) is used only where ``periodic[k]``."""

    lengths: np.ndarray
    periodic: np.ndarray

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
        lengths.setflags(write=False)
        periodic = periodic.copy()
        periodic.setflags(write=False)
        object.__setattr__(self, "lengths", lengths)
        object.__setattr__(self, "periodic", periodic)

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
    def from_lengths(cls, lengths) -> "Box":
        """Scenario form: (Lx, Ly, Lz) with 0 meaning "not periodic along that axis"."""
        arr = _as_lengths(lengths, "box lengths")
        if np.any(arr < 0):
            raise InputError(f"box lengths must be ≥ 0 (0: not periodic), got {arr.tolist()}")
        return cls(arr, arr > 0)

    # -- geometry -----------------------------------------------------------------
    @property
    def any_periodic(self) -> bool:
        """Whether at least one axis is periodic."""
        return bool(self.periodic.any())

    @property
    def volume(self) -> float | None:
        """Box volume (units R0³), or None unless all three axes are periodic."""
        if not self.periodic.all():
            return None
        return float(np.prod(self.lengths))

    def image_shift(self, dr) -> np.ndarray:
        """Integer shifts s (int64, same leading shape) with dr + s·L the minimum image."""
        dr = np.asarray(dr, dtype=np.float64)
        safe = np.where(self.periodic, self.lengths, 1.0)
        s = -np.rint(dr / safe)
        return np.where(self.periodic, s, 0.0).astype(np.int64)

    def minimum_image(self, dr) -> np.ndarray:
        """dr − L·round(dr/L) on the periodic axes; open axes unchanged. Shape (..., 3)."""
        dr = np.asarray(dr, dtype=np.float64)
        return dr + self.image_shift(dr) * self.lengths

    def wrap(self, positions) -> np.ndarray:
        """Positions mapped into [0, L) along the periodic axes (a new array)."""
        pos = np.array(positions, dtype=np.float64)
        if not self.any_periodic:
            return pos
        safe = np.where(self.periodic, self.lengths, 1.0)
        wrapped = pos - np.floor(pos / safe) * safe
        # x − floor(x/L)·L can round up to exactly L: map it to 0
        wrapped = np.where(wrapped >= safe, wrapped - safe, wrapped)
        return np.where(self.periodic, wrapped, pos)

    def __repr__(self) -> str:
        if not self.any_periodic:
            return "Box.open()"
        parts = [f"{AXES[k]}={self.lengths[k]:g}" if self.periodic[k] else f"{AXES[k]}=open"
                 for k in range(3)]
        return f"Box({', '.join(parts)})"

    def __eq__(self, other) -> bool:
        return (isinstance(other, Box) and np.array_equal(self.lengths, other.lengths)
                and np.array_equal(self.periodic, other.periodic))

    def __hash__(self):
        return hash((tuple(self.lengths), tuple(self.periodic)))
