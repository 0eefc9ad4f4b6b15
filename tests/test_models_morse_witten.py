"""Physics checks of the Morse-Witten core (mwsim.models.morse_witten)."""

import math
import warnings

import numpy as np
import pytest

from mwsim.errors import ContactGeometryError, ModelValidityError, ValidityWarning
from mwsim.models import morse_witten as mw

AXES = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float)


def random_directions(rng, k, min_angle_deg=30.0):
    """k unit vectors, pairwise at least min_angle_deg apart (rejection sampling)."""
    out = []
    while len(out) < k:
        v = rng.normal(size=3)
        v /= np.linalg.norm(v)
        if all(np.degrees(np.arccos(np.clip(v @ u, -1, 1))) > min_angle_deg for u in out):
            out.append(v)
    return np.array(out)


# --- the scalar laws -------------------------------------------------------------------

def test_green_special_values():
    """G(π/2) = −1/8π and G(π) = 5/24π (eqs. Gpi2, Gpi)."""
    assert mw.green(np.pi / 2) == pytest.approx(-1 / (8 * np.pi), rel=1e-14)
    assert mw.green(np.pi) == pytest.approx(5 / (24 * np.pi), rel=1e-14)


def test_green_matches_definition_and_diverges_at_zero():
    th = np.linspace(0.05, np.pi, 50)
    ref = -(0.5 + 4 / 3 * np.cos(th) + np.cos(th) * np.log(np.sin(th / 2) ** 2)) / (4 * np.pi)
    np.testing.assert_allclose(mw.green(th), ref, rtol=1e-12, atol=1e-15)
    assert mw.green(1e-6) > mw.green(1e-3) > mw.green(0.1) > 0


def test_s_is_the_paper_self_term():
    """s(f) = f/(24π)[5 + 6 ln(f/8π)] = (f/4π) ln(f/Λ) with Λ = 8π e^(−5/6)."""
    f = np.logspace(-8, 0.5, 40)
    np.testing.assert_allclose(mw.s(f), f / (24 * np.pi) * (5 + 6 * np.log(f / (8 * np.pi))),
                               rtol=1e-12)
    assert mw.s(0.0) == 0.0 and mw.phi(0.0) == 0.0
    assert mw.s_prime(0.0) == -np.inf


@pytest.mark.parametrize("f", [1e-6, 1e-3, 0.05, 0.4, 1.0, 2.0])
def test_phi_prime_is_s_and_s_prime_by_finite_differences(f):
    h = 1e-6 * f
    assert (mw.phi(f + h) - mw.phi(f - h)) / (2 * h) == pytest.approx(mw.s(f), rel=1e-7, abs=1e-14)
    assert (mw.s(f + h) - mw.s(f - h)) / (2 * h) == pytest.approx(mw.s_prime(f), rel=1e-6)


def test_fused_terms_equal_the_three_laws():
    """s_terms (one logarithm, used by the inner solve) gives s, s' and φ of the paper's
    forms, φ through ln(f/8π) = ln(f/Λ) − 5/6, over eight decades of force."""
    for f in np.logspace(-8, 0.5, 60):
        s_, ds, ph = mw.s_terms(f)
        assert s_ == pytest.approx(mw.s(f), rel=1e-13, abs=1e-300)
        assert ds == pytest.approx(mw.s_prime(f), rel=1e-13)
        assert ph == pytest.approx(f * f * (1 + 3 * math.log(f / (8 * math.pi))) / (24 * math.pi),
                                   rel=1e-12)


def test_s_inverse_on_the_loading_branch():
    f = np.concatenate([np.logspace(-10, 0, 30), [2.0, 3.5, mw.F_TURN * 0.999]])
    for fi in f:
        assert mw.s_inverse(mw.s(fi)) == pytest.approx(fi, rel=1e-10)
    assert mw.s_inverse(0.0) == 0.0 and mw.s_inverse(1e-3) == 0.0
    assert mw.s_inverse(-10.0) == pytest.approx(mw.F_TURN)


# --- one bubble: Φ, ∇Φ, ∇²Φ, E --------------------------------------------------------

def test_displacements_are_the_gradient_of_phi():
    rng = np.random.default_rng(1)
    n = random_directions(rng, 7)
    f = rng.uniform(0.01, 0.8, 7)
    x = mw.displacements(n, f)
    h = 1e-7
    for i in range(7):
        e = np.zeros(7)
        e[i] = h
        fd = (mw.potential(n, f + e) - mw.potential(n, f - e)) / (2 * h)
        assert fd == pytest.approx(x[i], rel=1e-6, abs=1e-11)


def test_hessian_by_finite_differences_and_symmetric():
    rng = np.random.default_rng(2)
    n = random_directions(rng, 6)
    f = rng.uniform(0.05, 0.6, 6)
    H = mw.hessian(n, f)
    np.testing.assert_allclose(H, H.T)
    h = 1e-7
    for j in range(6):
        e = np.zeros(6)
        e[j] = h
        col = (mw.displacements(n, f + e) - mw.displacements(n, f - e)) / (2 * h)
        np.testing.assert_allclose(col, H[:, j], rtol=1e-6, atol=1e-9)
    assert np.all(np.linalg.eigvalsh(H) < 0)


def test_energy_derivative_is_minus_force():
    """E(x) = Φ(f*) − f*·x satisfies dE/dx_i = −f_i (Legendre transform)."""
    rng = np.random.default_rng(3)
    n = random_directions(rng, 6)
    f_true = rng.uniform(0.05, 0.5, 6)
    x = mw.displacements(n, f_true)
    h = 1e-7
    for i in range(6):
        e = np.zeros(6)
        e[i] = h
        dE = (mw.deformation_energy(n, x + e) - mw.deformation_energy(n, x - e)) / (2 * h)
        assert dE == pytest.approx(-f_true[i], rel=1e-6)


# --- one bubble: the solve reproduces the closed forms -----------------------------------

@pytest.mark.parametrize("f", [1e-9, 1e-4, 0.01, 0.2, 0.6, 1.0])
def test_two_plates_law(f):
    """Between two plates: x = (f/4π) ln(f/8π)."""
    x = f / (4 * np.pi) * np.log(f / (8 * np.pi))
    sol = mw.solve_bubble(AXES[4:], [x, x], warn=False)
    np.testing.assert_allclose(sol.forces, f, rtol=1e-10)


@pytest.mark.parametrize("f", [1e-9, 1e-4, 0.01, 0.2, 0.6, 0.95])
def test_cube_box_law(f):
    """Six equal wall forces: x = (f/4π) ln(e² f/8π)."""
    x = f / (4 * np.pi) * np.log(np.e ** 2 * f / (8 * np.pi))
    sol = mw.solve_bubble(AXES, [x] * 6, warn=False)
    np.testing.assert_allclose(sol.forces, f, rtol=1e-10)


def test_cuboid_law_with_unequal_faces():
    """x_k = (f_k/4π) ln(f_k/8π) + Σ_{l≠k} f_l/4π over the three face pairs."""
    fk = np.array([0.1, 0.3, 0.6])
    tot = fk.sum()
    xk = fk / (4 * np.pi) * np.log(fk / (8 * np.pi)) + (tot - fk) / (4 * np.pi)
    x = np.repeat(xk, 2)
    sol = mw.solve_bubble(AXES, x, warn=False)
    np.testing.assert_allclose(sol.forces, np.repeat(fk, 2), rtol=1e-10)


@pytest.mark.parametrize("fB,conf", [(0.05, 1.0), (0.3, 0.93), (0.7, 0.91), (0.2, 0.83)])
def test_capillary_closed_form_from_a_plain_list_of_directions(fB, conf):
    """Eqs. XBF2, XCf3: four walls at x_C, two neighbours at x_B → the closed-form forces."""
    from scipy.special import lambertw
    xC = conf - 1
    a = 4 * np.pi * xC - fB
    fC = float(np.real(a / lambertw(a * np.e / (8 * np.pi), -1))) if a < 0 else 0.0
    xB = fB / (4 * np.pi) * np.log(fB / (8 * np.pi)) + fC / (2 * np.pi)
    x = [xC] * 4 + [xB] * 2
    sol = mw.solve_bubble(AXES, x, warn=False)
    np.testing.assert_allclose(sol.forces, [fC] * 4 + [fB] * 2, rtol=1e-9, atol=1e-14)


def test_generic_directions_round_trip_and_warm_start():
    rng = np.random.default_rng(4)
    for _ in range(20):
        k = rng.integers(2, 10)
        n = random_directions(rng, k, 35.0)
        f = rng.uniform(0.0, 0.5, k)
        x = mw.displacements(n, f)
        sol = mw.solve_bubble(n, x, warn=False)
        np.testing.assert_allclose(sol.forces, f, rtol=1e-8, atol=1e-12)
        warm = mw.solve_bubble(n, x, f0=f * (1 + 0.01 * rng.normal(size=k)), warn=False)
        np.testing.assert_allclose(warm.forces, f, rtol=1e-8, atol=1e-12)
        assert warm.iterations <= sol.iterations + 1


def test_unreachable_contact_is_released_beyond_the_free_surface():
    """A wall placed beyond the bulging free surface carries no force (f = 0)."""
    f = 0.3
    xp = f / (4 * np.pi) * np.log(f / (8 * np.pi))
    bulge = mw.free_surface(AXES[4:], [f, f], [[1, 0, 0]])[0] - 1       # equator bulge
    assert bulge == pytest.approx(2 * f / (8 * np.pi))                   # −2 G(π/2) f
    n = np.vstack([AXES[4:], [[1, 0, 0]]])
    sol = mw.solve_bubble(n, [xp, xp, bulge + 1e-4], warn=False)
    assert sol.forces[2] == 0.0 and sol.released[2]
    np.testing.assert_allclose(sol.forces[:2], f, rtol=1e-10)
    # just inside the free surface: the wall takes a (small) load
    sol = mw.solve_bubble(n, [xp, xp, bulge - 1e-4], warn=False)
    assert sol.forces[2] > 0


def test_contact_onset_is_continuous():
    """Forces go continuously to 0 as a wall reaches the free surface (no jump, no NaN)."""
    n = np.vstack([AXES[4:], [[1, 0, 0]]])
    f = 0.3
    xp = f / (4 * np.pi) * np.log(f / (8 * np.pi))
    bulge = 2 * f / (8 * np.pi)
    forces = [mw.solve_bubble(n, [xp, xp, bulge - d], warn=False).forces[2]
              for d in (1e-2, 1e-4, 1e-6, 1e-8)]
    assert np.all(np.isfinite(forces)) and np.all(np.diff(forces) < 0) and forces[-1] < 1e-8


def test_vectorised_batch_equals_one_by_one():
    rng = np.random.default_rng(5)
    offsets = [0]
    ns, xs, fs = [], [], []
    for _ in range(30):
        k = int(rng.integers(1, 8))
        n = random_directions(rng, k, 35.0)
        f = rng.uniform(0.0, 0.5, k)
        ns.append(n)
        fs.append(f)
        xs.append(mw.displacements(n, f))
        offsets.append(offsets[-1] + k)
    forces = mw.solve_bubbles(np.array(offsets), np.vstack(ns), np.concatenate(xs), warn=False)
    for b in range(30):
        one = mw.solve_bubble(ns[b], xs[b], warn=False).forces
        np.testing.assert_allclose(forces[offsets[b]:offsets[b + 1]], one, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(one, fs[b], rtol=1e-8, atol=1e-12)
    phis, x = mw.potentials(np.array(offsets), np.vstack(ns), forces)
    np.testing.assert_allclose(x, np.concatenate(xs), atol=1e-12)


# --- validity ----------------------------------------------------------------------------

def test_force_above_one_warns_with_the_worst_value():
    f = 1.2
    x = f / (4 * np.pi) * np.log(f / (8 * np.pi))
    with pytest.warns(ValidityWarning, match="1.2"):
        mw.solve_bubble(AXES[4:], [x, x])


def test_nearly_parallel_contacts_are_an_error_naming_the_bubble():
    n = np.array([[0, 0, 1.0], [np.sin(0.1), 0, np.cos(0.1)], [0, 0, -1.0]])
    with pytest.raises(ContactGeometryError, match="bubble 7") as err:
        mw.solve_bubble(n, [-0.01, -0.01, -0.01], bubble=7)
    assert err.value.contacts == (0, 1) and err.value.angle_deg == pytest.approx(np.degrees(0.1))


def test_no_solution_past_the_turning_point_is_an_error():
    """Twelve fcc contacts compressed past f ≈ 0.56: ∇²Φ loses definiteness → error."""
    fcc = np.array([[a, b, 0] for a in (1, -1) for b in (1, -1)]
                   + [[a, 0, b] for a in (1, -1) for b in (1, -1)]
                   + [[0, a, b] for a in (1, -1) for b in (1, -1)], float) / np.sqrt(2)
    Gm = mw.green_matrix(fcc)

    def x_of(f):
        return mw.displacements(fcc, np.full(12, f))[0]

    fs = np.linspace(0.3, 0.8, 501)
    xs = np.array([x_of(f) for f in fs])
    f_turn = fs[np.argmin(xs)]
    assert 0.5 < f_turn < 0.62
    # the definiteness boundary sits at the turning point of the equal-force law
    assert mw.is_negative_definite(np.full(12, f_turn - 0.01), Gm)
    assert not mw.is_negative_definite(np.full(12, f_turn + 0.01), Gm)
    # compress beyond the minimum x: no solution exists → error, never a silent answer
    with pytest.raises(ModelValidityError, match="not negative definite"):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ValidityWarning)
            mw.solve_bubble(fcc, np.full(12, xs.min() - 1e-3), bubble=3)


def test_bad_arguments():
    with pytest.raises(ValueError):
        mw.solve_bubble(AXES, [0.0] * 5)
    with pytest.raises(ValueError):
        mw.solve_bubble(AXES, [np.nan] * 6)
    with pytest.raises(ValueError):
        mw.solve_bubble([[0, 0, 0], [0, 0, 1]], [0.0, 0.0])


def test_isolated_bubble_has_no_forces_and_a_round_surface():
    sol = mw.solve_bubble(AXES, [0.01] * 6)
    assert np.all(sol.forces == 0) and sol.energy == 0.0
    r = mw.free_surface(AXES, sol.forces, AXES)
    np.testing.assert_allclose(r, 1.0)
