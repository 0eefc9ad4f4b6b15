"""L-BFGS on the radial residual (mwsim.engine.lbfgs) and relax(method="lbfgs")."""

import math
from pathlib import Path

import numpy as np
import pytest

from mwsim.engine.lbfgs import MAX_RECOVERIES, LbfgsParams, lbfgs_relax
from mwsim.engine.relax import relax
from mwsim.errors import InputError, ModelValidityError
from mwsim.scenes.builders import capillary_train, periodic_lattice, random_packing
from mwsim.theory import appendix_a
from balance import assert_each_bubble_balanced


def quadratic_field(n, seed, skew=0.0):
    """r(x) = −A (x − x*) with A SPD (a gradient field), plus a small antisymmetric part
    (``skew``: a field that is not a gradient, as the MW radial residual is not)."""
    rng = np.random.default_rng(seed)
    Q = rng.normal(size=(3 * n, 3 * n))
    A = Q @ Q.T / (3 * n) + 0.05 * np.eye(3 * n)
    K = rng.normal(size=(3 * n, 3 * n))
    A = A + skew * (K - K.T) / math.sqrt(3 * n)
    target = rng.normal(size=(n, 3))

    def fn(x):
        return (-(A @ (x - target).ravel())).reshape(n, 3), None
    return fn, target


@pytest.mark.parametrize("skew", [0.0, 0.02])
def test_converges_on_quadratic_fields_and_keeps_the_cap(skew):
    fn, target = quadratic_field(8, 1, skew)
    steps = []
    last = {}

    def observer(step, x, residual, energy):
        if "x" in last:
            steps.append(np.sqrt(((x - last["x"]) ** 2).sum(axis=1)).max())
        last["x"] = x.copy()

    x0 = np.zeros((8, 3))
    r = lbfgs_relax(fn, x0, LbfgsParams(max_step=0.05), force_tol=1e-12, observer=observer)
    assert r.converged, r.reason
    assert np.abs(r.positions - target).max() < 1e-10
    assert r.residual < 1e-12 and r.history[-1] == r.residual
    assert len(r.history) == r.steps + 1 and len(steps) == r.steps
    assert max(steps) <= 0.05 * (1 + 1e-12)            # per-bubble cap
    # quasi-Newton, not steepest descent: far fewer steps than the condition number asks
    assert r.steps < 200


def test_budget_and_stall_are_results_not_silence():
    fn, _ = quadratic_field(4, 2)
    r = lbfgs_relax(fn, np.zeros((4, 3)), force_tol=1e-12, max_steps=3)
    assert not r.converged and r.steps == 3 and "max_steps" in r.reason

    def flat(x):                  # a constant force: the residual can never fall
        return np.ones_like(x), None
    r = lbfgs_relax(flat, np.zeros((2, 3)), LbfgsParams(patience=5), force_tol=1e-10)
    assert not r.converged and "stalled" in r.reason and r.steps == 6


def test_falling_energy_is_progress_a_flat_one_is_not():
    """A residual that never halves is not a stall while the energy keeps falling (a
    packing rearranging); with the energy flat it is."""
    def downhill(x):              # constant force, E = −Σx falls along it
        return np.ones_like(x), -float(x.sum())
    r = lbfgs_relax(downhill, np.zeros((2, 3)), LbfgsParams(patience=5), force_tol=1e-10,
                    max_steps=40)
    assert not r.converged and "max_steps" in r.reason and r.steps == 40

    def level(x):                 # same forces, energy that does not move
        return np.ones_like(x), 1.0
    r = lbfgs_relax(level, np.zeros((2, 3)), LbfgsParams(patience=5), force_tol=1e-10,
                    max_steps=40)
    assert not r.converged and "nor did the energy fall" in r.reason and r.steps == 6


def test_no_solution_regions_are_stepped_back_from_then_reraised():
    fn, target = quadratic_field(3, 3)
    limit = float(np.abs(target).max()) + 0.05

    def guarded(x):               # no solution beyond |x_i| > limit, as past an MW turning point
        if np.abs(x).max() > limit:
            raise ModelValidityError("bubble 0: no solution here")
        return fn(x)
    r = lbfgs_relax(guarded, np.zeros((3, 3)), LbfgsParams(max_step=1.0, first_step=1.0),
                    force_tol=1e-10)
    assert r.converged and 1 <= r.recoveries <= MAX_RECOVERIES
    assert np.abs(r.positions - target).max() < 1e-9

    def never(x):
        if np.abs(x).max() > 0:
            raise ModelValidityError("bubble 0: no solution anywhere")
        return np.ones_like(x), None
    with pytest.raises(ModelValidityError, match="bubble 0"):
        lbfgs_relax(never, np.zeros((2, 3)), force_tol=1e-10)


def test_params_are_checked():
    with pytest.raises(InputError, match="memory"):
        LbfgsParams(memory=0)
    with pytest.raises(InputError, match="max_step"):
        LbfgsParams(max_step=-1.0)


@pytest.fixture(scope="module")
def packing():
    return random_packing(300, 0.72, 0.1, seed=7)


@pytest.mark.parametrize("model", ["morse-witten", "harmonic"])
def test_packing_converges_like_fire(packing, model):
    """Same tolerance as FIRE, an equilibrium of the same quality, in far fewer steps. A
    glassy packing has many minima; from this start both methods reach the same one (a
    rattler, without contacts, may sit elsewhere), so energy and pressure agree."""
    r = relax(packing, model, method="lbfgs")
    assert r.converged and r.residual < 1e-10, r.reason
    assert r.info["lbfgs_steps"] == r.iterations and r.info["fire_steps"] == 0
    assert np.all(np.isfinite(r.residual_history))
    assert_each_bubble_balanced(r, packing)
    fire = relax(packing, model, method="fire")
    assert r.iterations < fire.iterations / 2
    # from this start both reach the same minimum: at max|F| < 1e-10 energies differ by
    # O(|F|²/k) and pressures by O(|F|) (measured 1e-11 and 2e-10 relative)
    assert r.energy == pytest.approx(fire.energy, rel=1e-9)
    assert r.pressure == pytest.approx(fire.pressure, rel=1e-9)
    if model == "morse-witten":
        assert r.validity.ok


@pytest.mark.parametrize("tilt", [90.0, 30.0])
def test_trains_reach_the_newton_equilibrium(tilt):
    """A train has one equilibrium: L-BFGS finds the one FIRE + Newton finds, bubble by
    bubble (to force_tol 1e-12: the tilted train is soft, 1e-10 in force is ~1e-8 in L_B),
    and the vertical one is Appendix A's (the tilted one agrees with it to ~1e-5 only,
    see tests/test_engine_trains.py)."""
    sc = capillary_train(20, 0.91, tilt, 0.01)
    r = relax(sc, "mw", method="lbfgs", force_tol=1e-12)
    ref = relax(sc, "mw", method="newton", force_tol=1e-12)
    assert r.converged and ref.converged, (r.reason, ref.reason)
    assert r.iterations < ref.iterations
    np.testing.assert_allclose(r.axial_length, ref.axial_length, atol=1e-9)
    np.testing.assert_allclose(r.positions, ref.positions, atol=1e-8)
    np.testing.assert_allclose(np.sort(r.contacts.force), np.sort(ref.contacts.force), atol=1e-9)
    if tilt == 90.0:
        for n in (0, 9, 19):
            sol = appendix_a.solve_train_bubble(n + 1, 0.91, 0.01, tilt)
            assert r.axial_length[n] / 2 == pytest.approx(sol.L_B_over_2R0, abs=1e-9)


def test_stall_hands_over_to_the_preconditioner_then_to_fire(packing):
    # patience 1: the plain stage stalls, then the preconditioned one, then FIRE converges
    r = relax(packing, "harmonic", method="lbfgs", lbfgs=LbfgsParams(patience=1))
    assert r.converged and r.residual < 1e-10, r.reason
    assert r.info["lbfgs_steps"] >= 2 and r.info["fire_steps"] > 0
    assert r.info["lbfgs_precon_iterations"] > 0
    assert "L-BFGS steps and" in r.reason
    assert r.iterations == r.info["lbfgs_steps"] + r.info["fire_steps"]


def test_no_solution_past_the_fcc_turning_point_is_reported():
    """fcc at φ = 0.86 (past f_t ≈ 0.561): no solution; L-BFGS names the bubble too."""
    with pytest.raises(ModelValidityError) as info:
        relax(periodic_lattice("fcc", (1, 1, 1), 0.86), "mw", method="lbfgs")
    assert info.value.bubble in range(4) and len(info.value.contacts) == 12


SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"


def test_scenario_method_lbfgs_runs_and_resumes(tmp_path):
    """[solver] method = "lbfgs" in a scenario file (the shipped train, 6 bubbles): a run
    stopped by its step budget resumes from its last frame (L-BFGS restarts there with an empty memory) and ends in
    the equilibrium of an uninterrupted run."""
    from mwsim.io.h5md import read_static
    from mwsim.runner import outcome_json, run_scenario
    from mwsim.scenes.scenario import apply_overrides
    from mwsim.scenes.schema import load

    path = SCENARIOS / "capillary_train.toml"
    sc = apply_overrides(load(path).text, {"solver.method": "lbfgs", "solver.force_tol": 1e-11,
                                           "bubbles.count": 6, "output.every": 5},
                         str(path), str(SCENARIOS))
    ref = run_scenario(sc, trajectory=str(tmp_path / "ref.h5"))
    assert ref.error is None and ref.result.converged, ref.error or ref.result.reason
    assert ref.result.info["lbfgs_steps"] == ref.result.iterations > 0
    part = run_scenario(sc, trajectory=str(tmp_path / "part.h5"), max_steps=30)
    assert not part.result.converged and "max_steps" in part.result.reason
    assert read_static(str(tmp_path / "part.h5"))["frames"] >= 6
    done = run_scenario(sc, trajectory=str(tmp_path / "part.h5"), resume=True)
    assert done.result.converged, done.result.reason
    a, b = outcome_json(done), outcome_json(ref)
    for p, q in zip(a["bubbles"], b["bubbles"]):
        np.testing.assert_allclose(p["position"], q["position"], atol=1e-9)
