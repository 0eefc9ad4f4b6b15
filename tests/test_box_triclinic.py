"""The triclinic (tilted) periodic box: geometry, neighbour lists, contacts, shear, re-wrap.

References are independent of the code under test: brute force over periodic images
written out here, the closed-form energy and shear stress of an affinely sheared harmonic
fcc crystal from its twelve bond lengths, and lattice identities (the re-wrapped box is the
same lattice, a tilt flip moves no image).
"""

import itertools
import math

import numpy as np
import pytest

from mwsim.errors import InputError
from mwsim.geometry.box import Box, deform, remap_shifts
from mwsim.geometry.contacts import find_contacts
from mwsim.geometry.contact_table import remap_contacts, _contact_keys
from mwsim.geometry.neighbours import (brute_candidates, cell_candidates, cells_possible,
                                       NeighbourList)

RNG = np.random.default_rng(20261223)


def _edges(box):
    """Edge matrix written out from the LAMMPS convention (rows a, b, c)."""
    (lx, ly, lz), (xy, xz, yz) = box.lengths, box.tilt
    return np.array([[lx, 0, 0], [xy, ly, 0], [xz, yz, lz]], dtype=float)


def _random_box(rng, rewrap=True):
    lengths = rng.uniform(6.0, 9.0, 3)
    box = Box(lengths, np.ones(3, bool), (0.0, 0.0, 0.0))
    F = np.eye(3)
    F[0, 1], F[0, 2], F[1, 2] = rng.uniform(-3.0, 3.0, 3)
    return box.deformed(F, rewrap=rewrap)


def _brute_min_image(dr, edges):
    """The shortest dr + s·edges over every |s_k| ≤ K, K past any shift that can matter
    (|u_k| + 3 with u the fractional coordinates of dr)."""
    K = int(np.ceil(np.abs(np.linalg.solve(edges.T, dr)).max())) + 3
    s = np.array(list(itertools.product(range(-K, K + 1), repeat=3)), float)
    v = dr + s @ edges
    return v[np.argmin((v * v).sum(axis=1))]


def _brute_pairs(pos, radii, edges, extra, K=3):
    """Every (i, j, shift) within R_i + R_j + extra, each unordered pair/image once."""
    out = set()
    reach2 = (radii[:, None] + radii[None, :] + extra) ** 2
    upper = np.triu(np.ones((len(pos), len(pos)), bool))
    for s in itertools.product(range(-K, K + 1), repeat=3):
        d = pos[None, :, :] + np.array(s) @ edges - pos[:, None, :]
        close = ((d * d).sum(axis=2) < reach2) & upper
        if s == (0, 0, 0) or next(v for v in s if v) < 0:
            np.fill_diagonal(close, False)       # own image: s ≠ 0, one of ±s
        out.update((int(i), int(j)) + s for i, j in zip(*np.nonzero(close)))
    return out


def _as_set(pi, pj, sh):
    return {(int(a), int(b)) + tuple(int(v) for v in s) for a, b, s in zip(pi, pj, sh)}


# -- the box -------------------------------------------------------------------------
def test_orthorhombic_box_has_zero_tilt_and_diagonal_edges():
    box = Box.periodic_cube(4.0)
    assert not box.is_triclinic and np.array_equal(box.tilt, np.zeros(3))
    assert np.array_equal(box.edges, np.diag([4.0, 4.0, 4.0]))
    assert Box.from_edges(box.edges) == box


def test_edges_volume_fractional_and_inverse():
    for _ in range(20):
        box = _random_box(RNG, rewrap=False)
        E = _edges(box)
        assert np.allclose(box.edges, E)
        assert np.allclose(box.h, E.T) and np.allclose(box.h @ box.h_inv, np.eye(3))
        assert box.volume == pytest.approx(abs(np.linalg.det(E)), rel=1e-12)
        u = RNG.uniform(-2, 2, (10, 3))
        assert np.allclose(box.fractional(u @ E), u, atol=1e-12)
        # the face heights: V / |area of the face spanned by the other two edges|
        for k in range(3):
            other = [E[m] for m in range(3) if m != k]
            h = abs(np.linalg.det(E)) / np.linalg.norm(np.cross(*other))
            assert box.heights[k] == pytest.approx(h, rel=1e-12)
        assert Box.from_edges(box.edges) == box


def test_minimum_image_against_brute_force_over_images():
    for _ in range(40):
        box = _random_box(RNG, rewrap=bool(RNG.integers(2)))
        E = _edges(box)
        dr = RNG.uniform(-15, 15, (8, 3))
        got = box.minimum_image(dr)
        s = box.image_shift(dr)
        assert np.allclose(got, dr + s @ E, atol=1e-12)
        for d, g in zip(dr, got):
            ref = _brute_min_image(d, E)
            assert math.sqrt(g @ g) == pytest.approx(math.sqrt(ref @ ref), abs=1e-12)


def test_wrap_maps_into_the_cell_by_a_lattice_vector():
    box = _random_box(RNG)
    pos = RNG.uniform(-20, 20, (50, 3))
    w = box.wrap(pos)
    u = np.linalg.solve(_edges(box).T, w.T).T
    assert np.all(u >= -1e-12) and np.all(u < 1 + 1e-12)
    n = np.linalg.solve(_edges(box).T, (w - pos).T).T
    assert np.allclose(n, np.rint(n), atol=1e-9)


def test_simple_shear_and_rewrap_keep_the_lattice():
    L = np.array([5.0, 4.0, 6.0])
    box0 = Box(L, np.ones(3, bool))
    for gamma in np.linspace(-3.3, 3.3, 23):
        raw = box0.sheared(gamma, rewrap=False)
        assert raw.tilt[0] == pytest.approx(gamma * L[1])
        box, M = raw.rewrapped()
        assert -0.5 * L[0] <= box.tilt[0] < 0.5 * L[0]
        assert np.allclose(box.edges, M @ raw.edges)
        assert abs(round(np.linalg.det(M))) == 1 and np.array_equal(M, np.rint(M))
        s = RNG.integers(-3, 4, (20, 3))
        assert np.allclose(remap_shifts(s, M) @ box.edges, s @ raw.edges)
    # at exactly half an edge the tilt flips to −1/2 (the interval is [−1/2, 1/2))
    flipped = box0.deformed(np.array([[1, 2.5 / 4.0, 0], [0, 1, 0], [0, 0, 1]]))
    assert flipped.tilt[0] == pytest.approx(-2.5)


def test_deform_maps_centres_and_box_together():
    box = Box.periodic_cube(5.0)
    F = np.array([[1.1, 0.3, -0.2], [0, 0.9, 0.4], [0, 0, 1.05]])
    new = box.deformed(F, rewrap=False)
    assert np.allclose(new.edges, np.diag([5.0] * 3) @ F.T)
    pos = RNG.uniform(0, 5, (6, 3))
    assert np.allclose(deform(pos, F), (F @ pos.T).T)
    with pytest.raises(InputError, match="LAMMPS form"):
        box.deformed(np.array([[1, 0, 0], [0.2, 1, 0], [0, 0, 1]]))


def test_tilt_needs_both_axes_periodic_and_walls_must_contain_the_edges():
    with pytest.raises(InputError, match="xz"):
        Box([5.0, 5.0, 0.0], [True, True, False], (0.0, 1.0, 0.0))
    box = Box([5.0, 5.0, 0.0], [True, True, False], (1.0, 0.0, 0.0))
    box.check_walls([[0, 0, 1], [0, 0, -1]])           # plates across z: well defined
    tilted = Box.periodic_cube(5.0).sheared(0.2)
    with pytest.raises(InputError, match="wall 0"):
        tilted.check_walls([[0, 1, 0]])


# -- neighbour lists and contacts ----------------------------------------------------------
@pytest.mark.parametrize("rewrap", [True, False])
def test_candidates_against_brute_force_over_images(rewrap):
    rng = np.random.default_rng(7 + rewrap)
    for gamma in (0.3, -0.7, 1.4, -2.6):
        box = Box(np.array([7.0, 6.5, 7.5]), np.ones(3, bool)).sheared(gamma, rewrap=rewrap)
        F = np.eye(3)
        F[0, 2], F[1, 2] = rng.uniform(-0.4, 0.4, 2)
        box = box.deformed(F, rewrap=rewrap)
        n = 40
        pos = rng.uniform(-3, 10, (n, 3))
        radii = rng.uniform(0.4, 0.6, n)
        extra = 0.3
        ref = _brute_pairs(pos, radii, _edges(box), extra)
        assert _as_set(*brute_candidates(pos, radii, box, extra)) == ref
        if cells_possible(box, radii, extra):
            assert _as_set(*cell_candidates(pos, radii, box, extra)) == ref


def test_cell_list_matches_brute_force_in_a_large_sheared_box():
    rng = np.random.default_rng(3)
    for gamma in (0.5, 1.0, -1.7, 2.9):
        box = Box(np.full(3, 12.0), np.ones(3, bool)).sheared(gamma)
        pos = rng.uniform(0, 12, (300, 3))
        radii = np.full(300, 0.9)
        ref = _as_set(*brute_candidates(pos, radii, box, 0.4))
        assert _as_set(*cell_candidates(pos, radii, box, 0.4)) == ref
        # brute_candidates itself against the independent enumeration on a subset
        sub = slice(0, 60)
        assert (_as_set(*brute_candidates(pos[sub], radii[sub], box, 0.4))
                == _brute_pairs(pos[sub], radii[sub], _edges(box), 0.4, K=2))


def test_contacts_in_a_tilted_box_have_the_brute_force_distances():
    box = Box.periodic_cube(6.0).sheared(1.3)
    pos = RNG.uniform(0, 6, (30, 3))
    radii = np.full(30, 0.8)
    cs = find_contacts(pos, radii, box)
    E = _edges(box)
    ref = {k for k in _brute_pairs(pos, radii, E, 0.0)}
    got = {(int(a), int(b)) + tuple(int(v) for v in s) for a, b, s in zip(cs.a, cs.b, cs.shift)}
    assert got == ref
    for a, b, s, d, nrm in zip(cs.a, cs.b, cs.shift, cs.distance, cs.normal):
        v = pos[b] + s @ E - pos[a]
        assert d == pytest.approx(np.linalg.norm(v), abs=1e-12)
        assert np.allclose(nrm, v / np.linalg.norm(v), atol=1e-12)


# -- harmonic fcc under simple shear: closed forms from the bond lengths ---------------------
def _fcc(cells, a):
    basis = np.array([[0, 0, 0], [0.5, 0.5, 0], [0.5, 0, 0.5], [0, 0.5, 0.5]])
    grid = np.array(list(itertools.product(*(range(c) for c in cells))), float)
    return ((grid[:, None, :] + basis[None]) * a).reshape(-1, 3)


def _fcc_closed_form(gamma, a, k, sigma):
    """Energy per bubble and dU/dγ per bubble of the affinely sheared (x += γ y) harmonic
    fcc crystal, U_bond = (k/2)(1 − d/σ)²: the six bonds per bubble (a/2)(±1, ±1, 0),
    (a/2)(±1, 0, ±1), (a/2)(0, ±1, ±1) have lengths (a/2)√((1 ± γ)² + 1) (one each),
    (a/2)√2 (two) and (a/2)√(γ² + 2) (two); a bond stretched to d ≥ σ carries nothing."""
    h = a / 2
    d = [h * math.sqrt((1 + gamma) ** 2 + 1), h * math.sqrt((1 - gamma) ** 2 + 1),
         h * math.sqrt(2), h * math.sqrt(gamma ** 2 + 2)]
    dd = [h * h * (1 + gamma) / d[0], -h * h * (1 - gamma) / d[1], 0.0, h * h * gamma / d[3]]
    mult = [1, 1, 2, 2]
    U = sum(m * 0.5 * k * max(0.0, 1 - x / sigma) ** 2 for m, x in zip(mult, d))
    dU = sum(m * (-k / sigma) * max(0.0, 1 - x / sigma) * y for m, x, y in zip(mult, d, dd))
    return U, dU


@pytest.mark.parametrize("gamma,cells", [(0.0, (3, 3, 3)), (0.04, (3, 3, 3)),
                                         (-0.06, (3, 3, 3)), (0.2, (2, 6, 2)),
                                         (-0.15, (2, 6, 2))])
def test_sheared_harmonic_fcc_energy_and_shear_stress_from_relax(gamma, cells):
    """In a box three times taller than wide, γ = 0.2 tilts it past Lx/2: the re-wrapped
    box (xy = γ Ly − Lx) holds the same crystal."""
    from mwsim import relax
    from mwsim.engine.state import Scene
    from mwsim.models import get_law

    a, k = 2.7, 10.0                            # nn distance a/√2 ≈ 1.91 < σ = 2
    Ls = np.array(cells) * a
    pos0 = _fcc(cells, a)
    F = np.eye(3)
    F[0, 1] = gamma
    box = Box(Ls, np.ones(3, bool)).deformed(F)    # tilt re-wrapped past Lx/2
    assert -Ls[0] / 2 <= box.tilt[0] < Ls[0] / 2
    L = np.prod(Ls) ** (1 / 3)
    scene = Scene(deform(pos0, F), 1.0, box=box)
    res = relax(scene, get_law("harmonic", k=k), force_tol=1e-10)
    assert res.converged
    n = len(pos0)
    U_ref, dU_ref = _fcc_closed_form(gamma, a, k, 2.0)
    assert res.energy / n == pytest.approx(U_ref, rel=1e-9)
    # centro-symmetric: the affine positions are the equilibrium
    assert np.max(np.abs(box.minimum_image(res.positions - scene.positions))) < 1e-8
    # virial shear stress σ_xy = −(1/V) Σ_c F_c d_c n_x n_y (F > 0 repulsive), against
    # the thermodynamic (1/V) dU/dγ of the affine shear
    ct = res.contacts
    sxy = -np.sum(ct.force * ct.distance * ct.normal[:, 0] * ct.normal[:, 1]) / L ** 3
    assert sxy == pytest.approx(n * dU_ref / L ** 3, rel=1e-8, abs=1e-12)


# -- a tilt flip: contacts, forces and warm starts unchanged ---------------------------------
def _packed_scene(box, n, rng):
    from mwsim.engine.state import Scene
    pos = box.wrap(rng.uniform(0, 1, (n, 3)) @ box.edges)
    return Scene(pos, 1.0, box=box)


def test_tilt_flip_keeps_contacts_forces_and_the_mw_warm_start():
    from mwsim import relax
    from mwsim.engine.forcefield import ForceField
    from mwsim.engine.state import Scene

    rng = np.random.default_rng(11)
    L = 3.6                                                     # gas fraction 0.72
    raw = Box.periodic_cube(L).sheared(0.5, rewrap=False)        # xy = L/2: about to flip
    flipped, M = raw.rewrapped()
    assert flipped.tilt[0] == pytest.approx(-L / 2)
    relaxed = relax(_packed_scene(raw, 8, rng), "harmonic", force_tol=1e-9)
    pos = relaxed.positions
    sc_raw, sc_flip = Scene(pos, 1.0, box=raw), Scene(pos, 1.0, box=flipped)
    # the same contacts, same geometry: keys of the remapped set match the flipped table
    c_raw = find_contacts(pos, sc_raw.radii, raw)
    c_flip = find_contacts(pos, sc_flip.radii, flipped)
    remapped = remap_contacts(c_raw, M)
    k_old = _contact_keys(remapped, 8, 0)
    k_new = _contact_keys(c_flip, 8, 0)
    assert len(c_raw) > 0 and sorted(k_old) == sorted(k_new)
    assert np.any(remapped.shift != c_raw.shift)        # the flip renames images
    o1, o2 = np.argsort(k_old), np.argsort(k_new)
    assert np.allclose(remapped.distance[o1], c_flip.distance[o2], atol=1e-13)
    assert np.allclose(remapped.normal[o1], c_flip.normal[o2], atol=1e-13)
    # MW forces: solve in the raw box, warm-start the flipped one with the remapped keys
    ff_raw = ForceField(sc_raw, "morse-witten")
    ev_raw = ff_raw.evaluate(pos)
    ev_raw = ff_raw.evaluate(pos)                 # converged warm start in the raw box
    cs = remap_contacts(ev_raw.contacts, M)
    ff_flip = ForceField(sc_flip, "morse-witten")
    ff_flip.seed_warm_start(cs.a, cs.b, cs.wall, cs.shift, ev_raw.forces,
                            inner_tol=ff_raw.last_inner_tol)
    before = ff_flip.inner_iterations
    ev_flip = ff_flip.evaluate(pos)
    assert ff_flip.inner_iterations - before == 0      # a cold start takes ~10 here
    assert np.allclose(ev_flip.net, ev_raw.net, atol=1e-10)
    assert ev_flip.energy == pytest.approx(ev_raw.energy, rel=1e-10)
    # the neighbour list takes the flip without rebuilding
    nl = NeighbourList(raw, cutoff=0.25)
    nl.update(pos, sc_raw.radii)
    nl.set_box(flipped, M)
    assert not nl.update(pos, sc_flip.radii)
    ref = _as_set(*brute_candidates(pos, sc_flip.radii, flipped, nl.extra))
    assert _as_set(*nl.candidates) == ref


@pytest.mark.parametrize("method", ["brute", "cells"])
def test_fused_pairwise_forces_in_a_tilted_box(method):
    """The fused pairwise path's image vectors s·edges: the sheared fcc's energy is the
    closed form, and on a random packing the forces are those of the pairwise sum written
    out here over every image within reach (tilt 1.8 L, re-wrapped to −0.2 L for cells)."""
    from mwsim.engine.fused_pairwise import FusedPairwiseForces
    from mwsim.models import get_law

    a, k, gamma, cells = 2.7, 10.0, 0.04, (3, 7, 3)
    Ls = np.array(cells) * a
    F = np.eye(3)
    F[0, 1] = gamma
    box = Box(Ls, np.ones(3, bool)).deformed(F)
    pos = deform(_fcc(cells, a), F)
    law = get_law("harmonic", k=k).kernel_law()
    forces = FusedPairwiseForces(np.ones(len(pos)), box, law, method=method)
    Fx, U = forces(pos)
    assert U / len(pos) == pytest.approx(_fcc_closed_form(gamma, a, k, 2.0)[0], rel=1e-10)
    assert np.max(np.abs(Fx)) < 1e-10
    # a random packing in a strongly tilted (not re-wrapped) box
    rng = np.random.default_rng(5)
    box = Box(np.full(3, 9.0), np.ones(3, bool)).sheared(1.8, rewrap=method == "cells")
    n = 200
    pos = rng.uniform(0, 1, (n, 3)) @ box.edges
    radii = rng.uniform(0.9, 1.1, n)
    forces = FusedPairwiseForces(radii, box, law, method=method)
    Fx, U = forces(pos)
    E = _edges(box)
    F_ref = np.zeros((n, 3))
    U_ref = 0.0
    for (i, j, *s) in _brute_pairs(pos, radii, E, 0.0, K=4):
        d = pos[j] + np.array(s) @ E - pos[i]
        r = np.linalg.norm(d)
        sigma = radii[i] + radii[j]
        U_ref += 0.5 * k * (1 - r / sigma) ** 2
        f = k / sigma * (1 - r / sigma) * d / r          # repulsive, on j along d
        F_ref[j] += f
        F_ref[i] -= f
    assert U == pytest.approx(U_ref, rel=1e-12)
    assert np.allclose(Fx, F_ref, atol=1e-11)


# -- the box as part of the state ------------------------------------------------------------
def test_h5md_round_trip_of_a_tilted_box_per_frame(tmp_path):
    import h5py

    from mwsim.io.h5md import Frame, TrajectoryWriter, frame_box, read_frame

    box0 = Box(np.array([5.0, 4.0, 6.0]), np.ones(3, bool), (0.5, -1.0, 0.25))
    boxes = [box0, box0.sheared(0.3), box0.sheared(0.3).sheared(0.4)]
    path = tmp_path / "tilted.h5"
    pos = RNG.uniform(0, 4, (3, 3))
    empty = {k: np.zeros(0) for k in ("a", "b", "wall", "force", "x_a", "x_b", "gap")}
    empty["shift"] = np.zeros((0, 3))
    with TrajectoryWriter(path, np.ones(3), box0) as w:
        w.append(Frame(0, pos, empty, {"energy": 0.0}))                # the writer's box
        for t, b in enumerate(boxes[1:], start=1):
            w.append(Frame(t, pos, empty, {"energy": 0.0}, box=b.edges))
    with h5py.File(path, "r") as f:
        stored = f["particles/bubbles/box/edges/value"][()]
    for t, b in enumerate(boxes):
        # the H5MD box matrix: rows a = (Lx,0,0), b = (xy,Ly,0), c = (xz,yz,Lz)
        assert np.array_equal(stored[t], _edges(b))
        assert frame_box(read_frame(path, t)) == b


def test_views_draw_a_tilted_box_and_its_contacts_through_the_images():
    from mwsim.views.render import parallelepiped_corners
    from mwsim.views.scene import frame_view

    box = Box(np.array([5.0, 4.0, 6.0]), np.ones(3, bool), (1.5, -1.0, 0.5))
    E = _edges(box)
    pos = np.array([[0.2, 0.3, 0.4], [4.6, 3.5, 5.7]])
    shift = np.array([[0, -1, -1]])
    contacts = {"a": [0], "b": [1], "wall": [-1], "shift": shift, "force": [0.1]}
    view = frame_view(pos, np.ones(2), contacts, box.edges)
    assert np.allclose(view.box_matrix, E) and view.is_triclinic
    d = pos[1] + shift[0] @ E - pos[0]
    assert np.allclose(view.direction[0], d / np.linalg.norm(d))
    corners = parallelepiped_corners(view, np.zeros(3), np.zeros(3))
    ref = [i * E[0] + j * E[1] + k * E[2] for i in (0, 1) for j in (0, 1) for k in (0, 1)]
    assert sorted(map(tuple, np.round(corners, 12))) == sorted(map(tuple, np.round(ref, 12)))
