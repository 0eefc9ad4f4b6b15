r"""Equations of motion of overdamped bubbles: Durian's bubble model with wall drag.

Durian (Phys. Rev. Lett. 75, 4780 (1995)) lets every bubble move with the forces on it
balanced by viscous drag, inertia neglected. With the engine's residual force

    F_b = Σ_c (−F_c u_{b,c}) + F_buoy,b                    (units γR0)

(contact forces from the law, buoyancy from the scene's Bond number and gravity, exactly
the residual :func:`mwsim.relax` drives to zero; docs/theory.md "An energy for the
engine") the velocities v_b (units R0/τ) solve

    drag (v_b − u(r_b)) + pair_drag Σ_{c: b–j} (v_b − v_j) + wall_drag n_w,b v_b = F_b

* ``drag``: the mean-field drag against the imposed flow u (zero without a flow), Durian's
  b against the average velocity;
* ``pair_drag``: the local drag of the liquid films between touching bubbles, one term per
  loaded bubble–bubble contact c (F_c > 0) with the velocity relative to the partner; a
  bubble touching its own periodic image gets none (its relative velocity is zero);
* ``wall_drag``: the drag of the films on the walls, n_w,b the number of loaded wall
  contacts of bubble b (walls do not move).

In matrix form (drag I + pair_drag L + wall_drag W) V = F + drag U, with L the graph
Laplacian of the loaded bubble–bubble contacts and W = diag(n_w): a sparse, symmetric
positive definite system (drag > 0), the same for the three Cartesian components,
solved by a sparse LU factorisation (scipy.sparse.linalg.splu) for the three columns
at once. Bubbles that are held (not yet released) have v = 0: the system is solved for
the free bubbles only, a held partner entering as a bubble at rest.

Units: the coefficients are in γR0/(R0/τ) = γτ. The time unit is τ = η R0/γ with η the
viscosity of the liquid, so that each coefficient is a multiple of η R0, the scale of
Durian's b ~ η R (docs/dynamics.md says how to choose them).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import splu

from mwsim.errors import InputError


@dataclass(frozen=True)
class Drag:
    """Drag coefficients of the equations of motion (units γτ, τ = η R0/γ).

    ``drag`` > 0: mean-field drag against the imposed flow; ``pair_drag`` ≥ 0: drag on
    the velocity relative to each contacting bubble; ``wall_drag`` ≥ 0: drag per loaded
    wall contact. ``drag`` must be positive: it alone keeps the mobility system regular
    for a bubble without contacts.
    """

    drag: float = 1.0
    pair_drag: float = 0.0
    wall_drag: float = 0.0

    def __post_init__(self):
        check_coefficient("drag", self.drag, positive=True)
        check_coefficient("pair_drag", self.pair_drag, positive=False)
        check_coefficient("wall_drag", self.wall_drag, positive=False)


def check_coefficient(name: str, value, *, positive: bool) -> None:
    """InputError naming a drag coefficient that is not a finite number > 0 (``positive``)
    or ≥ 0."""
    ok = (not isinstance(value, bool) and isinstance(value, (int, float, np.floating))
          and math.isfinite(value) and (value > 0 if positive else value >= 0))
    if not ok:
        op = "> 0" if positive else "≥ 0"
        raise InputError(f"dynamics: {name} = {value!r}: must be a finite number {op} "
                         f"(units γτ, τ = η R0/γ)")


def loaded_pairs(ev) -> tuple[np.ndarray, np.ndarray]:
    """(a, b) of the evaluation's loaded bubble–bubble contacts between two different
    bubbles (F_c > 0; self-image contacts and wall contacts left out)."""
    cs = ev.contacts
    keep = (ev.forces > 0) & (cs.b >= 0) & (cs.a != cs.b)
    return cs.a[keep].astype(np.int64), cs.b[keep].astype(np.int64)


def wall_contact_counts(ev, n: int) -> np.ndarray:
    """(N,) number of loaded wall contacts n_w,b of each bubble."""
    cs = ev.contacts
    keep = (ev.forces > 0) & (cs.wall >= 0)
    return np.bincount(cs.a[keep].astype(np.int64), minlength=n).astype(np.float64)


def mobility_matrix(ev, n: int, coeffs: Drag, free: np.ndarray):
    """The drag matrix drag I + pair_drag L + wall_drag W restricted to the ``free``
    bubbles (boolean (N,)), as a scipy CSC matrix (units γτ), or its diagonal (a 1-D
    array) when ``pair_drag`` is 0."""
    diag = coeffs.drag + coeffs.wall_drag * wall_contact_counts(ev, n)
    if coeffs.pair_drag == 0.0:
        return diag[free]
    a, b = loaded_pairs(ev)
    p = coeffs.pair_drag
    diag = diag + p * (np.bincount(a, minlength=n) + np.bincount(b, minlength=n))
    index = np.full(n, -1, np.int64)
    index[free] = np.arange(int(free.sum()))
    both = free[a] & free[b]
    ia, ib = index[a[both]], index[b[both]]
    nf = int(free.sum())
    rows = np.concatenate([np.arange(nf), ia, ib])
    cols = np.concatenate([np.arange(nf), ib, ia])
    vals = np.concatenate([diag[free], np.full(2 * ia.shape[0], -p)])
    return sp.csc_matrix((vals, (rows, cols)), shape=(nf, nf))


def velocities(ev, coeffs: Drag, free: np.ndarray | None = None, flow=None) -> np.ndarray:
    """(N, 3) bubble velocities (R0/τ) at the evaluation ``ev`` (module docstring).

    ``free``: boolean (N,) of the bubbles that move (default all; held ones get v = 0);
    ``flow``: None or a callable u(positions) → (N, 3), the imposed flow (R0/τ) the
    mean-field drag acts against.
    """
    n = ev.positions.shape[0]
    free = np.ones(n, bool) if free is None else np.asarray(free, bool)
    rhs = np.array(ev.net, dtype=np.float64)
    if flow is not None:
        rhs += coeffs.drag * np.asarray(flow(ev.positions), dtype=np.float64)
    v = np.zeros((n, 3))
    if not free.any():
        return v
    A = mobility_matrix(ev, n, coeffs, free)
    if isinstance(A, np.ndarray):
        v[free] = rhs[free] / A[:, None]
    else:
        v[free] = splu(A).solve(np.ascontiguousarray(rhs[free]))
    return v


def release_times(scene, interval: float) -> np.ndarray:
    """(N,) release time of each bubble (τ) for bubbles released in turn every ``interval``
    (τ): the highest along −ĝ (closest to a cap above the train) first, the lowest last;
    interval 0 releases all at t = 0."""
    if isinstance(interval, bool) or not isinstance(interval, (int, float, np.floating)) \
            or not math.isfinite(interval) or interval < 0:
        raise InputError(f"dynamics: release_interval = {interval!r}: must be a finite "
                         f"number ≥ 0 (τ)")
    height = -(np.asarray(scene.positions) @ np.asarray(scene.gravity))
    rank = np.empty(scene.n_bubbles, np.int64)
    rank[np.argsort(-height, kind="stable")] = np.arange(scene.n_bubbles)
    return float(interval) * rank.astype(np.float64)
