"""Overdamped bubble dynamics (mwsim.dynamics) against independent references: closed
forms of the linear equations of motion, an independent integration of the two-bubble
Morse-Witten equation, terminal velocities, and static relaxations of the same scenes."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from mwsim import relax
from mwsim.dynamics import integrate, release_times
from mwsim.engine.state import Scene
from mwsim.errors import InputError
from mwsim.models import get_law
from mwsim.models.morse_witten import s_inverse
from mwsim.scenes import builders


pytestmark = pytest.mark.usefixtures("one_numba_thread")


#: both time steps (mwsim.dynamics.integrator.SCHEMES) against the same closed forms
SCHEMES = ["heun", "rosenbrock"]


def _separation(res):
    return np.linalg.norm(res.positions[:, 1] - res.positions[:, 0], axis=1)


@pytest.mark.parametrize("scheme", SCHEMES)
@pytest.mark.parametrize("pair_drag", [0.0, 0.75])
def test_two_harmonic_bubbles_relax_exponentially(pair_drag, scheme):
    """Harmonic pair: F = (k/σ)(1 − d/σ) along the line of centres (σ = R_a + R_b). With
    v_a = −v_b by symmetry the mobility system gives (drag + 2 pair_drag) v_b = F, so
    ḋ = 2 v_b = (2k/σ²)(σ − d)/(drag + 2 pair_drag): the overlap decays as exp(−t/τ_c)
    with τ_c = (drag + 2 pair_drag) σ² / (2k), i.e. drag/stiffness for the relative
    coordinate (stiffness 2k/σ² of ḋ, relative drag drag + 2 pair_drag)."""
    k, drag, sigma, xi0 = 4.0, 1.5, 2.0, 0.1
    scene = Scene(np.array([[0.0, 0.0, 0.0], [sigma - xi0, 0.0, 0.0]]), 1.0)
    tau_c = (drag + 2.0 * pair_drag) * sigma ** 2 / (2.0 * k)
    res = integrate(scene, get_law("harmonic", k=k), drag=drag, pair_drag=pair_drag,
                    duration=3.0 * tau_c, tolerance=1e-7, every=5, scheme=scheme)
    overlap = sigma - _separation(res)
    np.testing.assert_allclose(overlap, xi0 * np.exp(-res.times / tau_c), atol=2e-7)
    # the centre of mass stays put (equal and opposite forces, equal drags)
    np.testing.assert_allclose(res.positions.mean(axis=1)[:, 0], 0.5 * (sigma - xi0),
                               atol=1e-12)
    assert res.time == pytest.approx(3.0 * tau_c) and res.times[-1] == pytest.approx(3.0 * tau_c)


@pytest.mark.parametrize("scheme", SCHEMES)
def test_harmonic_bubble_pressed_into_a_wall_relaxes_with_the_wall_drag(scheme):
    """A harmonic bubble at a wall: F = (k/R)(1 − d/R) (σ = R for a wall contact), the
    only drags drag and one wall contact's wall_drag, so (drag + wall_drag) ḋ =
    (k/R²)(R − d): the overlap decays with τ_c = (drag + wall_drag) R²/k."""
    from mwsim.geometry import Wall

    k, drag, wall_drag, R, xi0 = 3.0, 1.0, 2.0, 1.2, 0.08
    scene = Scene(np.array([[0.0, 0.0, R - xi0]]), R,
                  walls=[Wall("floor", [0.0, 0.0, 0.0], [0.0, 0.0, 1.0])])
    tau_c = (drag + wall_drag) * R ** 2 / k
    res = integrate(scene, get_law("harmonic", k=k), drag=drag, wall_drag=wall_drag,
                    duration=2.0 * tau_c, tolerance=1e-7, every=5, scheme=scheme)
    np.testing.assert_allclose(R - res.positions[:, 0, 2], xi0 * np.exp(-res.times / tau_c),
                               atol=2e-7)


@pytest.mark.parametrize("scheme", SCHEMES)
def test_two_morse_witten_bubbles_follow_the_two_bubble_equation(scheme):
    """Two equal MW bubbles with one contact each: x = s(f) on each side (eq.
    interactionlaw with one contact), the contact plane midway, so d = 2R(1 + s(f)) and
    F = R s⁻¹(d/2R − 1) (γR0, R = 1). With drag only ḋ = 2F(d)/drag; solved here by
    scipy's solve_ivp on that scalar equation, not through the engine."""
    drag, d0 = 2.0, 1.9
    scene = Scene(np.array([[0.0, 0.0, 0.0], [d0, 0.0, 0.0]]), 1.0)
    res = integrate(scene, "morse-witten", drag=drag, duration=2.0, tolerance=1e-7, every=4,
                    scheme=scheme)
    ref = solve_ivp(lambda t, d: [2.0 * s_inverse(d[0] / 2.0 - 1.0) / drag], (0.0, 2.0),
                    [d0], t_eval=res.times, rtol=1e-11, atol=1e-13, method="DOP853")
    np.testing.assert_allclose(_separation(res), ref.y[0], atol=1e-6)
    assert _separation(res)[-1] > 1.98             # nearly apart: a test of the whole curve


def test_free_bubble_rises_at_the_terminal_velocity():
    """No contacts, drag only: drag v = F_buoy = (4π/3) Bo (R/R0)³ (−ĝ), at once and for
    ever (overdamped): the position is linear in time."""
    bond, drag, R = 0.1, 3.0, 1.3
    g = np.array([1.0, 0.0, -2.0]) / math.sqrt(5.0)
    scene = Scene(np.zeros((1, 3)), R, bond=bond, gravity=g)
    res = integrate(scene, "morse-witten", drag=drag, duration=4.0, every=1)
    v = (4.0 * math.pi / 3.0) * bond * R ** 3 / drag * (-g)
    np.testing.assert_allclose(res.positions[:, 0], res.times[:, None] * v[None, :],
                               atol=1e-12)


@pytest.mark.parametrize("scheme", SCHEMES)
def test_bubble_in_tilted_capillary_reaches_terminal_velocity(scheme):
    """A bubble squeezed by the four walls of a capillary tilted by β = 60°: once the
    transverse motion has relaxed, (drag + n_w wall_drag) v_z = F_buoy sin β with n_w = 4
    loaded wall contacts; across the axis it comes to rest."""
    bond, drag, wall_drag, beta = 0.05, 1.0, 0.5, 60.0
    scene = builders.capillary_train(1, 0.9, tilt_deg=beta, bond=bond, end_cap=False)
    res = integrate(scene, "morse-witten", drag=drag, wall_drag=wall_drag, duration=15.0,
                    tolerance=1e-6, every=1, scheme=scheme)
    walls = int(np.count_nonzero(res.final.contacts.wall >= 0))
    assert walls == 4
    z, t = res.positions[:, 0, 2], res.times
    v_z = (z[-1] - z[-2]) / (t[-1] - t[-2])
    f_b = (4.0 * math.pi / 3.0) * bond
    assert v_z == pytest.approx(f_b * math.sin(math.radians(beta)) / (drag + walls * wall_drag),
                                rel=1e-6)
    x = res.positions[:, 0, 0]
    assert abs(x[-1] - x[-2]) / (t[-1] - t[-2]) < 1e-4 * v_z


def test_train_at_long_times_is_the_static_relaxation():
    """A three-bubble MW train against the cap: the dynamic run ends at rest (residual
    below force_tol = 1e-10 γR0) in the configuration relax finds (unique: the train is a
    chain). The L-stable step grows as the motion slows; the explicit one would stall at
    stiffness × tolerance (docs/dynamics.md)."""
    scene = builders.capillary_train(3, 0.9, tilt_deg=90.0, bond=0.05, end_cap=True)
    static = relax(scene, "morse-witten", force_tol=1e-10)
    res = integrate(scene, "morse-witten", drag=1.0, pair_drag=0.5, wall_drag=0.5,
                    duration=600.0, tolerance=1e-5, every=1000, scheme="rosenbrock")
    assert res.residual < 1e-10
    np.testing.assert_allclose(res.final.positions, static.positions, atol=1e-9)
    assert len(res.final.contacts) == len(static.contacts)


@pytest.mark.parametrize("scheme, at_rest", [("heun", 1e-5), ("rosenbrock", 1e-10)])
def test_lattice_at_long_times_is_the_static_relaxation(scheme, at_rest):
    """A compressed fcc cell (harmonic, periodic) with displaced bubbles relaxes back to
    the lattice, the equilibrium relax finds too, up to the uniform translation a
    periodic box leaves free: the mean displacement, conserved since Σ_b F_b = 0 and the
    drags are equal (the mean-field drag alone acts on the mean velocity). The L-stable
    step ends at rest to force_tol; the explicit one near stiffness × tolerance."""
    lattice = builders.periodic_lattice("fcc", (1, 1, 1), 0.8)
    kick = 0.03 * np.random.default_rng(3).standard_normal((4, 3))
    scene = lattice.with_positions(lattice.positions + kick)
    law = get_law("harmonic")
    static = relax(scene, law, force_tol=1e-10)
    res = integrate(scene, law, drag=1.0, pair_drag=0.3, duration=10.0 if scheme == "heun"
                    else 100.0, tolerance=1e-7, every=1000, scheme=scheme)
    assert res.residual < at_rest
    np.testing.assert_allclose(res.final.positions, lattice.positions + kick.mean(axis=0),
                               atol=1e-6)
    np.testing.assert_allclose(res.final.positions, static.positions, atol=1e-6)


def test_stiff_pair_steps_far_past_the_explicit_stability_bound():
    """Two stiff harmonic bubbles (k = 1e4): the overlap mode decays with rate
    λ = 2k/(σ² drag) (see the exponential test), so an explicit step is bounded by
    h λ ≤ 2. The L-stable step grows past that bound by orders of magnitude as the
    overlap dies out, and the pair ends at contact (residual at round-off), in a fraction
    of the duration·λ/2 steps an explicit step needs at least."""
    k, drag, sigma = 1e4, 1.0, 2.0
    scene = Scene(np.array([[0.0, 0.0, 0.0], [sigma - 0.05, 0.0, 0.0]]), 1.0)
    lam = 2.0 * k / (sigma ** 2 * drag)
    res = integrate(scene, get_law("harmonic", k=k), drag=drag, duration=1.0,
                    tolerance=1e-6, scheme="rosenbrock")
    assert res.info["last_step"] * lam > 1e3
    assert res.steps < 0.25 * (1.0 * lam / 2.0)
    assert res.residual < 1e-11
    assert _separation(res)[-1] == pytest.approx(sigma, abs=1e-12)


def test_unknown_scheme_is_refused_naming_what_is_allowed():
    scene = Scene(np.zeros((1, 3)), 1.0)
    with pytest.raises(InputError, match=r"scheme = 'euler': allowed are 'heun', 'rosenbrock'"):
        integrate(scene, "harmonic", duration=1.0, scheme="euler")


@pytest.mark.parametrize("scheme", SCHEMES)
def test_released_bubbles_stack_against_the_cap_as_the_static_train(scheme):
    """Bubbles released in turn (the highest first) from the bottom of a tilted capillary
    rise, stack against the cap and end where the static relaxation of the train puts
    them; each waits at its start until its release time."""
    scene = builders.capillary_train(3, 0.9, tilt_deg=60.0, bond=0.05, end_cap=True, gap=0.5)
    static = relax(scene, "morse-witten", force_tol=1e-10)
    release = release_times(scene, 2.0)
    np.testing.assert_array_equal(np.argsort(release), np.argsort(-scene.positions[:, 2]))
    seen = []
    res = integrate(scene, "morse-witten", drag=1.0, pair_drag=0.5, duration=30.0,
                    tolerance=1e-6, release_interval=2.0, every=1, scheme=scheme,
                    on_step=lambda step, t, ev: seen.append((t, ev.positions[:, 2].copy())))
    lowest = int(np.argmax(release))
    before = [z[lowest] for t, z in seen if t <= release[lowest]]
    assert before and np.all(np.asarray(before) == scene.positions[lowest, 2])
    # at rest to the error the step allows (about stiffness × tolerance, docs/dynamics.md)
    assert res.residual < 1e-4
    np.testing.assert_allclose(res.final.positions, static.positions, atol=1e-5)


@pytest.mark.parametrize("kw, words", [
    ({"drag": 0.0}, "drag = 0.0: must be a finite number > 0"),
    ({"pair_drag": -1.0}, "pair_drag = -1.0: must be a finite number ≥ 0"),
    ({"wall_drag": math.nan}, "wall_drag = nan"),
    ({"duration": 0.0}, "duration = 0.0: must be a finite number > 0"),
    ({"tolerance": -1e-6}, "tolerance = -1e-06"),
    ({"every": 0}, "every = 0: must be an integer ≥ 1"),
    ({"release_interval": -2.0}, "release_interval = -2.0"),
])
def test_bad_arguments_name_the_key_and_what_is_allowed(kw, words):
    scene = Scene(np.zeros((1, 3)), 1.0)
    args = {"duration": 1.0, **kw}
    with pytest.raises(InputError, match="dynamics: " + words.replace("(", r"\(")):
        integrate(scene, "harmonic", **args)


def test_bubbles_without_contacts_follow_an_imposed_shear_flow_affinely():
    """drag (v − u) = 0 without forces: each bubble moves with u = (γ̇ y, 0, 0), so
    x(t) = x0 + γ̇ y0 t (affine) whatever the drag."""
    rate = 0.3
    start = np.array([[0.0, -4.0, 0.0], [0.0, 0.0, 0.0], [5.0, 4.0, 1.0]])
    scene = Scene(start, 1.0)
    res = integrate(scene, "harmonic", drag=2.5, pair_drag=1.0, duration=3.0, every=1,
                    flow=lambda p: np.column_stack([rate * p[:, 1], 0 * p[:, 0], 0 * p[:, 0]]))
    expect = start[None] + res.times[:, None, None] * rate * np.array(
        [[[y, 0.0, 0.0] for y in start[:, 1]]])
    np.testing.assert_allclose(res.positions, expect, atol=1e-12)
