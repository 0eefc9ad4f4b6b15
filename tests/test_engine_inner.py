"""Inner contact-force solve (mwsim.engine.inner): closed forms, envelope theorem, release."""

import math

import numpy as np
import pytest

from mwsim.engine.inner import InnerProblem, solve_contact_forces
from mwsim.errors import ContactGeometryError, InputError, ModelValidityError
from balance import require_two_threads

E6 = np.vstack([np.eye(3), -np.eye(3)])


def one_bubble(dirs, gaps, radius=1.0, entry_contact=None):
    dirs = np.asarray(dirs, float)
    k = dirs.shape[0]
    ec = np.arange(k) if entry_contact is None else np.asarray(entry_contact)
    return InnerProblem(np.array([radius]), np.array([0, k]), ec, dirs, np.asarray(gaps, float))


@pytest.mark.parametrize("radius", [1.0, 1.7])
@pytest.mark.parametrize("x", [-0.005, -0.03, -0.08])
def test_plates_closed_form(radius, x):
    """Bubble between two plates: x = (f/4π) ln(f/8π) (eqs. interactionlaw, Gpi), f = F/R."""
    p = one_bubble([[0, 0, 1], [0, 0, -1]], [x * radius] * 2, radius)
    F = solve_contact_forces(p).forces
    f = F / radius
    assert np.allclose(f[0], f[1], rtol=1e-13)
    assert f[0] / (4 * math.pi) * math.log(f[0] / (8 * math.pi)) == pytest.approx(x, abs=1e-13)


@pytest.mark.parametrize("x", [-0.01, -0.06, -0.095])
def test_cube_closed_form(x):
    """Six equal wall forces: x = (f/4π) ln(e² f/8π). (Equal to 1e-12: the contacts are
    started one at a time, so symmetry holds to the solve's tolerance, |ΔF| ≲ 1e-13/|s'|.)"""
    F = solve_contact_forces(one_bubble(E6, [x] * 6)).forces
    assert np.ptp(F) < 1e-12
    f = F[0]
    assert f / (4 * math.pi) * math.log(math.e ** 2 * f / (8 * math.pi)) == pytest.approx(x, abs=1e-13)


def test_cuboid_closed_form():
    """Face forces f_k: x_k = (f_k/4π) ln(f_k/8π) + Σ_{l≠k} f_l/(4π) (l over the other axes)."""
    xs = np.array([-0.02, -0.05, -0.09])
    F = solve_contact_forces(one_bubble(E6, np.concatenate([xs, xs]))).forces
    f = F[:3]
    assert np.allclose(F[:3], F[3:], rtol=1e-12)
    pred = f / (4 * math.pi) * np.log(f / (8 * math.pi)) + (f.sum() - f) / (4 * math.pi)
    assert np.allclose(pred, xs, atol=1e-13)


def test_self_image_contact_counts_both_sides():
    """A self-image contact (+n and −n in one bubble's list) obeys R x₊ + R x₋ = δ and
    gives the Bo → 0 capillary relations eqs. XBF2 and XCf2."""
    dirs = [[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]]
    x_C, x_B = -0.09, -0.05
    p = one_bubble(dirs, [x_C] * 4 + [2 * x_B], entry_contact=[0, 1, 2, 3, 4, 4])
    sol = solve_contact_forces(p)
    fC, fB = sol.forces[0], sol.forces[4]
    assert sol.x_entries[4] + sol.x_entries[5] == pytest.approx(2 * x_B, abs=1e-13)
    assert fB / (4 * math.pi) * math.log(fB / (8 * math.pi)) + fC / (2 * math.pi) == pytest.approx(x_B, abs=1e-13)
    assert fC / (4 * math.pi) * math.log(fC * math.e / (8 * math.pi)) + fB / (4 * math.pi) == pytest.approx(x_C, abs=1e-13)


def _three_bubbles():
    """Three unequal bubbles in a bent row between walls, with one open gap."""
    pos = np.array([[0.0, 0.0, 0.0], [1.78, 0.3, 0.0], [3.45, -0.2, 0.4]])
    R = np.array([1.0, 0.9, 1.1])
    pairs = [(0, 1), (1, 2), (0, 2)]
    walls = [(0, np.array([-1.0, 0, 0]), 0.95), (2, np.array([1.0, 0, 0]), 1.02),
             (1, np.array([0, 0, -1.0]), 0.87), (1, np.array([0, 1.0, 0]), 0.98)]
    a, b, nrm, gap = [], [], [], []
    for i, j in pairs:
        d = pos[j] - pos[i]
        a.append(i); b.append(j); nrm.append(d / np.linalg.norm(d))
        gap.append(np.linalg.norm(d) - R[i] - R[j])
    for i, n, dist in walls:
        a.append(i); b.append(-1); nrm.append(n); gap.append(dist - R[i])
    a, b, nrm, gap = map(np.array, (a, b, nrm, gap))
    ent = [[] for _ in range(3)]
    for c in range(len(a)):
        ent[a[c]].append((c, nrm[c]))
        if b[c] >= 0:
            ent[b[c]].append((c, -nrm[c]))
    offsets = np.cumsum([0] + [len(e) for e in ent])
    ec = np.array([c for e in ent for c, _ in e])
    dirs = np.array([d for e in ent for _, d in e])
    return R, offsets, ec, dirs, gap


def test_energy_derivative_is_minus_force():
    """Envelope theorem: ∂U/∂δ_c = −F_c (U = max Π*), by central finite differences,
    including a released contact (F = 0, ∂U/∂δ = 0)."""
    R, offsets, ec, dirs, gap = _three_bubbles()
    sol = solve_contact_forces(InnerProblem(R, offsets, ec, dirs, gap))
    assert sol.forces[2] == 0.0            # bubbles 0 and 2 do not touch
    assert sol.forces[6] == 0.0            # a wall beyond the bulge
    assert np.count_nonzero(sol.forces > 0) == 5
    h = 1e-6
    for c in range(gap.size):
        gp, gm = gap.copy(), gap.copy()
        gp[c] += h
        gm[c] -= h
        Up = solve_contact_forces(InnerProblem(R, offsets, ec, dirs, gp)).energy
        Um = solve_contact_forces(InnerProblem(R, offsets, ec, dirs, gm)).energy
        assert (Up - Um) / (2 * h) == pytest.approx(-sol.forces[c], abs=1e-8)
    # U = Σ_b R_b² E_b and the flat-film condition on every loaded contact
    loaded = sol.forces > 0
    rx = np.zeros(gap.size)
    owner = np.repeat(np.arange(3), np.diff(offsets))
    np.add.at(rx, ec, R[owner] * sol.x_entries)
    assert np.allclose(rx[loaded], gap[loaded], atol=1e-12)
    assert np.all(rx[~loaded] < gap[~loaded])
    assert sol.energy == pytest.approx(sol.bubble_energy.sum(), rel=1e-14)


def test_warm_start_gives_the_same_solution():
    R, offsets, ec, dirs, gap = _three_bubbles()
    p = InnerProblem(R, offsets, ec, dirs, gap)
    cold = solve_contact_forces(p).forces
    rng = np.random.default_rng(0)
    warm = solve_contact_forces(p, F0=cold * (1 + 0.3 * rng.standard_normal(cold.size)) + 0.05).forces
    assert np.allclose(cold, warm, atol=1e-12)


def test_bulge_closes_a_gap_and_far_wall_stays_open():
    """Squeezed between plates a bubble bulges at its equator by f/4π (−2G(π/2) f): a side
    wall inside the bulge is loaded, one beyond it stays released (F = 0)."""
    x = -0.06
    f = solve_contact_forces(one_bubble([[0, 0, 1], [0, 0, -1]], [x, x])).forces[0]
    bulge = f / (4 * math.pi)
    near = solve_contact_forces(one_bubble([[0, 0, 1], [0, 0, -1], [1, 0, 0]],
                                           [x, x, 0.5 * bulge])).forces
    far = solve_contact_forces(one_bubble([[0, 0, 1], [0, 0, -1], [1, 0, 0]],
                                          [x, x, 1.5 * bulge])).forces
    assert near[2] > 0
    assert far[2] == 0.0 and far[0] == pytest.approx(f, rel=1e-12)


def test_past_turning_point_raises_naming_the_bubble():
    with pytest.raises(ModelValidityError) as info:
        solve_contact_forces(one_bubble(E6, [-0.3] * 6))
    assert info.value.bubble == 0
    assert set(info.value.contacts) == set(range(6))


def test_nearly_parallel_loaded_contacts_raise():
    t = math.radians(5.0)
    dirs = [[0, 0, -1], [math.sin(t), 0, math.cos(t)], [-math.sin(t), 0, math.cos(t)]]
    with pytest.raises(ContactGeometryError) as info:
        solve_contact_forces(one_bubble(dirs, [-0.05] * 3))
    assert info.value.bubble == 0


def test_parallel_unloaded_candidate_gives_no_nan():
    """An open candidate exactly parallel to a loaded contact (G = ∞ there) is harmless."""
    sol = solve_contact_forces(one_bubble([[0, 0, 1], [0, 0, -1], [0, 0, 1]], [-0.05, -0.05, 0.2]))
    assert np.all(np.isfinite(sol.forces)) and np.all(np.isfinite(sol.x_entries))
    assert sol.forces[2] == 0.0


def _packing_problem(n=150, seed=4):
    from mwsim.engine.relax import ForceField, relax
    from mwsim.scenes.builders import random_packing

    sc = random_packing(n, 0.74, 0.1, seed=seed)
    r = relax(sc, "mw", method="fire", force_tol=1e-3)
    ev = ForceField(sc, "mw").evaluate(r.positions)
    return sc, r.positions, ev


def test_solution_does_not_depend_on_the_thread_count():
    """The per-bubble kernels run in parallel over bubbles but sum over contacts serially,
    so one and two numba threads give the same forces bit for bit."""
    import numba

    two = require_two_threads()
    _, _, ev = _packing_problem()
    p = ev.problem
    F0 = 0.9 * ev.forces
    old = numba.get_num_threads()
    try:
        sols = []
        for threads in (1, two):
            numba.set_num_threads(threads)
            sols.append(solve_contact_forces(p, F0.copy()))
    finally:
        numba.set_num_threads(old)
    assert np.array_equal(sols[0].forces, sols[1].forces)
    assert np.array_equal(sols[0].bubble_energy, sols[1].bubble_energy)
    assert sols[0].iterations == sols[1].iterations


def test_loose_tolerance_is_met_and_tight_one_far_exceeded():
    """The inexact-Newton forcing: a loose tolerance (FIRE far from equilibrium) is met,
    and the default tight one lands below it; both maximise the same Π*."""
    _, _, ev = _packing_problem()
    p = ev.problem
    rng = np.random.default_rng(2)
    q = InnerProblem(p.radii, p.offsets, p.entry_contact, p.directions(),
                     p.gaps + 1e-4 * rng.standard_normal(p.gaps.size))
    loose = solve_contact_forces(q, ev.forces.copy(), tol=1e-5)
    tight = solve_contact_forces(q, ev.forces.copy())
    for sol, tol in ((loose, 1e-5), (tight, 1e-13 * p.radii.max())):
        g = np.bincount(q.entry_contact, weights=q.radii[q.entry_bubble] * sol.x_entries,
                        minlength=q.n_contacts) - q.gaps
        pg = np.where(sol.forces > 0, g, np.maximum(g, 0.0))
        assert np.abs(pg).max() < tol
    assert np.abs(loose.forces - tight.forces).max() < 1e-3
    assert tight.iterations >= loose.iterations


def test_warm_start_by_candidate_index_equals_matching_by_identity():
    """Between neighbour-list builds the warm start looks contacts up by candidate index;
    it must give what matching the contact identities (a, b, wall, shift) gives."""
    from mwsim.geometry.contact_table import _contact_keys

    sc, x, _ = _packing_problem(60, seed=7)
    from mwsim.engine.relax import ForceField

    ff = ForceField(sc, "mw")
    ff.evaluate(x)
    moved = x + np.random.default_rng(3).normal(0, 2e-3, x.shape)
    cs = ff._find(moved, 0.6 * ff.margin)          # a smaller margin: a different table
    keys = _contact_keys(cs, sc.n_bubbles, 0)
    by_index = ff._warm_start(keys)
    ff._prev_source = None
    by_identity = ff._warm_start(keys)
    assert np.array_equal(by_index, by_identity)
    assert np.count_nonzero(by_index) > 0


def test_identity_matching_equals_a_sorted_search():
    """After a neighbour-list rebuild contacts are matched by identity, bucketed by bubble:
    the same rows as a binary search in the sorted previous keys, with walls, periodic
    shifts, new contacts and contacts gone."""
    from mwsim.geometry.contact_table import _keys_kernel, _match_index, key_stride

    rng = np.random.default_rng(11)
    nb, nw, m = 40, 2, 300
    a = rng.integers(0, nb, m)
    wall = np.where(rng.random(m) < 0.2, rng.integers(0, nw, m), -1)
    b = np.where(wall >= 0, -1, rng.integers(0, nb, m))
    shift = rng.integers(-1, 2, (m, 3))
    every = np.unique(_keys_kernel(a, b, wall, shift, nb, nw))
    prev = rng.permutation(every[: 2 * len(every) // 3])
    keys = rng.permutation(every[len(every) // 3:])
    order = np.argsort(prev, kind="stable")
    i = np.minimum(np.searchsorted(prev[order], keys), len(prev) - 1)
    expected = np.where(prev[order][i] == keys, order[i], -1)
    got = _match_index(prev, keys, key_stride(nb, nw), nb)
    assert np.array_equal(got, expected)
    assert 0 < np.count_nonzero(got >= 0) < len(keys)


def test_a_gap_left_out_by_the_reach_is_found_once_the_bulges_could_close_it():
    """Two bubbles squeezed between plates, side by side with an open gap of 0.03 R0 at
    their equators: each surface bulges out there by f/4π per plate. Starting with no
    reach (only gaps < MIN_MARGIN = 0.02 are candidates) the engine must notice that the
    forces it finds could close the gap, widen and solve again — and agree with a solve
    that had every gap as a candidate."""
    from mwsim.engine.relax import ForceField
    from mwsim.engine.state import Scene
    from mwsim.geometry import plates

    pos = np.array([[0.0, 0.0, 0.85], [2.03, 0.0, 0.85]])
    sc = Scene(pos, np.ones(2), walls=plates(1.7))
    ff = ForceField(sc, "mw")
    ff._reach = np.zeros(2)
    ev = ff.evaluate(pos)
    full = ForceField(sc, "mw")
    full.margin = 0.5
    ref = full.evaluate(pos)
    pair = ev.contacts.b >= 0
    assert pair.sum() == 1, "the side gap must be a candidate after the check"
    assert ev.contacts.gap[pair][0] == pytest.approx(0.03)
    assert ev.forces[pair][0] > 0.01                   # and the bulges do close it
    for key in ("a", "b", "wall"):
        assert np.array_equal(getattr(ev.contacts, key), getattr(ref.contacts, key))
    assert np.allclose(ev.forces, ref.forces, rtol=0, atol=1e-12)


def test_directions_from_contact_normals_equal_per_entry_directions():
    """The engine hands the inner solve its contacts' normals and a sign per entry (no
    (E, 3) copy); that problem is the same as the one with every entry's direction given,
    to the bit, and its compact index arrays are int32."""
    _, _, ev = _packing_problem()
    p = ev.problem
    assert p.entry_dir is None and p.entry_contact.dtype == np.int32
    assert p.c_ent.dtype == np.int32 and p.entry_bubble.dtype == np.int32
    dirs = p.directions()
    # the direction of an entry points from its bubble toward the contact: +n on a, −n on b
    cs = ev.contacts
    side_a = ev.entry_sign > 0
    assert np.array_equal(dirs[side_a], cs.normal[p.entry_contact[side_a]])
    assert np.array_equal(dirs[~side_a], -cs.normal[p.entry_contact[~side_a]])
    q = InnerProblem(p.radii, p.offsets, p.entry_contact.astype(np.int64), dirs, p.gaps)
    F0 = 0.9 * ev.forces
    a = solve_contact_forces(p, F0.copy())
    b = solve_contact_forces(q, F0.copy())
    assert np.array_equal(a.forces, b.forces) and a.iterations == b.iterations
    assert np.array_equal(a.bubble_energy, b.bubble_energy)
    with pytest.raises(InputError, match="entry_dir"):
        InnerProblem(p.radii, p.offsets, p.entry_contact, None, p.gaps)


def test_engine_csr_entries_are_contact_entries():
    """The engine builds each contact's entries (c_ent) and each entry's bubble in the pass
    that builds its CSR (relax._csr_entries_kernel); they are the tables contact_entries
    derives from the CSR, for pairs, walls (one entry) and a bubble touching its own image
    (both entries on one bubble), and the CSR is relax._csr_kernel's."""
    from mwsim.engine.inner import contact_entries
    from mwsim.engine.relax import ForceField
    from mwsim.geometry.contact_table import _csr_entries_kernel, _csr_kernel
    from mwsim.engine.state import Scene
    from mwsim.geometry import Box
    from mwsim.scenes.builders import capillary_train, random_packing

    scenes = [random_packing(80, 0.75, 0.1, seed=2), capillary_train(5, 0.9, 60.0, 0.01),
              Scene(np.array([[0.5, 0.5, 0.5], [2.0, 0.5, 0.5]]), np.array([1.0, 1.0]),
                    box=Box((3.0, 1.8, 40.0), (True, True, True)))]
    kinds = set()
    for sc in scenes:
        cs = ForceField(sc, "mw").evaluate(sc.positions).contacts
        a, b = np.ascontiguousarray(cs.a), np.ascontiguousarray(cs.b)
        kinds |= {"wall"} if (b < 0).any() else set()
        kinds |= {"own image"} if (a == b).any() else set()
        offsets, cidx, sign, c_ent, entry_bubble = _csr_entries_kernel(a, b, sc.n_bubbles)
        for x, y in zip((offsets, cidx, sign), _csr_kernel(a, b, sc.n_bubbles)):
            assert np.array_equal(x, y) and x.dtype == y.dtype
        ref_ent, ref_bubble = contact_entries(offsets, cidx, len(cs))
        assert np.array_equal(c_ent, ref_ent) and c_ent.dtype == ref_ent.dtype
        assert np.array_equal(entry_bubble, ref_bubble) and entry_bubble.dtype == np.int32
    assert kinds == {"wall", "own image"}


def test_gershgorin_shortcut_only_passes_definite_blocks():
    """The per-bubble definiteness shortcut (plain or diagonally scaled Gershgorin, before
    any Cholesky) never calls an indefinite −∇²Φ_b definite, and the scaled form passes
    blocks the plain one cannot (very unequal diagonal)."""
    from mwsim.engine.inner import _diagonally_dominant, _pk

    rng = np.random.default_rng(7)
    passed = 0
    for trial in range(400):
        k = int(rng.integers(2, 9))
        G = rng.normal(0.0, 0.15, k * (k - 1) // 2)
        hd = -rng.uniform(0.05, 1.0, k) * (10.0 ** rng.uniform(-1, 1, k))
        free = rng.random(k) < 0.85
        M = np.diag(-hd)
        for i in range(k):
            for j in range(i + 1, k):
                M[i, j] = M[j, i] = G[_pk(i, j, k)]
        idx = np.flatnonzero(free)
        ok = _diagonally_dominant(G, hd, 0, k, 0, np.arange(k, dtype=np.int32), free,
                                  np.empty(k), np.empty(2 * k))
        if ok and idx.size:
            passed += 1
            assert np.linalg.eigvalsh(M[np.ix_(idx, idx)]).min() > 0.0
    assert passed > 50
    # diag (100, 0.01), coupling 0.5: not dominant row by row (0.01 < 0.5), but the scaled
    # off-diagonal 0.5 / sqrt(100 · 0.01) = 0.5 < 1: SPD, and the shortcut sees it
    G = np.array([0.5])
    hd = np.array([-100.0, -0.01])
    free = np.ones(2, bool)
    assert _diagonally_dominant(G, hd, 0, 2, 0, np.arange(2, dtype=np.int32), free,
                                np.empty(2), np.empty(4))
    assert not _diagonally_dominant(np.array([1.5]), hd, 0, 2, 0, np.arange(2, dtype=np.int32),
                                    free, np.empty(2), np.empty(4))


def _state_after_one_newton_step(p, F0):
    """(F, g, G, gofs, Π*, kernel args) after one projected-Newton step from F0, built from
    the solve's own parts (restart, CG direction, arc search) so that the local finish can
    be run on its own (inside the solve it follows that step at once)."""
    from mwsim.engine import inner as I

    d = p.direction_arrays
    gofs, G, _ = I.green_blocks(p.offsets, *d)
    m, ne, nb = p.n_contacts, p.entry_contact.shape[0], p.radii.shape[0]
    F = np.array(F0, dtype=float)
    xe, g, pot, hd = np.empty(ne), np.empty(m), np.zeros(nb), np.empty(ne)
    args = (p.offsets, p.entry_contact, p.c_ent, p.entry_bubble, G, gofs, p.radii)
    psi = I._evaluate(*args, F, p.gaps, xe, g, pot, hd)
    dd = np.zeros(m)
    if I._restart_damped(p.offsets, p.entry_contact, p.entry_bubble, G, gofs, p.radii, F, g,
                         p.c_ent, dd, np.zeros(nb, np.int32)) > 0:
        F = dd.copy()
        psi = I._evaluate(*args, F, p.gaps, xe, g, pot, hd)
    free = F > 0.0
    I.pcg(p.offsets, p.entry_contact, p.c_ent, p.entry_bubble, G, gofs, hd, np.zeros(nb),
          free, g, dd, 1e-2, 4 * m + 50)
    pg = I.projected_gradient_norm(F, g)
    ok, psi = I._arc_search(*args, F, p.gaps, g, dd, psi, pg, xe, pot, hd)
    assert ok
    return F, g, G, gofs, psi, args


def _perturbed_packing_problem(scale=3e-4, seed=2):
    """The 150-bubble packing with its gaps perturbed by ``scale`` R0: one Newton step from
    its forces leaves 2 of its 744 contacts above 1e-5 (295 above 1e-6)."""
    _, _, ev = _packing_problem()
    p = ev.problem
    rng = np.random.default_rng(seed)
    q = InnerProblem(p.radii, p.offsets, p.entry_contact, p.directions(),
                     p.gaps + scale * rng.standard_normal(p.gaps.size))
    return q, ev.forces.copy()


def test_local_finish_is_an_exact_coordinate_ascent():
    """From the state after one Newton step, the local finish (Gauss-Seidel on the contacts
    above its target and the neighbours each update disturbs) brings every |P(g)_c| below
    the target, raises Π*, keeps g equal to a fresh evaluation (its incremental updates
    −G_e'e ΔF are eq. interactionlaw's x = s(f) − G f), and names every bubble whose forces
    it changed (re-evaluating those alone gives the full evaluation)."""
    from mwsim.engine import inner as I

    q, F0 = _perturbed_packing_problem()
    F, g, G, gofs, psi0, args = _state_after_one_newton_step(q, F0)
    target = 1e-8
    before = np.where(F > 0, np.abs(g), np.maximum(g, 0.0))
    assert (before > target).sum() > 0
    F_before = F.copy()
    touched = np.empty(q.radii.size, np.int32)
    updates, nt = I._local_finish(*args, F, g, target, 10**6, touched)
    assert updates > 0 and np.all(F >= 0.0)
    changed = np.unique(q.entry_bubble[np.isin(q.entry_contact, np.flatnonzero(F != F_before))])
    assert np.array_equal(np.sort(touched[:nt]), changed)
    after = np.where(F > 0, np.abs(g), np.maximum(g, 0.0))
    assert after.max() <= target
    ne = q.entry_contact.shape[0]
    g_fresh = np.empty(q.n_contacts)
    psi1 = I._evaluate(*args, F, q.gaps, np.empty(ne), g_fresh, np.zeros(q.radii.size),
                       np.empty(ne))
    np.testing.assert_allclose(g, g_fresh, rtol=0, atol=1e-15)
    assert psi1 > psi0
    ne_, nb_ = q.entry_contact.shape[0], q.radii.size
    xe_full, pot_full, hd_full = np.empty(ne_), np.zeros(nb_), np.empty(ne_)
    I._evaluate(*args, F, q.gaps, xe_full, np.empty(q.n_contacts), pot_full, hd_full)
    xe_part, pot_part, hd_part = np.empty(ne_), np.zeros(nb_), np.empty(ne_)
    I._evaluate(*args, F_before, q.gaps, xe_part, np.empty(q.n_contacts), pot_part, hd_part)
    g_part = g.copy()
    psi_part = I._evaluate_bubbles(*args, F, q.gaps, xe_part, g_part, pot_part, hd_part,
                                   touched, nt)
    np.testing.assert_allclose(xe_part, xe_full, rtol=0, atol=1e-15)
    np.testing.assert_allclose(hd_part, hd_full, rtol=1e-15, atol=0)
    np.testing.assert_allclose(g_part, g_fresh, rtol=0, atol=1e-15)
    assert abs(psi_part - psi1) <= 1e-14 * abs(psi1)
    # out of updates: stops early, still an ascent from where it was
    F2, g2, *_ = _state_after_one_newton_step(q, F0)
    assert I._local_finish(*args, F2, g2, target, 3, touched)[0] == -1
    psi2 = I._evaluate(*args, F2, q.gaps, np.empty(ne), g_fresh, np.zeros(q.radii.size),
                       np.empty(ne))
    assert psi0 < psi2 <= psi1 + 1e-14


def test_loose_solve_ends_in_one_newton_step_and_the_local_finish():
    """A loose tolerance (relax's FIRE and L-BFGS stages far from equilibrium) is met after
    one global Newton step when that step leaves few contacts above it: the finish drives
    them to LOCAL_TARGET × tol (two Newton steps before it, on this problem); the forces
    are the tight solution's to within what the tolerance allows."""
    from mwsim.engine import inner as I

    tol = 5e-5
    q, F0 = _perturbed_packing_problem(scale=5e-4)
    F, g, *_ = _state_after_one_newton_step(q, F0)
    pg1 = np.where(F > 0, np.abs(g), np.maximum(g, 0.0))
    assert (pg1 >= tol).sum() > 0                                    # 2 of 744
    assert (pg1 > I.LOCAL_TARGET * tol).sum() <= I.LOCAL_MAX_FRACTION * q.n_contacts  # 41
    loose = solve_contact_forces(q, F0.copy(), tol=tol)
    assert loose.iterations == 1
    g = np.bincount(q.entry_contact, weights=q.radii[q.entry_bubble] * loose.x_entries,
                    minlength=q.n_contacts) - q.gaps
    pg = np.where(loose.forces > 0, g, np.maximum(g, 0.0))
    assert np.abs(pg).max() <= I.LOCAL_TARGET * tol * (1 + 1e-9)
    tight = solve_contact_forces(q, F0.copy())
    assert np.abs(loose.forces - tight.forces).max() < 10 * tol
    # U = Π* − Σ F_c g_c: Π* is second order in the force error, U first order in g
    bound = loose.forces.sum() * I.LOCAL_TARGET * tol
    assert abs(loose.energy - tight.energy) < 1.01 * bound + 1e-12


def test_a_solve_with_many_contacts_above_the_target_stays_global():
    """When a Newton step leaves more than LOCAL_MAX_FRACTION of the contacts above the
    finish's target (here ~40 %), the next step is a global Newton step, as without the
    finish: the finish would cost more than that step."""
    from mwsim.engine import inner as I

    q, F0 = _perturbed_packing_problem(scale=3e-4)
    F, g, *_ = _state_after_one_newton_step(q, F0)
    pg1 = np.where(F > 0, np.abs(g), np.maximum(g, 0.0))
    assert (pg1 >= 1e-5).sum() > 0
    assert (pg1 > I.LOCAL_TARGET * 1e-5).sum() > I.LOCAL_MAX_FRACTION * q.n_contacts
    sol = solve_contact_forces(q, F0.copy(), tol=1e-5)
    assert sol.iterations == 2


def test_vectorised_green_matches_eq_green():
    """The inner solve's G (fdlibm's logarithm in SIMD passes, :func:`_green_in_place`)
    against green_cos (libm) and against eq. green in extended precision, over the whole
    range the solve uses: −1 (and a rounding below it) up to the clamp, with contacts
    near the clamp on a log scale and the mantissa boundaries of the reduction (√2, powers
    of two) included; lengths that are not multiples of the block size."""
    from mwsim.engine import inner as I
    from mwsim.models.morse_witten import green_cos

    rng = np.random.default_rng(4)
    gap = 1.0 - I._COS_CLAMP
    x_edges = np.concatenate([2.0 ** -np.arange(0, 34), np.sqrt(0.5) * 2.0 ** -np.arange(0, 34)])
    x_edges = x_edges[x_edges >= gap / 2]
    c = np.concatenate([
        rng.uniform(-1.0, I._COS_CLAMP, 50_001),
        1.0 - 10.0 ** rng.uniform(math.log10(gap), -1.0, 20_000),
        1.0 - 2.0 * np.concatenate([x_edges, np.nextafter(x_edges, 0), np.nextafter(x_edges, 1)]),
        [-1.0, np.nextafter(-1.0, -2.0), 0.0, 0.5, -0.5, I._COS_CLAMP]])
    c = np.minimum(c, I._COS_CLAMP)
    for n in (c.size, 1, I.GREEN_BLOCK + 3):
        got = c[:n].copy()
        I._green_in_place(got)
        assert np.all(np.isfinite(got))
        libm = green_cos(c[:n])
        # G ranges over [−0.125, 1.8]: both agree to 4 units of the last place of
        # max(|G|, 1/4) (the cancellation near the zero of G is the formula's, not the log's)
        assert np.all(np.abs(got - libm) <= 4 * np.spacing(np.maximum(np.abs(libm), 0.25)))
    cl = np.maximum(c, -1.0).astype(np.longdouble)
    exact = -(0.5 + 4 * cl / 3 + cl * np.log((1 - cl) / 2)) / (4 * np.longdouble(math.pi))
    got = c.copy()
    I._green_in_place(got)
    err_fast = np.abs(got - exact).max()
    err_libm = np.abs(green_cos(c) - exact).max()
    assert err_fast <= 1.25 * err_libm + 1e-17


def test_vectorised_log_is_correctly_reduced():
    """The logarithm inside the vectorised G: ln x for x = (1 − c)/2 over (7.6e-11, 1] to
    1 ulp of ln x (relative) or 1e-16 absolute near x = 1, against math.log."""
    from mwsim.engine import inner as I

    rng = np.random.default_rng(5)
    x = np.concatenate([10.0 ** rng.uniform(-10.1, 0.0, 20_000), [1.0, 0.5, 0.25, math.sqrt(0.5),
                        np.nextafter(math.sqrt(0.5), 1.0), np.nextafter(1.0, 0.0)]])
    n = x.size
    xf, kf, out = np.empty(n), np.empty(n), np.empty(n)
    C = 1.0 - 2.0 * x                               # _split_half_gap forms x = (1 − c)/2
    I._split_half_gap(C, 0, n, xf, xf.view(np.int64), kf)
    I._log_of_split(xf, kf, out, n)
    x_used = 0.5 * (1.0 - np.maximum(C, -1.0))
    ref = np.log(x_used)
    assert np.all(np.abs(out - ref) <= np.maximum(1.01 * np.spacing(np.abs(ref)), 1e-16))


def test_block_log_over_the_normal_range():
    """inner.block_log (the preconditioner's and the evaluations' logarithm) to 1 ulp of
    numpy's ln x over every normal float64, 2.2e-308 to 1.8e308, the powers of two and the
    reduction's edge √2 at all scales included; ``xf`` is overwritten, the input is not
    otherwise needed afterwards."""
    from mwsim.engine import inner as I

    rng = np.random.default_rng(8)
    k = np.arange(-1022, 1024, 7, dtype=float)
    x = np.concatenate([10.0 ** rng.uniform(-307.6, 308.2, 20_000), 2.0 ** k,
                        math.sqrt(2.0) * 2.0 ** k[:-1], np.nextafter(math.sqrt(2.0) * 2.0 ** k[:-1], 0),
                        [I._TINY, np.finfo(float).max, 1.0, np.nextafter(1.0, 2.0),
                         np.nextafter(1.0, 0.0)]])
    ref = np.log(x)
    for lo, hi in ((0, x.size), (3, 3 + I.GREEN_BLOCK), (7, 8)):
        n = hi - lo
        xf, kf, out = x[lo:hi].copy(), np.empty(n), np.empty(n)
        I.block_log(xf, kf, out, n)
        r = ref[lo:hi]
        assert np.all(np.abs(out - r) <= np.maximum(1.01 * np.spacing(np.abs(r)), 1e-16))
