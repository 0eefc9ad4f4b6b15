"""Morse-Witten deformed-bubble meshes: contact facets on their planes, volume, rims."""

import math

import numpy as np
import pytest

from mwsim.errors import InputError
from mwsim.models import morse_witten as mw
from mwsim.views.shapes import (bubble_shape, icosphere, mesh_centroid, mesh_volume,
                                rim_angles, scene_shapes)

SPHERE = 4.0 * math.pi / 3.0
AXES6 = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float)
PLATES = np.array([[0, 0, 1.0], [0, 0, -1.0]])


def capillary_cell_forces(confinement=0.91, length=1.9):
    """Forces of the capillary unit cell (4 walls + own image), solved with the MW law."""
    xc, xb = confinement - 1.0, length / 2.0 - 1.0
    return mw.solve_bubble(AXES6, [xc] * 4 + [xb] * 2).forces


def test_icosphere_is_closed_outward_and_converges_to_the_sphere():
    errs = []
    for level in (1, 2, 3, 4):
        v, f = icosphere(level)
        assert v.shape[0] == 10 * 4 ** level + 2 and f.shape[0] == 20 * 4 ** level
        np.testing.assert_allclose(np.linalg.norm(v, axis=1), 1.0, rtol=0, atol=1e-15)
        edges = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
        _, counts = np.unique(edges, axis=0, return_counts=True)
        assert np.all(counts == 2)                      # closed 2-manifold
        errs.append(SPHERE - mesh_volume(v, f))
    assert all(e > 0 for e in errs)                     # inscribed, outward oriented
    ratios = np.array(errs[:-1]) / np.array(errs[1:])
    assert np.all((ratios > 3.5) & (ratios < 4.5))      # second order in the edge length


def test_no_force_gives_the_round_bubble():
    s = bubble_shape(PLATES, [0.0, 0.0], radius=1.3, center=(1, 2, 3), level=3)
    np.testing.assert_allclose(np.linalg.norm(s.points - [1, 2, 3], axis=1), 1.3, rtol=1e-14)
    assert np.all(s.label == -1)


@pytest.mark.parametrize("case", ["plates", "cube", "capillary"])
def test_contact_facets_lie_exactly_on_their_planes(case):
    f = {"plates": [0.3, 0.3], "cube": [0.3] * 6, "capillary": capillary_cell_forces()}[case]
    normals = PLATES if case == "plates" else AXES6
    R, c = 1.7, np.array([0.5, -1.0, 2.0])
    s = bubble_shape(normals, f, radius=R, center=c, level=4)
    np.testing.assert_allclose(s.x, mw.displacements(normals, f), rtol=0, atol=1e-15)
    for j, n in enumerate(s.normals):
        faces = s.contact_faces(j)
        assert len(faces) >= 20, f"contact {j} has too few facets to be resolved"
        p = s.points[np.unique(s.faces[faces])]
        np.testing.assert_allclose((p - c) @ n, R * (1.0 + s.x[j]), rtol=1e-13)
        # nothing of the bubble lies beyond a contact plane
        assert np.max((s.points - c) @ n) <= R * (1.0 + s.x[j]) * (1 + 1e-13)
    assert not np.any(np.isnan(s.points))


def test_planes_follow_the_closed_forms():
    f = 0.2
    s = bubble_shape(PLATES, [f, f], level=2)
    np.testing.assert_allclose(s.x, f / (4 * math.pi) * math.log(f / (8 * math.pi)), rtol=1e-13)
    s = bubble_shape(AXES6, [f] * 6, level=2)
    np.testing.assert_allclose(s.x, f / (4 * math.pi) * math.log(math.e ** 2 * f / (8 * math.pi)),
                               rtol=1e-13)


@pytest.mark.parametrize("f", [0.1, 0.3, 0.5])
def test_volume_within_one_percent_up_to_half_a_unit_force(f):
    for normals, forces in [(PLATES, [f, f]), (AXES6, [f] * 6),
                            (AXES6, [f, f, f, f, 0.5 * f, 0.5 * f])]:
        s = bubble_shape(normals, forces, radius=2.0, center=(3, 0, 0), level=4)
        assert abs(s.volume / (SPHERE * 8.0) - 1.0) < 0.01
    s = bubble_shape(AXES6, capillary_cell_forces(), level=4)
    assert abs(s.volume / SPHERE - 1.0) < 0.01


def test_volume_error_of_the_linear_theory_is_second_order_in_f():
    """MW conserves volume to first order: the excess grows as f² (here level 5)."""
    base = SPHERE - mesh_volume(*icosphere(5))          # discretisation error of the sphere
    dv = [bubble_shape(AXES6, [f] * 6, level=5).volume - SPHERE + base for f in (0.2, 0.4)]
    assert 0 < dv[0] < dv[1]
    assert 3.0 < dv[1] / dv[0] < 5.0
    # beyond the nominal range the 1 % bound is lost (documented in docs/views.md)
    assert bubble_shape(AXES6, [0.8] * 6, level=4).volume / SPHERE - 1 > 0.01


def test_buoyant_bubble_keeps_its_centroid_to_second_order():
    """One contact (force balanced by buoyancy): the centroid moves by O(f²) only."""
    off = [np.linalg.norm(mesh_centroid(*(lambda s: (s.points, s.faces))(
        bubble_shape([[0, 0, 1.0]], [f], level=4)))) for f in (0.1, 0.2)]
    assert off[0] < 0.02 * 0.1 ** 2
    assert 3.0 < off[1] / off[0] < 4.5


def test_rim_meets_the_free_surface_and_tends_to_sqrt_f_over_2pi():
    ratios = []
    for f in (0.001, 0.01, 0.1):
        rim, gmax = rim_angles(PLATES, [f, f])
        assert np.all(gmax > 0)                          # crosses the plane: rim = outer root
        theta = rim[0, 0]
        d = np.array([[math.sin(theta), 0.0, math.cos(theta)]])
        r = mw.free_surface(PLATES, [f, f], d)[0]
        h = 1.0 + mw.displacements(PLATES, [f, f])[0]
        assert abs(r * math.cos(theta) - h) < 1e-12      # the free surface reaches the plane
        ratios.append(theta / math.sqrt(f / (2 * math.pi)))
    assert 1.0 < ratios[0] < 1.05 and ratios[0] < ratios[1] < ratios[2]


def test_unbalanced_bubble_rim_mismatch_is_small_and_reported():
    f = [0.3, 0.3, 0.6, 0.3, 0.3, 0.15]
    s = bubble_shape(AXES6, f, level=3)
    assert np.all(s.rim_mismatch <= 0)
    assert s.rim_mismatch.min() < 0                      # somewhere it falls short
    assert abs(s.rim_mismatch.min()) < 0.05 * max(f) ** 2
    assert np.all(np.isfinite(s.points))


def test_released_contact_changes_nothing():
    a = bubble_shape(AXES6[:5], [0.2, 0.2, 0.2, 0.2, 0.0], level=3)
    b = bubble_shape(AXES6[:4], [0.2, 0.2, 0.2, 0.2], level=3)
    np.testing.assert_allclose(a.points, b.points, rtol=0, atol=1e-14)


def test_scene_shapes_equals_one_bubble_at_a_time():
    n1, f1 = AXES6, capillary_cell_forces()
    n2, f2 = PLATES, np.array([0.25, 0.25])
    sc = scene_shapes([[0, 0, 0], [5, 0, 0]], [1.0, 0.8], [0, 6, 8], np.vstack([n1, n2]),
                      np.concatenate([f1, f2]), level=3)
    V = sc.verts_per_bubble
    for b, (n, f, c, R) in enumerate([(n1, f1, [0, 0, 0], 1.0), (n2, f2, [5, 0, 0], 0.8)]):
        one = bubble_shape(n, f, radius=R, center=c, level=3)
        np.testing.assert_allclose(sc.points[b * V:(b + 1) * V], one.points, rtol=0, atol=1e-13)
    assert set(np.unique(sc.label[V:])) <= {-1, 6, 7}   # global entry indices


def test_bad_input_is_named():
    with pytest.raises(InputError, match="forces"):
        bubble_shape(PLATES, [0.1, -0.1])
    with pytest.raises(InputError, match="normals"):
        bubble_shape(PLATES, [0.1])
    with pytest.raises(InputError, match="radius"):
        bubble_shape(PLATES, [0.1, 0.1], radius=0.0)
    with pytest.raises(InputError, match="level"):
        bubble_shape(PLATES, [0.1, 0.1], level=9)
