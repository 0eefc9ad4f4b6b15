r"""The state of a scene: bubbles, box, walls and body forces.

Units: lengths in R0 (the reference radius, ``r0``, default 1), forces in γR0, energies
in γR0² with γ = 1. ``bond`` is Bo = Δρ g R0²/γ.

Gravity and buoyancy (paper Appendix A): buoyancy on bubble b is

    F_buoy,b = (4π/3) Bo (R_b/R0)³ (−ĝ)      (units γR0; eqs. constraint2–3 per bubble)

with ĝ the unit gravity direction. For a capillary along z the tilt β rotates gravity in
the x–z plane, ĝ = (−cos β, 0, −sin β): β = 90° is a vertical capillary (bubbles rise
along +z), β = 0 a horizontal one whose +x wall is the top wall; the ±y walls stay
parallel to gravity as in Appendix A.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from mwsim.errors import InputError
from mwsim.geometry import Box, Walls, as_walls, validate_walls
from mwsim.geometry.walls import check_positions_radii

_AXES = {"x": 0, "y": 1, "z": 2}


def gravity_from_tilt(tilt_deg: float) -> np.ndarray:
    """ĝ = (−cos β, 0, −sin β) for a capillary along z tilted by β (degrees; 90 = vertical)."""
    beta = math.radians(float(tilt_deg))
    if not math.isfinite(beta):
        raise InputError(f"tilt_deg must be finite, got {tilt_deg}")
    g = np.array([-math.cos(beta), 0.0, -math.sin(beta)])
    g[np.abs(g) < 1e-16] = 0.0
    return g


@dataclass
class Scene:
    """Bubbles (positions, radii), an optional periodic box, walls and gravity.

    Parameters
    ----------
    positions : (N, 3) float
        Bubble centroids, units R0.
    radii : (N,) float or scalar, default 1
        Volume-equivalent radii R_b, units R0 (polydisperse allowed).
    box : Box, default Box.open()
        Periodic axes (mwsim.geometry.Box).
    walls : Walls or sequence of Wall, default none
        Planes with normals pointing to the bubbles' side (mwsim.geometry.walls).
    bond : float, default 0
        Bond number Bo = Δρ g R0²/γ (≥ 0).
    gravity : (3,) float, default (0, 0, −1)
        Direction of gravity (normalised here); bubbles rise along −gravity.
    r0 : float, default 1
        Reference radius R0 of the Bond number, units of length of the scene.
    coordination : int or None, default None
        The contact number of the lattice the scene was built on (sc 6, bcc 8, fcc 12;
        the lattice builders set it), None for other scenes. The two-body law takes its
        Lacasse κ(z), α(z) from it when its own ``z`` is not given. Law parameters
        themselves belong to the law (mwsim.models), not to the scene.
    axis : int or None
        Capillary axis (0, 1, 2) for the axial lengths L_B in results; capillary builders
        set 2 (z). None: no axial lengths.
    meta : dict
        Free-form description (builder name and arguments).
    """

    positions: np.ndarray
    radii: np.ndarray | float = 1.0
    box: Box = field(default_factory=Box.open)
    walls: Walls | None = None
    bond: float = 0.0
    gravity: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, -1.0]))
    r0: float = 1.0
    coordination: int | None = None
    axis: int | str | None = None
    meta: dict = field(default_factory=dict)

    def __post_init__(self):
        pos, rad = check_positions_radii(self.positions, self.radii)
        self.positions = np.ascontiguousarray(pos, dtype=np.float64).copy()
        self.radii = np.ascontiguousarray(rad, dtype=np.float64).copy()
        if not isinstance(self.box, Box):
            raise InputError(f"box must be a mwsim.geometry.Box, got {type(self.box).__name__}")
        self.walls = as_walls(self.walls)
        validate_walls(self.walls, self.positions, self.radii, self.box)
        self.bond = float(self.bond)
        if not (math.isfinite(self.bond) and self.bond >= 0):
            raise InputError(f"bond (Bond number) must be finite and ≥ 0, got {self.bond}")
        g = np.asarray(self.gravity, dtype=np.float64)
        if g.shape != (3,) or not np.all(np.isfinite(g)) or not np.linalg.norm(g) > 0:
            raise InputError(f"gravity must be a non-zero finite 3-vector, got {self.gravity!r}")
        self.gravity = g / np.linalg.norm(g)
        self.r0 = float(self.r0)
        if not (math.isfinite(self.r0) and self.r0 > 0):
            raise InputError(f"r0 must be positive and finite, got {self.r0}")
        if isinstance(self.axis, str):
            if self.axis not in _AXES:
                raise InputError(f"axis must be 'x', 'y', 'z', 0, 1, 2 or None, got {self.axis!r}")
            self.axis = _AXES[self.axis]
        if self.axis is not None and self.axis not in (0, 1, 2):
            raise InputError(f"axis must be 'x', 'y', 'z', 0, 1, 2 or None, got {self.axis!r}")
        if self.coordination is not None:
            if isinstance(self.coordination, bool) or int(self.coordination) != self.coordination \
                    or self.coordination < 0:
                raise InputError(f"coordination must be None or an integer ≥ 0, got "
                                 f"{self.coordination!r}")
            self.coordination = int(self.coordination)

    @property
    def n_bubbles(self) -> int:
        """Number of bubbles N."""
        return int(self.positions.shape[0])

    def __len__(self) -> int:
        return self.n_bubbles

    def body_forces(self) -> np.ndarray:
        """(N, 3) buoyancy (4π/3) Bo (R_b/R0)³ along −ĝ, units γR0."""
        mag = (4.0 * math.pi / 3.0) * self.bond * (self.radii / self.r0) ** 3
        return -mag[:, None] * self.gravity[None, :]

    def with_positions(self, positions) -> "Scene":
        """A copy of this scene with new positions (everything else shared)."""
        return replace(self, positions=np.array(positions, dtype=np.float64),
                       meta=dict(self.meta))

    def permuted(self, order) -> "Scene":
        """The same scene with bubbles renumbered: new bubble i is old bubble order[i]."""
        order = np.asarray(order, dtype=np.int64)
        if sorted(order.tolist()) != list(range(self.n_bubbles)):
            raise InputError("order must be a permutation of 0..N-1")
        return replace(self, positions=self.positions[order].copy(),
                       radii=self.radii[order].copy(), meta=dict(self.meta))

    def __repr__(self) -> str:
        return (f"Scene(N={self.n_bubbles}, box={self.box!r}, walls={list(self.walls.names)}, "
                f"bond={self.bond:g}, gravity={self.gravity.tolist()})")
