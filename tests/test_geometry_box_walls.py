"""Box and walls: minimum image, wrapping, wall distances/normals, validate_walls messages."""

import numpy as np
import pytest

from mwsim.errors import InputError
from mwsim.geometry import Box, Wall, Walls, capillary_walls, plates, validate_walls


def test_from_lengths_zero_means_open_axis():
    box = Box.from_lengths([3.0, 0.0, 5.0])
    assert box.periodic.tolist() == [True, False, True]
    assert box.volume is None
    assert Box.periodic_cube(2.0).volume == pytest.approx(8.0)
    assert Box.open().volume is None and not Box.open().any_periodic


@pytest.mark.parametrize("lengths", [[-1.0, 0, 0], [np.nan, 1, 1], [1.0, 2.0]])
def test_bad_box_lengths_are_input_errors(lengths):
    with pytest.raises(InputError, match="box length"):
        Box.from_lengths(lengths)


def test_periodic_axis_needs_positive_length():
    with pytest.raises(InputError, match="along y"):
        Box(np.array([1.0, 0.0, 1.0]), np.array([True, True, True]))


def test_minimum_image_is_the_nearest_image():
    box = Box.from_lengths([2.0, 0.0, 3.0])
    rng = np.random.default_rng(3)
    dr = rng.uniform(-10, 10, (500, 3))
    mi = box.minimum_image(dr)
    assert np.all(np.abs(mi[:, 0]) <= 1.0 + 1e-12) and np.all(np.abs(mi[:, 2]) <= 1.5 + 1e-12)
    assert np.array_equal(mi[:, 1], dr[:, 1])           # open axis untouched
    # differs from dr by whole box lengths
    k = (mi - dr)[:, [0, 2]] / np.array([2.0, 3.0])
    assert np.allclose(k, np.rint(k), atol=1e-12)
    # no other image is closer
    for s in (-1, 1):
        other = mi + s * np.array([2.0, 0.0, 0.0])
        assert np.all(np.linalg.norm(other, axis=1) >= np.linalg.norm(mi, axis=1) - 1e-12)


def test_wrap_maps_into_the_box_and_keeps_images():
    box = Box.from_lengths([2.0, 2.0, 0.0])
    pos = np.array([[-0.5, 4.25, -7.0], [2.0, -1e-17, 3.0], [1.0, 1.0, 1.0]])
    w = box.wrap(pos)
    assert np.all((w[:, :2] >= 0) & (w[:, :2] < 2.0))
    assert np.array_equal(w[:, 2], pos[:, 2])
    assert np.allclose(box.minimum_image(w - pos), 0.0, atol=1e-15)


def test_capillary_wall_distances_and_normals():
    walls = capillary_walls(1.8, cap_z=10.0)
    assert walls.names == ("+x", "-x", "+y", "-y", "cap")
    p = np.array([[0.1, -0.2, 5.0]])
    expect = {"+x": 0.9 - 0.1, "-x": 0.9 + 0.1, "+y": 0.9 + 0.2, "-y": 0.9 - 0.2, "cap": 5.0}
    for name, d in expect.items():
        assert walls[name].distance(p)[0] == pytest.approx(d, abs=1e-15)
    assert np.allclose(walls.distances(p)[0], list(expect.values()), atol=1e-15)
    # normals point inward: moving along the normal increases the distance
    for w in walls:
        assert np.linalg.norm(w.normal) == pytest.approx(1.0)
        assert w.distance(p + 0.01 * w.normal)[0] == pytest.approx(w.distance(p)[0] + 0.01)
    assert walls.index("-y") == 3 and walls[3].name == "-y"


def test_plates_and_normalisation():
    walls = plates(1.5, z0=-0.5)
    assert walls["bottom"].distance([[0, 0, 0.25]])[0] == pytest.approx(0.75)
    assert walls["top"].distance([[0, 0, 0.25]])[0] == pytest.approx(0.75)
    w = Wall("tilted", [0, 0, 0], [0, 3.0, 4.0])
    assert np.allclose(w.normal, [0, 0.6, 0.8])
    with pytest.raises(InputError, match="non-zero"):
        Wall("bad", [0, 0, 0], [0, 0, 0])
    with pytest.raises(InputError, match="unique"):
        Walls((Wall("a", [0, 0, 0], [1, 0, 0]), Wall("a", [1, 0, 0], [-1, 0, 0])))
    with pytest.raises(InputError, match="no wall named"):
        walls["side"]


def test_validate_walls_accepts_a_good_capillary():
    walls = capillary_walls(1.8)
    pos = np.array([[0.0, 0.0, 0.5], [0.05, -0.1, 2.5]])
    validate_walls(walls, pos, [1.0, 1.0], Box.from_lengths([0, 0, 4.0]))


def test_validate_walls_wall_across_periodic_axis():
    with pytest.raises(InputError, match=r"wall 'bottom'.*periodic axis z"):
        validate_walls(plates(2.0), [[0, 0, 1.0]], [1.0], Box.periodic_cube(5.0))


def test_validate_walls_facing_away():
    walls = Walls((Wall("low", [0, 0, 1.0], [0, 0, 1]), Wall("high", [0, 0, 0.0], [0, 0, -1])))
    with pytest.raises(InputError, match=r"'low' and 'high' face away.*no bubble fits"):
        validate_walls(walls, [[0, 0, 0.5]], [0.4], Box.open())
    same = Walls((Wall("p", [0, 0, 1.0], [0, 0, 1]), Wall("q", [0, 0, 1.0], [0, 0, -1])))
    with pytest.raises(InputError, match="coincide"):
        validate_walls(same, [[0, 0, 0.5]], [0.4], Box.open())


def test_validate_walls_bubble_on_wrong_side_names_both():
    pos = np.array([[0, 0, 0.5], [0, 0, 0.7], [0, 0, 2.5]])
    with pytest.raises(InputError, match=r"bubble 2 .*wrong side of wall 'top'"):
        validate_walls(plates(2.0), pos, [0.4] * 3, Box.open())


def test_validate_walls_bad_radius_names_bubble():
    with pytest.raises(InputError, match="bubble 1 has radius -0.1"):
        validate_walls(plates(2.0), [[0, 0, 1.0], [0, 0, 1.2]], [0.4, -0.1], Box.open())
    with pytest.raises(InputError, match=r"shape \(N, 3\)"):
        validate_walls(plates(2.0), [[0, 0, 1.0, 2.0]], [0.4], Box.open())
