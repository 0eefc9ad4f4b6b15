"""``mwsim compare`` on a ``[protocol] kind = "shear"`` scene: the laws' stress–strain
curves of one packing, matched by strain, side by side.

References, each independent of the compared runs:

* the initial slope dσ_xy/dγ of each law's curve against that law's G = C66 measured by
  mwsim.protocols.moduli (its own ±ε strains of a relaxed state). On the fcc crystal
  (4 bubbles, R = 1, φ = 0.8) from the first step, σ_xy(ε)/ε (σ_xy is odd in γ under
  the mirror x → −x, so the ratio differs from G by O(ε²)); on a small disordered
  packing the central difference of the states at ±ε around the state at γ = 0, against
  the moduli of that state at the same ε (the same relaxed reference, so equal up to the
  solver tolerance).
* fcc under harmonic and two-body: the whole curve is the lattice sum of the affinely
  strained crystal, σ = −(1/2v) Σ_c F(ℓ_c)/ℓ_c r_c ⊗ r_c over the 12 neighbours
  r_c = F d_c (mwsim.theory.lattices.pair_lattice_stress; every bubble a centre of
  inversion, so the affine map is in equilibrium; up to γ = 0.1 no farther lattice
  vector comes within σ = 2, the shortest stays at the cell edge a = 2.76), with
  contacts opening on the way; at small strain σ_xy/γ = C44 of the closed form
  fcc_pair_cubic (docs/moduli.md).
* fcc under Morse-Witten: the 12-contact system of eq. interactionlaw solved at the
  strained contact directions and distances (mwsim.theory.lattices.mw_lattice_stress).
"""

import json

import numpy as np
import pytest

from mwsim.cli import main
from mwsim.compare import compare_protocol, shear_comparison_summary
from mwsim.models.pairwise import two_body_force
from mwsim.models.pairwise_law import HARMONIC_K
from mwsim.protocols.moduli import elastic_constants, moduli
from mwsim.protocols.shear import shear
from mwsim.scenes.builders import periodic_lattice, random_packing
from mwsim.scenes.schema import load
from mwsim.theory import lattices as lat
import protocol_scenes

PHI = 0.8
MODELS = ("morse-witten", "two-body", "harmonic")


def harmonic_force(ell, k=HARMONIC_K, sigma=2.0):
    """F = (k/σ)(1 − ℓ/σ) for ℓ < σ (γR0)."""
    return np.where(ell < sigma, k / sigma * (1.0 - ell / sigma), 0.0)


def harmonic_stiffness(ell, k=HARMONIC_K, sigma=2.0):
    """s = −dF/dℓ = k/σ² inside contact."""
    return np.where(ell < sigma, k / sigma ** 2, 0.0)


def two_body_pair_force(ell, z=12, sigma=2.0):
    """Lacasse's force of eq. masonlaw at fcc's z = 12 (R̄ = 1)."""
    return two_body_force(ell / sigma - 1.0, z)


def two_body_stiffness(ell, z=12, sigma=2.0, h=1e-7):
    """−dF/dℓ of :func:`two_body_pair_force`, central difference."""
    return -(two_body_pair_force(ell + h, z, sigma) - two_body_pair_force(ell - h, z, sigma)) \
        / (2 * h)


PAIR_LAWS = {"harmonic": (harmonic_force, harmonic_stiffness),
             "two-body": (two_body_pair_force, two_body_stiffness)}


def fcc_shear(strain, step, phi=PHI):
    return protocol_scenes.fcc_shear(phi, strain, step)


def disordered_shear(eps):
    return f"""
[scene]
kind = "periodic"
[bubbles]
count = 16
radii = [1.0, 1.4]
[packing]
seed = 1
[solver]
method = "lbfgs"
[protocol]
kind = "shear"
gas_fraction = [0.75]
strain = [{-eps}, {eps}]
step = {eps}
"""


def compare_json(tmp_path, capsys, text, *extra):
    path = tmp_path / "shear.toml"
    path.write_text(text)
    code = main(["compare", str(path), "--models", ",".join(MODELS), "--json", *extra])
    return code, json.loads(capsys.readouterr().out)


def sxy(state):
    return state["stress"][0][1]


def test_fcc_initial_slope_is_each_laws_modulus_and_closed_form(tmp_path, capsys):
    eps = 1e-4
    code, out = compare_json(tmp_path, capsys, fcc_shear((0.0, 2 * eps), eps))
    assert code == 0
    for m in MODELS:
        states = out["protocols"][m]["states"]
        assert [s["strain"] for s in states] == pytest.approx([0.0, eps, 2 * eps])
        G = moduli(periodic_lattice("fcc", (1, 1, 1), PHI), m)[0].G
        assert sxy(states[1]) / eps == pytest.approx(G, rel=1e-6)
        if m in PAIR_LAWS:
            C44 = lat.fcc_pair_cubic(PHI, *PAIR_LAWS[m])["C44"]
            assert sxy(states[1]) / eps == pytest.approx(C44, rel=1e-6)


def test_fcc_curves_are_the_strained_lattice(tmp_path, capsys):
    figure = tmp_path / "shear.png"
    code, out = compare_json(tmp_path, capsys, fcc_shear((0.0, 0.1), 0.025),
                             "--plot", str(figure))
    assert code == 0 and figure.stat().st_size > 0
    assert [r["strain"] for r in out["rows"]] == pytest.approx([0, 0.025, 0.05, 0.075, 0.1])
    for row in out["rows"]:
        F = lat.voigt_gradient(5, row["strain"])
        refs = {m: lat.pair_lattice_stress("fcc", PHI, F, PAIR_LAWS[m][0]) for m in PAIR_LAWS}
        refs["morse-witten"] = lat.mw_lattice_stress("fcc", PHI, F)
        for m, ref in refs.items():
            assert row[m]["stress_xy"] == pytest.approx(ref[0, 1], abs=1e-6 * np.abs(ref).max())
            assert row[m]["pressure"] == pytest.approx(-np.trace(ref) / 3, rel=1e-6)
        for m in MODELS[1:]:
            assert row[m]["stress_difference"] == pytest.approx(
                row[m]["stress_xy"] - row["morse-witten"]["stress_xy"])
    # contacts open under the pairwise laws (z 12 → 10) but not under Morse-Witten here
    last = out["rows"][-1]
    assert last["harmonic"]["z"] == 10 and last["morse-witten"]["z"] == 12
    for m in MODELS:
        s = out["shear"][m]
        assert s["peak_strain"] == pytest.approx(0.1)        # still rising at γ = 0.1
        assert s["peak_stress"] == pytest.approx(out["rows"][-1][m]["stress_xy"])
        assert (s["event_count"], s["swap_count"], s["yield_stress"]) == (0, 0, None)
        assert s["final_strain"] == pytest.approx(0.1)
    assert set(out) >= {"models", "reference", "stiffness", "protocols", "rows", "shear"}
    assert set(out["protocols"]["harmonic"]["shear"]) == {"yield_stress", "peak_stress",
                                                          "peak_strain", "events"}


def test_a_law_that_stops_early_leaves_the_other_strains_to_the_rest(tmp_path, capsys):
    """fcc at φ = 0.845, near Morse-Witten's turning point (φ_t = 0.849): the shear raises
    the loads of some contacts until a bubble's ∇²Φ_b loses definiteness, and the
    Morse-Witten run (the reference) ends with no_solution before γ = 0.2; the pairwise
    laws go on to γ = 0.3, their rows still the strained lattice, the differences
    against the reference None where it has no state."""
    phi = 0.845
    code, out = compare_json(tmp_path, capsys, fcc_shear((0.0, 0.3), 0.05, phi))
    assert code == 0                                  # no_solution is a clean end
    assert out["protocols"]["morse-witten"]["stopped"]["reason"] == "no_solution"
    mw_last = out["shear"]["morse-witten"]["final_strain"]
    assert mw_last < 0.2
    assert [r["strain"] for r in out["rows"]] == pytest.approx(np.arange(7) * 0.05)
    for row in out["rows"]:
        F = lat.voigt_gradient(5, row["strain"])
        for m in PAIR_LAWS:
            ref = lat.pair_lattice_stress("fcc", phi, F, PAIR_LAWS[m][0])
            assert row[m]["stress_xy"] == pytest.approx(ref[0, 1], abs=1e-6 * np.abs(ref).max())
        if row["strain"] > mw_last + 1e-9:
            assert row["morse-witten"] is None
            assert row["harmonic"]["stress_difference"] is None
        else:
            ref = lat.mw_lattice_stress("fcc", phi, F)
            assert row["morse-witten"]["stress_xy"] == pytest.approx(
                ref[0, 1], abs=1e-6 * np.abs(ref).max())
    for m in PAIR_LAWS:
        assert out["shear"][m]["final_strain"] == pytest.approx(0.3)


def test_disordered_initial_slope_is_each_laws_modulus(tmp_path):
    eps = 1e-4
    path = tmp_path / "shear.toml"
    path.write_text(disordered_shear(eps))
    pc = compare_protocol(load(str(path)), MODELS)
    for m in MODELS:
        minus, zero, plus = pc.protocols[m].states
        assert [minus.strain, zero.strain, plus.strain] == pytest.approx([-eps, 0.0, eps])
        slope = (plus.stress[0, 1] - minus.stress[0, 1]) / (2 * eps)
        ref = elastic_constants(zero.result, zero.result.law, strain=eps)
        assert slope == pytest.approx(ref.G, abs=1e-6 * ref.K), m
    # every law sheared the scenario's one packing: the curve of a law is that of
    # mwsim.protocols.shear on the scene the scenario builds
    scene = random_packing(16, 0.75, mixture=([1.0, 1.4], [0.5, 0.5]), seed=1)
    direct = shear(scene, "harmonic", strain=(-eps, eps), step=eps)
    for a, b in zip(direct.states, pc.protocols["harmonic"].states):
        np.testing.assert_allclose(a.stress, b.stress, rtol=0, atol=1e-12 * abs(a.pressure))


def test_summary_counts_events_and_swaps_of_the_run():
    scene = random_packing(16, 0.75, mixture=([1.0, 1.4], [0.5, 0.5]), seed=1)
    run = shear(scene, "harmonic", strain=(0.0, 1.0), step=0.05)
    s = shear_comparison_summary(run)
    events = run.shear["events"]
    assert s["event_count"] == len(events) > 0
    assert s["swap_count"] == sum(e["swaps"] for e in events) > 0
    assert s["largest_stress_drop"] == pytest.approx(max(e["stress_drop"] for e in events))
    assert s["yield_stress"] == pytest.approx(run.shear["yield_stress"])
    assert s["final_strain"] == pytest.approx(1.0)


def test_table_lists_each_laws_yield_peak_and_events(tmp_path, capsys):
    from mwsim.compare import SHEAR_TABLE_ROWS

    path = tmp_path / "shear.toml"
    path.write_text(fcc_shear((0.0, 0.06), 0.001))            # 61 states
    assert main(["compare", str(path), "--models", "morse-witten,harmonic"]) == 0
    text = capsys.readouterr().out
    assert "sxy[harmonic]" in text and "dsxy[harmonic]" in text
    strains = [float(line.split()[0]) for line in text.splitlines()
               if line.strip() and line.split()[0][0].isdigit()]
    assert len(strains) <= SHEAR_TABLE_ROWS + 1
    assert strains[0] == 0.0 and strains[1] == pytest.approx(0.002) and strains[-1] == 0.06
    assert "(one row in 2 of 61 strains; --json has all)" in text
    assert "harmonic: yield stress n/a" in text and "0 events" in text
    assert "reached the stop value strain 0.06" in text
