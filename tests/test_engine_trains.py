"""Capillary trains of 20 bubbles under buoyancy against Appendix A, bubble by bubble.

The engine knows nothing about Appendix A: it only sees walls, neighbours and buoyancy.
"""

import math

import numpy as np
import pytest

from mwsim.engine.relax import relax
from mwsim.scenes.builders import capillary_train
from mwsim.theory import appendix_a

C = 0.91
BO = 0.01


def bubble_forces(r, n):
    idx = r.contacts.of_bubble(n)
    d = {}
    for i in idx:
        name = r.contacts.wall_name[i]
        if name:
            d[name] = r.contacts.force[i]
        else:
            other = r.contacts.b[i] if r.contacts.a[i] == n else r.contacts.a[i]
            d["Bt" if other > n else "Bb"] = r.contacts.force[i]
    d.setdefault("Bb", 0.0)
    return d


@pytest.fixture(scope="module")
def vertical():
    return relax(capillary_train(20, C, 90.0, BO), "mw", method="newton")


@pytest.fixture(scope="module")
def tilted():
    return relax(capillary_train(20, C, 30.0, BO), "mw", method="newton")


def test_vertical_train_reproduces_appendix_a(vertical):
    r = vertical
    assert r.converged, r.reason
    for n in range(20):
        sol = appendix_a.solve_train_bubble(n + 1, C, BO, 90.0)
        d = bubble_forces(r, n)
        top = d.get("cap", d.get("Bt"))
        assert top == pytest.approx(sol.f_Bt, abs=1e-9)
        assert d["Bb"] == pytest.approx(sol.f_Bb, abs=1e-9)
        for w in ("+x", "-x", "+y", "-y"):
            assert d[w] == pytest.approx(sol.f_Cv, abs=1e-9)
        assert r.axial_length[n] / 2 == pytest.approx(sol.L_B_over_2R0, abs=1e-9)
    # the top contact (against the cap) reaches f ≈ 0.84 = 20 (4π/3) Bo
    assert bubble_forces(r, 19)["cap"] == pytest.approx(20 * 4 * math.pi / 3 * BO, abs=1e-9)
    assert r.validity.ok


def test_tilted_train_reproduces_appendix_a(tilted):
    """β = 30°: the +x wall is the top wall. Appendix A assumes neighbour contacts exactly
    along the axis; in the engine the bubbles' lateral offsets differ slightly along the
    train (their wall forces differ), tilting the neighbour contacts by ~1e-4 rad, so the
    agreement is ~1e-5 rather than round-off."""
    r = tilted
    assert r.converged, r.reason
    sb, cb = math.sin(math.radians(30.0)), math.cos(math.radians(30.0))
    for n in range(20):
        sol = appendix_a.solve_train_bubble(n + 1, C, BO, 30.0)
        d = bubble_forces(r, n)
        top = d.get("cap", d.get("Bt"))
        assert top == pytest.approx(sol.f_Bt, abs=2e-5)
        assert d["Bb"] == pytest.approx(sol.f_Bb, abs=2e-5)
        assert d["+x"] == pytest.approx(sol.f_Ct, abs=2e-5)
        assert d["-x"] == pytest.approx(sol.f_Cb, abs=2e-5)
        assert d["+y"] == pytest.approx(sol.f_Cv, abs=2e-5)
        assert d["-y"] == pytest.approx(d["+y"], abs=1e-9)
        assert r.axial_length[n] / 2 == pytest.approx(sol.L_B_over_2R0, abs=2e-5)
        # eqs. constraint2–3, up to the slight tilt of the neighbour contacts
        assert d["+x"] - d["-x"] == pytest.approx(4 * math.pi / 3 * BO * cb, abs=2e-5)
        assert top - d["Bb"] == pytest.approx(4 * math.pi / 3 * BO * sb, abs=2e-5)
    # the full vector balance of every bubble is exact
    assert np.abs(r.residual_forces).max() < 1e-10


def test_train_bubbles_stacked_with_bubble_zero_lowest(vertical):
    z = vertical.positions[:, 2]
    assert np.all(np.diff(z) > 0)
    assert np.allclose(vertical.positions[:, :2], 0.0, atol=1e-9)


@pytest.mark.parametrize("confinement", [1.0, 0.93, 0.91, 0.83])
def test_horizontal_train_matches_appendix_a_and_lifts_off_the_bottom_wall(confinement):
    """β = 0: no axial load; buoyancy presses each bubble on the top (+x) wall.

    The films between neighbours carry f → 0 (contacts at onset, s'(0) = −∞) and at
    W_C/2R0 = 1 the bottom wall unloads (Appendix A) — a hard case for the inner solve.
    """
    from mwsim.engine.relax import relax
    from mwsim.scenes.builders import capillary_train
    from mwsim.theory import appendix_a

    import warnings

    from mwsim.errors import ValidityWarning

    Bo = 0.0432
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = relax(capillary_train(6, confinement, tilt_deg=0.0, bond=Bo), "morse-witten",
                    method="newton", force_tol=1e-10)
    assert res.converged
    warned = any(issubclass(w.category, ValidityWarning) for w in caught)
    assert warned == (res.validity.worst > 1.0)      # at 0.83 the top wall passes f = 1
    sol = appendix_a.solve(0.0, 0.0, confinement, Bo, 0.0, warn=False)
    np.testing.assert_allclose(res.axial_length / 2, sol.L_B_over_2R0, rtol=1e-7)
    t = res.contacts
    top = t.f_a[np.array([n == "+x" for n in t.wall_name])]
    np.testing.assert_allclose(top, sol.f_Ct, rtol=1e-6)
    bottom = np.array([n == "-x" for n in t.wall_name])
    if confinement == 1.0:
        assert not bottom.any(), "the bottom wall lifts off at W_C/2R0 = 1"
    else:
        np.testing.assert_allclose(t.f_a[bottom], sol.f_Cb, rtol=1e-6)
