"""Capillary train, Bo → 0: the closed forms of paper section 2.2 (eqs. XBF2–XBF4,
XCf2–XCf3, aspectratio, IsolatedBubbles), their inverse, the R0 calibration, the force
calculation and the two-body prediction."""

import math
import warnings

import numpy as np
import pytest

from mwsim.errors import InputError, ModelValidityError, ValidityWarning
from mwsim.theory import capillary as cap

PI = math.pi
CONFS = (1.0, 0.93, 0.91, 0.83)


def xC_residual(f_B, f_C, c):
    """eq. XCf2: x_C − [(f_C/4π) ln(e f_C/8π) + f_B/4π]."""
    return (c - 1.0) - (f_C / (4 * PI) * np.log(math.e * f_C / (8 * PI)) + f_B / (4 * PI))


# ---------------------------------------------------------------------------
# Green's function values used by the reduction (eqs. Gpi2, Gpi)
# ---------------------------------------------------------------------------

def test_green_constants_match_the_green_function():
    from mwsim.models.morse_witten import green
    assert cap.G_HALF_PI == pytest.approx(float(green(PI / 2)), rel=1e-14, abs=0)
    assert cap.G_PI == pytest.approx(float(green(PI)), rel=1e-14, abs=0)
    assert cap.G_HALF_PI == pytest.approx(-1 / (8 * PI), rel=1e-15)
    assert cap.G_PI == pytest.approx(5 / (24 * PI), rel=1e-15)


# ---------------------------------------------------------------------------
# Lambert W₋₁
# ---------------------------------------------------------------------------

def _h(t):
    """log1p(t) − t, accurate for small t (series), for the branch-point check."""
    t = np.asarray(t, float)
    out = np.log1p(t) - t
    small = np.abs(t) < 0.05
    ts = t[small]
    out[small] = sum((-1) ** (k + 1) * ts**k / k for k in range(2, 30))
    return out


def test_lambert_wm1_solves_its_equation_near_the_branch_point():
    # W = −1 − t with (1 + t) e^(−t) = 1 − q, i.e. log1p(t) − t = log1p(−q): a form of
    # the defining equation that stays well conditioned as q → 0 (z → −1/e)
    q = np.logspace(-15, -0.5, 60)
    w = cap.lambert_wm1((q - 1) / math.e, q)
    t = -1.0 - w
    assert np.all(t > 0)
    # error in t (= error in W) from the residual: δt = δh / h'(t), h'(t) = −t/(1 + t);
    # W near −1 is stored to ≈ 1.1e-16, so a few ulps is all that can be asked
    dt = (_h(t) - np.log1p(-q)) / (-t / (1 + t))
    assert np.max(np.abs(dt)) < 5e-16
    assert cap.lambert_wm1(-1 / math.e, 0.0)[()] == -1.0


def test_lambert_wm1_far_from_the_branch_point_and_at_zero():
    z = -np.logspace(-300, np.log10(0.3), 50)
    w = cap.lambert_wm1(z)
    # w e^w = z in log form (|w| up to ≈ 700 amplifies ulps in e^w)
    np.testing.assert_allclose(w + np.log(-w), np.log(-z), rtol=4e-16)
    assert np.all(w < -1)
    assert cap.lambert_wm1(0.0)[()] == -np.inf


def test_lambert_wm1_continuous_across_the_series_switch():
    q0 = 1e-4
    wl = cap.lambert_wm1((q0 * (1 - 1e-9) - 1) / math.e, q0 * (1 - 1e-9))
    wr = cap.lambert_wm1((q0 * (1 + 1e-9) - 1) / math.e, q0 * (1 + 1e-9))
    # dW/dq ≈ −1/√(2q) = −70.7: a change of 2e-13 in q moves W by ≈ 1.4e-11
    assert abs(wl - wr) < 3e-11


# ---------------------------------------------------------------------------
# wall force, eq. XCf3
# ---------------------------------------------------------------------------

@pytest.mark.parametrize("c", CONFS)
def test_wall_force_solves_eq_XCf2(c):
    fb = np.linspace(0.0, min(1.5, cap.max_force_real(c)), 40)
    fc = cap.wall_force(fb, c)
    assert np.all(fc > 0) if c < 1 else np.all(fc[1:] > 0)
    loaded = fc > 0
    np.testing.assert_allclose(xC_residual(fb[loaded], fc[loaded], c), 0.0, atol=2e-15)
    # W₋₁ is the branch with the small-force asymptotics x ~ f ln f: f_C below 8π/e²
    assert np.all(fc <= cap.F_C_BRANCH)


def test_walls_unload_while_4pi_xC_exceeds_f_B():
    c = 1.05
    onset = 4 * PI * (c - 1)
    fb = np.linspace(0, onset, 20)
    assert np.all(cap.wall_force(fb, c) == 0.0)
    # two-plate law for the neighbours when the walls carry nothing
    np.testing.assert_allclose(cap.axial_length(fb[1:], c) - 1,
                               fb[1:] / (4 * PI) * np.log(fb[1:] / (8 * PI)), rtol=1e-14)
    # the wall force rises continuously from zero past the onset
    above = cap.wall_force(onset * (1 + np.array([1e-12, 1e-8, 1e-4])), c)
    assert np.all(above > 0) and np.all(np.diff(above) > 0) and above[0] < 1e-12


def test_wall_force_continuous_at_the_branch_point_and_beyond_it_an_error():
    c = 0.91
    fmax = cap.max_force_real(c)
    assert fmax == pytest.approx(4 * PI * (c - 1) + 8 * PI / math.e**2, rel=1e-15)
    at = cap.wall_force(fmax, c)
    assert at == pytest.approx(8 * PI / math.e**2, rel=1e-12)
    eps = np.logspace(-15, -3, 25)
    near = cap.wall_force(fmax * (1 - eps), c)
    assert np.all(np.isfinite(near))
    # square-root approach to the branch point: f_C(fmax) − f_C ∝ √ε
    gap = at - near
    assert np.all(gap >= 0) and np.all(np.diff(gap) > 0)
    ratio = gap[-8:] / np.sqrt(eps[-8:])
    np.testing.assert_allclose(ratio, ratio[-1], rtol=0.05)
    with pytest.raises(ModelValidityError, match="−1/e"):
        cap.wall_force(fmax * (1 + 1e-9), c)
    with pytest.raises(ModelValidityError, match="1 − 2/e²"):
        cap.wall_force(0.0, 0.7)


def test_wall_force_continuous_as_f_B_goes_to_zero():
    for c in (0.83, 0.91, 1.0):
        f0 = cap.wall_force(0.0, c)
        small = cap.wall_force(np.array([1e-300, 1e-100, 1e-14, 1e-10]), c)
        assert np.all(np.isfinite(small))
        assert np.all(np.abs(small - f0) <= 1e-8 + 1e-8 * f0)
    # at W_C/2R0 = 1 the walls load as f_C ≈ f_B/(−ln f_B) → 0
    assert cap.wall_force(1e-100, 1.0) == pytest.approx(1e-100 / (math.log(8 * PI / (math.e**2 * 1e-100))), rel=0.02)


# ---------------------------------------------------------------------------
# axial length, eqs. XBF2–XBF4, and the generic per-bubble solve
# ---------------------------------------------------------------------------

@pytest.mark.parametrize("c,fb", [(1.0, 0.3), (0.93, 0.1), (0.91, 0.5), (0.91, 0.9), (0.83, 0.4),
                                  (1.05, 0.2), (1.05, 1.0)])
def test_closed_form_equals_generic_per_bubble_solve(c, fb):
    """Six plain contact directions ±x, ±y (walls at x_C) and ±z (neighbours at x_B from
    eq. XBF4): the general MW solver gives back f_C four times and f_B twice."""
    from mwsim.models.morse_witten import solve_bubble
    x_B = cap.axial_length(fb, c, warn=False) - 1.0
    x = np.array([c - 1.0] * 4 + [x_B] * 2)
    sol = solve_bubble(cap.SIX_DIRECTIONS, x, warn=False)
    np.testing.assert_allclose(sol.forces[4:], fb, rtol=1e-10, atol=1e-13)
    np.testing.assert_allclose(sol.forces[:4], cap.wall_force(fb, c), rtol=1e-10, atol=1e-13)


def test_axial_length_is_eq_XBF4_written_out():
    c, fb = 0.91, np.linspace(0.01, 1.2, 30)
    W = np.array([float(cap.lambert_wm1(math.e / 2 * (c - 1) - math.e / (8 * PI) * f)) for f in fb])
    xbf4 = 1 + fb / (4 * PI) * np.log(fb / (8 * PI)) + (4 * PI * c - 4 * PI - fb) / (2 * PI * W)
    np.testing.assert_allclose(cap.axial_length(fb, c, warn=False), xbf4, rtol=1e-14)


def test_isolated_length_is_the_f_B_to_zero_limit():
    c = np.array([0.75, 0.8, 0.83, 0.91, 0.93, 0.99, 1.0, 1.2])
    iso = cap.isolated_length(c)
    np.testing.assert_allclose(iso, cap.axial_length(np.zeros_like(c), c, warn=False), rtol=1e-15)
    np.testing.assert_allclose(cap.axial_length(1e-13, c, warn=False), iso, atol=1e-11)
    # eq. deformatop, x_B = 2 x_C / W₋₁(x_C e/2), and a sphere when it does not touch
    x_C = c - 1
    touching = x_C < 0
    W = cap.lambert_wm1(x_C[touching] * math.e / 2)
    np.testing.assert_allclose(iso[touching] - 1, 2 * x_C[touching] / W, rtol=1e-14)
    assert np.all(iso[~touching] == 1.0)
    # confined bubbles are longer than wide and longer than a sphere
    assert np.all(iso[touching] > 1.0) and np.all(np.diff(iso[touching]) < 0)


def test_aspect_ratio_fit_agrees_with_eq_aspectratio():
    c = np.linspace(0.80, 1.0, 21)
    fit = cap.aspect_ratio_fit(c)
    exact = cap.aspect_ratio_exact(c)
    assert cap.aspect_ratio_fit(1.0) == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(fit, exact, rtol=0.011)
    assert np.all(np.diff(fit) < 0)
    with pytest.warns(ValidityWarning):
        cap.aspect_ratio_fit(0.7)


# ---------------------------------------------------------------------------
# validity: ∇²Φ of the six contacts, and the turning point of L_B(f_B)
# ---------------------------------------------------------------------------

def _turning_force(c):
    """f_B where L_B(f_B) is smallest (eq. XBF4: the train turns back there), found by
    scanning L_B on a grid and a bounded minimisation around the lowest grid point: an
    independent computation of the validity limit (which validity_limit finds from the
    determinant of ∇²Φ's symmetric block)."""
    from scipy.optimize import minimize_scalar

    def length(f):
        try:
            return cap.axial_length(f, c, warn=False)
        except ModelValidityError:          # past the real wall force: no train at all
            return np.nan

    grid = np.linspace(0.05, 2.0, 196)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        L = np.array([length(f) for f in grid], dtype=float)
    k = int(np.nanargmin(L))
    res = minimize_scalar(lambda f: cap.axial_length(f, c, warn=False),
                          bounds=(grid[k - 1], grid[k + 1]), method="bounded",
                          options={"xatol": 1e-10})
    return float(res.x)


@pytest.mark.parametrize("c", [0.91, 0.83, 0.93])
def test_validity_limit_is_the_turning_point_of_the_train(c):
    fstar = cap.validity_limit(c)
    assert fstar == pytest.approx(_turning_force(c), abs=1e-6)
    assert cap.validity(fstar * (1 - 1e-9), c) and not cap.validity(fstar * (1 + 1e-9), c)
    # the limit is where L_B(f_B) turns back: dL/df_B = 0 (symmetric block singular)
    assert cap._det_symmetric(fstar * (1 - 1e-6), c) > 0 > cap._det_symmetric(fstar * (1 + 1e-6), c)
    h = 1e-5
    L = lambda f: cap.axial_length(f, c, warn=False)
    slope_before = (L(fstar - h) - L(fstar - 2 * h)) / h
    slope_after = (L(fstar + 2 * h) - L(fstar + h)) / h
    assert slope_before < 0 < slope_after


def test_validity_mask_and_warning():
    c = 0.91
    fb = np.array([0.0, 0.5, 1.0, 1.3, 1.35, 2.0, 2.5])
    ok = cap.validity(fb, c)
    assert ok.tolist() == [True, True, True, True, False, False, False]   # 2.5: no real W
    with pytest.warns(ValidityWarning) as record:
        cap.axial_length(1.35, c)
    assert any("not negative definite" in str(r.message) for r in record)
    with pytest.warns(ValidityWarning, match="> 1"):
        cap.axial_length(1.2, c)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        cap.axial_length(0.5, c)


def test_closed_form_point_flags():
    assert cap.closed_form_point(0.5, 0.91)["status"] == "ok"
    assert cap.closed_form_point(1.2, 0.91)["status"] == "force-above-1"
    assert cap.closed_form_point(1.0, 0.83)["status"] == "not-negative-definite"
    p = cap.closed_form_point(1.3, 0.83)
    assert p["status"] == "no-solution" and p["L_B_over_2R0"] is None and p["valid"] is False


# ---------------------------------------------------------------------------
# inverse: f_B from L_B
# ---------------------------------------------------------------------------

@pytest.mark.parametrize("c", CONFS + (1.05,))
def test_force_from_length_round_trips(c):
    fstar = cap.validity_limit(c)
    fb = np.linspace(0.0, fstar * 0.999, 15)
    L = cap.axial_length(fb, c, warn=False)
    back = cap.force_from_length(L, c)
    np.testing.assert_allclose(back, fb, atol=1e-9, rtol=1e-9)
    np.testing.assert_allclose(cap.axial_length(back, c, warn=False), L, atol=1e-14)


@pytest.mark.parametrize("c", (0.93, 0.91, 0.97))
def test_cubic_bubble_where_length_equals_width(c):
    """At L_B = W_C all six contacts are equivalent: f_B = f_C, and both obey the cube-box
    law x = (f/4π) ln(e² f/8π) (the only point where the two-body fit can be right)."""
    fb = cap.force_from_length(c, c)
    assert fb == pytest.approx(cap.wall_force(fb, c), rel=1e-9)
    assert c - 1 == pytest.approx(fb / (4 * PI) * math.log(math.e**2 * fb / (8 * PI)), abs=1e-13)


def test_force_from_length_edges():
    c = 0.91
    iso = cap.isolated_length(c)
    assert cap.force_from_length(iso, c) == 0.0
    assert cap.force_from_length(iso + 0.1, c) == 0.0     # neighbours do not touch
    Lmin = cap.axial_length(cap.validity_limit(c), c, warn=False)
    with pytest.raises(ModelValidityError, match="shorter"):
        cap.force_from_length(Lmin - 1e-3, c)


# ---------------------------------------------------------------------------
# R0 calibration from L_B at zero tilt
# ---------------------------------------------------------------------------

@pytest.mark.parametrize("c", (0.82, 0.83, 0.91, 0.97))
def test_radius_calibration_round_trips(c):
    W_C = 0.78e-3                       # metres: the unit comes back unchanged
    R0 = W_C / (2 * c)
    L_exact = 2 * R0 * cap.isolated_length(c)
    assert cap.radius_from_zero_tilt_length(L_exact, W_C, "exact") == pytest.approx(R0, rel=1e-12)
    L_fit = W_C * cap.aspect_ratio_fit(c)
    assert cap.radius_from_zero_tilt_length(L_fit, W_C, "fit") == pytest.approx(R0, rel=1e-12)
    rc = cap.radius_calibration(L_exact, W_C)
    assert rc.R0_exact == pytest.approx(R0, rel=1e-12)
    assert rc.relative_difference == pytest.approx((rc.R0_fit - rc.R0_exact) / rc.R0_exact, rel=1e-14)
    assert 0 < abs(rc.relative_difference) < 0.01      # the fit is good to < 1 % in R0


def test_radius_calibration_free_sphere_and_errors():
    # shorter than the capillary is wide: the bubble does not touch the walls
    assert cap.radius_from_zero_tilt_length(0.7, 1.0, "exact") == pytest.approx(0.35)
    assert cap.radius_from_zero_tilt_length(0.7, 1.0, "fit") == pytest.approx(0.35)
    with pytest.raises(ModelValidityError):
        cap.radius_from_zero_tilt_length(2.5, 1.0, "exact")
    with pytest.raises(InputError, match="method"):
        cap.radius_from_zero_tilt_length(1.2, 1.0, "cubic")
    with pytest.raises(InputError, match="W_C"):
        cap.radius_from_zero_tilt_length(1.2, -1.0)


# ---------------------------------------------------------------------------
# the experiment's force calculation
# ---------------------------------------------------------------------------

def test_experiment_forces():
    n = np.arange(1, 8)
    ef = cap.experiment_forces(n, 30.0, 0.06)
    unit = 4 * PI / 3 * 0.06 * 0.5
    np.testing.assert_allclose(ef.f_bottom, unit * (n - 1), rtol=1e-15)
    np.testing.assert_allclose(ef.f_top[:-1], ef.f_bottom[1:], rtol=1e-15)   # F_B(n+1)
    np.testing.assert_allclose(ef.f, unit * (n - 0.5), rtol=1e-15)
    assert ef.f_bottom[0] == 0.0                                             # bottom bubble
    assert np.all(cap.experiment_forces(n, 0.0, 0.06).f == 0.0)              # horizontal


def test_experiment_forces_si_matches_dimensionless():
    R0, drho, gamma, g = 0.45e-3, 998.0, 0.034, 9.81
    Bo = cap.bond_number(R0, drho, gamma, g)
    ef = cap.experiment_forces_si(np.arange(1, 5), 17.0, R0, drho, gamma, g)
    ref = cap.experiment_forces(np.arange(1, 5), 17.0, Bo)
    np.testing.assert_allclose(ef.f, ref.f, rtol=1e-13)
    # F_B(n) = sin β g ρ (n − 1) (4/3) π R0³ in newtons
    np.testing.assert_allclose(ef.F_bottom, math.sin(math.radians(17)) * g * drho
                               * np.arange(0, 4) * 4 / 3 * PI * R0**3, rtol=1e-13)


def test_experiment_forces_bad_input():
    with pytest.raises(InputError, match="n"):
        cap.experiment_forces(0, 10, 0.05)
    with pytest.raises(InputError, match="tilt_deg"):
        cap.experiment_forces(1, 120, 0.05)
    with pytest.raises(InputError, match="bond"):
        cap.experiment_forces(1, 10, -0.05)


# ---------------------------------------------------------------------------
# the two-body prediction
# ---------------------------------------------------------------------------

def test_two_body_prediction_each_contact_on_its_own():
    from mwsim.models.pairwise import two_body_force
    c = 0.91
    fb = np.array([0.0, 0.2, 0.5, 1.0])
    pred = cap.two_body_prediction(fb, c)
    np.testing.assert_allclose(two_body_force(pred.L_B_over_2R0 - 1), fb, rtol=1e-12, atol=1e-14)
    kappa, alpha, x = 0.78, 2.2, c - 1
    f_C = kappa * alpha * ((1 + x) ** -3 - 1) ** (alpha - 1) / (1 + x) ** 4
    np.testing.assert_allclose(pred.f_C, f_C, rtol=1e-14)
    # no coupling: the wall force ignores f_B, unlike Morse-Witten's, which grows with it
    assert np.ptp(pred.f_C) == 0.0
    assert np.all(np.diff(cap.wall_force(fb, c)) > 0)
    assert cap.two_body_prediction(0.0, c).L_B_over_2R0 == 1.0


def test_two_body_gravity_balances_the_buoyancy():
    tb = cap.two_body_prediction_gravity(0.4, 0.91, 0.08, 25.0)
    assert tb.f_Ct - tb.f_Cb == pytest.approx(4 * PI / 3 * 0.08 * math.cos(math.radians(25)), rel=1e-10)
    assert tb.f_Bt - tb.f_Bb == pytest.approx(4 * PI / 3 * 0.08 * math.sin(math.radians(25)), rel=1e-12)
    same = cap.two_body_prediction_gravity(0.4, 0.91, 0.0, 0.0)
    assert same.L_B_over_2R0 == pytest.approx(cap.two_body_prediction(0.4, 0.91).L_B_over_2R0, rel=1e-14)


# ---------------------------------------------------------------------------
# bad input
# ---------------------------------------------------------------------------

@pytest.mark.parametrize("call,name", [
    (lambda: cap.wall_force(0.1, 0.0), "confinement"),
    (lambda: cap.wall_force(0.1, -1.0), "confinement"),
    (lambda: cap.wall_force(-0.1, 0.9), "f_B"),
    (lambda: cap.axial_length(float("nan"), 0.9), "f_B"),
    (lambda: cap.isolated_length(0.0), "confinement"),
    (lambda: cap.force_from_length(-1.0, 0.9), "L_B_over_2R0"),
    (lambda: cap.two_body_prediction(0.1, 0.9, z=7), "z"),
])
def test_bad_input_names_the_argument(call, name):
    with pytest.raises(InputError, match=name):
        call()
