"""Relaxation (mwsim.engine.relax): closed forms, unit cell, invariances, pairwise FD, edge cases."""

import math
import warnings

import numpy as np
import pytest
from scipy.special import lambertw

from mwsim.engine.relax import ForceField, relax
from mwsim.engine.state import Scene
from mwsim.errors import InputError, ValidityWarning
from mwsim.geometry import find_contacts, plates
from mwsim.scenes.builders import capillary_train, random_packing, single_bubble
from balance import assert_each_bubble_balanced, require_two_threads


def s_plates(f):
    return f / (4 * math.pi) * math.log(f / (8 * math.pi))


@pytest.mark.parametrize("model", ["morse-witten", "harmonic"])
def test_bubble_between_plates_centres_and_obeys_closed_form(model):
    sc = single_bubble("plates", (1, 1, 0.95), offset=(0.3, -0.2, 0.03))
    r = relax(sc, model)
    assert r.converged and r.residual < 1e-10
    assert r.positions[0, 2] == pytest.approx(0.0, abs=1e-9)          # centre in the middle
    assert np.allclose(r.positions[0, :2], [0.3, -0.2])                # free to slide
    F = r.contacts.force
    assert len(F) == 2 and F[0] == pytest.approx(F[1], abs=2e-10)
    if model == "morse-witten":
        assert s_plates(F[0]) == pytest.approx(-0.05, abs=1e-10)       # x = (f/4π) ln(f/8π)
        assert np.allclose(r.contacts.x_a, -0.05, atol=1e-10)
    else:
        from mwsim.models.pairwise_law import HARMONIC_K        # the default k
        assert F[0] == pytest.approx(HARMONIC_K * 0.05, abs=2e-10)      # F = (k/σ)(1 − d/σ)


def test_bubble_in_cube_and_cuboid():
    r = relax(single_bubble("cube", (0.93, 0.93, 0.93), offset=(0.02, -0.03, 0.01)), "mw")
    assert r.converged and np.allclose(r.positions, 0, atol=1e-9)
    f = r.contacts.force
    assert np.ptp(f) < 1e-9
    assert f[0] / (4 * math.pi) * math.log(math.e ** 2 * f[0] / (8 * math.pi)) == pytest.approx(-0.07, abs=1e-10)
    h = np.array([0.97, 0.94, 0.91])
    r = relax(single_bubble("cuboid", h, offset=(0.01, 0.02, -0.02)), "mw")
    assert r.converged and np.allclose(r.positions, 0, atol=1e-9)
    fk = {}
    for name, F in zip(r.contacts.wall_name, r.contacts.force):
        fk.setdefault(name[1], []).append(F)
    f = np.array([np.mean(fk[a]) for a in "xyz"])
    pred = f / (4 * math.pi) * np.log(f / (8 * math.pi)) + (f.sum() - f) / (4 * math.pi)
    assert np.allclose(pred, h - 1, atol=1e-10)


def lambert_unit_cell(f_B, c):
    """Eqs. XCf3 and XBF4 (Bo → 0 capillary) written out with scipy's W₋₁."""
    x_C = c - 1.0
    q = 4 * math.pi * x_C - f_B
    f_C = q / lambertw(q * math.e / (8 * math.pi), -1).real
    x_B = f_B / (4 * math.pi) * math.log(f_B / (8 * math.pi)) + f_C / (2 * math.pi)
    return f_C, 1.0 + x_B


@pytest.mark.parametrize("c, forces", [(0.83, (0.02, 0.2, 0.5)), (0.91, (0.01, 0.2, 0.5, 0.9)),
                                       (0.97, (0.05, 0.5, 0.95))])
def test_capillary_unit_cell_lambert_w(c, forces):
    """One bubble, periodic along z (self-image contact) in 4 walls: the closed form to 1e-8
    over f_B < 1 (below the validity limit, f_B* ≈ 0.66 at W_C/2R0 = 0.83)."""
    for f_B in forces:
        f_C, half = lambert_unit_cell(f_B, c)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ValidityWarning)
            r = relax(capillary_train(1, c, 90.0, 0.0, period=2 * half), "mw")
        assert r.converged
        pair = r.contacts.b >= 0
        assert r.contacts.a[pair][0] == r.contacts.b[pair][0] == 0     # its own image
        assert r.contacts.force[pair][0] == pytest.approx(f_B, abs=1e-8)
        assert np.allclose(r.contacts.force[~pair], f_C, atol=1e-8)
        assert r.axial_length[0] / 2 == pytest.approx(half, abs=1e-10)


def test_unit_cell_above_validity_warns():
    f_C, half = lambert_unit_cell(1.1, 0.91)
    with pytest.warns(ValidityWarning):
        r = relax(capillary_train(1, 0.91, period=2 * half), "mw")
    assert r.validity.n_above >= 1 and r.validity.worst == pytest.approx(1.1, abs=1e-8)
    assert r.validity.n_above == int(np.count_nonzero(r.contacts.force > 1.0))


def test_single_free_bubble_and_rattler():
    """N = 1 without contacts: converged at once, zero energy, no NaN anywhere."""
    r = relax(Scene(np.zeros((1, 3))), "mw")
    assert r.converged and r.iterations == 0 and len(r.contacts) == 0
    assert r.energy == 0.0 and r.pressure is None
    # two bubbles stacked between plates, plus a far rattler
    gap = 4 * 0.96
    pos = np.array([[0, 0, 1.0], [0, 0, 2.9], [8.0, 0, 1.9]])
    sc = Scene(pos, 1.0, walls=plates(gap, 0.0))
    r = relax(sc, "mw")
    assert r.converged
    assert len(r.contacts.of_bubble(2)) == 0 and r.bubble_energy[2] == 0.0
    assert np.allclose(r.positions[2], pos[2])
    F = r.contacts.force
    assert np.ptp(F) < 1e-9                                  # wall–bubble–bubble–wall chain
    assert s_plates(F[0]) == pytest.approx(-0.04, abs=1e-10)
    assert r.positions[1, 2] - r.positions[0, 2] == pytest.approx(2 * 0.96, abs=1e-9)
    for arr in (r.positions, r.contacts.x_a, r.contacts.x_b, r.bubble_energy, r.residual_history):
        assert np.all(np.isfinite(arr))


@pytest.fixture(scope="module")
def packing():
    return random_packing(300, 0.72, 0.1, seed=7)     # N ≈ 300


@pytest.mark.parametrize("model", ["morse-witten", "harmonic", "two-body", "hertz"])
def test_polydisperse_packing_converges(packing, model):
    r = relax(packing, model, method="newton")
    assert r.converged and r.residual < 1e-10, r.reason
    assert np.all(np.isfinite(r.residual_history))
    assert_each_bubble_balanced(r, packing)
    if model == "morse-witten":
        assert r.validity.ok


@pytest.mark.parametrize("method", ["fire", "lbfgs"])
def test_a_converged_packing_relaxed_again_takes_no_step(method):
    """A start at equilibrium is recognised as one: the first evaluation, solved to the
    loose tolerance FIRE_INNER_TOL_MAX (no residual yet to scale it by), is refined at the
    tolerance its residual asks for, so relaxing a converged MW packing again stops at
    once, where it is, instead of stepping on forces the loose solve left ~1e-5 off."""
    from mwsim.engine import relax as relax_module

    sc = random_packing(30, 0.74, 0.1, seed=4)
    r1 = relax(sc, "mw", method="lbfgs", warn=False)
    assert r1.converged
    again = Scene(r1.positions, sc.radii, box=sc.box, r0=sc.r0)
    ff = ForceField(again, "mw", adaptive_inner=True)
    ev = ff.evaluate(again.positions)
    assert ev.residual < 1e-10 and ff.n_evaluations > 1           # refined, not loose
    assert ff.last_inner_tol < relax_module.FIRE_INNER_TOL_MAX
    r2 = relax(again, "mw", method=method, warn=False)
    assert r2.converged and r2.iterations == 0 and r2.residual < 1e-10
    assert np.array_equal(r2.positions, r1.positions)
    # far from equilibrium the first evaluation is not refined (one solve, loose tolerance)
    far = ForceField(sc, "mw", adaptive_inner=True)
    far.evaluate(sc.positions)
    assert far.n_evaluations == 1 and far.last_inner_tol == relax_module.FIRE_INNER_TOL_MAX


def test_bubble_order_does_not_matter():
    sc = random_packing(30, 0.74, 0.1, seed=4)
    r1 = relax(sc, "mw", method="newton")
    order = np.random.default_rng(3).permutation(sc.n_bubbles)
    r2 = relax(sc.permuted(order), "mw", method="newton")
    # the same packing up to a rigid translation (periodic box: the path may differ)
    d = r2.positions - r1.positions[order]
    assert np.allclose(d, d.mean(axis=0), atol=1e-8)
    assert np.allclose(np.sort(r1.contacts.force), np.sort(r2.contacts.force), atol=1e-9)
    assert r1.energy == pytest.approx(r2.energy, rel=1e-10)


def test_neighbour_list_matches_brute_force():
    sc = random_packing(300, 0.70, 0.1, seed=5)
    for model in ("morse-witten", "harmonic"):
        evs = [ForceField(sc, model, neighbours=m).evaluate(sc.positions) for m in ("cells", "brute")]
        assert evs[0].contacts.keys() and sorted(evs[0].contacts.keys()) == sorted(evs[1].contacts.keys())
        assert np.allclose(evs[0].net, evs[1].net, atol=1e-11)
        assert evs[0].energy == pytest.approx(evs[1].energy, rel=1e-12)
    # and the per-step contact kernel agrees with mwsim.geometry.find_contacts
    ff = ForceField(sc, "harmonic")
    cs = ff._find(sc.positions, 0.0)
    ref = find_contacts(sc.positions, sc.radii, sc.box, margin=0.0)
    assert sorted(cs.keys()) == sorted(ref.keys())
    # ... in compact dtypes (int32 indices, int8 shifts: it lives through the inner solve),
    # while a result's contact table is int64 as find_contacts'
    assert cs.a.dtype == cs.b.dtype == cs.wall.dtype == np.int32 and cs.shift.dtype == np.int8
    table = relax(sc, "harmonic", max_steps=1, warn=False).contacts
    assert table.a.dtype == table.b.dtype == table.wall.dtype == table.shift.dtype == np.int64


def test_contact_table_is_the_same_for_any_thread_count():
    """The per-step table is built in parallel over fixed blocks of candidates: row for
    row and bit for bit the table of one thread, walls after the pairs, and the first
    pair with coincident centres is the one named, whichever block finds it."""
    import numba

    from mwsim.engine import forcefield as F
    from mwsim.geometry import Box
    from mwsim.geometry import contact_table as R

    base = random_packing(300, 0.70, 0.1, seed=5)
    box = Box(np.array([base.box.lengths[0], base.box.lengths[1], 0.0]), (True, True, False))
    lo = base.positions[:, 2].min() - 0.8
    sc = Scene(base.positions, base.radii, box=box, walls=plates(
        base.positions[:, 2].max() + 0.8 - lo, z0=lo))
    ff = ForceField(sc, "morse-witten")
    ff.evaluate(sc.positions)                        # candidates and the MW reach
    pi, pj, sh = ff.nl.candidates
    args = [sc.positions, sc.radii, np.ascontiguousarray(pi), np.ascontiguousarray(pj),
            np.ascontiguousarray(sh), np.ascontiguousarray(box.lengths, np.float64),
            ff._wpts, ff._wnrm, float(ff.margin), ff._reach, F._SRC32]
    old = numba.get_num_threads()
    try:
        tables = []
        for threads in (1, require_two_threads()):
            numba.set_num_threads(threads)
            tables.append(R._contacts_kernel(*args))
        # two bubbles moved onto others, in different blocks of candidates
        pos = sc.positions.copy()
        c1, c2 = 3, len(pi) - 2
        pos[pj[c1]] = pos[pi[c1]] - sh[c1] * box.lengths
        pos[pj[c2]] = pos[pi[c2]] - sh[c2] * box.lengths
        args[0] = pos
        coincident = R._contacts_kernel(*args)[7]
    finally:
        numba.set_num_threads(old)
    one, two = tables
    assert np.count_nonzero(one[2] >= 0) > 0 and np.count_nonzero(one[2] < 0) > 1000
    assert np.all(np.diff(one[8][one[2] < 0]) > 0)       # pairs in candidate order
    for x, y in zip(one, two):
        assert np.array_equal(x, y) if isinstance(x, np.ndarray) else x == y
    assert coincident == c1


@pytest.mark.parametrize("model", ["harmonic", "hertz", "two-body"])
def test_pairwise_force_is_minus_energy_gradient(model):
    sc = random_packing(20, 0.75, 0.15, seed=2, relax_pairwise=False)
    ff = ForceField(sc, model)
    x0 = sc.positions
    net = ff.evaluate(x0).net
    h = 1e-6
    for i in range(0, 20, 3):
        for k in range(3):
            xp, xm = x0.copy(), x0.copy()
            xp[i, k] += h
            xm[i, k] -= h
            g = (ff.evaluate(xp).energy - ff.evaluate(xm).energy) / (2 * h)
            assert net[i, k] == pytest.approx(-g, rel=1e-6, abs=1e-8)


def test_contacts_open_and_close_without_nan():
    """A harmonic packing relaxed under MW: contacts appear and vanish on the way."""
    sc = random_packing(40, 0.72, 0.1, seed=11)
    residuals = []

    def observer(step, positions, residual):
        residuals.append(residual)

    r = relax(sc, "mw", observer=observer, every=5)
    assert r.converged
    assert np.all(np.isfinite(r.residual_history)) and np.all(np.isfinite(residuals))
    start = ForceField(sc, "mw").evaluate(sc.positions)
    k0 = set(start.contacts.subset(start.forces > 0).keys())
    k1 = {(int(a), int(b), *map(int, s), int(w)) for a, b, s, w in
          zip(r.contacts.a, r.contacts.b, r.contacts.shift, r.contacts.wall)}
    assert k0 - k1 or k1 - k0                                # the contact network changed
    assert len(residuals) > 2                               # the observer hook ran


def test_non_convergence_is_explicit():
    r = relax(random_packing(40, 0.72, 0.1, seed=11), "mw", max_steps=3)
    assert not r.converged and "max_steps" in r.reason and r.iterations == 3
    assert np.isfinite(r.residual) and r.residual > 1e-10


def test_bad_input_is_named():
    sc = single_bubble("plates", (1, 1, 0.95))
    with pytest.raises(InputError, match="model"):
        relax(sc, "lennard-jones")
    with pytest.raises(InputError, match="force_tol"):
        relax(sc, force_tol=-1.0)
    with pytest.raises(InputError, match="method"):
        relax(sc, method="bfgs")
    with pytest.raises(InputError, match="bond"):
        Scene(np.zeros((1, 3)), bond=-0.1)
    with pytest.raises(InputError):
        Scene(np.zeros((2, 3)), radii=[1.0, -1.0])


def test_two_body_prerelax_then_morse_witten_reaches_mw_equilibrium():
    """relax(..., prerelax="two-body"): the two-body stage ends below PRERELAX_TOL, and the
    MW stage from its positions ends in MW force balance to force_tol (checked by a fresh
    evaluation); the stage is reported, and bad combinations are named."""
    from mwsim.engine import relax as relax_module
    from mwsim.engine.fire import FireState

    sc = random_packing(60, 0.72, 0.1, seed=3)
    r = relax(sc, "mw", method="lbfgs", prerelax="two-body", warn=False)
    pre = r.info["prerelax"]
    assert pre["model"] == "two-body" and pre["converged"] and pre["steps"] > 0
    assert pre["residual"] < relax_module.PRERELAX_TOL
    assert r.converged and r.residual < 1e-10
    ev = ForceField(sc, "mw").evaluate(r.positions)
    assert ev.residual < 1e-10
    # the stage (fused pairwise forces) ends in two-body force balance by relax's own
    # pairwise evaluation (contact table), a separate code path
    x, info = relax_module._prerelax(sc, "morse-witten", "two-body", 100_000, "auto", None)
    assert info["steps"] == pre["steps"] and info["converged"]
    end = ForceField(sc, "two-body").evaluate(x).residual
    start = ForceField(sc, "two-body").evaluate(sc.positions).residual
    assert end < 1.001 * relax_module.PRERELAX_TOL and start > 10 * relax_module.PRERELAX_TOL
    for model, bad, match in (("mw", "mw", "prerelax must be"), ("mw", "lattice", "unknown model"),
                              ("two-body", "two-body", "model itself")):
        with pytest.raises(InputError, match=match):
            relax(sc, model, method="lbfgs", prerelax=bad)
    with pytest.raises(InputError, match="fire_state"):
        relax(sc, "mw", prerelax="two-body", fire_state=FireState.start(sc.positions))


def test_prerelax_stage_goes_on_with_fire_when_lbfgs_stops_short(monkeypatch):
    """A stage whose L-BFGS stops unconverged (here cut off after 20 steps, as a stall
    would) is finished by the fused FIRE from where it stopped, to PRERELAX_TOL in two-body
    force balance by relax's own evaluation; its steps count both parts."""
    from mwsim.engine import lbfgs as lbfgs_module
    from mwsim.engine import relax as relax_module

    calls = []
    real = lbfgs_module.lbfgs_relax

    def cut_short(*args, **kw):
        kw["max_steps"] = 20
        calls.append(real(*args, **kw))
        return calls[-1]

    monkeypatch.setattr(lbfgs_module, "lbfgs_relax", cut_short)
    sc = random_packing(60, 0.72, 0.1, seed=3)
    x, info = relax_module._prerelax(sc, "morse-witten", "two-body", 100_000, "auto", None)
    assert len(calls) == 1 and not calls[0].converged and calls[0].steps == 20
    assert info["converged"] and info["residual"] < relax_module.PRERELAX_TOL
    assert info["steps"] > 20
    assert ForceField(sc, "two-body").evaluate(x).residual < 1.001 * relax_module.PRERELAX_TOL


def test_prerelax_relaxes_mw_from_a_random_start():
    """A uniform random start (the yardstick's, φ = 0.70) is far outside MW validity;
    with a two-body stage first, MW relaxes it to force balance in one call."""
    from mwsim.bench.yardstick import yardstick_packing

    pos, rad, box = yardstick_packing(150, 5)
    sc = Scene(pos, rad, box=box, r0=1.0)
    r = relax(sc, "mw", method="lbfgs", prerelax="two-body", warn=False, max_steps=20_000)
    assert r.converged and r.residual < 1e-10 and r.info["prerelax"]["converged"]
    assert np.all(np.isfinite(r.contacts.force)) and r.validity.worst < 1.0
