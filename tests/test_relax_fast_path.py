"""The user's path is the benchmark's: relax's FIRE on a pairwise law runs the fused kernels
(the yardstick's loop, bit for bit on one thread), its observers see the residual of the
positions they are given, walls and buoyancy hold, and "auto" resolves to one method that
the scenario path and the API path both run, step for step."""

import json

import numba
import numpy as np
import pytest

import mwsim
from balance import assert_each_bubble_balanced
from mwsim.bench.yardstick import yardstick_packing
from mwsim.engine.fire import FireParams
from mwsim.engine.fused_pairwise import fire_relax_pairwise, pairwise_force_fn
from mwsim.engine.relax import resolve_method
from mwsim.engine.state import Scene
from mwsim.models import get_law
from mwsim.runner import outcome_json, run_scenario
from mwsim.scenes.builders import capillary_train
from mwsim.scenes.schema import load


def one_thread(fn):
    """fn() with numba on one thread (relax's fused stage then runs the serial loop)."""
    old = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        return fn()
    finally:
        numba.set_num_threads(old)


def yardstick_scene(n, seed):
    pos, rad, box = yardstick_packing(n, seed)
    return Scene(pos, rad, box=box)


def test_relax_fire_on_a_pairwise_packing_runs_the_yardstick_loop():
    """mwsim.relax(method="fire") takes the steps of fire_relax_pairwise (the benchmark's
    kernel) and ends at its positions bit for bit, and every bubble's balance recomputed
    from the contact table is below force_tol."""
    sc = yardstick_scene(400, 3)
    law = get_law("harmonic", k=1.0)
    res = one_thread(lambda: mwsim.relax(sc, law, method="fire", fire=FireParams()))
    ref = fire_relax_pairwise(sc.positions, sc.radii, sc.box, law.kernel_law(), threads=1)
    assert res.converged and ref.converged
    assert res.method == "fire" and res.iterations == ref.steps
    assert res.info["evaluations"] == 1          # the force field only for the result
    np.testing.assert_array_equal(res.positions, ref.positions)
    assert_each_bubble_balanced(res, sc)


def test_pairwise_lbfgs_runs_on_the_fused_forces():
    """L-BFGS under a pairwise law evaluates the fused forces (the force field evaluates
    only the result) and ends with every bubble balanced, recomputed from the contact
    table."""
    sc = yardstick_scene(300, 4)
    res = mwsim.relax(sc, "harmonic", method="lbfgs", warn=False)
    assert res.converged and res.info["lbfgs_steps"] > 50 and res.info["fire_steps"] == 0
    assert res.info["evaluations"] == 1
    assert_each_bubble_balanced(res, sc)


def test_observer_residual_is_the_residual_of_its_positions():
    """Every observed residual is max_i |F_i| of the observed positions, recomputed by the
    reference force function (find_contacts + the law per contact), including the steps
    at which the neighbour list was rebuilt; observing does not change the run."""
    sc = yardstick_scene(300, 5)
    law = get_law("harmonic")
    F_of = pairwise_force_fn(sc.radii, sc.box, law.kernel_law(), method="brute")
    seen = []

    def observer(step, positions, residual):
        F, _ = F_of(positions)
        seen.append((step, residual, float(np.sqrt((F * F).sum(axis=1)).max())))

    res = mwsim.relax(sc, law, method="fire", max_steps=400, every=1, observer=observer,
                      warn=False)
    plain = mwsim.relax(sc, law, method="fire", max_steps=400, warn=False)
    np.testing.assert_array_equal(res.positions, plain.positions)
    assert [s for s, _, _ in seen] == list(range(401))
    for step, residual, reference in seen:
        assert residual == pytest.approx(reference, rel=1e-9, abs=1e-14), step
    # the yardstick's own loop: the residual after a rebuild is that of the new positions
    calls = []
    ref = fire_relax_pairwise(sc.positions, sc.radii, sc.box, law.kernel_law(), max_steps=300,
                              every=1, observer=lambda s, st, r: calls.append(
                                  (r, F_of(st.positions)[0])))
    assert ref.info["n_builds"] > 3
    for r, F in calls:
        assert r == pytest.approx(float(np.sqrt((F * F).sum(axis=1)).max()), rel=1e-9,
                                  abs=1e-14)


@pytest.mark.parametrize("model", ["harmonic", "two-body"])
def test_fused_fire_holds_walls_and_buoyancy(model):
    """A vertical capillary train under buoyancy (Bo = 0.1), pushed against its cap: each
    bubble balances its buoyancy against walls and neighbours, recomputed from the contact
    table, and the cap carries the whole train's buoyancy Σ (4π/3) Bo R_b³ (the sum of
    the balances, which walls make informative)."""
    sc = capillary_train(6, 0.9, 90.0, 0.1)
    res = mwsim.relax(sc, model, method="fire", max_steps=50_000, warn=False)
    assert res.converged, res.reason
    assert_each_bubble_balanced(res, sc)
    t = res.contacts
    cap = (np.asarray(t.b) < 0) & (np.asarray(t.wall_name) == "cap")
    z_push = -(np.asarray(t.force)[cap] * np.asarray(t.normal)[cap][:, 2]).sum()
    assert z_push == pytest.approx(-(4 * np.pi / 3) * 0.1 * np.sum(sc.radii ** 3), rel=1e-8)


def test_auto_resolves_by_the_documented_rule():
    """"auto": L-BFGS for packings (periodic in x, y, z, no walls, ≥ AUTO_PACKING_MIN
    bubbles), FIRE for trains, plates and small cells; a restart keeps its stage; the
    result names the method that ran, and it ends in every bubble's balance."""
    from mwsim.engine.fire import FireState
    from mwsim.engine.relax import AUTO_PACKING_MIN, RelaxOptions
    from mwsim.scenes.builders import periodic_lattice, plates_lattice

    pack = yardstick_scene(AUTO_PACKING_MIN, 1)
    small = yardstick_scene(AUTO_PACKING_MIN - 1, 1)
    others = (capillary_train(4, 0.9, 90.0, 0.1), plates_lattice((8, 8)), small,
              periodic_lattice("fcc", (1, 1, 1), 0.8))
    for model in ("harmonic", "hertz", "two-body", "morse-witten"):
        assert resolve_method("auto", get_law(model).for_scene(pack), pack) == "lbfgs"
        for sc in others:
            assert resolve_method("auto", get_law(model).for_scene(sc), sc) == "fire"
        assert resolve_method("newton", get_law(model), pack) == "newton"
    law = get_law("harmonic")
    restart = FireState.start(pack.positions)
    assert resolve_method("auto", law, pack, RelaxOptions(fire_state=restart)) == "fire"
    assert resolve_method("auto", law, pack, RelaxOptions(fire_state=restart,
                                                          lbfgs_steps=0)) == "lbfgs"
    res = mwsim.relax(pack, "harmonic", warn=False)
    assert res.method == "lbfgs" and res.info["method_requested"] == "auto"
    assert res.converged and res.info["fire_steps"] == 0
    assert_each_bubble_balanced(res, pack)


def test_scenario_path_and_api_path_take_the_same_steps(tmp_path):
    """A scenario file without [solver] method and mwsim.relax without method= resolve to
    the same method and take the same steps to the same positions; --json says which ran."""
    sc = yardstick_scene(160, 2)
    rows = [",".join(repr(float(v)) for v in (*p, r)) for p, r in zip(sc.positions, sc.radii)]
    (tmp_path / "b.csv").write_text("x,y,z,radius\n" + "\n".join(rows) + "\n")
    L = float(sc.box.lengths[0])
    path = tmp_path / "s.toml"
    path.write_text(f"""
[scene]
kind = "custom"
[bubbles]
file = "b.csv"
[box]
periodic = [{L!r}, {L!r}, {L!r}]
[model]
name = "harmonic"
[solver]
force_tol = 1e-10
""")
    scenario = load(path)
    out = run_scenario(scenario, trajectory=str(tmp_path / "t.h5"))
    js = json.loads(json.dumps(outcome_json(out)))
    api = mwsim.relax(out.scene, "harmonic")
    assert js["method"] == api.method == "lbfgs" and js["method_requested"] == "auto"
    assert out.result.iterations == api.iterations and js["iterations"] == api.iterations
    np.testing.assert_array_equal(out.result.positions, api.positions)
    assert_each_bubble_balanced(api, out.scene)
