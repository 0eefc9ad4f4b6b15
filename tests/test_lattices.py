"""Equal-force lattice laws (mwsim.theory.lattices) and the engine's periodic crystals."""

import math

import numpy as np
import pytest

from mwsim.engine.relax import relax
from mwsim.errors import ModelValidityError
from mwsim.models.morse_witten import green
from mwsim.scenes.builders import periodic_lattice
from mwsim.theory import lattices as lat


def test_green_sums_from_the_geometry():
    g2, g1 = float(green(math.pi / 2)), float(green(math.pi))
    assert lat.green_sum("sc") == pytest.approx(4 * g2 + g1, rel=1e-14)
    c = 1.0 / 3.0          # bcc: 3 neighbours at cos ±1/3 each, 1 opposite
    bcc = 3 * float(green(math.acos(c))) + 3 * float(green(math.acos(-c))) + g1
    assert lat.green_sum("bcc") == pytest.approx(bcc, rel=1e-14)
    assert [lat.coordination(k) for k in ("sc", "bcc", "fcc")] == [6, 8, 12]


@pytest.mark.parametrize("name", ["sc", "bcc", "fcc"])
def test_lattice_law_roundtrip_and_turning_point(name):
    ft = lat.turning_force(name)
    h = 1e-6
    # dx/df = 0 at the turning point, x decreasing before it
    assert (lat.displacement(ft + h, name) - lat.displacement(ft - h, name)) / (2 * h) == pytest.approx(0, abs=1e-6)
    for f in (0.01, 0.2, 0.9 * ft):
        assert lat.force(lat.displacement(f, name), name) == pytest.approx(f, rel=1e-10)
    assert lat.validity_limit(name) <= ft * (1 + 1e-12)
    with pytest.raises(ModelValidityError):
        lat.force(lat.displacement(ft, name) - 1e-3, name)
    for phi in (0.6, 0.7):
        assert lat.gas_fraction(lat.x_from_gas_fraction(phi, name), name) == pytest.approx(phi, rel=1e-13)


def test_fcc_turning_point_is_the_closed_form():
    """With all twelve forces equal, each contact's x = s(f) − f Σ_j G(θ_ij) (eq.
    interactionlaw), Σ over the other eleven fcc neighbours: 4 at 60°, 2 at 90°, 4 at
    120°, 1 at 180°. x(f) turns where s'(f) = (ln(f/Λ) + 1)/4π equals Σ G, so
    f* = Λ exp(4π Σ G − 1) (≈ 0.561)."""
    import math

    from mwsim.models import morse_witten as mw

    G = lambda deg: float(mw.green(math.radians(deg)))
    total = 4 * G(60) + 2 * G(90) + 4 * G(120) + G(180)
    assert lat.turning_force("fcc") == pytest.approx(mw.LAMBDA * math.exp(4 * math.pi * total - 1),
                                                     rel=1e-10)


@pytest.mark.parametrize("name, phi", [("sc", 0.65), ("bcc", 0.75), ("fcc", 0.80)])
def test_engine_crystal_equal_force_law_and_virial(name, phi):
    sc = periodic_lattice(name, (2, 2, 2), phi)
    assert sc.coordination == lat.coordination(name)
    r = relax(sc, "mw")
    assert r.converged
    x = lat.x_from_gas_fraction(phi, name)
    f = lat.force(x, name)
    assert len(r.contacts) == sc.n_bubbles * lat.coordination(name) // 2
    assert np.allclose(r.contacts.force, f, atol=1e-11)
    assert np.allclose(r.contacts.x_a, x, atol=1e-12)
    assert r.pressure == pytest.approx(lat.pressure(f, x, name), rel=1e-11)


def test_one_cell_crystal_uses_images():
    """A one-bubble sc cell touches itself through 3 image pairs: same law as 2×2×2."""
    r1 = relax(periodic_lattice("sc", (1, 1, 1), 0.65), "mw")
    assert len(r1.contacts) == 3 and np.all(r1.contacts.a == r1.contacts.b)
    f = lat.force(lat.x_from_gas_fraction(0.65, "sc"), "sc")
    assert np.allclose(r1.contacts.force, f, atol=1e-11)


def test_fcc_past_turning_point_fails_loudly():
    x_t = lat.displacement(lat.turning_force("fcc"), "fcc")
    phi = lat.gas_fraction(x_t - 0.005, "fcc")
    with pytest.raises(ModelValidityError) as info:
        relax(periodic_lattice("fcc", (1, 1, 1), phi), "mw")
    assert info.value.bubble is not None and len(info.value.contacts) == 12
    # just below the turning point the same crystal is fine
    phi_ok = lat.gas_fraction(lat.displacement(0.45, "fcc"), "fcc")
    r = relax(periodic_lattice("fcc", (1, 1, 1), phi_ok), "mw")
    assert np.allclose(r.contacts.force, 0.45, atol=1e-10)
