"""Paper Appendix A: the five-contact train bubble with gravity, by Newton and by the
paper's self-consistent iteration, against the closed form, the general per-bubble
Morse-Witten solver, the constraints and eq. nonlinear2."""

import itertools
import math

import numpy as np
import pytest

from mwsim.errors import InputError, ModelValidityError
from mwsim.theory import appendix_a as A
from mwsim.theory import capillary as cap

PI = math.pi
LAM = cap.LAMBDA
METHODS = ("newton", "iteration")


def s(f):
    return f / (4 * PI) * math.log(f / LAM) if f > 0 else 0.0


# ---------------------------------------------------------------------------
# Bo = 0: the closed form
# ---------------------------------------------------------------------------

@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("c,fb", [(1.0, 0.0), (1.0, 0.4), (0.93, 0.2), (0.91, 0.0), (0.91, 0.7),
                                  (0.91, 1.2), (0.83, 0.3), (1.05, 0.3), (1.05, 1.0)])
def test_bo_zero_equals_closed_form(method, c, fb):
    sol = A.solve(fb, fb, c, 0.0, 37.0, method, warn=False)
    f_C = cap.wall_force(fb, c)
    for v in (sol.f_Ct, sol.f_Cb, sol.f_Cv):
        assert v == pytest.approx(f_C, abs=1e-12)
    assert sol.L_B_over_2R0 == pytest.approx(cap.axial_length(fb, c, warn=False), abs=1e-12)


# ---------------------------------------------------------------------------
# the two methods agree, and both satisfy the primary equations
# ---------------------------------------------------------------------------

CASES = [(c, Bo, t, fm) for c, Bo, t, fm in itertools.product(
    (1.0, 0.93, 0.91, 0.83, 1.05), (0.044, 0.087, 0.3), (0.0, 30.0, 60.0, 90.0), (0.25, 0.6))
    if fm >= A.minimum_mean_force(Bo, t)]


def _solve_both(c, Bo, t, fm):
    return [A.solve_mean(fm, c, Bo, t, m, strict=False, warn=False) for m in METHODS]


@pytest.mark.parametrize("c,Bo,t,fm", CASES)
def test_newton_and_iteration_agree(c, Bo, t, fm):
    newton, iteration = _solve_both(c, Bo, t, fm)
    np.testing.assert_allclose(newton.forces6, iteration.forces6, atol=1e-11)
    assert newton.L_B_over_2R0 == pytest.approx(iteration.L_B_over_2R0, abs=1e-12)
    assert newton.released == iteration.released


@pytest.mark.parametrize("c,Bo,t,fm", CASES[::3])
def test_solution_satisfies_eqs_Bt_to_xCb_and_the_constraints(c, Bo, t, fm):
    sol = A.solve_mean(fm, c, Bo, t, strict=False, warn=False)
    b = 4 * PI / 3 * Bo * math.cos(math.radians(t))
    x_C = c - 1
    Gh, Gp = -1 / (8 * PI), 5 / (24 * PI)
    fBt, fBb, fCt, fCb, fCv = sol.f_Bt, sol.f_Bb, sol.f_Ct, sol.f_Cb, sol.f_Cv
    # eq. constraint2, constraint3 (force balance)
    assert fCt - fCb == pytest.approx(b, abs=1e-13)
    assert fBt - fBb == pytest.approx(4 * PI / 3 * Bo * math.sin(math.radians(t)), abs=1e-13)
    # eqs. Bt, Bb, xCv, xCT, xCb written out from the paper
    assert sol.x_Bt == pytest.approx(s(fBt) - Gh * (2 * fCv + fCt + fCb) - Gp * fBb, abs=1e-14)
    assert sol.x_Bb == pytest.approx(s(fBb) - Gh * (2 * fCv + fCt + fCb) - Gp * fBt, abs=1e-14)
    x_Cv = s(fCv) - Gh * (fCt + fCb + fBt + fBb) - Gp * fCv
    x_Ct = s(fCt) - Gh * (2 * fCv + fBt + fBb) - Gp * fCb
    x_Cb = s(fCb) - Gh * (2 * fCv + fBt + fBb) - Gp * fCt
    assert sol.x_Ct == pytest.approx(x_Ct, abs=1e-14)
    # eq. constraint1 on loaded walls; released walls: free surface inside the wall
    if fCv > 0:
        assert x_Cv == pytest.approx(x_C, abs=1e-12)
    else:
        assert x_Cv <= x_C + 1e-13 and sol.gap_Cv >= 0
    if fCb > 0:
        assert x_Ct + x_Cb == pytest.approx(2 * x_C, abs=1e-12)
    else:
        assert x_Ct + x_Cb <= 2 * x_C + 1e-13 and sol.gap_Cb >= 0
    # eq. LB
    assert sol.L_B_over_2R0 == pytest.approx(1 + (sol.x_Bt + sol.x_Bb) / 2, abs=1e-15)


def test_contact_forces_carry_the_buoyancy():
    """Σ f_i n_i over the six contacts is the buoyancy (4π/3) Bo along 'up'."""
    Bo, t = 0.2, 35.0
    sol = A.solve_mean(0.5, 0.91, Bo, t)
    total = sol.forces6 @ cap.SIX_DIRECTIONS
    up = np.array([0.0, math.cos(math.radians(t)), math.sin(math.radians(t))])
    np.testing.assert_allclose(total, 4 * PI / 3 * Bo * up, atol=1e-13)


@pytest.mark.parametrize("c,Bo,t,fm", [(0.91, 0.087, 30.0, 0.3), (1.0, 0.087, 0.0, 0.05),
                                       (1.05, 0.3, 20.0, 0.4), (1.2, 0.2, 10.0, 0.3),
                                       (0.83, 0.1, 45.0, 0.4), (0.93, 0.3, 90.0, 0.7)])
def test_general_per_bubble_solver_reproduces_appendix_a(c, Bo, t, fm):
    """Independent check: the six obstacles placed where Appendix A puts them (walls,
    neighbours' contact planes) → morse_witten.solve_bubble gives back the same forces,
    including walls that lifted off (solve_bubble releases them on its own)."""
    from mwsim.models.morse_witten import solve_bubble
    sol = A.solve_mean(fm, c, Bo, t, warn=False)
    ref = solve_bubble(cap.SIX_DIRECTIONS, sol.targets6, warn=False)
    np.testing.assert_allclose(ref.forces, sol.forces6, atol=1e-11)
    assert [n for n, r in zip(("Cv", "Cv", "Ct", "Cb", "Bt", "Bb"), ref.released) if r and n[0] == "C"] \
        == [n for n in ("Cv", "Cv", "Ct", "Cb") if n in sol.released]


# ---------------------------------------------------------------------------
# eq. nonlinear2 as printed and as derived
# ---------------------------------------------------------------------------

def test_nonlinear2_third_line_needs_five_eighteenths_not_five_over_18_pi():
    Bo, t, c = 0.15, 20.0, 0.91
    sol = A.solve_mean(0.4, c, Bo, t)
    cb = math.cos(math.radians(t))
    fCb, fCv, fBm = sol.f_Cb, sol.f_Cv, sol.f_Bm
    x_Cv, x_Ct = c - 1, sol.x_Ct
    line1 = (math.log(fCv / LAM) * fCv / (4 * PI) + Bo * cb / 6 + (fCb + fBm) / (4 * PI)
             - 5 * fCv / (24 * PI))
    line2 = (math.log((fCb + 4 * PI / 3 * Bo * cb) / LAM) * (Bo * cb / 3 + fCb / (4 * PI))
             + (fCv + fBm) / (4 * PI) - 5 * fCb / (24 * PI))
    rhs3 = lambda K: (math.log(fCb / LAM) * fCb / (4 * PI) + (fCv + fBm) / (4 * PI)
                      - 5 * fCb / (24 * PI) - K * Bo * cb)
    assert line1 == pytest.approx(x_Cv, abs=1e-13)
    assert line2 == pytest.approx(x_Ct, abs=1e-13)
    assert rhs3(5 / 18) == pytest.approx(2 * x_Cv - x_Ct, abs=1e-13)          # derived
    printed_error = rhs3(5 / (18 * PI)) - (2 * x_Cv - x_Ct)
    assert printed_error == pytest.approx((5 / 18) * (1 - 1 / PI) * Bo * cb, rel=1e-9)


# ---------------------------------------------------------------------------
# walls that unload, and the physics the text describes
# ---------------------------------------------------------------------------

@pytest.mark.parametrize("method", METHODS)
def test_bottom_wall_lifts_off_at_confinement_one_horizontal(method):
    Bo = 0.087
    sol = A.solve_mean(0.05, 1.0, Bo, 0.0, method)
    assert sol.released == ("Cb",)
    assert sol.f_Cb == 0.0 and sol.f_Ct == pytest.approx(4 * PI / 3 * Bo, rel=1e-14)
    assert sol.gap_Cb > 0                      # the free bottom pole lies above the wall
    # pushed harder along the axis, the bubble widens and touches the bottom wall again
    loaded = A.solve_mean(1.0, 1.0, Bo, 0.0, method, warn=False)
    assert loaded.f_Cb > 0 and loaded.released == ()


def test_isolated_bubble_floats_to_the_top_wall():
    sol = A.solve(0.0, 0.0, 1.1, 0.2, 0.0)
    assert sol.released == ("Cb", "Cv")
    assert sol.f_Ct == pytest.approx(4 * PI / 3 * 0.2)
    no_gravity = A.solve(0.0, 0.0, 1.1, 0.0, 0.0)
    assert no_gravity.released == ("Ct", "Cb", "Cv") and no_gravity.L_B_over_2R0 == 1.0


def test_vertical_train_longer_at_fixed_mean_force_shorter_only_at_the_bottom():
    """β = 90°: the wall system only sees f_Bm, so f_C is the Bo → 0 value, and
    L_B(Bo) − L_B(0) = [s(f_Bt) + s(f_Bb) − 2 s(f_Bm)]/2 > 0 (s convex): at fixed f_Bm a
    vertical train is longer with Bo. The text's 'shorter' holds only at the low-force
    end: the bottom bubble (f_Bb = 0) is shorter than the Bo = 0 isolated bubble."""
    c = 0.91
    for Bo in (0.044, 0.087, 0.15):
        for fm in (0.4, 0.8):
            sol = A.solve_mean(fm, c, Bo, 90.0, warn=False)
            assert sol.f_Ct == sol.f_Cb == pytest.approx(cap.wall_force(fm, c), abs=1e-13)
            assert sol.f_Cv == pytest.approx(cap.wall_force(fm, c), abs=1e-13)
            extra = 0.5 * (s(sol.f_Bt) + s(sol.f_Bb) - 2 * s(fm))
            assert sol.L_B_over_2R0 - cap.axial_length(fm, c) == pytest.approx(extra, abs=1e-13)
            assert extra > 0
        bottom = A.solve_train_bubble(1, c, Bo, 90.0)
        assert bottom.f_Bb == 0.0
        assert bottom.L_B_over_2R0 < cap.isolated_length(c)
        assert bottom.L_B_over_2R0 > cap.axial_length(bottom.f_Bm, c)


def test_horizontal_train_longer_with_bo():
    """β = 0 (the paper: squeezed against the top wall, L_B increases), small effect at
    Bo ≤ 0.075 for W_C/2R0 = 0.91."""
    c, fm = 0.91, 0.3
    L0 = cap.axial_length(fm, c)
    Ls = [A.solve_mean(fm, c, Bo, 0.0, warn=False).L_B_over_2R0 for Bo in (0.02, 0.075, 0.3)]
    assert L0 < Ls[0] < Ls[1] < Ls[2]
    assert Ls[1] - L0 < 2e-3


def test_train_bubble_uses_the_force_calculation():
    ef = cap.experiment_forces(4, 25.0, 0.06)
    sol = A.solve_train_bubble(4, 0.91, 0.06, 25.0)
    assert sol.f_Bb == ef.f_bottom and sol.f_Bt == ef.f_top
    assert sol.f_Bm == pytest.approx(ef.f, rel=1e-15)


# ---------------------------------------------------------------------------
# validity and errors
# ---------------------------------------------------------------------------

def test_not_negative_definite_is_an_error_or_flagged():
    with pytest.raises(ModelValidityError, match="not negative definite"):
        A.solve_mean(1.4, 0.91, 0.05, 30.0, warn=False)
    sol = A.solve_mean(1.4, 0.91, 0.05, 30.0, strict=False, warn=False)
    assert not sol.negative_definite and not sol.valid
    assert A.solution_point(sol)["status"] == "not-negative-definite"


@pytest.mark.parametrize("method", METHODS)
def test_no_solution_past_the_real_domain(method):
    with pytest.raises(ModelValidityError, match="no stable solution"):
        A.solve_mean(0.5, 0.75, 0.0, 0.0, method, warn=False)


def test_bad_input():
    with pytest.raises(InputError, match="constraint3"):
        A.solve(0.5, 0.4, 0.91, 0.05, 30.0)
    with pytest.raises(InputError, match="f_Bt"):
        A.solve(-0.1, -0.1, 0.91, 0.0, 0.0)
    with pytest.raises(InputError, match="confinement"):
        A.solve(0.1, 0.1, 0.0, 0.0, 0.0)
    with pytest.raises(InputError, match="method"):
        A.solve(0.1, 0.1, 0.9, 0.0, 0.0, method="secant")
    with pytest.raises(InputError, match="tilt_deg"):
        A.solve_mean(0.1, 0.9, 0.05, 100.0)
    with pytest.raises(ModelValidityError, match="pull"):
        A.solve_mean(0.01, 0.9, 0.2, 90.0)
