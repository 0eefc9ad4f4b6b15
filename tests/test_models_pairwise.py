"""Pairwise laws: closed forms, force = −dU/dd, stiffness = dF/dd, the Lacasse table."""

import numpy as np
import pytest

from mwsim.errors import InputError
from mwsim.models import canonical_model_name
from mwsim.models.pairwise import LACASSE, PairwiseLaw, two_body_force, two_body_overlap


@pytest.mark.parametrize("name", ["two-body", "harmonic", "hertz"])
@pytest.mark.parametrize("sigma,rbar", [(2.0, 1.0), (1.2, 0.6), (0.7, 0.7)])
def test_force_is_minus_energy_gradient_and_stiffness_is_its_derivative(name, sigma, rbar):
    law = PairwiseLaw(name)
    d = sigma * np.array([0.82, 0.9, 0.97, 0.999])
    h = 1e-7 * sigma
    F, U, dF = law.evaluate(d, sigma, rbar)
    Fp, Up, _ = law.evaluate(d + h, sigma, rbar)
    Fm, Um, _ = law.evaluate(d - h, sigma, rbar)
    np.testing.assert_allclose(-(Up - Um) / (2 * h), F, rtol=1e-6, atol=1e-12)
    np.testing.assert_allclose((Fp - Fm) / (2 * h), dF, rtol=1e-5, atol=1e-10)
    assert np.all(F > 0) and np.all(dF < 0)


@pytest.mark.parametrize("name", ["two-body", "harmonic", "hertz"])
def test_no_force_beyond_contact(name):
    F, U, dF = PairwiseLaw(name).evaluate([2.0, 2.5], 2.0)
    assert np.all(F == 0) and np.all(U == 0) and np.all(dF == 0)


def test_harmonic_and_hertz_closed_forms():
    d, s = np.array([1.8, 1.95]), 2.0
    F, U, _ = PairwiseLaw("harmonic", k=3.0).evaluate(d, s)
    np.testing.assert_allclose(U, 1.5 * (1 - d / s) ** 2)
    np.testing.assert_allclose(F, 3.0 / s * (1 - d / s))
    F, U, _ = PairwiseLaw("hertz").evaluate(d, s)
    np.testing.assert_allclose(F, (1 / s) * (1 - d / s) ** 1.5)


@pytest.mark.parametrize("z", [6, 8, 12])
def test_two_body_law_is_the_paper_equation(z):
    """eq. masonlaw: f = κα((1+x)^−3 − 1)^(α−1)/(1+x)^4 with f = F/γR̄."""
    kappa, alpha = LACASSE[z]
    x = np.array([-0.2, -0.05, -0.001])
    ref = kappa * alpha * ((1 + x) ** -3 - 1) ** (alpha - 1) / (1 + x) ** 4
    np.testing.assert_allclose(two_body_force(x, z), ref)
    F, _, _ = PairwiseLaw("two-body", z=z).evaluate(2 * (1 + x), 2.0)   # equal bubbles, R = 1
    np.testing.assert_allclose(F, ref)
    np.testing.assert_allclose(two_body_force(two_body_overlap(ref, z), z), ref, rtol=1e-10)


def test_two_body_small_overlap_is_nearly_harmonic_for_z6():
    """α(6) = 2.2: f ∝ (−x)^1.2 for small overlaps (paper, section twobody)."""
    x = np.array([-1e-4, -1e-3])
    f = two_body_force(x, 6)
    slope = np.log(f[1] / f[0]) / np.log(10)
    assert slope == pytest.approx(1.2, abs=4e-3)   # corrections O(x) at x = −1e-3


def test_table_values_and_bad_input():
    """κ(z), α(z) as published: Lacasse, Grest, Levine, Mason and Weitz, Phys. Rev. E 54,
    5436 (1996), Table 1 (κ = 12πC; z = 6 with κ = 0.78, the value the paper quotes for
    its two-body curves after eq. masonlaw)."""
    assert LACASSE[6] == (0.78, 2.2) and LACASSE[8] == (1.01, 2.3) and LACASSE[12] == (2.07, 2.5)
    with pytest.raises(InputError, match="z = 7"):
        PairwiseLaw("two-body", z=7)
    with pytest.raises(InputError, match="allowed"):
        PairwiseLaw("spring")
    with pytest.raises(InputError, match="k must be positive"):
        PairwiseLaw("harmonic", k=-1.0)
    with pytest.raises(InputError, match="force must be"):
        two_body_overlap(-0.1)
    with pytest.raises(InputError, match="z = 5"):
        two_body_force(-0.1, z=5)


def test_model_names_and_alias():
    assert canonical_model_name("MW") == "morse-witten"
    assert canonical_model_name("two-body") == "two-body"
    with pytest.raises(InputError, match="did you mean 'harmonic'"):
        canonical_model_name("harmonik")


@pytest.mark.parametrize("z", sorted(LACASSE))
def test_two_body_law_is_accurate_near_contact(z):
    """F, U and dF/dd of eq. masonlaw against long-double arithmetic, down to overlaps of
    1e-11: P = (1+x)^−3 − 1 is formed without the cancellation of y^−3 − 1."""
    kappa, alpha = LACASSE[z]
    sigma, rbar = 1.2, 0.6
    d = sigma * (1.0 - np.array([0.3, 0.05, 1e-3, 1e-7, 1e-11]))
    F, U, dF = PairwiseLaw("two-body", z=z).evaluate(d, sigma, rbar)
    L = np.longdouble
    u = (L(sigma) - d.astype(L)) / L(sigma)         # 1 − y, exact in the subtraction
    y = L(1) - u
    P = u * (1 + y + y * y) / y ** 3
    a = L(alpha)
    F_ref = L(rbar) * L(kappa) * a * P ** (a - 1) / y ** 4
    U_ref = L(kappa) * L(sigma) * L(rbar) / 3 * P ** a
    dF_ref = L(rbar) * L(kappa) * a * ((a - 1) * P ** (a - 2) * (-3) / y ** 8
                                       - 4 * P ** (a - 1) / y ** 5) / L(sigma)
    for got, ref in ((F, F_ref), (U, U_ref), (dF, dF_ref)):
        assert np.all(np.abs(got - ref.astype(float)) <= 1e-13 * np.abs(ref.astype(float)))
