"""Athermal quasi-static simple shear (mwsim.protocols.shear, docs/shear.md).

References, each independent of the engine:

* fcc under the harmonic law: a Bravais lattice stays affine under any strain (every
  bubble a centre of inversion), so its stress at strain γ is the lattice sum
  σ = −(1/2v) Σ_r F(ℓ)/ℓ r ⊗ r over every lattice vector r = F d of the strained lattice
  with ℓ < σ (built here from the fcc basis, all images, so contacts gained and lost with
  the strain count); to 1e-9 relative at every state, across the tilt re-wrap at γ = 1/2
  (the reference is a smooth function of γ: the flip leaves the stress continuous). At
  small strain σ_xy/γ = C44 of the closed form (mwsim.theory.lattices.fcc_pair_cubic,
  docs/moduli.md), to 1e-6: σ_xy is odd in γ (the mirror x → −x), so σ_xy/γ − C44 = O(γ²).
* fcc under Morse-Witten: the 12-contact system of eq. interactionlaw solved at the
  strained contact directions and distances (mwsim.theory.lattices.mw_lattice_stress);
  to 1e-6 at each strain; across the tilt re-wrap (L_y = 2 L_x, contacts opened), the
  relaxation of the same strained lattice in the box left unwrapped, to 1e-9.
* a disordered harmonic packing: the initial slope dσ_xy/dγ against G = C66 from
  mwsim.protocols.moduli at the same ε (the central difference of the ±ε states; the
  same relaxed reference, so equal up to the solver tolerance: 1e-6 of K).
* a small disordered packing sheared to strain 1: stress drops with contact swaps.
"""

import json
import math

import numpy as np
import pytest

from mwsim.errors import InputError
from mwsim.models.pairwise_law import HARMONIC_K
from mwsim.protocols.moduli import moduli
from mwsim.protocols.shear import (YIELD_WINDOW, shear, shear_summary, strain_steps)
from mwsim.scenes.builders import periodic_lattice, random_packing
from mwsim.theory import lattices as lat
from protocol_scenes import fcc_shear

PHI = 0.8


def harmonic_force(ell, k=HARMONIC_K, sigma=2.0):
    """F = (k/σ)(1 − ℓ/σ) for ℓ < σ (γR0)."""
    return np.where(ell < sigma, k / sigma * (1.0 - ell / sigma), 0.0)


def fcc_lattice_sum(phi, gamma, sigma=2.0, reach=4):
    """(σ (3,3), z) of the harmonic fcc lattice at φ under x += γ y: every lattice vector
    of the conventional cube (edge a) and its 4-point basis, sheared, within ℓ < σ; z the
    number of such neighbours."""
    a = lat.cell_edge(phi, "fcc")
    basis = np.array([[0, 0, 0], [0.5, 0.5, 0], [0.5, 0, 0.5], [0, 0.5, 0.5]]) * a
    n = np.arange(-reach, reach + 1)
    cells = np.stack(np.meshgrid(n, n, n, indexing="ij"), -1).reshape(-1, 3) * a
    d = (cells[:, None, :] + basis[None]).reshape(-1, 3)
    d = d[np.linalg.norm(d, axis=1) > 0]
    F = np.eye(3)
    F[0, 1] = gamma
    r = d @ F.T
    ell = np.linalg.norm(r, axis=1)
    near = ell < sigma
    r, ell = r[near], ell[near]
    f = harmonic_force(ell, sigma=sigma)
    v = a ** 3 / 4.0
    return -np.einsum("c,ci,cj->ij", f / ell, r, r) / (2.0 * v), int(ell.size)


def fcc_lattice_sum_stress(phi, gamma):
    """σ (3,3) of :func:`fcc_lattice_sum`."""
    return fcc_lattice_sum(phi, gamma)[0]


def wrapped_tilt(gamma, Lx, Ly):
    """xy = γ L_y brought into [−L_x/2, L_x/2)."""
    return (gamma * Ly + 0.5 * Lx) % Lx - 0.5 * Lx


# -- fcc: the exact lattice response ---------------------------------------------------

def test_fcc_small_strain_slope_is_c44():
    scene = periodic_lattice("fcc", (1, 1, 1), PHI)
    res = shear(scene, "harmonic", strain=(0.0, 3e-4), step=1e-4)
    ref = lat.fcc_pair_cubic(PHI, harmonic_force,
                             lambda ell: np.where(ell < 2.0, HARMONIC_K / 4.0, 0.0))
    assert [s.strain for s in res.states] == pytest.approx([0.0, 1e-4, 2e-4, 3e-4])
    for state in res.states[1:]:
        assert state.stress[0, 1] / state.strain == pytest.approx(ref["C44"], rel=1e-6)
    assert res.stopped.reason == "end"


def test_fcc_stress_is_the_lattice_sum_across_the_tilt_flip():
    scene = periodic_lattice("fcc", (1, 1, 1), PHI)
    Lx, Ly = scene.box.lengths[:2]
    res = shear(scene, "harmonic", strain=(0.4, 0.6), step=0.05)
    tilts = [s.scene.box.tilt[0] for s in res.states]
    assert tilts[1] > 0 > tilts[2]                   # the tilt re-wraps at γ = 1/2
    for state in res.states:
        ref = fcc_lattice_sum_stress(PHI, state.strain)
        assert np.allclose(state.stress, ref, atol=1e-9 * np.abs(ref).max())
        assert state.scene.box.tilt[0] == pytest.approx(wrapped_tilt(state.strain, Lx, Ly),
                                                        abs=1e-12)
        assert state.iterations == 0                 # the affine map is in equilibrium
    # the crystal passes its peak without rearranging: every drop has no swap
    assert all(e["swaps"] == 0 for e in res.shear["events"])
    assert res.shear["peak_strain"] == pytest.approx(0.45)


def test_negative_strain_mirrors_the_stress():
    scene = periodic_lattice("fcc", (1, 1, 1), PHI)
    res = shear(scene, "harmonic", strain=(0.0, -0.1), step=0.05)
    assert [s.strain for s in res.states] == pytest.approx([0.0, -0.05, -0.1])
    for state in res.states:
        ref = fcc_lattice_sum_stress(PHI, state.strain)
        assert state.stress[0, 1] == pytest.approx(ref[0, 1], rel=1e-9, abs=1e-14)
        assert state.stress[0, 1] <= 0


def test_morse_witten_fcc_is_the_strained_lattice_solve():
    scene = periodic_lattice("fcc", (1, 1, 1), PHI)
    res = shear(scene, "morse-witten", strain=(0.0, 0.02), step=0.01)
    assert len(res.states) == 3
    for state in res.states:
        ref = lat.mw_lattice_stress("fcc", PHI, lat.voigt_gradient(5, state.strain))
        assert np.allclose(state.stress, ref, atol=1e-6 * np.abs(ref).max())


def test_morse_witten_across_the_tilt_flip_is_the_unwrapped_box():
    """fcc with L_y = 2 L_x re-wraps at γ = 1/4, where two of the 12 contacts have opened:
    each state equals the relaxation of the same strained lattice in the box that is not
    re-wrapped (the same periodic system, other lattice names), and σ_xy stays smooth."""
    from mwsim.engine.relax import relax
    from mwsim.geometry.box import deform
    from mwsim.protocols.packing import cell_volume
    from mwsim.protocols.quasistatic import protocol_options
    from mwsim.protocols.state import virial_stress

    scene = periodic_lattice("fcc", (1, 2, 1), PHI)
    res = shear(scene, "morse-witten", strain=(0.2, 0.3), step=0.025)
    assert res.stopped.reason == "end"
    tilts = [s.scene.box.tilt[0] for s in res.states]
    assert tilts[1] > 0 > tilts[2]
    for state in res.states[1:4]:
        F = lat.voigt_gradient(5, state.strain)
        plain = relax(deform(scene, F, rewrap=False), "morse-witten", protocol_options())
        ref = virial_stress(plain.contacts, cell_volume(plain.scene))
        assert np.allclose(state.stress, ref, atol=1e-9 * np.abs(ref).max())
    sxy = np.array([s.stress[0, 1] for s in res.states])
    slope = np.diff(sxy)
    assert np.all(slope > 0) and np.ptp(slope) < 0.1 * slope.mean()   # no jump at the flip


# -- disordered packings ---------------------------------------------------------------

@pytest.fixture(scope="module")
def harmonic_packing():
    scene = random_packing(64, 0.70, mixture=([1.0, 1.4], [0.5, 0.5]), seed=3)
    return moduli(scene, "harmonic")


def test_initial_slope_of_a_disordered_packing_is_g(harmonic_packing):
    m, ref = harmonic_packing
    eps = m.strain
    up = shear(ref.scene, "harmonic", strain=(0.0, eps), step=eps, previous=ref)
    down = shear(ref.scene, "harmonic", strain=(0.0, -eps), step=eps, previous=ref)
    slope = (up.states[-1].stress[0, 1] - down.states[-1].stress[0, 1]) / (2 * eps)
    assert slope == pytest.approx(m.G, abs=1e-6 * m.K)


def test_small_packing_to_strain_one_yields_with_events():
    scene = random_packing(16, 0.75, mixture=([1.0, 1.4], [0.5, 0.5]), seed=1)
    res = shear(scene, "harmonic", strain=(0.0, 1.0), step=0.05)
    assert res.stopped.reason == "end" and len(res.states) == 21
    summary = res.shear
    strains = np.array([s.strain for s in res.states])
    sxy = np.array([s.stress[0, 1] for s in res.states])
    window = (strains >= YIELD_WINDOW[0] - 1e-12) & (strains <= YIELD_WINDOW[1] + 1e-12)
    assert summary["yield_stress"] == pytest.approx(sxy[window].mean(), rel=1e-12)
    assert summary["yield_stress"] > 0
    assert summary["peak_stress"] == pytest.approx(sxy.max())
    events = summary["events"]
    assert events and all(e["stress_drop"] > summary["drop_tol"] for e in events)
    assert any(e["swaps"] > 0 for e in events)       # plastic: the contact network changes


def test_summary_definitions_on_a_given_curve():
    strains = [0.0, 0.5, 0.75, 1.0]
    stresses = [0.0, 2.0, 1.0, 3.0]
    keys = [{(0, 1, 0, 0, 0)}, {(0, 1, 0, 0, 0)}, {(0, 2, 0, 0, 0)}, {(0, 2, 0, 0, 0)}]
    s = shear_summary(strains, stresses, 10.0, keys, drop_tol=0.5)
    assert s["yield_stress"] == pytest.approx(2.0)
    assert (s["peak_stress"], s["peak_strain"]) == (3.0, 1.0)
    assert s["events"] == [{"strain": 0.75, "stress_drop": 1.0, "swaps": 2}]
    none = shear_summary([0.0, 0.1], [0.0, 1.0], 1.0, [set(), set()])
    assert none["yield_stress"] is None                # the run never reaches γ = 0.5


# -- the scenario form -----------------------------------------------------------------

SCENARIO = fcc_shear("0.80", (0.45, 0.55), 0.05, "harmonic")


def run_json(tmp_path, capsys, text):
    from mwsim.cli import main

    (tmp_path / "s.toml").write_text(text)
    code = main(["run", str(tmp_path / "s.toml"), "-o", str(tmp_path / "t.h5"), "--json",
                 "--quiet"])
    out = capsys.readouterr()
    return code, (json.loads(out.out) if code == 0 else out.err)


def test_run_json_states_frames_and_summary(tmp_path, capsys):
    from mwsim.io.h5md import frame_box, read_frame

    code, out = run_json(tmp_path, capsys, SCENARIO)
    assert code == 0
    assert set(out["shear"]) == {"yield_stress", "peak_stress", "peak_strain", "events"}
    strains = [s["strain"] for s in out["states"]]
    assert strains == pytest.approx([0.45, 0.5, 0.55])
    Lx = lat.cell_edge(PHI, "fcc")
    for i, state in enumerate(out["states"]):
        ref, z = fcc_lattice_sum(PHI, state["strain"])
        assert np.allclose(state["stress"], ref, atol=1e-9 * np.abs(ref).max())
        assert state["pressure"] == pytest.approx(-np.trace(ref) / 3, rel=1e-9)
        assert state["z"] == z
        box = frame_box(read_frame(str(tmp_path / "t.h5"), i))
        assert box.tilt[0] == pytest.approx(wrapped_tilt(state["strain"], Lx, Lx), abs=1e-12)
        assert box.lengths == pytest.approx([Lx] * 3)
    assert out["shear"]["yield_stress"] == pytest.approx(
        np.mean([s["stress"][0][1] for s in out["states"][1:]]))


def test_movie_of_a_sheared_run_draws_each_states_box(tmp_path, capsys):
    """`mwsim render --movie` of a shear trajectory: every movie frame is drawn in its own
    state's box (the view's box matrix is the frame's tilted box, and it changes with the
    strain), so the movie shows the box deforming."""
    pytest.importorskip("pyvista")
    from mwsim.cli import main
    from mwsim.io.h5md import frame_box, read_frame
    from mwsim.views.scene import load_frame

    code, out = run_json(tmp_path, capsys, SCENARIO)
    assert code == 0
    path = str(tmp_path / "t.h5")
    tilts = []
    for i in range(len(out["states"])):
        view = load_frame(path, i)
        np.testing.assert_array_equal(view.box_matrix, frame_box(read_frame(path, i)).edges)
        tilts.append(view.box_matrix[1, 0])
    assert len(set(tilts)) == len(tilts)            # the box deforms from state to state
    movie = tmp_path / "shear.mp4"
    assert main(["render", path, "--movie", str(movie), "--size", "160x120"]) == 0
    assert movie.stat().st_size > 0
    assert f"({len(tilts)} frames)" in capsys.readouterr().out


@pytest.mark.parametrize("old, new, named", [
    ("step = 0.05", "step = 0.0", "[protocol] step = 0.0: must be > 0"),
    ("step = 0.05", "step = -0.05", "[protocol] step = -0.05: must be > 0"),
    ("strain = [0.45, 0.55]\n", "", "[protocol] strain: is required for kind = 'shear'"),
    ("strain = [0.45, 0.55]", "strain = [0.5, 0.5]", "[protocol] strain = [0.5, 0.5]: must be"),
    ("gas_fraction = [0.80]", "gas_fraction = [0.80, 0.82]",
     "[protocol] gas_fraction = [0.8, 0.82]: kind = 'shear' shears at one gas fraction"),
    ('kind = "periodic"\n[lattice]\ntype = "fcc"\ncells = [1, 1, 1]',
     'kind = "monolayer"\n[lattice]\ntype = "square"\ncells = [2, 2]\n[plates]\ngap = 2.0',
     "[protocol] kind = 'shear': needs a box periodic along x, y and z"),
    ('kind = "shear"\ngas_fraction = [0.80]', 'kind = "compress"\ngas_fraction = [0.78, 0.80]',
     "[protocol] strain = [0.45, 0.55]: is only used by kind = 'shear'"),
])
def test_bad_shear_input_exits_2_naming_table_key_value(tmp_path, capsys, old, new, named):
    assert old in SCENARIO
    code, err = run_json(tmp_path, capsys, SCENARIO.replace(old, new))
    assert code == 2
    assert named in err


def test_bad_python_input():
    from mwsim.scenes.builders import plates_lattice

    with pytest.raises(InputError, match="periodic along x, y and z"):
        shear(plates_lattice((2, 2)), "harmonic", strain=(0, 0.1), step=0.01)
    for bad in (0.0, -1e-3, math.nan, math.inf):
        with pytest.raises(InputError, match="step"):
            strain_steps((0.0, 1.0), bad)
    with pytest.raises(InputError, match="strain"):
        strain_steps((0.0,), 0.1)
    assert strain_steps((0.0, -0.25), 0.1) == pytest.approx([0.0, -0.1, -0.2, -0.25])
