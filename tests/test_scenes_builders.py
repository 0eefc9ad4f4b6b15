"""Scene builders: geometry, gravity convention, gas fractions, reproducible packings."""

import math

import numpy as np
import pytest

from mwsim.engine.state import Scene, gravity_from_tilt
from mwsim.errors import InputError
from mwsim.scenes.builders import (capillary_train, isolated_half_length, periodic_lattice,
                                   plates_lattice, random_packing, single_bubble)
from mwsim.theory import lattices as lat


def test_gravity_convention():
    assert np.allclose(gravity_from_tilt(90), [0, 0, -1])
    assert np.allclose(gravity_from_tilt(0), [-1, 0, 0])        # +x wall is the top wall
    g = gravity_from_tilt(30)
    assert g[1] == 0 and g[0] == pytest.approx(-math.cos(math.radians(30)))


def test_capillary_train_geometry_and_buoyancy():
    sc = capillary_train(5, 0.91, 90.0, 0.02)
    assert sc.walls.names == ("+x", "-x", "+y", "-y", "cap")
    assert np.all(np.diff(sc.positions[:, 2]) > 0)              # bubble 0 the lowest
    half = isolated_half_length(0.91)
    assert sc.walls["cap"].point[2] == pytest.approx(sc.positions[-1, 2] + half)
    assert np.allclose(np.diff(sc.positions[:, 2]), 2 * half)
    assert sc.walls["+x"].point[0] == pytest.approx(0.91)
    body = sc.body_forces()
    assert np.allclose(body, [0, 0, 4 * math.pi / 3 * 0.02])
    assert sc.axis == 2
    per = capillary_train(3, 0.9, period=1.9)
    assert per.box.periodic.tolist() == [False, False, True]
    assert per.box.lengths[2] == pytest.approx(5.7) and "cap" not in per.walls.names


def test_isolated_length_closed_form():
    from scipy.special import lambertw
    x_C = 0.91 - 1
    assert isolated_half_length(0.91) == pytest.approx(1 + 2 * x_C / lambertw(x_C * math.e / 2, -1).real)
    assert isolated_half_length(1.2) == 1.0
    with pytest.raises(InputError):
        isolated_half_length(0.5)


@pytest.mark.parametrize("name", ["sc", "bcc", "fcc"])
def test_periodic_lattice_gas_fraction(name):
    sc = periodic_lattice(name, (2, 3, 2), 0.7)
    vol = np.sum(4 * math.pi / 3 * sc.radii ** 3)
    assert vol / sc.box.volume == pytest.approx(0.7, rel=1e-13)
    assert sc.n_bubbles == 12 * lat.LATTICES[name][0]


def test_plates_lattice():
    sc = plates_lattice((4, 4), 1.9, 1.9, "hexagonal")
    assert sc.n_bubbles == 16 and sc.box.periodic.tolist() == [True, True, False]
    assert np.allclose(sc.positions[:, 2], 0.95)
    with pytest.raises(InputError, match="even"):
        plates_lattice((4, 3), 1.9, 1.9, "hexagonal")


def test_random_packing_protocol_is_reproducible():
    a = random_packing(50, 0.68, 0.1, seed=9)
    b = random_packing(50, 0.68, 0.1, seed=9)
    assert np.array_equal(a.positions, b.positions)
    assert a.radii.mean() == pytest.approx(1.0)
    assert np.sum(4 * math.pi / 3 * a.radii ** 3) / a.box.volume == pytest.approx(0.68)
    assert a.meta["pairwise_stage"]["converged"]
    bi = random_packing(40, 0.7, bidisperse=(0.5, 0.7), relax_pairwise=False)
    assert sorted(set(bi.radii.tolist())) == [0.5, 0.7]


def test_builders_reject_bad_input():
    with pytest.raises(InputError, match="count"):
        capillary_train(0, 0.9)
    with pytest.raises(InputError, match="gas_fraction"):
        periodic_lattice("fcc", 1, 1.2)
    with pytest.raises(InputError, match="lattice"):
        periodic_lattice("hcp", 1, 0.7)
    with pytest.raises(InputError, match="kind"):
        single_bubble("sphere")
    with pytest.raises(InputError):
        Scene(np.zeros((1, 3)), walls=single_bubble("plates", (1, 1, 0.5)).walls,
              gravity=[0, 0, 0])


def test_square_monolayer_between_plates_matches_cuboid_closed_form():
    """A square monolayer squeezed by plates: each bubble has 4 neighbours at 90° and two
    plates, so by symmetry x_k = (f_k/4π) ln(f_k/8π) + Σ_{l≠k} f_l/(4π) with f_x = f_y."""
    from mwsim.engine.relax import relax

    sc = plates_lattice((4, 4), spacing=2 * 0.96, gap=2 * 0.93, lattice="square")
    r = relax(sc, "mw")
    assert r.converged
    wall = r.contacts.wall >= 0
    f_p, f_l = r.contacts.force[wall].mean(), r.contacts.force[~wall].mean()
    assert np.ptp(r.contacts.force[wall]) < 1e-12 and np.ptp(r.contacts.force[~wall]) < 1e-12
    f = np.array([f_l, f_l, f_p])
    pred = f / (4 * math.pi) * np.log(f / (8 * math.pi)) + (f.sum() - f) / (4 * math.pi)
    assert np.allclose(pred, [-0.04, -0.04, -0.07], atol=1e-12)
