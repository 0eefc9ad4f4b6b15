"""Border detection on grey profiles, and profile input (docs/analysis.md)."""

import numpy as np
import pytest

from mwsim.analysis.borders import detect_borders, noise_level, otsu_threshold
from mwsim.analysis.profile import orient_profile, profile_from_arrays, read_profile_csv
from mwsim.errors import InputError

W_PX = 100.0        # capillary width in px for the handmade profiles


def handmade_profile(films, caps=(), m=900, band=9.0, d=5.0, sig=1.3, amp=(0.5, 0.4),
                     dark=0.15, noise=0.0, seed=0):
    """Bright bubbles (0.85) with a flat-bottomed dark zone of half-width ``band`` around
    each film and a triple of Gaussians (central at the film); caps are one-sided."""
    x = np.arange(m, dtype=float)
    g = np.full(m, 0.85)
    for f in films:
        g -= (0.85 - dark) * np.exp(-(np.abs(x - f) / band) ** 4)
        g += amp[0] * np.exp(-0.5 * ((x - f) / sig) ** 2)
        g += amp[1] * (np.exp(-0.5 * ((x - f - d) / sig) ** 2) + np.exp(-0.5 * ((x - f + d) / sig) ** 2))
    for c, side in caps:        # side = −1: liquid below c (bottom cap), +1 above
        inside = (x - c) * side < 0
        depth = np.abs(x - c)
        g = np.where(inside, g - (0.85 - dark) * np.exp(-(depth / band) ** 4), 0.95)
    rng = np.random.default_rng(seed)
    return g + noise * rng.normal(size=m)


FILMS = [180.3, 318.75, 452.1, 590.6, 731.45]


def test_clean_triples_found_to_a_tenth_of_a_pixel():
    det = detect_borders(handmade_profile(FILMS, caps=[(60.0, -1), (850.0, +1)]), W_PX)
    kinds = [z.kind for z in det.zones]
    assert kinds == ["cap"] + ["film"] * 5 + ["cap"]
    np.testing.assert_allclose(det.borders, FILMS, atol=0.1)
    assert all(z.spots == 3 and not z.flags for z in det.films)


def test_mirror_symmetry():
    g = handmade_profile(FILMS, noise=0.01, seed=2)
    a = detect_borders(g, W_PX).borders
    b = detect_borders(g[::-1], W_PX).borders
    np.testing.assert_allclose(np.sort(g.size - 1 - b), a, atol=0.05)


def test_uneven_lighting_does_not_move_borders():
    g = handmade_profile(FILMS, noise=0.005, seed=3)
    x = np.arange(g.size)
    lit = g * (0.4 + 1.2 * x / x[-1]) * (1 + 0.1 * np.sin(x / 150.0))
    a = detect_borders(g, W_PX).borders
    b = detect_borders(lit * 200.0, W_PX).borders          # any grey scale
    np.testing.assert_allclose(b, a, atol=0.15)


@pytest.mark.parametrize("d,sig,amp", [(4.0, 0.9, (0.3, 0.6)), (7.0, 2.0, (0.6, 0.2)),
                                       (5.5, 1.5, (0.25, 0.25))])
def test_no_assumption_on_spot_width_spacing_contrast(d, sig, amp):
    band = d + 2.5 * sig + 2
    g = handmade_profile(FILMS, d=d, sig=sig, amp=amp, band=band, noise=0.01, seed=4)
    det = detect_borders(g, W_PX)
    assert len(det.films) == len(FILMS)
    np.testing.assert_allclose(det.borders, FILMS, atol=0.35)


def test_film_without_spots_between_films_is_flagged():
    g = handmade_profile(FILMS, noise=0.003)
    x = np.arange(g.size)
    g -= 0.5 * np.exp(-0.5 * ((x - FILMS[2]) / 1.3) ** 2)         # erase the central spot
    g -= 0.4 * (np.exp(-0.5 * ((x - FILMS[2] - 5) / 1.3) ** 2)
                + np.exp(-0.5 * ((x - FILMS[2] + 5) / 1.3) ** 2))
    det = detect_borders(g, W_PX)
    z = det.films[2]
    assert z.kind == "film_without_spots" and "film_without_spots" in z.flags
    assert abs(z.border - FILMS[2]) < 1.0


def test_noise_level_and_otsu():
    rng = np.random.default_rng(5)
    assert noise_level(1.0 + 0.03 * rng.normal(size=5000)) == pytest.approx(0.03, rel=0.1)
    sample = np.concatenate([rng.normal(0.2, 0.05, 300), rng.normal(0.9, 0.05, 700)])
    t = otsu_threshold(sample)
    assert np.all(sample[:300] < t) and np.all(sample[300:] > t)


def test_bad_profiles_are_rejected():
    with pytest.raises(InputError, match="capillary width"):
        detect_borders(np.ones(500), 3.0)
    with pytest.raises(InputError, match="shorter than two capillary widths"):
        detect_borders(np.ones(150), 100.0)
    with pytest.raises(InputError, match="increase strictly"):
        profile_from_arrays(np.r_[0:20][::-1], np.ones(20))


def test_profile_csv_round_trip(tmp_path):
    g = handmade_profile(FILMS)
    pos = np.arange(g.size) * 0.5                 # half-pixel sampling: resampled to 1 px
    path = tmp_path / "p.csv"
    with open(path, "w") as fh:
        fh.write("# exported profile\nposition,grey\n")
        for p, v in zip(pos, g):
            fh.write(f"{p},{v}\n")
    prof = read_profile_csv(path)
    assert np.all(np.diff(prof.position) == 1.0)
    det = detect_borders(prof.grey, W_PX / 2)
    np.testing.assert_allclose(det.borders, np.array(FILMS) / 2, atol=0.1)
    rev = orient_profile(read_profile_csv(path), "right")
    np.testing.assert_allclose(rev.grey, prof.grey[::-1])
    bad = tmp_path / "bad.csv"
    bad.write_text("x,y\n1,2\n")
    with pytest.raises(InputError, match="position.*grey"):
        read_profile_csv(bad)
    with pytest.raises(InputError, match="--bottom"):
        orient_profile(read_profile_csv(path), "up")
