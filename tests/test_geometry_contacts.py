"""Contact table: periodic images, self-images, walls, CSR lists, neighbour list = brute force."""

import itertools

import numpy as np
import pytest

from mwsim.errors import InputError
from mwsim.geometry import Box, NeighbourList, capillary_walls, find_contacts, plates
from mwsim.geometry.neighbours import brute_candidates, cell_candidates



def brute_contacts(pos, rad, box, walls=None, margin=0.0):
    """Reference: find_contacts on the O(N²) all-pairs, all-images candidates."""
    from mwsim.geometry.neighbours import brute_candidates
    return find_contacts(pos, rad, box, walls, margin=margin,
                         pairs=brute_candidates(pos, rad, box, margin))

def naive_contacts(pos, rad, box, margin, nimg=3):
    """Obvious enumeration: every pair a ≤ b, every image shift in [−nimg, nimg]³."""
    out = {}
    rng_k = [range(-nimg, nimg + 1) if box.periodic[k] else range(1) for k in range(3)]
    for a in range(len(pos)):
        for b in range(a, len(pos)):
            for s in itertools.product(*rng_k):
                if a == b and (s == (0, 0, 0) or next(v for v in s if v) < 0):
                    continue
                d = np.linalg.norm(pos[b] + np.array(s) * box.lengths - pos[a])
                if d - rad[a] - rad[b] < margin:
                    out[(a, b) + tuple(s)] = d
    return out


def random_scene(n, phi, seed, periodic=(True, True, True)):
    rng = np.random.default_rng(seed)
    rad = rng.uniform(0.4, 0.9, n)
    L = (np.sum(4 / 3 * np.pi * rad**3) / phi) ** (1 / 3)
    box = Box(np.full(3, L), np.array(periodic))
    return rng.uniform(0, L, (n, 3)), rad, box


def test_pair_touching_through_two_images():
    # box just below 2σ along x: bubble 1 touches bubble 0 on both sides
    box = Box.periodic_cube(2.1)
    pos = np.array([[0.0, 0.0, 0.0], [1.05, 0.0, 0.0]])
    cs = find_contacts(pos, [0.55, 0.55], box)
    assert len(cs) == 2 and cs.n_wall == 0
    assert sorted(cs.shift[:, 0].tolist()) == [-1, 0]
    assert np.allclose(cs.gap, -0.05) and np.allclose(cs.distance, 1.05)
    assert np.allclose(sorted(cs.normal[:, 0]), [-1.0, 1.0]) and np.allclose(cs.normal[:, 1:], 0)
    offsets, idx, sign = cs.bubble_csr(2)
    assert offsets.tolist() == [0, 2, 4]
    # each bubble sees two opposite directions
    for k in range(2):
        e = slice(offsets[k], offsets[k + 1])
        dirs = sign[e, None] * cs.normal[idx[e]]
        assert np.allclose(dirs.sum(axis=0), 0.0)


def test_one_bubble_touching_its_own_image_capillary_cell():
    # capillary unit cell: one bubble, periodic along z with L < 2R, 4 walls
    L, width = 1.9, 1.8
    box = Box.from_lengths([0, 0, L])
    cs = find_contacts([[0.02, 0.0, 0.3]], [1.0], box, capillary_walls(width))
    assert cs.n_pairs == 1 and cs.n_wall == 4
    self_c = np.flatnonzero(cs.b >= 0)[0]
    assert (cs.a[self_c], cs.b[self_c]) == (0, 0)
    assert cs.shift[self_c].tolist() == [0, 0, 1]
    assert np.allclose(cs.normal[self_c], [0, 0, 1]) and cs.gap[self_c] == pytest.approx(L - 2)
    gaps = dict(zip(cs.wall[cs.wall >= 0].tolist(), cs.gap[cs.wall >= 0]))
    assert gaps[0] == pytest.approx(0.9 - 0.02 - 1) and gaps[1] == pytest.approx(0.9 + 0.02 - 1)
    assert np.allclose(cs.normal[cs.wall == 0], [[1, 0, 0]])       # toward the +x wall
    offsets, idx, sign = cs.bubble_csr(1)
    assert offsets.tolist() == [0, 6]                                # self-image twice + 4 walls
    dirs = sign[:, None] * cs.normal[idx]
    assert np.allclose(dirs.sum(axis=0), [0, 0, 0], atol=1e-15)
    assert sorted(sign[idx == self_c].tolist()) == [-1, 1]


def test_one_bubble_cubic_cell_has_three_self_contacts():
    cs = find_contacts([[0.3, 0.4, 0.5]], [1.0], Box.periodic_cube(1.9))
    assert len(cs) == 3
    assert sorted(map(tuple, cs.shift.tolist())) == [(0, 0, 1), (0, 1, 0), (1, 0, 0)]
    # a looser margin reaches the face diagonals (distance 1.9√2 − 2 = 0.687)
    assert len(find_contacts([[0, 0, 0]], [1.0], Box.periodic_cube(1.9), margin=0.7)) == 3 + 6


def test_brute_force_matches_naive_enumeration_in_a_tiny_box():
    pos, rad, box = random_scene(6, 0.6, seed=5)      # box of a few radii: many images
    for margin in (0.0, 0.3):
        cs = find_contacts(pos, rad, box, margin=margin)
        naive = naive_contacts(pos, rad, box, margin)
        keys = {k[:5]: d for k, d in zip(cs.keys(), cs.distance)}
        assert set(keys) == set(naive)
        assert np.allclose([keys[k] for k in naive], list(naive.values()), rtol=0, atol=1e-12)
        assert len(keys) == len(cs)                    # each unordered (a, b, shift) once


def test_geometry_fields_are_consistent():
    pos, rad, box = random_scene(150, 0.55, seed=7)
    walls = None
    cs = find_contacts(pos, rad, box, walls, margin=0.1)
    partner = pos[cs.b] + cs.shift * box.lengths
    dr = partner - pos[cs.a]
    assert np.allclose(np.linalg.norm(dr, axis=1), cs.distance, rtol=1e-14)
    assert np.allclose(cs.normal * cs.distance[:, None], dr, atol=1e-12)
    assert np.allclose(cs.gap, cs.distance - rad[cs.a] - rad[cs.b], atol=1e-14)
    assert np.all(cs.gap < 0.1)
    assert np.all((cs.a < cs.b) | ((cs.a == cs.b) & (cs.shift != 0).any(axis=1)))


def _compare(cs1, cs2):
    assert cs1.keys() == cs2.keys()
    assert np.array_equal(cs1.gap, cs2.gap) and np.array_equal(cs1.normal, cs2.normal)


@pytest.mark.parametrize("seed", [1, 2])
def test_neighbour_list_equals_brute_force_periodic_polydisperse(seed):
    pos, rad, box = random_scene(300, 0.6, seed)
    pos = pos + np.random.default_rng(seed).integers(-2, 3, pos.shape) * box.lengths  # unwrapped
    nl = NeighbourList(box, cutoff=0.25, skin=0.2, method="cells")
    nl.update(pos, rad)
    assert nl.method_used == "cells"
    _compare(brute_contacts(pos, rad, box, margin=0.25),
             find_contacts(pos, rad, box, margin=0.25, pairs=nl.candidates))
    # the candidate sets themselves agree
    b = find_contacts(pos, rad, box, margin=0.45, pairs=brute_candidates(pos, rad, box, 0.45))
    c = find_contacts(pos, rad, box, margin=0.45, pairs=cell_candidates(pos, rad, box, 0.45))
    _compare(b, c)


def test_neighbour_list_equals_brute_force_walled_capillary():
    rng = np.random.default_rng(11)
    n, width, L = 240, 3.0, 40.0
    rad = rng.uniform(0.45, 0.8, n)
    pos = np.column_stack([rng.uniform(-1.2, 1.2, n), rng.uniform(-1.2, 1.2, n),
                           rng.uniform(0, L, n)])
    box, walls = Box.from_lengths([0, 0, L]), capillary_walls(width)
    nl = NeighbourList(box, cutoff=0.25, skin=0.2, method="cells")
    nl.update(pos, rad)
    brute = brute_contacts(pos, rad, box, walls, margin=0.25)
    assert brute.n_wall > 0 and brute.n_pairs > 0
    _compare(brute, find_contacts(pos, rad, box, walls, margin=0.25, pairs=nl.candidates))


def test_contacts_independent_of_bubble_order():
    pos, rad, box = random_scene(200, 0.6, seed=4)
    walls = None
    perm = np.random.default_rng(0).permutation(len(pos))
    cs = brute_contacts(pos, rad, box, walls, margin=0.1)
    nl = NeighbourList(box, cutoff=0.1, skin=0.2, method="cells")
    nl.update(pos[perm], rad[perm])
    cp = find_contacts(pos[perm], rad[perm], box, margin=0.1, pairs=nl.candidates)
    # map back to the original labels, re-orient canonically and compare as sets
    ref = {k[:5]: g for k, g in zip(cs.keys(), cs.gap)}
    got = {}
    for a, b, s, g in zip(perm[cp.a], perm[cp.b], cp.shift, cp.gap):
        s = tuple(int(v) for v in s)
        if a > b or (a == b and next(v for v in s if v) < 0):
            a, b, s = b, a, tuple(-v for v in s)
        got[(int(a), int(b)) + s] = g
    assert set(got) == set(ref)
    assert max(abs(got[k] - ref[k]) for k in ref) < 1e-13


def test_wall_contacts_between_plates():
    pos = np.array([[0, 0, 0.9], [3.0, 0, 1.0], [6.0, 0, 1.6]])
    rad = [1.0, 0.8, 0.5]
    cs = find_contacts(pos, rad, Box.open(), plates(2.0))
    assert [(int(a), int(w)) for a, w in zip(cs.a, cs.wall)] == [(0, 0), (2, 1)]
    assert np.all(cs.b == -1) and np.all(cs.shift == 0)
    assert np.allclose(cs.distance, [0.9, 0.4]) and np.allclose(cs.gap, [-0.1, -0.1])
    assert np.allclose(cs.normal, [[0, 0, -1], [0, 0, 1]])    # toward the wall = −wall normal
    offsets, idx, sign = cs.bubble_csr(3)
    assert offsets.tolist() == [0, 1, 1, 2] and sign.tolist() == [1, 1]
    # margin widens the criterion: gaps 0.1 (bubble 0, top) and 0.2 (bubble 1, both plates)
    cs2 = find_contacts(pos, rad, Box.open(), plates(2.0), margin=0.25)
    assert [(int(a), int(w)) for a, w in zip(cs2.a, cs2.wall)] == [
        (0, 0), (0, 1), (1, 0), (1, 1), (2, 1)]
    assert np.allclose(cs2.gap, [-0.1, 0.1, 0.2, 0.2, -0.1])


def test_bad_pairs_argument():
    with pytest.raises(InputError, match="pairs must be"):
        find_contacts([[0, 0, 0], [1, 0, 0]], [1, 1], Box.open(), pairs=([0], [1]))
    with pytest.raises(InputError, match="outside"):
        find_contacts([[0, 0, 0], [1, 0, 0]], [1, 1], Box.open(),
                      pairs=(np.array([0]), np.array([5]), np.zeros((1, 3), int)))
    with pytest.raises(InputError, match="n_bubbles"):
        find_contacts([[0, 0, 0], [1, 0, 0]], [1, 1], Box.open()).bubble_csr(1)


def test_default_search_uses_cells_for_large_n_with_the_same_result():
    pos, rad, box = random_scene(400, 0.6, seed=12)
    _compare(brute_contacts(pos, rad, box, margin=0.2), find_contacts(pos, rad, box, margin=0.2))
