"""Frames arranged for drawing: contact directions, both sides of a contact, pressure."""

import math

import numpy as np
import pytest

from mwsim.errors import InputError
from mwsim.models import morse_witten as mw
from mwsim.views import examples
from mwsim.views.scene import frame_view, load_frame


def test_plates_frame_directions_pressure_and_shape_planes(tmp_path):
    path = tmp_path / "plates.h5"
    f = examples.write_plates(path, gap=1.8)
    x = 0.9 - 1.0
    np.testing.assert_allclose(mw.displacements([[0, 0, -1], [0, 0, 1]], f), [x, x], atol=1e-13)
    v = load_frame(path)
    np.testing.assert_allclose(v.direction, [[0, 0, -1], [0, 0, 1]])          # −wall normal
    np.testing.assert_allclose(v.point_a[:, 2], [0.0, 1.8], atol=1e-13)      # on the plates
    F, d = f[0], 1.0 + x
    assert v.pressure[0] == pytest.approx(2 * F * d / (3 * 4 * math.pi / 3), rel=1e-13)
    assert v.max_force[0] == pytest.approx(f.max())


def test_periodic_self_contact_counts_on_both_sides(tmp_path):
    path = tmp_path / "cell.h5"
    f = examples.write_capillary_cell(path, confinement=0.91, length=1.9)
    v = load_frame(path)
    assert v.offsets.tolist() == [0, 6]                # 4 walls + the image contact twice
    dirs = v.entry_dir[v.entry_contact == 4]
    np.testing.assert_allclose(sorted(dirs[:, 2]), [-1.0, 1.0])
    # with the 6 directions and forces of the bubble, the MW law gives the cell's x
    x = mw.displacements(v.entry_dir, v.entry_f)
    np.testing.assert_allclose(np.sort(x), sorted([0.91 - 1] * 4 + [1.9 / 2 - 1] * 2), atol=1e-12)
    np.testing.assert_allclose(np.sort(v.entry_f), np.sort(f), rtol=1e-14)


def test_train_force_balance_with_buoyancy(tmp_path):
    """Each drop: Σ F n + buoyancy (4π/3)Bo (−z) = 0; every film is flat and shared."""
    bond = 0.03
    pos, c, _ = examples.capillary_train_state(4, 0.91, bond)
    v = frame_view(pos, np.ones(4), c, walls=examples.capillary_train_state(4, 0.91, bond)[2])
    for b in range(4):
        lo, hi = v.offsets[b], v.offsets[b + 1]
        net = -(v.entry_f[lo:hi, None] * v.entry_dir[lo:hi]).sum(axis=0)  # forces on the drop
        np.testing.assert_allclose(net + [0, 0, -4 * math.pi / 3 * bond], 0.0, atol=1e-12)
    films = c["b"] >= 0
    np.testing.assert_allclose(v.point_a[films], v.point_b[films], atol=1e-12)


def test_bad_frames_are_named():
    with pytest.raises(InputError, match="radii"):
        frame_view(np.zeros((2, 3)), [1.0], {"a": []})
    with pytest.raises(InputError, match="out of range"):
        frame_view(np.zeros((1, 3)), [1.0], {"a": [0], "b": [3], "wall": [-1],
                                             "shift": [[0, 0, 0]], "force": [0.1]})
    with pytest.raises(InputError, match="color_by"):
        frame_view(np.zeros((1, 3)), [1.0], {"a": []}).color_values("heat")
