r"""The periodic capillary unit cell under the extended Morse-Witten law (Bo → 0).

The counterpart of eqs. XBF4 and XCf3 (:mod:`mwsim.theory.capillary`) for the law of
docs/mw-extended.md: one bubble of a periodic train in a square capillary touches four
walls at W_C/2 (directions ±x, ±y, force f_C each) and the films with its two neighbours
at L_B/2 (±z, force f_B each). Given f_B, the wall force is the root of the wall
displacement x_C(f_C, f_B) = W_C/2R0 − 1 on the stable branch (the first root from
f_C = 0; the walls stay unloaded, f_C = 0, while the free surface under the films alone
does not reach them), and L_B/2R0 = 1 + x_B(f_C, f_B). The law has no closed form, so
both come from its one-bubble displacements x = ∇Φ(f) (mwsim.models.mw_extended). The
curve ends where the six-contact ∇²Φ stops being negative definite.

Units: forces γR0, lengths R0 (L_B/2R0 and W_C/2R0 dimensionless).
"""

from __future__ import annotations

import functools
import math

import numpy as np

#: the six contact directions: four walls (±x, ±y), then the two films (±z)
CELL_NORMALS = np.array([[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0],
                         [0.0, -1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, -1.0]])
#: the wall-force bracket is scanned geometrically from this force (γR0) upward
F_C_SCAN_MIN = 1e-12
#: and no further than this force (γR0): past it the law has lost definiteness
F_C_SCAN_MAX = 20.0


def _forces(f_C: float, f_B: float) -> np.ndarray:
    return np.array([f_C] * 4 + [f_B] * 2)


@functools.cache
def _coupling():
    """(G, D) of the cell's fixed directions (mwsim.models.mw_extended.coupling_matrices)."""
    from mwsim.models.mw_extended import coupling_matrices
    return coupling_matrices(CELL_NORMALS)


def _displacements(f_C: float, f_B: float) -> np.ndarray:
    """x = ∇Φ(f) of the cell's six contacts (mwsim.models.mw_extended.bubble_terms)."""
    from mwsim.models.mw_extended import bubble_terms

    x = np.empty(6)
    bubble_terms(_forces(f_C, f_B), *_coupling(), x, np.empty((6, 6)))
    return x


def wall_force(f_B: float, confinement: float) -> float:
    """f_C (γR0) of the unit cell at film force f_B (γR0) and W_C/2R0: the first root of
    x_C(f_C) = W_C/2R0 − 1 from f_C = 0 (0 while the walls are not reached); NaN where
    there is none below F_C_SCAN_MAX."""
    from scipy.optimize import brentq

    x_C = float(confinement) - 1.0

    def gap(f_C):
        return float(_displacements(f_C, f_B)[0]) - x_C

    if gap(0.0) <= 0.0:
        return 0.0
    lo = F_C_SCAN_MIN
    if gap(lo) <= 0.0:
        return float(brentq(gap, 0.0, lo, xtol=1e-300, rtol=1e-15))
    while lo < F_C_SCAN_MAX:
        hi = lo * 2.0
        if gap(hi) <= 0.0:
            return float(brentq(gap, lo, hi, xtol=1e-15, rtol=1e-14))
        lo = hi
    return math.nan


def unit_cell(f_B, confinement):
    """(L_B/2R0, f_C) of the unit cell for each film force f_B (γR0, ≥ 0) at W_C/2R0 =
    ``confinement``: arrays of f_B's shape, NaN where the law has no stable solution (no
    wall-force root, or ∇²Φ of the six loaded contacts not negative definite)."""
    from mwsim.models.mw_extended import is_negative_definite

    fb = np.atleast_1d(np.asarray(f_B, dtype=np.float64))
    L = np.full(fb.shape, np.nan)
    fc = np.full(fb.shape, np.nan)
    for i, f in np.ndenumerate(fb):
        f_C = wall_force(float(f), confinement)
        if not math.isfinite(f_C) or not is_negative_definite(CELL_NORMALS, _forces(f_C, f)):
            continue
        fc[i] = f_C
        L[i] = 1.0 + float(_displacements(f_C, float(f))[4])
    return L, fc
