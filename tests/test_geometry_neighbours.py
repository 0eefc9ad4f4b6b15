"""Neighbour list: skin logic (rebuild only past skin/2, never a missed contact), methods."""

import numpy as np
import pytest

from mwsim.errors import InputError
from mwsim.geometry import Box, NeighbourList, capillary_walls, find_contacts



def brute_contacts(pos, rad, box, walls=None, margin=0.0):
    """Reference: find_contacts on the O(N²) all-pairs, all-images candidates."""
    from mwsim.geometry.neighbours import brute_candidates
    return find_contacts(pos, rad, box, walls, margin=margin,
                         pairs=brute_candidates(pos, rad, box, margin))

def scene(n=250, phi=0.6, seed=0):
    rng = np.random.default_rng(seed)
    rad = rng.uniform(0.4, 0.9, n)
    L = (np.sum(4 / 3 * np.pi * rad**3) / phi) ** (1 / 3)
    return rng.uniform(0, L, (n, 3)), rad, Box.periodic_cube(L)


def test_no_rebuild_for_small_moves_rebuild_past_half_skin():
    pos, rad, box = scene()
    nl = NeighbourList(box, cutoff=0.1, skin=0.2, method="cells")
    assert nl.update(pos, rad) and nl.n_builds == 1
    moved = pos.copy()
    moved[17] += [0.0999, 0.0, 0.0]                     # just under skin/2
    assert not nl.update(moved, rad) and nl.n_builds == 1
    moved[17] += [0.0002, 0.0, 0.0]                     # just past skin/2
    assert nl.update(moved, rad) and nl.n_builds == 2
    assert not nl.update(moved, rad)
    # changed radii or N force a rebuild
    assert nl.update(moved, rad * 1.01)
    assert nl.update(moved[:-1], rad[:-1] * 1.01)


def test_rewrapping_positions_triggers_a_rebuild_and_stays_correct():
    pos, rad, box = scene(seed=3)
    nl = NeighbourList(box, cutoff=0.1, skin=0.2, method="cells")
    nl.update(pos, rad)
    shifted = pos.copy()
    shifted[0] += box.lengths                          # same physical scene, other image
    assert nl.update(shifted, rad)
    ref = brute_contacts(shifted, rad, box, margin=0.1)
    got = find_contacts(shifted, rad, box, margin=0.1, pairs=nl.candidates)
    assert ref.keys() == got.keys()


@pytest.mark.parametrize("method", ["cells", "brute"])
def test_never_a_missed_contact_along_a_random_walk(method):
    pos, rad, box = scene(n=200, seed=1)
    rng = np.random.default_rng(2)
    cutoff, skin = 0.15, 0.3
    nl = NeighbourList(box, cutoff=cutoff, skin=skin, method=method)
    builds = 0
    for step in range(60):
        builds += nl.update(pos, rad)
        ref = brute_contacts(pos, rad, box, margin=cutoff)
        got = find_contacts(pos, rad, box, margin=cutoff, pairs=nl.candidates)
        assert ref.keys() == got.keys(), f"step {step}"
        pos = pos + rng.normal(0, 0.01, pos.shape)      # ~0.017 per step per bubble
    assert 2 <= builds < 60                               # it did skip rebuilds, and did rebuild


def test_candidates_are_within_range_and_unique():
    pos, rad, box = scene(seed=5)
    nl = NeighbourList(box, cutoff=0.25, skin=0.2)
    nl.update(pos, rad)
    pi, pj, sh = nl.candidates
    d = np.linalg.norm(pos[pj] + sh * box.lengths - pos[pi], axis=1)
    assert np.all(d < rad[pi] + rad[pj] + 0.45)
    assert np.all(pi < pj)
    keys = set(zip(pi.tolist(), pj.tolist(), map(tuple, sh.tolist())))
    assert len(keys) == len(pi)


def test_auto_method_falls_back_to_brute_in_small_boxes():
    box = Box.from_lengths([0, 0, 1.9])
    nl = NeighbourList(box, cutoff=0.25, skin=0.2)
    nl.update([[0, 0, 0.0]], [1.0])
    assert nl.method_used == "brute"
    assert nl.candidates[0].tolist() == [0] and nl.candidates[2].tolist() == [[0, 0, 1]]
    with pytest.raises(InputError, match="'cells' needs"):
        NeighbourList(box, method="cells").update([[0, 0, 0.0]], [1.0])
    with pytest.raises(InputError, match="method"):
        NeighbourList(box, method="verlet")
    with pytest.raises(InputError, match="skin"):
        NeighbourList(box, skin=-0.1)


def test_open_capillary_with_sparse_far_bubbles():
    # open axes with a huge extent: the cell count stays bounded and results stay exact
    rng = np.random.default_rng(8)
    n = 300
    rad = rng.uniform(0.4, 0.6, n)
    pos = np.column_stack([rng.uniform(-0.5, 0.5, n), rng.uniform(-0.5, 0.5, n),
                           np.sort(rng.uniform(0, 200, n))])
    pos[-1, 2] = 1e5                                       # one bubble far away
    walls = capillary_walls(2.2)
    nl = NeighbourList(Box.open(), cutoff=0.2, skin=0.2, method="cells")
    nl.update(pos, rad)
    ref = brute_contacts(pos, rad, Box.open(), walls, margin=0.2)
    got = find_contacts(pos, rad, Box.open(), walls, margin=0.2, pairs=nl.candidates)
    assert ref.keys() == got.keys() and ref.n_pairs > 50


def test_bulge_cutoff_bounds_the_mw_free_surface():
    from mwsim.geometry.neighbours import G_MIN, bulge_cutoff
    from mwsim.models.morse_witten import free_surface, green
    theta = np.linspace(1e-3, np.pi, 20001)
    assert green(theta).min() == pytest.approx(G_MIN, abs=1e-9)
    rng = np.random.default_rng(4)
    dirs = rng.normal(size=(4000, 3))
    for _ in range(20):
        k = rng.integers(1, 9)
        normals = rng.normal(size=(k, 3))
        f = rng.uniform(0, 1, k)
        bulge = free_surface(normals, f, dirs).max() - 1.0      # outward, units R
        assert bulge <= abs(G_MIN) * f.sum() + 1e-12
    # pair bound: 2|G_min| max R Σf, and the default covers R Σf ≤ 2.67
    assert bulge_cutoff([1.0, 0.5], [2.0, 3.0]) == pytest.approx(2 * abs(G_MIN) * 2.0)
    assert bulge_cutoff([1.0], [2.67]) <= 0.25
    with pytest.raises(InputError, match="force_sums"):
        bulge_cutoff([1.0], [-1.0])


def test_candidates_are_stored_compact_and_exact():
    """int32 indices and int8 shifts, the same candidates as the int64 enumeration; values
    that do not fit keep int64."""
    from mwsim.geometry.neighbours import brute_candidates, compact_candidates

    pos, rad, box = scene(seed=5)
    nl = NeighbourList(box, cutoff=0.25, skin=0.2, method="brute")
    nl.update(pos, rad)
    pi, pj, sh = nl.candidates
    assert pi.dtype == np.int32 and pj.dtype == np.int32 and sh.dtype == np.int8
    ref = brute_candidates(pos, rad, box, nl.extra)
    assert ref[0].dtype == np.int64
    for got, want in zip((pi, pj, sh), ref):
        np.testing.assert_array_equal(got, want)
    cells = NeighbourList(box, cutoff=0.25, skin=0.2, method="cells")
    cells.update(pos, rad)
    assert [a.dtype for a in cells.candidates] == [np.int32, np.int32, np.int8]
    assert len(cells.candidates[0]) == len(pi)
    big = compact_candidates(np.array([0]), np.array([1]), np.array([[0, 0, 300]]))
    assert big[2].dtype == np.int64 and big[2][0, 2] == 300 and big[0].dtype == np.int32


@pytest.mark.parametrize("periodic", [(True, True, True), (True, True, False)])
def test_parallel_cell_search_writes_the_single_pass_list(periodic):
    """The cell list searches fixed blocks of cells in parallel, each into its own share of
    the buffers, then moves the shares together: the list is the single pass's (one numba
    thread), pair for pair and in the same order, and the set brute force finds. A scene
    dense in one half and dilute in the other overflows a block's share on the first try
    (the blocks hold equally many bubbles, not equally many pairs), which the retry with
    larger buffers must also get right."""
    import numba

    from mwsim.geometry import neighbours as nb

    rng = np.random.default_rng(4)
    L = 16.0
    dense = rng.uniform(0.0, [8.0, L, L], size=(1200, 3))     # x: the cells' slowest axis
    dilute = rng.uniform([8.0, 0.0, 0.0], [3 * L, L, L], size=(800, 3))
    x = np.vstack([dense, dilute])
    r = rng.uniform(0.4, 0.6, x.shape[0])
    box = Box(np.array([3 * L, L, L]), np.array(periodic))
    extra = 1.0
    if numba.config.NUMBA_NUM_THREADS < 2:
        pytest.skip("the blocks are searched in parallel only on two or more numba threads")
    threads = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        single = nb.cell_candidates(x, r, box, extra)
        numba.set_num_threads(2)
        work = nb.CellWork()
        work.ensure(x.shape[0], 8 * x.shape[0] + 64)
        first_cap = work.cap
        blocks = nb.cell_candidates(x, r, box, extra, work)
    finally:
        numba.set_num_threads(threads)
    assert single[0].shape[0] < first_cap < work.cap    # fits in all, not in the shares
    for s, p in zip(single, blocks):
        assert np.array_equal(s, p)
    brute = nb.brute_candidates(x, r, box, extra)
    as_set = lambda c: {(i, j, *s) for i, j, s in zip(c[0].tolist(), c[1].tolist(),
                                                       c[2].tolist())}
    assert as_set(blocks) == as_set(brute)
