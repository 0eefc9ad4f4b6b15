r"""Gas fraction of a packing and its affine rescaling (what a protocol step changes).

Two kinds of packing take part in the protocols:

* **3D periodic** (box periodic along x, y and z): gas fraction φ = Σ_b (4π/3) R_b³ / V,
  V = L_x L_y L_z (R0³). A step rescales the box and the centres by s = (φ/φ')^(1/3).
* **Monolayer between plates** (periodic along x and y, plates "bottom" and "top" normal
  to z, the form of :func:`mwsim.scenes.builders.plates_lattice`): the protocol steps the
  in-plane area fraction φ₂ = Σ_b π R_b² / A, A = L_x L_y, the form ``[packing]`` uses;
  the 3D gas fraction φ = Σ_b (4π/3) R_b³ / (A h), h the plate gap, is reported beside it.
  A step rescales x and y by s = (φ₂/φ₂')^(1/2); the plates stay.

Lengths in R0; gas fractions dimensionless.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from mwsim.engine.state import Scene
from mwsim.errors import InputError
from mwsim.geometry import Box


def is_periodic_3d(scene: Scene) -> bool:
    """Whether ``scene``'s box is periodic along all three axes."""
    return bool(scene.box.periodic.all())


def is_monolayer(scene: Scene) -> bool:
    """Whether ``scene`` is a monolayer: periodic in x and y, open in z, two plates ±z."""
    box, walls = scene.box, scene.walls
    return (bool(box.periodic[0]) and bool(box.periodic[1]) and not bool(box.periodic[2])
            and walls is not None and len(walls) == 2
            and set(walls.names) == {"bottom", "top"}
            and bool(np.allclose(np.abs(walls.normals[:, 2]), 1.0)))


def check_protocol_scene(scene: Scene) -> None:
    """InputError unless ``scene`` is a packing a protocol can rescale (see module)."""
    if not (is_periodic_3d(scene) or is_monolayer(scene)):
        raise InputError(
            "a protocol needs a periodic box: periodic along x, y and z, or a monolayer "
            f"periodic along x and y between plates 'bottom' and 'top'; got {scene.box!r} "
            f"with {0 if scene.walls is None else len(scene.walls)} wall(s)")


def plate_gap(scene: Scene) -> float:
    """Distance h (R0) between a monolayer's two plates."""
    w = scene.walls
    return float(abs((w.points[1] - w.points[0]) @ w.normals[0]))


def cell_volume(scene: Scene) -> float:
    """Volume of the periodic cell (R0³): L_x L_y L_z, or A h for a monolayer."""
    if is_periodic_3d(scene):
        return float(np.prod(scene.box.lengths))
    return float(scene.box.lengths[0] * scene.box.lengths[1]) * plate_gap(scene)


def gas_fraction_3d(scene: Scene) -> float:
    """φ = Σ_b (4π/3) R_b³ / V with V the cell volume (:func:`cell_volume`)."""
    return float(np.sum(4.0 * math.pi / 3.0 * scene.radii ** 3)) / cell_volume(scene)


def gas_fraction(scene: Scene) -> float:
    """The gas fraction a protocol steps: φ (3D periodic) or φ₂ = Σ π R_b² / A (monolayer)."""
    check_protocol_scene(scene)
    if is_periodic_3d(scene):
        return gas_fraction_3d(scene)
    area = float(scene.box.lengths[0] * scene.box.lengths[1])
    return float(np.sum(math.pi * scene.radii ** 2)) / area


def _scale_factors(scene: Scene, target: float) -> np.ndarray:
    """(3,) factors of the affine map from ``scene``'s gas fraction to ``target``."""
    ratio = gas_fraction(scene) / target
    if is_periodic_3d(scene):
        return np.full(3, ratio ** (1.0 / 3.0))
    s = math.sqrt(ratio)
    return np.array([s, s, 1.0])


def rescaled(scene: Scene, target: float) -> Scene:
    """``scene`` mapped affinely to gas fraction ``target`` (the stepped one, see module):
    box lengths and centres multiplied by the same factors, radii and plates kept."""
    target = float(target)
    if not 0 < target < 1:
        raise InputError(f"gas fraction must lie in (0, 1), got {target!r}")
    s = _scale_factors(scene, target)
    box = Box(scene.box.lengths * s, scene.box.periodic)
    return replace(scene, positions=scene.positions * s[None, :], box=box,
                   meta={**scene.meta, "gas_fraction": target})


def sauter_radius(scene: Scene) -> float:
    """Sauter mean radius R32 = Σ R³ / Σ R² (R0)."""
    return float(np.sum(scene.radii ** 3) / np.sum(scene.radii ** 2))
