"""The stage matrix of the L-stable step (mwsim.dynamics.rosenbrock) against the
linearised equations of motion, its Jacobian ∂F/∂r taken by central finite differences
of the engine's residual forces (not from the law's analytic Jacobian)."""

import numpy as np
import pytest

from mwsim.dynamics.motion import Drag, velocities
from mwsim.dynamics.rosenbrock import StageMatrix
from mwsim.engine.forcefield import ForceField
from mwsim.scenes import builders


pytestmark = pytest.mark.usefixtures("one_numba_thread")


def _fd_jacobian(scene, law, x, free, eps=1e-6):
    """∂F/∂r over the free bubbles' coordinates by central differences (γ)."""
    cols = [3 * b + q for b in np.flatnonzero(free) for q in range(3)]
    J = np.zeros((len(cols), len(cols)))
    for j, c in enumerate(cols):
        nets = []
        for sgn in (1.0, -1.0):
            y = x.copy()
            y.flat[c] += sgn * eps
            nets.append(ForceField(scene, law).evaluate(y).net.ravel()[cols])
        J[:, j] = (nets[0] - nets[1]) / (2 * eps)
    return J, cols


@pytest.mark.parametrize("law, drag", [
    ("harmonic", Drag(1.0, 0.4, 0.7)),
    ("two-body", Drag(2.0, 0.0, 0.5)),
    ("morse-witten", Drag(1.0, 0.5, 0.5)),
])
def test_stage_solves_the_linearised_equations_of_motion(law, drag):
    """k = W⁻¹ A v with W = A ⊗ I₃ − γh ∂F/∂r: then (A ⊗ I₃) k − γh J_fd k = A v = G, the
    force. Checked on a capillary train (bubble, wall and cap contacts) with one bubble
    held, at γh where the two terms are comparable; and k → v as γh → 0."""
    scene = builders.capillary_train(3, 0.9, tilt_deg=70.0, bond=0.05, end_cap=True)
    ff = ForceField(scene, law)
    x = scene.positions + 0.01 * np.random.default_rng(0).standard_normal(scene.positions.shape)
    ev = ff.evaluate(x)
    free = np.array([True, True, False])
    v = velocities(ev, drag, free)
    J, cols = _fd_jacobian(scene, law, x, free)
    for gh in (0.0, 0.3):
        W = StageMatrix(ev, drag, free, gh)
        k = W.solve(W.drag_times(v))
        assert np.all(k[~free] == 0.0)
        lhs = W.drag_times(k).ravel()[cols] - gh * J @ k.ravel()[cols]
        G = W.drag_times(v).ravel()[cols]
        scale = np.abs(G).max()
        np.testing.assert_allclose(lhs, G, atol=2e-6 * scale)
        if gh == 0.0:
            np.testing.assert_allclose(k, v, atol=1e-12 * np.abs(v).max())


TRAIN = """
[scene]
kind = "capillary_train"
[bubbles]
count = 3
radius = 1.0
[capillary]
confinement = 0.9
tilt_deg = 90
end_cap = true
[gravity]
bond = 0.05
[model]
name = "morse-witten"
[dynamics]
drag = 1.0
pair_drag = 0.5
wall_drag = 0.5
duration = 600
tolerance = 1e-5
every = 100
scheme = "rosenbrock"
"""


def test_run_with_the_rosenbrock_scheme_ends_at_the_static_train(tmp_path, capsys):
    """``[dynamics] scheme = "rosenbrock"`` through ``mwsim run``: the train ends at rest
    (residual below the default force_tol 1e-10 γR0) where ``mwsim.relax`` puts it."""
    import json

    from mwsim import relax
    from mwsim.cli import main
    from mwsim.scenes.scenario import build_scene
    from mwsim.scenes.schema import load

    path = tmp_path / "train.toml"
    path.write_text(TRAIN)
    assert main(["run", str(path), "--json", "--quiet"]) == 0
    js = json.loads(capsys.readouterr().out)
    assert js["residual"] < 1e-10
    static = relax(build_scene(load(str(path))), "morse-witten", force_tol=1e-10)
    got = np.array([b["position"] for b in js["bubbles"]])
    np.testing.assert_allclose(got, static.positions, atol=1e-9)


def test_unknown_scheme_in_a_scenario_exits_2(tmp_path, capsys):
    import json

    from mwsim.cli import main

    path = tmp_path / "train.toml"
    path.write_text(TRAIN.replace('scheme = "rosenbrock"', 'scheme = "rk4"'))
    assert main(["run", str(path), "--json", "--quiet"]) == 2
    err = json.loads(capsys.readouterr().out)["error"]
    assert "[dynamics] scheme" in err and "rk4" in err and "rosenbrock" in err
