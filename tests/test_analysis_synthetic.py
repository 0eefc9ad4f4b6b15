"""Synthetic capillary trains and images: physics of the drawn shapes (docs/analysis.md)."""

import warnings

import numpy as np
import pytest

from mwsim.analysis.synthetic import (Camera, FilmOptics, render_image, train_from_engine,
                                      train_from_theory)
from mwsim.errors import InputError, ValidityWarning
from mwsim.theory import appendix_a
from mwsim.theory.capillary import (G_STANDARD, axial_length, bond_number,
                                    experiment_forces, isolated_length)


def test_zero_tilt_train_is_a_row_of_isolated_bubbles():
    """At β = 0 no neighbour force: every bubble, the five-contact end bubbles with their
    free pole included, has the isolated length of eq. aspectratio."""
    c = 0.9
    tr = train_from_theory(5, c, 0.0, 0.05, R0_mm=0.4)
    expected = 2 * 0.4 * isolated_length(c)
    np.testing.assert_allclose(tr.lengths_mm, expected, rtol=1e-9)
    assert tr.lower_kind[0] == "pole" and tr.upper_kind[-1] == "pole"
    # films are where consecutive bubbles meet, bubble 1 starts at 0
    np.testing.assert_allclose(tr.upper_mm[:-1], tr.lower_mm[1:], atol=1e-12)
    assert tr.lower_mm[0] == 0.0


def test_tilted_train_lengths_follow_eq_XBF4_and_force_calculation():
    c, tilt, bo = 0.93, 30.0, 0.06
    tr = train_from_theory(7, c, tilt, bo, R0_mm=0.5, ends="films")
    ef = experiment_forces(np.arange(1, 8), tilt, bo)
    np.testing.assert_allclose(tr.f, ef.f, rtol=0, atol=0)
    np.testing.assert_allclose(tr.lengths_mm, [2 * 0.5 * axial_length(f, c) for f in ef.f],
                               rtol=1e-12)
    # bubbles lower in the train carry less force and are longer
    assert np.all(np.diff(tr.lengths_mm) < 0)


def test_outline_touches_walls_and_films():
    """Outlines are flat on the walls (at W_C/2) and reach the film planes."""
    tr = train_from_theory(4, 0.9, 20.0, 0.07, R0_mm=0.5)
    W = tr.width_mm
    b = 1                                    # an interior bubble
    th = tr.theta
    r = tr.outline_mm[b]
    side = np.abs(np.sin(th)) * r
    assert side.max() == pytest.approx(W / 2, rel=1e-9)
    assert np.all(side <= W / 2 + 1e-12)
    top = tr.outline(b, np.array([0.0]))[0]
    assert top == pytest.approx(tr.upper_mm[b] - tr.centres_mm[b], rel=1e-9)
    # mirror symmetry across the axis (walls ±y equal)
    np.testing.assert_allclose(tr.outline(b, th), tr.outline(b, -th), atol=1e-12)


def test_end_bubble_pole_bulges_beyond_its_film_side():
    """The free pole of the bottom bubble lies farther from the centroid than its loaded
    film (the force squeezes the contact side)."""
    tr = train_from_theory(4, 0.9, 45.0, 0.08, R0_mm=0.5)
    lo = tr.centres_mm[0] - tr.lower_mm[0]
    hi = tr.upper_mm[0] - tr.centres_mm[0]
    assert lo > hi


def test_render_is_deterministic_and_film_truth_in_pixels():
    tr = train_from_theory(4, 0.92, 10.0, 0.05, R0_mm=0.4)
    cam = Camera(pixel_size=0.01, noise=0.02, seed=3, axis_deg=0.0)
    a = render_image(tr, FilmOptics(), cam)
    b = render_image(tr, FilmOptics(), cam)
    assert np.array_equal(a.pixels, b.pixels)
    assert a.pixels.dtype == np.uint8
    # films sit on the centre line, ordered left to right for bottom = left
    assert np.all(np.diff(a.film_px[:, 1]) > 0)
    np.testing.assert_allclose(np.diff(a.film_px[:, 1]) * 0.01, np.diff(tr.films_mm), rtol=1e-12)
    # the central spot is the brightest point of each film's dark zone on the centre line
    row = int(round(a.film_px[0, 0]))
    col = a.film_px[0, 1]
    line = render_image(tr, FilmOptics(), Camera(pixel_size=0.01, blur_px=0.0, seed=1)).image[row]
    j = int(round(col))
    seg = line[j - 2:j + 3]
    assert np.argmax(seg) == 2


def test_render_rejects_bad_settings():
    tr = train_from_theory(3, 0.92, 0.0, 0.05)
    with pytest.raises(InputError, match="pixel-size"):
        render_image(tr, camera=Camera(pixel_size=-1.0))
    with pytest.raises(InputError, match="band_mm"):
        render_image(tr, optics=FilmOptics(band_mm=0.0))
    with pytest.raises(InputError, match="count"):
        train_from_theory(0, 0.9, 0.0, 0.0)
    with pytest.raises(InputError, match="engine"):
        train_from_engine(object())


def test_validity_warning_passes_through():
    with pytest.warns(ValidityWarning):
        train_from_theory(4, 0.91, 90.0, 0.08, ends="films")


GAMMA, RHO = 0.034, 1000.0          # N/m, kg/m³ (SDS solution of the paper)


@pytest.fixture(scope="module")
def engine_train():
    """A real engine run: five bubbles at W_C/2R0 = 0.91, β = 30°, R0 = 0.5 mm (so Bo from
    γ, ρ, g), relaxed under Morse-Witten against the end cap, to force_tol 1e-10."""
    from mwsim.engine.relax import relax
    from mwsim.scenes.builders import capillary_train
    c, tilt, R0 = 0.91, 30.0, 0.5
    bo = bond_number(R0 * 1e-3, RHO, GAMMA, G_STANDARD)
    res = relax(capillary_train(5, c, tilt, bo, end_cap=True), "morse-witten",
                method="newton", force_tol=1e-10)
    assert res.converged, res.reason
    return res, c, tilt, bo, R0


def test_engine_train_follows_the_force_calculation_and_appendix_a(engine_train):
    """train_from_engine on a relaxed engine train: the bottom bubble has a free pole, the
    top one the cap; f(n) is the paper's force calculation (axial force balance: the film
    above bubble n carries the buoyancy of n bubbles) and every L_B/2R0 is Appendix A's."""
    res, c, tilt, bo, R0 = engine_train
    tr = train_from_engine(res, R0_mm=R0)
    assert tr.lower_kind == ["pole"] + ["film"] * 4
    assert tr.upper_kind == ["film"] * 4 + ["wall"]
    assert tr.width_mm == pytest.approx(2 * c * R0, rel=1e-12)
    # the films tilt by ~1e-3 rad (the bubbles shift across the axis by different
    # amounts), so a film force exceeds its axial component by ~θ²/2 ≈ 5e-7
    np.testing.assert_allclose(tr.f, experiment_forces(np.arange(1, 6), tilt, bo).f, rtol=2e-6)
    sols = [appendix_a.solve_train_bubble(n, c, bo, tilt, warn=False) for n in range(1, 6)]
    # Appendix A linearises gravity across a bubble: measured agreement ≤ 5e-6
    np.testing.assert_allclose(tr.lengths_mm / (2 * R0), [s.L_B_over_2R0 for s in sols],
                               rtol=1.5e-5)
    # consecutive bubbles meet at their film: each end is read on the axis through its own
    # centroid, and the centroids are 2e-3 R0 apart across it, times the films' tilt
    np.testing.assert_allclose(tr.lower_mm[1:], tr.upper_mm[:-1], rtol=0, atol=2e-6 * R0)


def test_photograph_of_an_engine_train_is_measured_back(engine_train):
    """The analysis pipeline, given only the picture, W_C, the pixel size, β, γ and ρ,
    recovers the engine's lengths to half a pixel (sub-pixel edges, measured ≤ 0.25 px, the
    largest at the top bubble's flat face on the cap) and numbers the bubbles so that its
    f(n) are the engine's contact forces."""
    from mwsim.analysis.pipeline import analyze
    res, c, tilt, bo, R0 = engine_train
    tr = train_from_engine(res, R0_mm=R0)
    p = 0.008
    img = render_image(tr, FilmOptics(), Camera(pixel_size=p, noise=0.02, seed=5))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        a = analyze(img.pixels, tr.width_mm, p, tilt, GAMMA, RHO, radius_mm=R0)
    assert len(a.measurement.detection.films) == 4
    assert [b.n for b in a.bubbles] == [1, 2, 3, 4, 5]
    assert [b.kind for b in a.bubbles] == ["end_of_train"] + ["interior"] * 3 + ["end_of_train"]
    for b in a.bubbles:
        assert abs(b.L_B_mm - tr.lengths_mm[b.n - 1]) < 0.5 * p, f"bubble {b.n}"
        assert b.f == pytest.approx(tr.f[b.n - 1], rel=2e-6)
