"""The target protocols of mwsim.protocols.targets.

* kind "pressure": an fcc crystal brought to target pressures lands on the gas fractions
  of the equal-force lattice law (mwsim.theory.lattices) that have those pressures.
* kind "jamming": harmonic bidisperse spheres (radii 1 : 1.4, 50:50, N = 256), a uniform
  random start quenched by energy minimisation, decompressed to vanishing pressure:
  φ_J within 0.01 of O'Hern, Silbert, Liu and Nagel's 0.639 (PRE 68, 011306 (2003),
  the N → ∞ value; φ_J of one N = 256 packing scatters by about 0.005 about it). One seed
  here to keep the test near a minute; the docs' figure averages more.
"""

import json
from pathlib import Path

import numpy as np
import pytest

from mwsim.cli import main
from mwsim.protocols import at_pressure, jamming
from mwsim.protocols.targets import JAMMED_PRESSURE
from mwsim.scenes.builders import periodic_lattice, random_packing
from mwsim.theory import lattices as lat
from protocol_scenes import bidisperse_harmonic


def fcc_pressure(phi):
    x = lat.x_from_gas_fraction(phi, "fcc")
    return lat.pressure(lat.force(x, "fcc"), x, "fcc")


def test_fcc_at_target_pressures_follows_lattice_law():
    scene = periodic_lattice("fcc", (1, 1, 1), 0.80)
    wanted = (0.82, 0.835)
    run = at_pressure(scene, "morse-witten", [fcc_pressure(p) for p in wanted],
                      gas_fraction=(0.80, 0.845), step=0.01)
    assert run.stopped.reason == "pressure_reached"
    assert [s.gas_fraction for s in run.states] == pytest.approx(wanted, abs=1e-6)
    for s, phi in zip(run.states, wanted):
        assert s.pressure == pytest.approx(fcc_pressure(phi), rel=1e-6)


def test_bidisperse_harmonic_jamming_point():
    scene = random_packing(256, 0.66, mixture=([1.0, 1.4], [0.5, 0.5]), seed=2)
    run = jamming(scene, "harmonic", gas_fraction=(0.66, 0.60), step=0.01, width=1e-3)
    phi_j, err = run.jamming["gas_fraction"], run.jamming["uncertainty"]
    assert run.stopped.reason == "jammed"
    assert abs(phi_j - 0.639) < 0.01
    assert 0 < err <= 5e-4
    # the bracket: jammed just above φ_J, not just below
    above = min((s for s in run.states if s.gas_fraction > phi_j), key=lambda s: s.gas_fraction)
    below = max((s for s in run.states if s.gas_fraction < phi_j), key=lambda s: s.gas_fraction)
    assert above.pressure > JAMMED_PRESSURE >= below.pressure
    assert above.gas_fraction - below.gas_fraction == pytest.approx(2 * err)
    assert below.z == 0 or below.z_nonrattler == 0



def test_a_relaxation_that_stalls_unpreconditioned_goes_on_preconditioned():
    """tests/data/jamming_stall_N1000.npz: the harmonic bidisperse packing of
    random_packing(1000, 0.66, mixture=([1.0, 1.4], [0.5, 0.5]), seed=8), as the jamming
    search maps it to φ = 0.6490625, just above its φ_J ≈ 0.64893 (Π ≈ 3e-5 γ/R0). There
    plain L-BFGS stalls near 2e-9 γR0, and FIRE after it stays above force_tol = 1e-10
    within the step budget; relax goes on from the stall with the contact-stiffness
    preconditioner, without spending FIRE's budget first, and reaches it: each bubble in
    balance to force_tol, still jammed. The protocols' relaxation is relax's."""
    from mwsim.engine.state import Scene
    from mwsim.geometry import Box
    from mwsim.models import get_law
    from mwsim.protocols.quasistatic import protocol_options, relax_warm

    data = np.load(Path(__file__).parent / "data" / "jamming_stall_N1000.npz")
    scene = Scene(data["positions"], data["radii"], box=Box(data["lengths"], np.ones(3, bool)),
                  r0=1.0)
    law = get_law("harmonic").for_scene(scene)
    res = relax_warm(scene, law, protocol_options(max_steps=12_000))
    assert res.converged, res.reason
    assert res.info["lbfgs_precon_iterations"] > 0 and res.info["fire_steps"] == 0
    assert "with the preconditioner, after" in res.reason
    assert np.linalg.norm(res.residual_forces, axis=1).max() < 1e-10
    assert res.pressure > 10 * JAMMED_PRESSURE


SMALL_JAMMING = bidisperse_harmonic("jamming", 0.72, 0.55)


def test_run_reports_the_jamming_point(tmp_path, capsys):
    (tmp_path / "s.toml").write_text(SMALL_JAMMING)
    code = main(["run", str(tmp_path / "s.toml"), "-o", "", "--json", "--quiet"])
    out = json.loads(capsys.readouterr().out)
    assert code == 0
    j = out["jamming"]
    assert set(j) == {"gas_fraction", "uncertainty", "undecided"}
    assert 0.55 < j["gas_fraction"] < 0.72 and j["undecided"] == []
    assert out["stopped"]["reason"] == "jammed"
    assert out["stopped"]["gas_fraction"] == pytest.approx(j["gas_fraction"])
