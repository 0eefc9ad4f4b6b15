r"""The state of a scene: bubbles, box, walls and body forces.

Units: lengths in R0 (the reference radius, ``r0``, default 1), forces in γR0, energies
in γR0² with γ = 1. ``bond`` is Bo = Δρ g R0²/γ.

Gravity and buoyancy (paper Appendix A): buoyancy on bubble b is

    F_buoy,b = (4π/3) Bo (R_b/R0)³ (−ĝ)      (units γR0; eqs. constraint2–3 per bubble)

with ĝ the unit gravity direction.

Scenes that cannot exist are refused when made (:func:`check_possible`), where the input
alone tells: bubbles whose volume exceeds what the periodic box and walls enclose (gas
volume is conserved), and buoyancy so strong that the highest bubble presses on the walls
above it with f ≥ F_TURN, past the largest force any Morse-Witten contact carries
(docs/models.md "Scenes that cannot exist"). For a capillary along z the tilt β rotates gravity in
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
        check_possible(self)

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


def _enclosed_extent(scene: Scene, axis: int) -> float | None:
    """Length (R0) the scene leaves the bubbles along ``axis``: the periodic length, or the
    distance between two walls facing each other across it; None when unbounded."""
    box = scene.box
    if bool(box.periodic[axis]):
        return float(box.lengths[axis])
    walls = scene.walls
    if walls is None or len(walls) == 0:
        return None
    n = np.asarray(walls.normals, dtype=np.float64)
    pts = np.asarray(walls.points, dtype=np.float64)
    lower = [pts[i, axis] for i in range(len(n)) if n[i, axis] > 1.0 - 1e-12]
    upper = [pts[i, axis] for i in range(len(n)) if n[i, axis] < -1.0 + 1e-12]
    if not lower or not upper:
        return None
    return float(min(upper) - max(lower))


def check_volume(scene: Scene) -> None:
    """InputError when Σ (4π/3) R_b³ exceeds the volume that the periodic box and walls
    enclose (every axis periodic or between two walls facing each other): bubbles keep
    their volume, so no packing of them exists (a gas fraction above 1)."""
    extents = [_enclosed_extent(scene, k) for k in range(3)]
    if any(e is None for e in extents):
        return
    room = float(np.prod(extents))
    gas = float(np.sum(4.0 * math.pi / 3.0 * scene.radii ** 3))
    if gas > room:
        raise InputError(
            f"the bubbles' volume Σ (4π/3) R³ = {gas:.4g} R0³ exceeds the {room:.4g} R0³ "
            f"that the periodic box (lengths {[float(v) for v in scene.box.lengths]}) and the walls "
            f"enclose (gas fraction {gas / room:.3g} > 1): bubbles keep their volume, so no "
            f"such packing exists; enlarge the box ([box] periodic in a scenario) or the plate "
            f"gap ([plates] gap), or use fewer or smaller bubbles")


def least_top_force(scene: Scene) -> float | None:
    """A lower bound on the largest f = F/(γR) that some wall contact must carry under
    buoyancy, from the input alone, or None where it gives none.

    Whichever bubble ends highest along −ĝ, its bubble neighbours push it up (repulsive
    contacts from below), so the walls facing down on it balance at least its buoyancy:
    Σ_w F_w (n_w·ĝ) ≥ (4π/3) Bo (R/R0)³ (γR0), and its most loaded wall contact carries
    f ≥ (4π/3) Bo (R_min/R0)³ / (R_min Σ_w max(n_w·ĝ, 0)) (f in γR of that bubble).
    None without gravity, without a wall facing down, or when gravity has a component
    along a periodic axis (no highest bubble)."""
    if scene.bond <= 0 or scene.walls is None or len(scene.walls) == 0:
        return None
    g = scene.gravity
    if np.any(np.abs(g[np.asarray(scene.box.periodic, dtype=bool)]) > 1e-12):
        return None
    down = np.clip(np.asarray(scene.walls.normals, dtype=np.float64) @ g, 0.0, None).sum()
    if down <= 1e-12:
        return None
    r_min = float(np.min(scene.radii))
    return (4.0 * math.pi / 3.0) * scene.bond * (r_min / scene.r0) ** 3 / r_min / float(down)


def check_buoyancy(scene: Scene) -> None:
    """InputError when :func:`least_top_force` reaches F_TURN = Λ/e ≈ 4.02, where s'(f) = 0:
    a Morse-Witten contact cannot carry more (∇²Φ stops being negative definite, eq.
    interactionlaw), and every pairwise law here is meant for f < 1."""
    from mwsim.models.morse_witten import F_TURN

    f = least_top_force(scene)
    if f is not None and f >= F_TURN:
        bo_max = F_TURN / (f / scene.bond)
        raise InputError(
            f"Bond number Bo = {scene.bond:g} ([gravity] bond in a scenario) is too large for "
            f"this scene: the highest bubble presses on the walls above it with at least its "
            f"own buoyancy, f ≥ {f:.4g} on one contact, past F_TURN = {F_TURN:.4f}, the "
            f"largest force a Morse-Witten contact can carry (s'(f) = 0 there); the bubble "
            f"would flatten far beyond every law here (meant for f < 1). Use Bo < {bo_max:.3g}")


def check_possible(scene: Scene) -> None:
    """The checks of a scene that cannot exist, whatever the law (module docstring)."""
    if scene.walls is not None and len(scene.walls):
        scene.box.check_walls(scene.walls.normals)      # walls in a tilted box
    check_volume(scene)
    check_buoyancy(scene)
