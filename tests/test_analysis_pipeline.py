"""Photographs → L_B, R0, f(n): synthetic images analysed back to their truth (docs/analysis.md).

Film optics (spot widths, spacing, contrast, dark band, asymmetry) are drawn at random
by ``random_optics``; the analyser is told only W_C, the pixel size, the tilt and γ, ρ.
"""

import math
import warnings

import numpy as np
import pytest

from mwsim.analysis.pipeline import AnalysisWarning, analyze, measure_train
from mwsim.analysis.profile import profile_from_arrays
from mwsim.analysis.synthetic import Camera, random_optics, render_image, train_from_theory
from mwsim.errors import InputError
from mwsim.theory.capillary import (G_STANDARD, axial_length, bond_number,
                                    experiment_forces, radius_from_zero_tilt_length)

GAMMA, RHO = 0.034, 1000.0


def scene(seed, *, count=7, tilt=None, noise=(0.0, 0.02), gradient=(0.0, 0.3), blur=(0.3, 1.2),
          axis_deg=0.0, bottom="left", ends="poles", view=None, spotless=()):
    """A train with random R0, confinement, tilt, pixel size and film optics."""
    rng = np.random.default_rng(seed)
    R0 = rng.uniform(0.4, 0.6)
    c = rng.uniform(0.88, 0.97)
    tilt = rng.uniform(5.0, 40.0) if tilt is None else tilt
    p = rng.uniform(0.007, 0.012)
    bo = bond_number(R0 * 1e-3, RHO, GAMMA, G_STANDARD)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        tr = train_from_theory(count, c, tilt, bo, R0_mm=R0, ends=ends)
    optics = random_optics(rng, p, tr.width_mm)
    cam = Camera(pixel_size=p, noise=rng.uniform(*noise), blur_px=rng.uniform(*blur),
                 gradient=rng.uniform(*gradient), gradient_deg=rng.uniform(0, 360),
                 axis_deg=axis_deg, bottom=bottom, seed=seed, view_mm=view)
    return render_image(tr, optics, cam, spotless_films=spotless), R0, tilt, bo


def run(r, tilt, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return analyze(r.pixels, r.train.width_mm, r.camera.pixel_size, tilt, GAMMA, RHO, **kw)


def axial_errors_px(a, r):
    """|detected − true| along the axis for every true film (px), in image coordinates."""
    prof = a.measurement.profile
    pts = prof.image_points(a.measurement.detection.borders)
    t = math.radians(prof.axis_deg)
    along = np.array([-math.sin(t), math.cos(t)])
    return np.array([np.min(np.abs((pts - f) @ along)) for f in r.film_px])


@pytest.mark.parametrize("seed", [11, 12, 13, 14, 15])
def test_random_optics_lengths_within_a_pixel_and_forces_exact(seed):
    r, R0, tilt, bo = scene(seed)
    a = run(r, tilt, radius_mm=R0)
    tr = r.train
    films = a.measurement.detection.films
    assert len(films) == tr.count - 1, "every film found, none invented"
    assert all(f.kind == "film" for f in films)
    interior = [b for b in a.bubbles if b.kind == "interior"]
    assert [b.n for b in interior] == list(range(2, tr.count))
    p = r.camera.pixel_size
    for b in interior:
        assert abs(b.L_B_mm - tr.lengths_mm[b.n - 1]) < p, f"bubble {b.n}"
    # the two end bubbles are reported as such (free poles), not as interior bubbles
    assert a.bubbles[0].kind == "end_of_train" and a.bubbles[-1].kind == "end_of_train"
    # f(n) exactly the paper's force calculation for the true train
    assert a.bond_exact == pytest.approx(bo, rel=1e-14)
    ef = experiment_forces(np.arange(1, tr.count + 1), tilt, bo)
    for b in a.bubbles:
        assert b.f == ef.f[b.n - 1]
        assert b.f_bottom == ef.f_bottom[b.n - 1] and b.f_top == ef.f_top[b.n - 1]


def test_noisy_unevenly_lit_images_give_the_right_borders():
    for seed in (21, 22, 23):
        r, R0, tilt, bo = scene(seed, noise=(0.04, 0.05), gradient=(0.5, 0.6), blur=(1.0, 1.4))
        a = run(r, tilt, radius_mm=R0)
        assert len(a.measurement.detection.films) == r.train.count - 1
        err = axial_errors_px(a, r)
        assert err.max() < 1.0, (seed, err)


def px_in_force(f, confinement, R0, pixel_size):
    """|df| per pixel of L_B: the pixel (in units of 2R0) over the slope d(L_B/2R0)/df of
    the Bo → 0 length (eq. XBF4) at f, by central difference."""
    h = 1e-4 * f
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        slope = (axial_length(f + h, confinement) - axial_length(f - h, confinement)) / (2 * h)
    return pixel_size / (2 * R0) / abs(slope)


def test_zero_tilt_gives_R0_by_both_routes_and_forces_follow():
    seed = 31
    z, R0, _, bo = scene(seed, tilt=0.0)
    t, _, tilt, _ = scene(seed, tilt=25.0)     # same train (same R0, confinement), tilted
    a0 = run(z, 0.0)                           # a zero-tilt picture calibrates itself
    assert a0.R0_mean_exact_mm == pytest.approx(R0, rel=3e-3)
    # the fit route is the paper's cubic applied to the same lengths
    L = np.array([b.L_B_mm for b in a0.measurement.valid])
    W = z.train.width_mm
    fit = np.mean([radius_from_zero_tilt_length(x, W, "fit") for x in L])
    assert a0.R0_mean_fit_mm == pytest.approx(fit, rel=1e-12)
    assert a0.R0_mean_fit_mm != a0.R0_mean_exact_mm
    assert all(b.f == 0.0 for b in a0.bubbles)
    a = run(t, 25.0, zero_tilt=z.pixels)
    assert a.R0_source == "zero-tilt image"
    for b in a.measurement.valid:
        assert b.R0_source == "zero-tilt"
        assert b.R0_exact_mm == pytest.approx(R0, rel=5e-3)
        truth_f = experiment_forces(b.n, 25.0, bo).f
        assert b.f == pytest.approx(truth_f, rel=1e-2)
        # the MW law read at the measured length gives back the force it was drawn with, to
        # what 0.2 px in L_B/2R0 moves f along eq. XBF4 (measured: ≤ 0.07 px, seeds 31-34)
        assert abs(b.f_mw_from_length - truth_f) < 0.2 * px_in_force(truth_f, W / (2 * R0),
                                                                     R0, t.camera.pixel_size)


def test_film_without_spots_is_flagged_not_merged():
    r, R0, tilt, _ = scene(41, spotless=(2,))
    with pytest.warns(AnalysisWarning, match="no bright spots"):
        a = analyze(r.pixels, r.train.width_mm, r.camera.pixel_size, tilt, GAMMA, RHO,
                    radius_mm=R0)
    kinds = [z.kind for z in a.measurement.detection.films]
    assert kinds.count("film_without_spots") == 1
    assert len(a.bubbles) == r.train.count
    flagged = [b.n for b in a.bubbles if "approximate_border" in b.flags]
    assert flagged == [3, 4]
    err = axial_errors_px(a, r)
    assert err.max() < 1.5


def test_missing_film_is_reported_and_counted():
    """Erase one film (its dark zone and spots) from the profile: the long segment is
    flagged ``missing_film``, counts as two bubbles, and the numbering above stays right."""
    r, R0, tilt, _ = scene(51, count=8)
    a = run(r, tilt, radius_mm=R0)
    prof = a.measurement.profile
    grey = prof.grey.copy()
    films = a.measurement.detection.films
    z = films[3]
    lo, hi = z.start - 4, z.stop + 4
    # replaced by the bright middle of bubble 2, with its noise
    mid = int(0.5 * (films[0].border + films[1].border))
    grey[lo:hi] = grey[mid - (hi - lo) // 2: mid - (hi - lo) // 2 + (hi - lo)]
    p2 = profile_from_arrays(prof.position, grey, source="erased")
    with pytest.warns(AnalysisWarning, match="film is missing"):
        m = measure_train(p2, r.train.width_mm, r.camera.pixel_size)
    bad = [b for b in m.bubbles if b.kind == "missing_film"]
    assert len(bad) == 1 and bad[0].count == 2 and not bad[0].valid
    assert bad[0].n == 4             # films[3] separated bubbles 4 and 5
    assert [b.n for b in m.bubbles] == [1, 2, 3, 4, 6, 7, 8]
    assert all(b.L_B_mm < 1.3 * r.train.lengths_mm.max() for b in m.valid)
    # the film above the bottom (end) bubble erased too: the end segment is reported
    z0 = films[0]
    lo, hi = z0.start - 4, z0.stop + 4
    mid = int(0.5 * (films[1].border + films[2].border))
    grey[lo:hi] = grey[mid - (hi - lo) // 2: mid - (hi - lo) // 2 + (hi - lo)]
    with pytest.warns(AnalysisWarning, match="film is missing"):
        m2 = measure_train(profile_from_arrays(prof.position, grey), r.train.width_mm,
                           r.camera.pixel_size)
    assert m2.bubbles[0].kind == "missing_film" and m2.bubbles[0].count == 2
    assert [b.n for b in m2.bubbles] == [1, 3, 4, 6, 7, 8]


def test_bubbles_cut_by_the_image_edge_are_reported():
    rng_view = (1.5, 5.0)
    r, R0, tilt, bo = scene(61, count=8, ends="films", view=rng_view)
    with pytest.warns(AnalysisWarning, match="cut by the image edge"):
        a = analyze(r.pixels, r.train.width_mm, r.camera.pixel_size, tilt, GAMMA, RHO,
                    radius_mm=R0, first_n=int(np.argmax(r.visible)) + 1)
    assert a.bubbles[0].kind == "cut_by_edge" and a.bubbles[-1].kind == "cut_by_edge"
    assert not a.bubbles[0].valid and not a.bubbles[-1].valid
    tr = r.train
    visible = np.flatnonzero(r.visible) + 1
    assert [b.n for b in a.bubbles] == list(visible)
    for b in a.measurement.valid:
        assert abs(b.L_B_mm - tr.lengths_mm[b.n - 1]) < r.camera.pixel_size
        assert b.f == experiment_forces(b.n, tilt, bo).f
    # without --first-n the numbering starts at the cut bubble, with a warning
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        a2 = analyze(r.pixels, tr.width_mm, r.camera.pixel_size, tilt, GAMMA, RHO, radius_mm=R0)
    assert any("--first-n" in str(w.message) for w in caught)
    assert a2.bubbles[0].n == 1


@pytest.mark.parametrize("axis_deg,bottom,told", [(90.0, "bottom", None), (97.0, "top", "top"),
                                                  (-6.0, "right", "right"), (4.0, "left", None)])
def test_automatic_direction_and_bottom_end(axis_deg, bottom, told):
    """The capillary direction is found; the bottom end defaults to the image's left
    (near-horizontal) or bottom (near-vertical) end."""
    r, R0, tilt, _ = scene(71, count=6, axis_deg=axis_deg, bottom=bottom)
    a = run(r, tilt, radius_mm=R0, bottom=told)
    assert a.measurement.profile.bottom == bottom
    prof = a.measurement.profile
    assert (prof.axis_deg - r.direction_deg + 180) % 360 - 180 == pytest.approx(0.0, abs=0.2)
    for b in a.measurement.valid:
        assert abs(b.L_B_mm - r.train.lengths_mm[b.n - 1]) < r.camera.pixel_size


def test_bottom_choice_reverses_numbering():
    r, R0, tilt, _ = scene(72, count=6)
    a = run(r, tilt, radius_mm=R0, bottom="left")
    b = run(r, tilt, radius_mm=R0, bottom="right")
    La = [x.L_B_mm for x in a.bubbles]
    Lb = [x.L_B_mm for x in b.bubbles]
    np.testing.assert_allclose(La, Lb[::-1], atol=r.camera.pixel_size)
    with pytest.raises(InputError, match="--bottom 'top'"):
        run(r, tilt, radius_mm=R0, bottom="top")


def test_outputs_have_units_and_no_nan(tmp_path):
    r, R0, tilt, _ = scene(81, count=5)
    a = run(r, tilt, radius_mm=R0)
    a.write_csv(tmp_path / "b.csv")
    a.write_json(tmp_path / "a.json")
    import json
    text = (tmp_path / "a.json").read_text()
    assert "NaN" not in text and "Infinity" not in text
    d = json.loads(text)
    assert d["units"]["L_B_mm"] == "mm" and d["pixel_size_mm"] == r.camera.pixel_size
    assert len(d["bubbles"]) == 5
    csv_text = (tmp_path / "b.csv").read_text()
    assert csv_text.startswith("# mwsim analyze:") and "nan" not in csv_text.lower()


def test_bad_inputs_name_the_argument():
    r, R0, tilt, _ = scene(91, count=4)
    px, W = r.camera.pixel_size, r.train.width_mm
    with pytest.raises(InputError, match="--pixel-size"):
        analyze(r.pixels, W, -1.0, tilt, radius_mm=R0)
    with pytest.raises(InputError, match="--tilt-deg"):
        analyze(r.pixels, W, px, 120.0, radius_mm=R0)
    with pytest.raises(InputError, match="--zero-tilt.*--radius"):
        analyze(r.pixels, W, px, tilt)
    with pytest.raises(InputError, match="--radius"):
        analyze(r.pixels, W, px, tilt, radius_mm=0.0)
    with pytest.raises(InputError, match="capillary width"):
        analyze(r.pixels, 0.05, px, tilt, radius_mm=R0)
