"""Independent checks shared by tests: mechanical equilibrium bubble by bubble, and thread counts.

The residual of each bubble is recomputed from a result's contact table alone (normals,
forces) and the buoyancy of the scene, Σ_c (−F_c u_{b,c}) + (4π/3) Bo (R_b/R0)³ (−ĝ),
without the engine's residual kernel, and must lie below the relaxation's force_tol. In a
periodic packing the sum over all bubbles cancels by construction (±F·n), so only the
per-bubble balance carries information.
"""

from __future__ import annotations

import math

import numpy as np


def bubble_residuals(res, scene) -> np.ndarray:
    """(N, 3) residual force (γR0) of every bubble from ``res.contacts`` and the buoyancy."""
    t = res.contacts
    net = np.zeros((res.positions.shape[0], 3))
    F = np.asarray(t.force)[:, None] * np.asarray(t.normal)
    np.add.at(net, np.asarray(t.a), -F)
    pair = np.asarray(t.b) >= 0
    np.add.at(net, np.asarray(t.b)[pair], F[pair])
    buoy = (4.0 * math.pi / 3.0) * scene.bond * (scene.radii / scene.r0) ** 3
    return net - buoy[:, None] * scene.gravity[None, :]


def assert_each_bubble_balanced(res, scene, force_tol: float = 1e-10) -> None:
    """Every bubble's recomputed residual is below ``force_tol`` (γR0), and equals the one
    the result reports to rounding."""
    r = bubble_residuals(res, scene)
    worst = float(np.sqrt((r * r).sum(axis=1)).max()) if r.size else 0.0
    assert worst < force_tol, f"largest recomputed bubble residual {worst:.3g} γR0"
    np.testing.assert_allclose(r, res.residual_forces, atol=1e-12 + 1e-9 * force_tol)


def require_two_threads() -> int:
    """The thread count a thread-determinism test compares with one thread (at most 2);
    skips visibly where numba has only one thread (such a test would compare one thread
    with one thread)."""
    import numba
    import pytest

    n = int(numba.config.NUMBA_NUM_THREADS)
    if n < 2:
        pytest.skip(f"needs ≥ 2 numba threads to compare thread counts (NUMBA_NUM_THREADS "
                    f"= {n})")
    return min(2, n)
