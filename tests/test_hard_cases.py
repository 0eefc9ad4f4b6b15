"""Hard cases of the engine (docs/engine.md): each against a closed form, Appendix A, statics
or symmetry, under morse-witten and, where meaningful, the pairwise laws.

Two groups:

* must converge to force_tol, never NaN: contacts at onset (f → 0), strong confinement
  (W_C/2R0 = 0.83), rattlers, the free lower pole of a train's bottom bubble, contacts that
  appear and vanish repeatedly, N = 1 and N = 2, Bo from 0 to 0.5 where a solution exists,
  radii in a ratio of 3;
* must stop with a message naming the bubble and the reason: forces past the point where
  the model has a solution, nearly parallel contacts on one bubble, input that makes no
  geometric sense — through ``mwsim.relax`` and through ``mwsim run`` on a scenario file.

Units: lengths R0, forces γR0 (f = F/R_b per side), Bo = Δρ g R0²/γ.
"""

import json
import math
import warnings
from collections import Counter

import numpy as np
import pytest
from scipy.optimize import brentq

from mwsim.cli import main as cli_main
from mwsim.engine.relax import relax
from mwsim.models import get_law
from mwsim.engine.state import Scene
from mwsim.errors import ContactGeometryError, InputError, ModelValidityError, ValidityWarning
from mwsim.geometry import Box, Wall, Walls, plates
from mwsim.models import morse_witten as mw
from mwsim.models.pairwise import PairwiseLaw
from mwsim.scenes.builders import capillary_train, periodic_lattice, random_packing, single_bubble
from mwsim.theory import appendix_a, capillary, lattices
from balance import assert_each_bubble_balanced

PAIRWISE = ["two-body", "harmonic", "hertz"]
C = 0.91                                   # W_C/2R0 of the paper's trains
F_PLATES_TURN = 8 * math.pi * math.exp(-8 / 3)   # plates: s'(f) + G(π) = 0, the tilt mode


# ---------------------------------------------------------------------------
# independent references
# ---------------------------------------------------------------------------

def plates_x(f):
    """Two antipodal equal contacts: x = s(f) − G(π) f = (f/4π) ln(f/8π) (eq. interactionlaw)."""
    return f / (4 * math.pi) * math.log(f / (8 * math.pi))


def plates_force(x):
    """Loading-branch root of plates_x(f) = x (x < 0), to relative round-off."""
    return brentq(lambda f: plates_x(f) - x, 1e-300, 8 * math.pi / math.e, xtol=1e-300,
                  rtol=1e-15, maxiter=500)


def sides(res, b):
    """(directions from b, f, x) of bubble b's loaded contacts in a RelaxResult."""
    t = res.contacts
    dirs, fs, xs = [], [], []
    for c in t.of_bubble(b):
        if t.a[c] == b:
            dirs.append(t.normal[c])
            fs.append(t.f_a[c])
            xs.append(t.x_a[c])
        if t.b[c] == b:
            dirs.append(-t.normal[c])
            fs.append(t.f_b[c])
            xs.append(t.x_b[c])
    return np.array(dirs).reshape(-1, 3), np.array(fs), np.array(xs)


def assert_mw_physics(res, atol_x=1e-9):
    """Every bubble obeys eq. interactionlaw on its loaded contacts (one-bubble API, not
    the engine), every film is flat (R_a x_a + R_b x_b = δ), forces ≥ 0, nothing NaN."""
    t = res.contacts
    for arr in (res.positions, t.force, t.x_a, t.x_b, res.bubble_energy, res.residual_history):
        assert np.all(np.isfinite(arr))
    assert np.all(t.force > 0)
    R = res.radii
    rb = np.where(t.b >= 0, R[np.maximum(t.b, 0)], 0.0)
    np.testing.assert_allclose(R[t.a] * t.x_a + rb * t.x_b, t.gap, atol=1e-10)
    for b in range(res.positions.shape[0]):
        n, f, x = sides(res, b)
        if len(f):
            np.testing.assert_allclose(mw.displacements(n, f), x, atol=atol_x)


def free_pole(dirs, f, sign):
    """r(±ẑ)/R = 1 − Σ_j G(θ_j) f_j, the free surface of a bubble of radius 1 (eq. green)."""
    return 1.0 - sum(mw.green(math.acos(max(-1.0, min(1.0, sign * u[2])))) * fj
                     for u, fj in zip(dirs, f))


def appendix_a_bubble(res, n):
    """Forces of bubble n (0 = bottom) by obstacle: 'top' (neighbour or cap), 'bottom', walls."""
    t = res.contacts
    d = {"bottom": 0.0, "top": 0.0}
    for c in t.of_bubble(n):
        if t.wall_name[c]:
            d["top" if t.wall_name[c] == "cap" else t.wall_name[c]] = t.f_a[c]
        else:
            other = t.b[c] if t.a[c] == n else t.a[c]
            d["top" if other > n else "bottom"] = t.f_a[c]
    return d


def cli_run(tmp_path, capsys, text, csv=None):
    """``mwsim run FILE --json`` on a scenario written to tmp_path: (exit code, json|None, err)."""
    path = tmp_path / "scene.toml"
    path.write_text(text)
    if csv is not None:
        (tmp_path / "bubbles.csv").write_text(csv)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rc = cli_main(["run", str(path), "--json", "--quiet"])
    out = capsys.readouterr()
    return rc, (json.loads(out.out) if out.out.strip() else None), out.err


TRAIN_TOML = """
[scene]
kind = "capillary_train"
[bubbles]
count = {count}
[capillary]
confinement = 0.91
tilt_deg = 90.0
[gravity]
bond = {bond}
[solver]
method = "newton"
"""


WALLS_TOML = """
[scene]
kind = "custom"
[bubbles]
file = "bubbles.csv"
[[walls]]
name = "floor"
point = [0.0, 0.0, {floor}]
normal = [0.0, 0.0, 1.0]
[[walls]]
name = "ceiling"
point = [0.0, 0.0, {ceiling}]
normal = [0.0, 0.0, -1.0]
"""


# ---------------------------------------------------------------------------
# contacts at onset: f → 0 (s'(0) = −∞)
# ---------------------------------------------------------------------------

@pytest.mark.parametrize("model", ["morse-witten"] + PAIRWISE)
def test_plates_at_onset_x_minus_1e8(model):
    """Plates at x = −1e-8: a contact opens and closes at F ~ 1e-9 (MW) or 1e-12 (Hertz).
    The bubble starts off-centre with one wall OPEN (gap +5e-9): that contact must appear
    at f → 0. force_tol is set 1e-5 below the force itself so the test can fail."""
    x = -1e-8
    h = 1.0 + x
    if model == "morse-witten":
        F = plates_force(x)
    else:
        F = float(PairwiseLaw(model).evaluate(np.array([h]), np.array([1.0]), np.array([1.0]))[0][0])
    sc = single_bubble("plates", (1, 1, h), offset=(0, 0, 1.5e-8))
    assert sc.walls.distances(sc.positions)[0].max() > 1.0      # the bottom wall starts open
    law = get_law(model, k=1.0) if model in ("harmonic", "hertz") else model   # PairwiseLaw's k
    r = relax(sc, law, method="newton", force_tol=1e-5 * F)
    assert r.converged, r.reason
    assert len(r.contacts) == 2
    np.testing.assert_allclose(r.contacts.force, F, rtol=1e-4)
    assert abs(r.positions[0, 2]) < 1e-3 * abs(x)               # centred by symmetry
    assert np.all(np.isfinite(r.residual_history))
    # and the default force_tol (1e-10) converges at once, without NaN
    r10 = relax(sc, model)
    assert r10.converged and np.all(np.isfinite(r10.contacts.x_a))


def test_vertical_train_with_tiny_bond_matches_appendix_a():
    """Bo = 1e-8: neighbour films carry f = n (4π/3) Bo ~ 4e-8, at onset."""
    Bo, count = 1e-8, 5
    r = relax(capillary_train(count, C, 90.0, Bo), "mw", method="newton", force_tol=1e-14)
    assert r.converged, r.reason
    unit = 4 * math.pi / 3 * Bo
    for n in range(count):
        sol = appendix_a.solve_train_bubble(n + 1, C, Bo, 90.0)
        d = appendix_a_bubble(r, n)
        assert d["top"] == pytest.approx((n + 1) * unit, rel=1e-6)
        assert d["bottom"] == pytest.approx(n * unit, rel=1e-6, abs=1e-300)
        assert d["+x"] == pytest.approx(sol.f_Cv, rel=1e-9)
        assert r.axial_length[n] / 2 == pytest.approx(sol.L_B_over_2R0, abs=1e-12)
    assert_mw_physics(r)


# ---------------------------------------------------------------------------
# strong confinement W_C/2R0 = 0.83 (wall forces near 1), N = 1 and N = 2
# ---------------------------------------------------------------------------

def test_isolated_bubble_at_083_is_the_lambert_w_closed_form():
    """N = 1, W_C/2R0 = 0.83, no cap, no gravity: both poles free, eq. aspectratio."""
    r = relax(capillary_train(1, 0.83, 90.0, 0.0, end_cap=False), "mw", method="newton")
    assert r.converged and len(r.contacts) == 4
    assert r.axial_length[0] / 2 == pytest.approx(capillary.isolated_length(0.83), abs=1e-12)
    # four equal wall forces, one opposite (θ = π) and two at right angles (θ = π/2):
    # x_C = s(f) − G(π) f − 2 G(π/2) f (eq. interactionlaw)
    f = r.contacts.f_a
    np.testing.assert_allclose(f, f[0], rtol=1e-12)
    x_C = mw.s(f[0]) - (mw.green(math.pi) + 2 * mw.green(math.pi / 2)) * f[0]
    assert x_C == pytest.approx(0.83 - 1, abs=1e-12)
    assert 0.9 < f[0] < 1.0


@pytest.mark.parametrize("count,bond", [(2, 0.05), (4, 0.02)])
def test_train_at_083_inside_its_solvable_range(count, bond):
    """W_C/2R0 = 0.83 (f_B* ≈ 0.66): wall forces 1.0–1.2 > 1, so a ValidityWarning, and
    every bubble matches Appendix A; N = 2 included."""
    with pytest.warns(ValidityWarning):
        r = relax(capillary_train(count, 0.83, 90.0, bond), "mw", method="newton")
    assert r.converged, r.reason
    assert r.validity.n_above > 0 and r.validity.worst < 1.3
    for n in range(count):
        sol = appendix_a.solve_train_bubble(n + 1, 0.83, bond, 90.0, warn=False)
        assert sol.f_Bt < capillary.validity_limit(0.83)
        d = appendix_a_bubble(r, n)
        assert d["top"] == pytest.approx(sol.f_Bt, abs=1e-9)
        assert d["bottom"] == pytest.approx(sol.f_Bb, abs=1e-9)
        for w in ("+x", "-x", "+y", "-y"):
            assert d[w] == pytest.approx(sol.f_Cv, abs=1e-9)
        assert r.axial_length[n] / 2 == pytest.approx(sol.L_B_over_2R0, abs=1e-9)
    assert_mw_physics(r)


# ---------------------------------------------------------------------------
# Bo from 0 to 0.5 where a solution exists; the bottom bubble's free lower pole
# ---------------------------------------------------------------------------

BOND_CASES = [(0.0, 3), (1e-3, 5), (0.1, 3), (0.3, 1)]   # top force n(4π/3)Bo < f_B* ≈ 1.33


@pytest.mark.parametrize("bond,count", BOND_CASES)
def test_vertical_train_bond_sweep_matches_appendix_a(bond, count):
    """Each bubble against solve_train_bubble (forces, L_B); the bottom bubble (n = 1) has
    no contact below: its lower pole is the free surface R[1 − Σ G f]."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        r = relax(capillary_train(count, C, 90.0, bond), "mw", method="newton")
    above_1 = count * 4 * math.pi / 3 * bond > 1.0
    assert any(issubclass(w.category, ValidityWarning) for w in caught) == above_1
    assert r.converged and r.residual < 1e-10, r.reason
    for n in range(count):
        sol = appendix_a.solve_train_bubble(n + 1, C, bond, 90.0, warn=False)
        d = appendix_a_bubble(r, n)
        assert d["top"] == pytest.approx(sol.f_Bt, abs=1e-9)
        assert d["bottom"] == pytest.approx(sol.f_Bb, abs=1e-9)
        assert d["+y"] == pytest.approx(sol.f_Cv, abs=1e-9)
        assert r.axial_length[n] / 2 == pytest.approx(sol.L_B_over_2R0, abs=1e-9)
    # bottom bubble: nothing below it; its lower pole is the free surface
    # r(−ẑ) = R[1 − Σ_j G(θ_j) f_j] (eq. green), its upper end the contact plane R(1 + x)
    n0, f0, x0 = sides(r, 0)
    assert not np.any(n0[:, 2] < -0.5)
    lower = free_pole(n0, f0, -1.0)
    top = np.flatnonzero(n0[:, 2] > 0.9)
    upper = 1.0 + x0[top[0]] if top.size else free_pole(n0, f0, +1.0)   # Bo = 0: no load above
    assert r.axial_length[0] == pytest.approx(lower + upper, abs=1e-12)
    assert lower > 1.0                                   # the free pole bulges out
    assert_mw_physics(r)


@pytest.mark.parametrize("model", PAIRWISE)
def test_pairwise_vertical_train_obeys_statics_up_to_bond_half(model):
    """Any law: the film above bubble n carries (n + 1)(4π/3) Bo (axial statics), here at
    Bo = 0.5, where Morse-Witten has no solution but the pairwise laws do (harmonic and
    Hertz with k = 20 γR0²: their force at zero centre–wall distance must exceed the
    3 (4π/3) Bo = 6.3 γR0 on the cap)."""
    bond, count = 0.5, 3
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ValidityWarning)      # f > 1 (the MW bound)
        law = get_law(model) if model == "two-body" else get_law(model, k=20.0)
        r = relax(capillary_train(count, C, 90.0, bond), law, method="newton")
    assert r.converged, r.reason
    unit = 4 * math.pi / 3 * bond
    for n in range(count):
        d = appendix_a_bubble(r, n)
        assert d["top"] == pytest.approx((n + 1) * unit, rel=1e-10)
        assert d["bottom"] == pytest.approx(n * unit, rel=1e-10, abs=1e-12)
        assert d["+x"] == pytest.approx(d["-y"], rel=1e-10)
    assert np.all(np.isfinite(r.residual_history))


def test_harmonic_law_too_soft_to_hold_the_train_names_the_bubble():
    """Harmonic with k = 1: a wall pushes at most k/R = 1 γR0 (centre on the wall), less
    than the 6.3 γR0 the cap must take at Bo = 0.5: no equilibrium in front of the cap."""
    with pytest.raises(ModelValidityError, match=r"bubble \d: its centre .* wall 'cap'") as info:
        relax(capillary_train(3, C, 90.0, 0.5), get_law("harmonic", k=1.0), method="newton")
    assert info.value.bubble in (0, 1, 2)


def test_harmonic_law_too_soft_via_cli(tmp_path, capsys):
    text = TRAIN_TOML.format(count=3, bond=0.5) + '[model]\nname = "harmonic"\nk = 1.0\n'
    rc, js, _ = cli_run(tmp_path, capsys, text)
    assert rc == 1 and js["error"].startswith("ModelValidityError: bubble ")
    assert "wall 'cap'" in js["error"]


@pytest.mark.parametrize("model", ["morse-witten", "harmonic"])
def test_two_bubble_periodic_train_touches_its_neighbour_through_two_images(model):
    """N = 2 in a periodic capillary of period 2·L_B: each bubble touches the other above
    and, through the periodic image, below. It is the one-bubble unit cell twice over, so
    under MW the Lambert-W closed form (eqs. XCf2, XBF2) at f_B = 0.3; any model: the
    two films carry one force (symmetry)."""
    f_B = 0.3
    L = float(capillary.axial_length(f_B, C, warn=False))
    r = relax(capillary_train(2, C, period=2 * L), model, method="newton")
    assert r.converged, r.reason
    t = r.contacts
    films = np.flatnonzero(t.b >= 0)
    assert len(films) == 2 and sorted(abs(int(s[2])) for s in t.shift[films]) == [0, 1]
    np.testing.assert_allclose(t.force[films], t.force[films[0]], rtol=1e-12)
    if model == "morse-witten":
        np.testing.assert_allclose(t.force[films], f_B, rtol=1e-9)
        np.testing.assert_allclose(t.force[t.b < 0], capillary.wall_force(f_B, C), rtol=1e-9)
        np.testing.assert_allclose(r.axial_length / 2, L, rtol=1e-12)
        assert_mw_physics(r)


# ---------------------------------------------------------------------------
# rattlers
# ---------------------------------------------------------------------------

def _fcc_with_loose_bubble(offset_from_neighbour=None):
    """fcc, one cell (4 bubbles, φ = 0.80), plus a bubble of R = 0.2 in the octahedral void
    at the cell centre (radius a/2 − 1 ≈ 0.37); or, with ``offset_from_neighbour`` = d, at
    distance d from the void's neighbour (0, a/2, a/2) toward the void."""
    base = periodic_lattice("fcc", (1, 1, 1), 0.80)
    a = base.meta["cell_edge"]
    if offset_from_neighbour is None:
        loose = np.array([0.5 * a + 0.03, 0.5 * a - 0.02, 0.5 * a + 0.01])
    else:
        loose = np.array([offset_from_neighbour, 0.5 * a, 0.5 * a])
    sc = Scene(np.vstack([base.positions, loose]), np.append(base.radii, 0.2), box=base.box,
               coordination=base.coordination)
    return base, sc, a


@pytest.mark.parametrize("model", ["morse-witten", "harmonic"])
def test_rattler_in_a_crystal_neither_stalls_nor_changes_it(model):
    """No contact, zero energy, it does not move, and the crystal keeps its forces (the
    equal-force lattice law x(f) = s(f) − f ΣG under MW)."""
    base, sc, a = _fcc_with_loose_bubble()
    r = relax(sc, model, method="newton")
    ref = relax(base, model, method="newton")
    assert r.converged and ref.converged, r.reason
    assert len(r.contacts.of_bubble(4)) == 0 and r.bubble_energy[4] == 0.0
    np.testing.assert_allclose(r.positions[4], sc.positions[4], atol=1e-14)
    np.testing.assert_allclose(np.sort(r.contacts.force), np.sort(ref.contacts.force), rtol=1e-12)
    if model == "morse-witten":
        x = a / math.sqrt(8) - 1
        assert r.contacts.force == pytest.approx(lattices.force(x, "fcc"), rel=1e-9)
    assert np.all(np.isfinite(r.residual_history))


def test_rattler_pushed_out_of_an_overlap_releases_its_last_contact():
    """The loose bubble starts pressed into a crystal bubble (gap −0.01): the contact must
    unload (to below the tolerance: s'(0) = −∞ at the end) without stalling convergence;
    the crystal is back to its lattice law (up to a rigid translation)."""
    _, sc, a = _fcc_with_loose_bubble(1.0 + 0.2 - 0.01)
    for tol in (1e-10, 1e-13):
        r = relax(sc, "mw", method="newton", force_tol=tol)
        assert r.converged and r.residual < tol, r.reason
        # whatever load is left on the rattler is below the tolerance of its own balance
        left = r.contacts.force[r.contacts.of_bubble(4)]
        assert left.sum() < tol and abs(r.bubble_energy[4]) < tol
    crystal = np.setdiff1d(np.arange(len(r.contacts.force)), r.contacts.of_bubble(4))
    assert len(crystal) == 24
    assert r.contacts.force[crystal] == pytest.approx(
        lattices.force(a / math.sqrt(8) - 1, "fcc"), rel=1e-9)
    assert_mw_physics(r)


# ---------------------------------------------------------------------------
# radii in a ratio of 3; contacts appearing and vanishing repeatedly
# ---------------------------------------------------------------------------

def _chain(model, squeeze=0.08):
    """Wall – R = 0.5 – R = 1.5 – wall along z, the walls 2(0.5 + 1.5) − squeeze apart."""
    D = 2 * 0.5 + 2 * 1.5 - squeeze
    pos = np.array([[0.0, 0.0, 0.5], [0.0, 0.0, 1.0 + 1.5]])
    return D, relax(Scene(pos, [0.5, 1.5], walls=plates(D, 0.0)), model, method="newton")


def test_radius_ratio_3_chain_closed_form():
    """All three films carry one force F (statics); each bubble is a two-plate bubble,
    x_b = plates_x(F/R_b), and the lengths add up: D = Σ 2R_b(1 + x_b)."""
    D, r = _chain("mw")
    assert r.converged, r.reason
    F = brentq(lambda F: sum(2 * R * (1 + plates_x(F / R)) for R in (0.5, 1.5)) - D,
               1e-9, 1.0, xtol=1e-16)
    np.testing.assert_allclose(r.contacts.force, F, rtol=1e-9)
    assert r.positions[0, 2] == pytest.approx(0.5 * (1 + plates_x(F / 0.5)), abs=1e-10)
    assert_mw_physics(r)


@pytest.mark.parametrize("model", PAIRWISE)
def test_radius_ratio_3_chain_pairwise(model):
    _, r = _chain(model)
    assert r.converged, r.reason
    t = r.contacts
    np.testing.assert_allclose(t.force, t.force[0], rtol=1e-9)      # one force along a chain
    law = r.law.kernel_law()                                          # the k relax used
    sigma = np.where(t.b >= 0, 2.0, r.radii[t.a])
    rbar = np.where(t.b >= 0, 1.0, r.radii[t.a])
    F = law.evaluate(t.distance, sigma, rbar)[0]
    np.testing.assert_allclose(t.force, F, rtol=1e-12)


@pytest.fixture(scope="module")
def bidisperse():
    """30 bubbles, radii 0.5 and 1.5 (ratio 3), φ = 0.70, after the harmonic stage."""
    return random_packing(30, 0.70, bidisperse=(0.5, 1.5), seed=3)


def test_ratio_3_packing_with_contacts_flickering_under_mw(bidisperse):
    """Under MW the relaxation opens and closes the same contacts many times over (one of
    them more than 5 times); it still converges to 1e-10 and each bubble obeys the MW law."""
    appeared = Counter()
    last = {}

    def frames(step, state, ev, residual):
        keys = set(zip(ev.contacts.a[ev.forces > 0].tolist(), ev.contacts.b[ev.forces > 0].tolist(),
                       map(tuple, ev.contacts.shift[ev.forces > 0].tolist())))
        appeared.update(keys - last.get("keys", keys))
        last["keys"] = keys

    r = relax(bidisperse, "mw", method="fire", frame_observer=frames)
    assert r.converged and r.residual < 1e-10, r.reason
    assert appeared.most_common(1)[0][1] > 5
    assert_each_bubble_balanced(r, bidisperse)
    assert_mw_physics(r)


@pytest.mark.parametrize("model", PAIRWISE)
def test_ratio_3_packing_pairwise(bidisperse, model):
    r = relax(bidisperse, model, method="newton")
    assert r.converged and r.residual < 1e-10, r.reason
    assert_each_bubble_balanced(r, bidisperse)
    assert np.all(np.isfinite(r.residual_history))


# ---------------------------------------------------------------------------
# must stop, naming the bubble and the reason
# ---------------------------------------------------------------------------



@pytest.mark.parametrize("bond,count", [(0.1, 4), (0.5, 1)])
def test_vertical_train_past_f_b_star_names_the_top_bubble(bond, count, tmp_path, capsys):
    """Top force count·(4π/3)Bo = 1.68 and 2.09 > f_B* ≈ 1.33 at W_C/2R0 = 0.91: Appendix A
    has no stable solution, nor has the engine; the top bubble is named (relax and CLI)."""
    top = count - 1
    assert count * 4 * math.pi / 3 * bond > capillary.validity_limit(C)
    with pytest.raises(ModelValidityError):
        appendix_a.solve_train_bubble(count, C, bond, 90.0, warn=False)
    for method in ("fire", "newton", "lbfgs"):
        with pytest.raises(ModelValidityError, match=f"bubble {top}:") as info:
            relax(capillary_train(count, C, 90.0, bond), "mw", method=method)
        assert info.value.bubble == top and len(info.value.contacts) >= 5
    rc, js, _ = cli_run(tmp_path, capsys, TRAIN_TOML.format(count=count, bond=bond))
    assert rc == 1 and js["converged"] is False
    assert js["error"].startswith(f"ModelValidityError: bubble {top}:")


def test_plates_squeezed_past_the_tilt_mode_limit():
    """A bubble between plates is solvable while f < 8π e^(−8/3) ≈ 1.75 (there
    s'(f) + G(π) = 0: the mode loading one plate and unloading the other turns), i.e. for
    x above plates_x(1.75) ≈ −0.371. Just inside: the closed form; just outside and deeper
    (including x ≈ −0.7, where an inner iteration can creep to a saddle and stop with an
    anonymous ConvergenceError): ModelValidityError naming bubble 0."""
    x_lim = plates_x(F_PLATES_TURN)
    inside = x_lim + 0.002
    with pytest.warns(ValidityWarning):                      # f ≈ 1.73 > 1
        r = relax(single_bubble("plates", (1, 1, 1 + inside)), "mw", method="newton")
    assert r.converged
    np.testing.assert_allclose(r.contacts.force, plates_force(inside), rtol=1e-10)
    for x in (x_lim - 0.002, -0.5, -0.7, -0.72, -0.8):
        with pytest.raises(ModelValidityError, match="bubble 0:") as info:
            relax(single_bubble("plates", (1, 1, 1 + x)), "mw")
        assert info.value.bubble == 0 and info.value.contacts


def test_plates_squeezed_past_the_limit_via_cli(tmp_path, capsys):
    rc, js, _ = cli_run(tmp_path, capsys, WALLS_TOML.format(floor=-0.6, ceiling=0.6),
                        "x,y,z,radius\n0,0,0,1\n")
    assert rc == 1 and js["error"].startswith("ModelValidityError: bubble 0:")
    # just inside the limit the same file converges to the closed form
    h = 1 + plates_x(F_PLATES_TURN) + 0.002
    rc, js, _ = cli_run(tmp_path, capsys, WALLS_TOML.format(floor=-h, ceiling=h),
                        "x,y,z,radius\n0,0,0,1\n")
    assert rc == 0 and js["converged"]
    forces = [c["force"] for c in js["bubbles"][0]["contacts"]]
    np.testing.assert_allclose(forces, plates_force(h - 1), rtol=1e-9)


def test_fcc_past_its_turning_point_via_cli(tmp_path, capsys):
    """fcc at φ = 0.86 > 0.849 (f_t = 0.561): no solution; `mwsim run` exits 1 naming it."""
    x_t = lattices.displacement(lattices.turning_force("fcc"), "fcc")
    assert lattices.gas_fraction(x_t, "fcc") < 0.86
    with pytest.raises(ModelValidityError):
        lattices.force(lattices.x_from_gas_fraction(0.86, "fcc"), "fcc")
    text = """
[scene]
kind = "periodic"
[lattice]
type = "fcc"
cells = [1, 1, 1]
gas_fraction = 0.86
"""
    with pytest.raises(ModelValidityError) as info:
        relax(periodic_lattice("fcc", (1, 1, 1), 0.86), "mw")
    assert info.value.bubble in range(4) and len(info.value.contacts) == 12
    rc, js, _ = cli_run(tmp_path, capsys, text)
    assert rc == 1 and js["converged"] is False and js["bubbles"] == []
    assert "ModelValidityError: bubble " in js["error"] and "turning point" in js["error"]


def _parallel_scene():
    """A big bubble (R = 3) touched by two small ones (R = 0.3) that touch each other: their
    directions from the big centre are 10.4° apart (< 15°: G(θ) → ∞ as θ → 0)."""
    rs, Rb = 0.3, 3.0
    d = Rb + rs - 0.002
    half = math.asin(rs / d)
    pos = np.array([[0, 0, 0], [d * math.sin(half), 0, d * math.cos(half)],
                    [-d * math.sin(half), 0, d * math.cos(half)]])
    return pos, np.array([Rb, rs, rs]), 2 * math.degrees(half)


def test_nearly_parallel_contacts_name_the_bubble(tmp_path, capsys):
    pos, rad, angle = _parallel_scene()
    assert angle < mw.MIN_CONTACT_ANGLE_DEG
    with pytest.raises(ContactGeometryError, match="bubble 0:") as info:
        relax(Scene(pos, rad), "mw")
    assert info.value.bubble == 0 and info.value.angle_deg == pytest.approx(angle, abs=1e-2)
    # pairwise laws have no G(θ): the same scene relaxes (the small ones are pushed off)
    r = relax(Scene(pos, rad), "harmonic")
    assert r.converged and np.all(np.isfinite(r.positions))
    csv = "x,y,z,radius\n" + "\n".join(",".join(f"{v:.17g}" for v in (*p, R))
                                       for p, R in zip(pos, rad)) + "\n"
    text = '[scene]\nkind = "custom"\n[bubbles]\nfile = "bubbles.csv"\n'
    rc, js, _ = cli_run(tmp_path, capsys, text, csv)
    assert rc == 1 and js["error"].startswith("ContactGeometryError: bubble 0:")
    assert "apart" in js["error"]




def test_wedge_of_walls_5_degrees_apart_names_the_bubble():
    """A floor and a sloped wall 5° apart, both touched by one bubble: ContactGeometryError
    under MW; a pairwise law has no G(θ) and slides the bubble off the slope."""
    t = math.radians(5.0)
    walls = Walls((Wall("floor", [0, 0, 0], [0, 0, 1]),
                   Wall("slope", [0, 0, 0], [math.sin(t), 0, math.cos(t)]),
                   Wall("top", [0, 0, 1.95], [0, 0, -1])))
    sc = Scene(np.array([[0.0, 0.0, 0.975]]), walls=walls)
    with pytest.raises(ContactGeometryError, match="bubble 0: .* 5° apart") as info:
        relax(sc, "mw")
    assert info.value.bubble == 0
    r = relax(sc, get_law("harmonic", k=1.0))
    assert r.converged and sorted(r.contacts.wall_name) == ["floor", "top"]
    np.testing.assert_allclose(r.contacts.force, r.contacts.force[0], rtol=1e-9)


@pytest.mark.parametrize("z2", [0.0, -0.05])
def test_parallel_walls_facing_the_same_side_are_refused(z2, tmp_path, capsys):
    """A duplicated floor (or one hidden behind it) bounds nothing new, but a harmonic
    bubble touching both would feel the floor twice and be pushed up by double force (a
    silent wrong answer): an InputError naming both walls."""
    walls = Walls((Wall("floor", [0, 0, 0], [0, 0, 1]), Wall("floor2", [0, 0, z2], [0, 0, 1]),
                   Wall("top", [0, 0, 1.95], [0, 0, -1])))
    with pytest.raises(InputError, match="walls 'floor' and 'floor2' (coincide|are parallel)"):
        Scene(np.array([[0.0, 0.0, 0.975]]), walls=walls)
    text = WALLS_TOML.format(floor=0.0, ceiling=1.95) + (
        f'[[walls]]\nname = "floor2"\npoint = [0.0, 0.0, {z2}]\nnormal = [0.0, 0.0, 1.0]\n')
    rc, js, err = cli_run(tmp_path, capsys, text, "x,y,z,radius\n0,0,0.975,1\n")
    assert rc == 2 and "walls 'floor' and 'floor2'" in err
    assert "walls 'floor' and 'floor2'" in js["error"]          # --json: one error object


def test_walls_facing_away_are_refused(tmp_path, capsys):
    with pytest.raises(InputError, match="'floor' and 'ceiling' face away"):
        Scene(np.zeros((1, 3)), walls=Walls((Wall("floor", [0, 0, 1], [0, 0, 1]),
                                             Wall("ceiling", [0, 0, -1], [0, 0, -1]))))
    rc, js, err = cli_run(tmp_path, capsys, WALLS_TOML.format(floor=1.0, ceiling=-1.0),
                          "x,y,z,radius\n0,0,0,1\n")
    assert rc == 2 and "face away from each other" in js["error"]
    assert "walls 'floor' and 'ceiling' face away from each other" in err


def test_bubble_behind_a_wall_is_refused(tmp_path, capsys):
    with pytest.raises(InputError, match="bubble 1 .* wrong side of wall 'top'"):
        Scene(np.array([[0, 0, 1.0], [0, 0, 5.0]]), walls=plates(2.0, 0.0))
    rc, js, err = cli_run(tmp_path, capsys, WALLS_TOML.format(floor=0.0, ceiling=2.0),
                          "x,y,z,radius\n0,0,1,1\n0,0,5,1\n")
    assert rc == 2 and "wrong side of wall 'ceiling'" in js["error"]
    assert "bubble 1" in err and "wrong side of wall 'ceiling'" in err


@pytest.mark.parametrize("model", ["morse-witten", "harmonic"])
def test_coincident_centres_are_refused(model, tmp_path, capsys):
    """Two bubbles at one point have no contact direction. A contact kernel that skipped
    such pairs would let the scene "converge" with no contact at all."""
    for neighbours in ("brute", "cells"):
        with pytest.raises(InputError, match="bubbles 0 and 1 .* coincident centres"):
            relax(Scene(np.array([[0.0, 0, 0], [0.0, 0, 0], [5.0, 0, 0]])), model,
                  neighbours=neighbours)
    # and the same pair through a periodic image (bubble 1 one box length away)
    with pytest.raises(InputError, match="coincident centres"):
        relax(Scene(np.array([[1.0, 1, 1], [1.0, 1, 5]]), box=Box.periodic_cube(4.0)), model)
    text = f'[scene]\nkind = "custom"\n[bubbles]\nfile = "bubbles.csv"\n[model]\nname = "{model}"\n'
    rc, _, err = cli_run(tmp_path, capsys, text, "x,y,z,radius\n0,0,0,1\n0,0,0,1\n")
    assert rc == 2 and "coincident centres" in err


def test_free_bubble_under_buoyancy_has_no_equilibrium(tmp_path, capsys):
    """N = 1 with Bo > 0 and nothing above it: it rises for ever. Not converged, and the
    reason names the bubble and why (relax and CLI, a small step budget)."""
    r = relax(Scene(np.zeros((1, 3)), bond=0.1), "mw", max_steps=200)
    assert not r.converged
    assert r.residual == pytest.approx(4 * math.pi / 3 * 0.1, rel=1e-12)   # all buoyancy
    assert "bubble 0, which touches nothing" in r.reason
    text = ('[scene]\nkind = "custom"\n[bubbles]\nfile = "bubbles.csv"\n[gravity]\nbond = 0.1\n'
            '[solver]\nmax_steps = 200\n')
    rc, js, _ = cli_run(tmp_path, capsys, text, "x,y,z,radius\n0,0,0,1\n")
    assert rc == 1 and js["converged"] is False and "touches nothing" in js["reason"]
