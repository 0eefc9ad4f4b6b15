"""The capillary unit cell under the extended law (mwsim.theory.capillary_extended), the
curve `mwsim experiment` draws beside Morse-Witten's.

References: Morse-Witten's closed forms (eqs. XBF4, XCf3, mwsim.theory.capillary), which
the law must approach as the forces vanish, by O(f² |ln f|) (docs/mw-extended.md); the
one-bubble solve of the law at the cell's planes (mwsim.models.mw_extended.solve_bubble,
forces from displacements, the inverse problem of the curve's); and the engine relaxing
the periodic one-bubble cell (contacts with its own image, a film on each side).
"""

import math
import warnings

import numpy as np
import pytest

from mwsim.engine.relax import relax
from mwsim.models import mw_extended as ext
from mwsim.scenes.builders import capillary_train
from mwsim.theory import capillary as mw_cap
from mwsim.theory import capillary_extended as cap


def test_reduces_to_morse_witten_as_the_forces_vanish():
    """At W_C/2R0 = 1 both forces vanish together: the lengths part by O(f² |ln f|)."""
    scaled = []
    for f in (1e-4, 1e-3, 1e-2):
        L, f_C = cap.unit_cell(f, 1.0)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            L_mw = mw_cap.axial_length(f, 1.0)
        scaled.append(abs(L[0] - L_mw) / (f * f * abs(math.log(f))))
        assert f_C[0] == pytest.approx(float(mw_cap.wall_force(f, 1.0)), rel=0.1)
    assert max(scaled) < 0.05


@pytest.mark.parametrize("confinement", [1.0, 0.93, 0.91, 0.83])
def test_the_law_solved_at_the_cells_planes_gives_back_its_forces(confinement):
    f_B = np.array([0.05, 0.4, 0.9, 1.4])
    L, f_C = cap.unit_cell(f_B, confinement)
    assert np.all(np.isfinite(L))
    for fb, l, fc in zip(f_B, L, f_C):
        x = [confinement - 1.0] * 4 + [l - 1.0] * 2
        forces = ext.solve_bubble(cap.CELL_NORMALS, x)
        assert forces[4:] == pytest.approx([fb, fb], rel=1e-7)
        assert forces[:4] == pytest.approx([fc] * 4, rel=1e-7, abs=1e-12)


def test_the_engine_relaxes_the_periodic_cell_onto_the_curve():
    """One bubble in a periodic capillary at W_C/2R0 = 0.91, L_B/2R0 = 0.89 (a cell where
    MW over-predicts SE by +21 %): its wall and film forces are the curve's."""
    scene = capillary_train(1, 0.91, period=2 * 0.89, end_cap=False)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = relax(scene, "mw-extended", method="newton")
    t = res.contacts
    film = [c for c in range(len(t)) if t.b[c] >= 0]
    walls = [c for c in range(len(t)) if t.b[c] < 0]
    assert len(walls) == 4 and film
    f_B = float(t.force[film[0]])
    L, f_C = cap.unit_cell(f_B, 0.91)
    assert L[0] == pytest.approx(0.89, abs=1e-7)
    assert t.force[walls] == pytest.approx([f_C[0]] * 4, rel=1e-6)
