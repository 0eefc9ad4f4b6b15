"""Newton on the radial residual: the implicit-derivative Jacobian against finite differences."""

import numpy as np
import pytest

from mwsim.engine.newton import dense_jacobian, newton_relax
from mwsim.engine.relax import ForceField, relax
from mwsim.scenes.builders import capillary_train, random_packing


def fd_jacobian(ff, x0, h=1e-6):
    n = x0.shape[0]
    J = np.zeros((3 * n, 3 * n))
    for j in range(3 * n):
        xp, xm = x0.ravel().copy(), x0.ravel().copy()
        xp[j] += h
        xm[j] -= h
        J[:, j] = (ff.evaluate(xp.reshape(n, 3)).net.ravel()
                   - ff.evaluate(xm.reshape(n, 3)).net.ravel()) / (2 * h)
    ff.evaluate(x0)
    return J


@pytest.fixture(scope="module")
def small_packing():
    sc = random_packing(12, 0.74, 0.1, seed=1)
    r = relax(sc, "mw", force_tol=1e-4)
    return sc, r.positions + np.random.default_rng(5).normal(0, 1e-3, r.positions.shape)


@pytest.mark.parametrize("model", ["morse-witten", "harmonic", "hertz", "two-body"])
def test_jacobian_matches_finite_differences(small_packing, model):
    """J = D − C H⁻¹ B (MW, with the G(θ) terms) and the pairwise K blocks, vs central FD."""
    sc, x0 = small_packing
    ff = ForceField(sc, model)
    ev = ff.evaluate(x0)
    J = dense_jacobian(ev, sc.n_bubbles)
    Jfd = fd_jacobian(ff, x0)
    scale = np.abs(J).max()
    assert np.abs(J - Jfd).max() < 1e-7 * max(scale, 1.0)
    if model == "morse-witten":
        # the G(θ) terms matter: dropping them leaves a visible error
        assert np.abs(J - J.T).max() > 1e-6


def test_jacobian_with_walls_and_buoyancy():
    sc = capillary_train(4, 0.91, 30.0, 0.02)
    r = relax(sc, "mw", force_tol=1e-5)
    x0 = r.positions + np.random.default_rng(2).normal(0, 1e-4, r.positions.shape)
    ff = ForceField(sc, "mw")
    J = dense_jacobian(ff.evaluate(x0), sc.n_bubbles)
    Jfd = fd_jacobian(ff, x0)
    assert np.abs(J - Jfd).max() < 1e-7 * np.abs(J).max()


def test_newton_converges_quadratically(small_packing):
    sc, x0 = small_packing
    ff = ForceField(sc, "mw")
    nr = newton_relax(ff, x0, force_tol=1e-12)
    assert nr.converged, nr.reason
    h = np.array(nr.history)
    assert nr.iterations <= 8
    # quadratic convergence at the end: r_{k+1} ≲ C r_k² (linear convergence would give
    # r_{k+1} ~ r_k); here C ~ 10² (γR0)⁻¹. Steps that land on the round-off floor of the
    # forces (~1e-13: the inner solve's tolerance is 1e-13 R̄) are left out
    tail = [(a, b) for a, b in zip(h[:-1], h[1:]) if a < 1e-4 and b > 1e-13]
    assert tail
    for a, b in tail:
        assert b < 1e3 * a * a


def test_newton_and_fire_agree():
    sc = capillary_train(6, 0.91, 60.0, 0.02)
    a = relax(sc, "mw", method="fire")
    b = relax(sc, "mw", method="newton")
    assert a.converged and b.converged
    assert np.allclose(a.positions, b.positions, atol=1e-9)
    assert b.info["newton_iterations"] >= 1


@pytest.fixture(scope="module")
def medium_packing():
    """A 3D packing near its MW equilibrium (FIRE to 1e-5, where relax hands over)."""
    sc = random_packing(120, 0.74, 0.1, seed=3)
    r = relax(sc, "mw", method="fire", force_tol=1e-5)
    return sc, r.positions


def test_krylov_step_equals_the_dense_step(medium_packing):
    """GMRES on the Schur complement J = D − C H⁻¹ B (KrylovSystem) solves the same system
    as the dense bordered solve, for small and large Levenberg–Marquardt shifts μ (up to
    a rigid translation: the null space of a periodic packing, fixed only by μ)."""
    from mwsim.engine.newton import KrylovSystem, mw_system

    sc, x0 = medium_packing
    ev = ForceField(sc, "mw").evaluate(x0)
    r = ev.net.ravel()
    ks = KrylovSystem(ev, sc.n_bubbles)
    for mu in (1e-9, 1e-2):
        M, nA, _ = mw_system(ev, mu)
        dense = np.linalg.solve(M.toarray(), np.concatenate([np.zeros(nA), -r]))[nA:]
        krylov = ks.solve(r, mu, 1e-12)
        diff = (krylov - dense).reshape(-1, 3)
        diff -= diff.mean(axis=0)
        assert np.abs(diff).max() < 1e-8 * np.abs(dense).max()
    assert ks.gmres_iterations > 0


def test_newton_krylov_converges_quadratically(medium_packing, monkeypatch):
    """The Newton–Krylov path (forced here by DENSE_BELOW = 0; used above 3000 unknowns)
    reaches 1e-10 from FIRE's hand-over point in a few iterations, as the dense one does."""
    import mwsim.engine.newton as newton

    sc, x0 = medium_packing
    dense = newton_relax(ForceField(sc, "mw"), x0, force_tol=1e-10)
    monkeypatch.setattr(newton, "DENSE_BELOW", 0)
    kr = newton_relax(ForceField(sc, "mw"), x0, force_tol=1e-10)
    assert dense.converged and kr.converged, (dense.reason, kr.reason)
    assert kr.iterations <= dense.iterations + 1 <= 7
    shift = kr.positions - dense.positions            # equal up to a rigid translation
    assert np.abs(shift - shift.mean(axis=0)).max() < 1e-9
