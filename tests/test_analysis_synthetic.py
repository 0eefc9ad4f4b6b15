"""Synthetic capillary trains and images: physics of the drawn shapes (docs/analysis.md)."""

import numpy as np
import pytest

from mwsim.analysis.synthetic import (Camera, FilmOptics, render_image, train_from_engine,
                                      train_from_theory)
from mwsim.errors import InputError, ValidityWarning
from mwsim.theory.capillary import axial_length, experiment_forces, isolated_length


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


def _engine_like_result(c, tilt, bo):
    """Two bubbles as the engine would report them (RelaxResult fields used by
    train_from_engine): the lower one with a free bottom pole, the upper with a free top
    pole, one loaded film between them, MW-law displacements on every contact."""
    from types import SimpleNamespace
    from mwsim.analysis.synthetic import _wall_force_five
    from mwsim.models.morse_witten import displacements
    F = float(experiment_forces(1, tilt, bo).f_top)          # film force, γR0
    walls = [(1.0, 0, 0), (-1.0, 0, 0), (0, 1.0, 0), (0, -1.0, 0)]
    rows, x_in = [], []
    for bubble, inner in ((0, (0, 0, 1.0)), (1, (0, 0, -1.0))):
        fc = _wall_force_five(F, "top" if bubble == 0 else "bottom", c)
        x = displacements(np.array([inner] + walls), np.array([F, fc, fc, fc, fc]))
        x_in.append(x[0])
        rows += [(bubble, -1, w, fc, x[1 + k], 0.0) for k, w in enumerate(walls)]
    rows.insert(0, (0, 1, (0, 0, 1.0), F, x_in[0], x_in[1]))
    a, b, n, force, xa, xb = (np.array(v) for v in zip(*rows))
    ct = SimpleNamespace(a=a, b=b, normal=n.astype(float), force=force, x_a=xa, x_b=xb,
                         of_bubble=lambda k: np.flatnonzero((a == k) | (b == k)))
    pos = np.array([[0, 0, 0.0], [0, 0, 2.0 + x_in[0] + x_in[1]]])
    scene = SimpleNamespace(axis=2, r0=1.0, meta={"confinement": c, "tilt_deg": tilt},
                            bond=bo, gravity=[-np.sin(np.radians(90 - tilt)), 0.0,
                                              -np.sin(np.radians(tilt))])
    return SimpleNamespace(scene=scene, positions=pos, radii=np.ones(2), contacts=ct,
                           converged=True, model="morse-witten", method="fire", residual=0.0)


def test_engine_result_conversion_matches_the_theory_train():
    """train_from_engine on engine-format data equals train_from_theory for the same
    two-bubble train: pole-to-film lengths, film position, outlines, f(1)."""
    c, tilt, bo = 0.91, 30.0, 0.07
    te = train_from_engine(_engine_like_result(c, tilt, bo), R0_mm=0.5)
    tt = train_from_theory(2, c, tilt, bo, R0_mm=0.5)
    np.testing.assert_allclose(te.lengths_mm, tt.lengths_mm, rtol=1e-10)
    np.testing.assert_allclose(te.films_mm, tt.films_mm, rtol=1e-10)
    assert te.lower_kind == ["pole", "film"] and te.upper_kind == ["film", "pole"]
    assert te.f[0] == pytest.approx(experiment_forces(1, tilt, bo).f, rel=1e-12)
    np.testing.assert_allclose(te.outline_mm, tt.outline_mm, atol=1e-9)
    assert te.width_mm == pytest.approx(tt.width_mm)
