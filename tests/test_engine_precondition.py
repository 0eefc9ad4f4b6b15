"""Contact stiffness k = dF/dδ at work: the L-BFGS preconditioner
(mwsim.engine.precondition) and the predicted warm start of the MW solve."""

import numpy as np
import pytest

from mwsim.engine.lbfgs import LbfgsParams, lbfgs_relax
from mwsim.engine.precondition import (MU_COORDINATION, MU_FRACTION, StiffnessPreconditioner,
                                       contact_stiffness, preconditioner_for)
import mwsim.engine.forcefield as relax_module
from mwsim.geometry.contact_table import _contact_keys
from mwsim.engine.relax import ForceField, relax
from mwsim.engine.state import Scene
from mwsim.errors import InputError
from mwsim.geometry import Box
from mwsim.models.morse_witten import s
from mwsim.scenes.builders import capillary_train, periodic_lattice, random_packing
from balance import assert_each_bubble_balanced, require_two_threads


def regulariser(P):
    """M = diag(μ_b), each bubble's μ_b on its three rows."""
    return np.diag(np.repeat(P.mu_bubble, 3))


def dense_stiffness(ev, k, n_bubbles):
    """K = Σ_c k_c n nᵀ assembled contact by contact (3N × 3N), walls on (a, a) only."""
    K = np.zeros((3 * n_bubbles, 3 * n_bubbles))
    cs = ev.contacts
    for c in range(len(cs)):
        a, b = int(cs.a[c]), int(cs.b[c])
        blk = k[c] * np.outer(cs.normal[c], cs.normal[c])
        K[3 * a:3 * a + 3, 3 * a:3 * a + 3] += blk
        if b >= 0:
            K[3 * b:3 * b + 3, 3 * b:3 * b + 3] += blk
            K[3 * a:3 * a + 3, 3 * b:3 * b + 3] -= blk
            K[3 * b:3 * b + 3, 3 * a:3 * a + 3] -= blk
    return K


@pytest.fixture(scope="module")
def packing_eval():
    sc = random_packing(120, 0.75, 0.1, seed=3)
    ev = ForceField(sc, "morse-witten").evaluate(sc.positions)
    return sc, ev


@pytest.fixture(scope="module")
def train_eval():
    """Bubble–bubble and bubble–wall contacts (a capillary train with end caps)."""
    sc = capillary_train(6, 0.9, 60.0, 0.01)
    r = relax(sc, "mw", method="lbfgs", force_tol=1e-8)
    ev = ForceField(sc, "morse-witten").evaluate(r.positions)
    assert ev.contacts.n_wall > 0 and ev.contacts.n_pairs > 0
    return sc, ev


@pytest.mark.parametrize("which", ["packing_eval", "train_eval"])
def test_matvec_is_the_assembled_contact_stiffness(which, request):
    sc, ev = request.getfixturevalue(which)
    k = contact_stiffness(ev)
    assert np.all(k >= 0) and np.all(k[ev.forces > 0] > 0) and np.all(k[ev.forces == 0] == 0)
    P = preconditioner_for(ev)
    assert P.mu == pytest.approx(MU_FRACTION * k[k > 0].mean())
    A = dense_stiffness(ev, k, sc.n_bubbles) + regulariser(P)
    v = np.random.default_rng(0).normal(size=(sc.n_bubbles, 3))
    np.testing.assert_allclose(P.matvec(v).ravel(), A @ v.ravel(), rtol=0, atol=1e-12 * np.abs(A).max())


@pytest.mark.parametrize("which", ["packing_eval", "train_eval"])
def test_block_jacobi_inverts_the_diagonal_blocks(which, request):
    """The CG's preconditioner D⁻¹: each bubble's inv is the inverse of its 3 × 3 diagonal
    block μ_b I + Σ_c k_c n nᵀ of K + M (built in the same pass as w and μ_b)."""
    sc, ev = request.getfixturevalue(which)
    k = contact_stiffness(ev)
    P = preconditioner_for(ev)
    A = dense_stiffness(ev, k, sc.n_bubbles) + regulariser(P)
    for b in range(sc.n_bubbles):
        blk = A[3 * b:3 * b + 3, 3 * b:3 * b + 3]
        np.testing.assert_allclose(P.block_inverse(b) @ blk, np.eye(3), atol=1e-12)


def test_regulariser_follows_the_coordination(packing_eval):
    """μ_b = μ (1 + max(0, z* − z_b)) with z_b the loaded contacts of bubble b counted
    contact by contact (walls and both sides of a pair); z* = 0 is the uniform μ."""
    sc, ev = packing_eval
    k = contact_stiffness(ev)
    loaded = k > 0
    z = (np.bincount(ev.contacts.a[loaded], minlength=sc.n_bubbles)
         + np.bincount(ev.contacts.b[loaded & (ev.contacts.b >= 0)], minlength=sc.n_bubbles))
    assert z.min() < MU_COORDINATION <= z.max()       # both kinds of bubble are there
    P = preconditioner_for(ev)
    np.testing.assert_allclose(P.mu_bubble, P.mu * (1 + np.maximum(0, MU_COORDINATION - z)),
                               rtol=1e-15)
    U = StiffnessPreconditioner(ev.offsets, ev.entry_contact, ev.entry_sign, ev.contacts.a,
                                ev.contacts.b, ev.contacts.normal, k, mu_coordination=0)
    assert U.mu == P.mu and np.all(U.mu_bubble == P.mu)


def test_mw_stiffness_is_the_flat_film_law_by_finite_differences():
    """Two bubbles alone: δ(F) = R_a s(F/R_a) + R_b s(F/R_b) (eq. interactionlaw with no other
    contact), so k = dF/dδ = 1 / (dδ/dF), here by central differences of δ(F)."""
    radii = np.array([1.0, 0.7])
    for d in (1.699, 1.68, 1.6):
        pos = np.array([[0.0, 0.0, 0.0], [d, 0.0, 0.0]])
        sc = Scene(pos, radii)
        ev = ForceField(sc, "morse-witten").evaluate(pos)
        Fc = float(ev.forces[0])             # the contact's solved force at this distance
        assert Fc > 0
        h = 1e-6 * Fc

        def delta(f):
            return radii[0] * s(f / radii[0]) + radii[1] * s(f / radii[1])

        k_fd = 2 * h / (delta(Fc + h) - delta(Fc - h))
        k = contact_stiffness(ev)
        assert k[0] == pytest.approx(-k_fd, rel=1e-6)


def test_own_image_contacts_add_nothing():
    """A bubble touching its own periodic image moves with it: no stiffness (nor a count
    in its z_b), P v = v / μ_b there (μ from the other contacts)."""
    sc = Scene(np.array([[0.5, 0.5, 0.5], [2.0, 0.5, 0.5]]), np.array([1.0, 1.0]),
               box=Box((3.0, 1.8, 40.0), (True, True, True)))
    ev = ForceField(sc, "morse-witten").evaluate(sc.positions)
    cs = ev.contacts
    own = np.asarray(cs.a) == np.asarray(cs.b)
    assert own.any() and (ev.forces[own] > 0).any() and (ev.forces[~own] > 0).any()
    k = contact_stiffness(ev)
    assert np.all(k[own] == 0)
    P = preconditioner_for(ev)
    A = dense_stiffness(ev, k, 2) + regulariser(P)
    v = np.random.default_rng(1).normal(size=(2, 3))
    np.testing.assert_allclose(P.matvec(v).ravel(), A @ v.ravel(), atol=1e-12)


def test_apply_solves_the_regularised_system(packing_eval):
    sc, ev = packing_eval
    k = contact_stiffness(ev)
    A = dense_stiffness(ev, k, sc.n_bubbles)
    for rtol in (1e-2, 1e-10):
        P = StiffnessPreconditioner(ev.offsets, ev.entry_contact, ev.entry_sign, ev.contacts.a,
                                    ev.contacts.b, ev.contacts.normal, k, rtol=rtol)
        M = A + regulariser(P)
        r = np.random.default_rng(2).normal(size=3 * sc.n_bubbles)
        x = P.apply(r)
        assert x.shape == r.shape and P.iterations > 0
        assert np.linalg.norm(M @ x - r) <= rtol * np.linalg.norm(r) * (1 + 1e-9)
        assert r @ x > 0                       # a descent direction stays one
        if rtol < 1e-8:
            np.testing.assert_allclose(x, np.linalg.solve(M, r), rtol=1e-7, atol=1e-9)


def test_no_loaded_contact_is_the_identity():
    sc = Scene(np.array([[0.0, 0.0, 0.0], [5.0, 0.0, 0.0]]), np.array([1.0, 1.0]))
    ev = ForceField(sc, "morse-witten").evaluate(sc.positions)
    P = preconditioner_for(ev)
    assert not P.active
    v = np.arange(6.0).reshape(2, 3)
    np.testing.assert_array_equal(P.apply(v), v)


class _Exact:
    """P = M⁻¹ exactly; ``iterations`` counts its applications."""

    def __init__(self, M):
        self.Minv = np.linalg.inv(M)
        self.iterations = 0

    def apply(self, v):
        self.iterations += 1
        return (self.Minv @ np.ravel(v)).reshape(np.shape(v))


def test_lbfgs_with_the_exact_inverse_hessian_as_preconditioner():
    """r(x) = −A (x − x*): with P = A⁻¹ the two-loop's H₀ is already the inverse Hessian,
    so L-BFGS converges in a handful of steps where H₀ = γ I needs many more."""
    n = 10
    rng = np.random.default_rng(4)
    Q = rng.normal(size=(3 * n, 3 * n))
    evals = np.geomspace(1e-3, 1.0, 3 * n)
    U, _ = np.linalg.qr(Q)
    A = U @ np.diag(evals) @ U.T
    target = rng.normal(size=(n, 3)) * 0.01

    def fn(x):
        return (-(A @ (x - target).ravel())).reshape(n, 3), None

    params = LbfgsParams(max_step=10.0, first_step=10.0)
    plain = lbfgs_relax(fn, np.zeros((n, 3)), params, force_tol=1e-12)
    pre = lbfgs_relax(fn, np.zeros((n, 3)), params, force_tol=1e-12,
                      precondition=lambda: _Exact(A))
    assert plain.converged and pre.converged
    assert np.abs(pre.positions - target).max() < 1e-9
    assert pre.steps <= 3 < plain.steps
    # P r on the first step, then P y (for γ) and P q on every later one
    assert pre.precon_iterations == 1 + 2 * (pre.steps - 1)


def test_relax_uses_it_for_morse_witten_and_converges():
    """relax's default for MW L-BFGS: a random packing re-relaxed under MW to 1e-10, each
    step preconditioned; the same packing without it converges too. The two-body start
    rearranges under MW, and the two paths end in different minima of the glassy packing
    (energies 2 % apart): each is checked as an equilibrium bubble by bubble, not against
    the other."""
    sc = random_packing(200, 0.74, 0.1, seed=11)
    r = relax(sc, "mw", method="lbfgs")
    assert r.converged and r.residual < 1e-10, r.reason
    assert r.info["lbfgs_precon_iterations"] >= r.iterations
    assert r.validity.ok and np.all(np.isfinite(r.contacts.force))
    assert_each_bubble_balanced(r, sc)
    plain = relax(sc, "mw", method="lbfgs", lbfgs=LbfgsParams(max_step=0.02))
    assert plain.converged and plain.info["lbfgs_precon_iterations"] == 0
    assert_each_bubble_balanced(plain, sc)


def test_the_cg_tolerance_of_the_steps_is_a_parameter():
    """LbfgsParams.precondition_rtol reaches the CG of every step: the same shaken fcc
    cell relaxed with a tighter tolerance spends more CG iterations per L-BFGS step and
    returns to the same lattice; a tolerance outside (0, 1) is refused."""
    lattice = periodic_lattice("fcc", (2, 2, 2), 0.8)
    rng = np.random.default_rng(3)
    shaken = Scene(lattice.positions + rng.normal(0.0, 0.03, lattice.positions.shape),
                   lattice.radii, box=lattice.box, r0=lattice.r0)
    per_step = {}
    for rtol in (0.2, 1e-4):
        r = relax(shaken, "mw", method="lbfgs",
                  lbfgs=LbfgsParams(max_step=0.02, precondition=True, precondition_rtol=rtol))
        assert r.converged, r.reason
        d = r.positions - lattice.positions
        np.testing.assert_allclose(d - d.mean(axis=0), 0.0, atol=1e-9)
        per_step[rtol] = r.info["lbfgs_precon_iterations"] / r.iterations
    assert per_step[1e-4] > 1.5 * per_step[0.2]
    for bad in (0.0, 1.0, -0.1, float("nan")):
        with pytest.raises(InputError, match="precondition_rtol"):
            LbfgsParams(precondition_rtol=bad)


def test_with_and_without_it_a_shaken_crystal_returns_to_the_lattice():
    """A crystal has one minimum near it: an fcc cell (32 bubbles, φ = 0.8) shaken by
    0.03 R0 returns to the lattice (up to a common translation) with and without the
    preconditioner, and both have the lattice's energy and pressure."""
    lattice = periodic_lattice("fcc", (2, 2, 2), 0.8)
    rng = np.random.default_rng(3)
    shaken = Scene(lattice.positions + rng.normal(0.0, 0.03, lattice.positions.shape),
                   lattice.radii, box=lattice.box, r0=lattice.r0)
    at_lattice = relax(lattice, "mw", method="lbfgs")
    assert at_lattice.iterations == 0          # an equilibrium by symmetry
    for params, preconditioned in ((None, True), (LbfgsParams(max_step=0.02), False)):
        r = relax(shaken, "mw", method="lbfgs", lbfgs=params)
        assert r.converged, r.reason
        assert (r.info["lbfgs_precon_iterations"] > 0) == preconditioned
        d = r.positions - lattice.positions
        # max|F| < 1e-10 over a stiffness of order 0.1 γ: positions to ~1e-9 R0
        # (measured 2e-11); energy O(|F|²), pressure O(|F|) (measured 2e-12 relative)
        np.testing.assert_allclose(d - d.mean(axis=0), 0.0, atol=1e-9)
        assert r.energy == pytest.approx(at_lattice.energy, rel=1e-9)
        assert r.pressure == pytest.approx(at_lattice.pressure, rel=1e-9)


def test_precondition_flag_is_checked():
    with pytest.raises(InputError, match="precondition"):
        LbfgsParams(precondition="yes")


def test_predicted_warm_start_is_the_first_order_response():
    """Two bubbles alone, pushed together by h: the predicted start F − k Δδ differs from
    the solved force by O(h²) (against a change of O(h))."""
    radii = np.array([1.0, 0.7])
    errs = []
    for h in (1e-3, 5e-4, 2.5e-4):
        ff = ForceField(Scene(np.array([[0, 0, 0], [1.65, 0, 0]], float), radii), "mw")
        pos = np.array([[0, 0, 0], [1.65, 0, 0]], float)
        F_old = ff.evaluate(pos).forces[0]
        pos[1, 0] -= h
        cs = ff._find(pos, ff.margin, ff._reach)
        keys = _contact_keys(cs, 2, 0)
        F_pred = ff._predicted_forces(keys, cs)[0]
        F_new = ff.evaluate(pos).forces[0]
        assert F_new - F_old > 0.1 * h
        errs.append(abs(F_pred - F_new))
        assert errs[-1] < 1e-2 * (F_new - F_old)
    assert errs[1] / errs[0] == pytest.approx(0.25, rel=0.2)     # second order in h
    assert errs[2] / errs[1] == pytest.approx(0.25, rel=0.2)


def test_predicted_warm_start_saves_newton_iterations(monkeypatch):
    """Along one L-BFGS path (N = 150) the same configurations are solved with fewer inner
    Newton iterations from the predicted start than from the last forces; same forces."""
    sc = random_packing(150, 0.75, 0.1, seed=5)
    path = []
    relax(sc, "mw", method="lbfgs", max_steps=40, warn=False,
          observer=lambda step, x, res: path.append(x.copy()))
    its, forces = {}, {}
    for flag in (False, True):
        monkeypatch.setattr(relax_module, "PREDICT_WARM_START", flag)
        ff = ForceField(sc, "mw")
        for x in path:
            ev = ff.evaluate(x)
        its[flag], forces[flag] = ff.inner_iterations, ev.forces
    assert its[True] < 0.9 * its[False]           # 143 against 176 when written
    np.testing.assert_allclose(forces[True], forces[False], atol=1e-11)


def test_handed_on_stiffness_gives_the_same_predicted_start(monkeypatch):
    """The L-BFGS stage hands each preconditioner's k on to the next force prediction
    (ForceField.keep_stiffness) instead of computing it twice: along one path (N = 150)
    the solves see the same warm starts, so the same Newton iterations and forces, bit for
    bit, as a force field left to compute k itself. A k that does not fit the last
    evaluation's contacts is ignored, and a new evaluation drops the one handed on."""
    sc = random_packing(150, 0.75, 0.1, seed=5)
    path = []
    relax(sc, "mw", method="lbfgs", max_steps=30, warn=False,
          observer=lambda step, x, res: path.append(x.copy()))
    starts = {True: [], False: []}
    original = relax_module.ForceField._predicted_forces

    def recorded(self, keys, cs):
        F = original(self, keys, cs)
        starts[self._handing_on].append(F.copy())
        return F

    monkeypatch.setattr(relax_module.ForceField, "_predicted_forces", recorded)
    fields = {}
    for hand_on in (True, False):
        ff = ForceField(sc, "mw")
        ff._handing_on = hand_on
        for x in path:
            ev = ff.evaluate(x)
            if hand_on:
                ff.keep_stiffness(contact_stiffness(ev))
                assert ff._prev_k is not None
        fields[hand_on] = (ff, ev)
    assert len(starts[True]) == len(starts[False]) >= len(path)   # a widened margin: 2
    for a, b in zip(starts[True], starts[False]):
        assert np.array_equal(a, b)
    (ff, ev), (ff_plain, ev_plain) = fields[True], fields[False]
    assert ff.inner_iterations == ff_plain.inner_iterations
    assert np.array_equal(ev.forces, ev_plain.forces)
    ff.evaluate(path[0])
    assert ff._prev_k is None                     # dropped by the new evaluation
    ff.keep_stiffness(np.ones(3))                 # not the last evaluation's contacts
    assert ff._prev_k is None


def test_preconditioner_does_not_depend_on_the_thread_count(packing_eval):
    """The mat-vec, the stiffness and the entry terms run in parallel over bubbles,
    contacts or entries, each output summed by one thread in a fixed order, and the CG's
    dot products over NCHUNK fixed blocks of bubbles: one and two numba threads give P r
    bit for bit alike (so relaxations do not depend on them)."""
    import numba

    two = require_two_threads()
    sc, ev = packing_eval
    r = np.random.default_rng(5).normal(size=(sc.n_bubbles, 3))
    old = numba.get_num_threads()
    out = []
    try:
        for threads in (1, two):
            numba.set_num_threads(threads)
            P = preconditioner_for(ev)
            out.append((P.apply(r), P.iterations, contact_stiffness(ev)))
    finally:
        numba.set_num_threads(old)
    assert out[0][1] == out[1][1] > 0
    assert np.array_equal(out[0][0], out[1][0]) and np.array_equal(out[0][2], out[1][2])


def test_two_right_hand_sides_give_each_the_bits_of_one(packing_eval):
    """apply_many(v, v2) runs both CGs over shared passes: each result is bit for bit
    apply() alone, also when one converges many iterations before the other (a smooth v2:
    a uniform translation is nearly in K's null space, only μ resists it) or starts at 0."""
    sc, ev = packing_eval
    rng = np.random.default_rng(11)
    v = rng.normal(size=(sc.n_bubbles, 3))
    for v2 in (np.tile([0.3, -0.2, 0.5], (sc.n_bubbles, 1)), rng.normal(size=3 * sc.n_bubbles),
               np.zeros((sc.n_bubbles, 3))):
        P = preconditioner_for(ev)
        a, a2 = P.apply(v), P.apply(v2)
        one_by_one = P.iterations
        Q = preconditioner_for(ev)
        b, b2 = Q.apply_many(v, v2)
        assert b.shape == v.shape and b2.shape == v2.shape
        assert np.array_equal(a, b) and np.array_equal(a2, b2)
        assert Q.iterations == one_by_one > 0
    b2, b = Q.apply_many(v2, v)                  # the order does not matter either
    assert np.array_equal(a, b) and np.array_equal(a2, b2)


def test_vectorised_contact_stiffness_matches_film_compliance():
    """mw_contact_stiffness (its logarithms in vectorised blocks) against 1/film_compliance
    (libm) contact by contact: bubble pairs of unequal radii, walls (b < 0), unloaded
    contacts and a bubble's contact with its own image (k = 0), over more contacts than one
    block, forces from 1e-12 to past the turning point and a few whose f/Λ is at or below
    the smallest normal number (libm's log there; k stays positive)."""
    from mwsim.engine.precondition import film_compliance, mw_contact_stiffness

    rng = np.random.default_rng(3)
    m = 3000
    radii = rng.uniform(0.5, 0.7, 40)
    a = rng.integers(0, 40, m).astype(np.int32)
    b = rng.integers(-1, 40, m).astype(np.int32)
    F = 10.0 ** rng.uniform(-12, 0.3, m)
    F[rng.random(m) < 0.1] = 0.0
    b[:5] = a[:5]                                   # self-image contacts
    F[5:11] = [1e-300, 3e-308, 1e-310, 5e-324, 2.3e-307, 2.5e-307]   # f/Λ near and below
    b[5:11] = [1, 2, -1, 3, 4, -1]                  # the smallest normal number
    a[5:11] = 0
    k = mw_contact_stiffness(a, b, radii, F)
    ref = np.array([0.0 if (F[c] <= 0 or a[c] == b[c]) else 1.0 / film_compliance(F[c], a[c], b[c], radii)
                    for c in range(m)])
    assert np.all(k[:5] == 0.0) and np.all(k[F == 0] == 0.0)
    assert np.all(np.isfinite(k)) and np.all(k >= 0.0)
    np.testing.assert_allclose(k, ref, rtol=4e-15, atol=0)
