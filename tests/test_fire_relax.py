"""FIRE: convergence, force = −∇E, per-bubble cap, fused = generic, explicit non-convergence,
bit-identical restarts."""

import numpy as np
import pytest

from mwsim.errors import ConvergenceError, InputError
from mwsim.engine.fire import FireParams, FireState, fire_relax
from mwsim.engine.fused_pairwise import (FusedPairwiseForces, fire_relax_pairwise,
                                         pairwise_force_fn)
from mwsim.geometry import Box, plates
from mwsim.models.pairwise import PairwiseLaw
from balance import require_two_threads


def bidisperse(n, phi=0.70, seed=0):
    rng = np.random.default_rng(seed)
    rad = np.where(np.arange(n) % 2 == 0, 0.5, 0.7)
    L = (np.sum(4 / 3 * np.pi * rad**3) / phi) ** (1 / 3)
    return rng.uniform(0, L, (n, 3)), rad, Box.periodic_cube(L)


def slab(n=80, seed=3):
    """Bubbles between plates, periodic in x and y, pushed up by a buoyancy-like body force."""
    rng = np.random.default_rng(seed)
    rad = rng.uniform(0.45, 0.65, n)
    L, gap = 4.0, 3.0
    pos = np.column_stack([rng.uniform(0, L, n), rng.uniform(0, L, n),
                           rng.uniform(0.7, gap - 0.7, n)])
    body = np.zeros((n, 3))
    body[:, 2] = 0.02 * rad**3
    return pos, rad, Box.from_lengths([L, L, 0]), plates(gap), body


def test_fire_finds_the_minimum_of_a_quadratic_well():
    rng = np.random.default_rng(1)
    x0 = rng.normal(size=(20, 3))
    k = rng.uniform(0.2, 3.0, size=(20, 3))
    res = fire_relax(lambda x: (-k * (x - x0), 0.5 * np.sum(k * (x - x0) ** 2)),
                     FireState.start(np.zeros((20, 3))), force_tol=1e-12)
    assert res.converged and res.residual < 1e-12
    assert np.max(np.abs(res.positions - x0)) < 1e-12 / k.min()
    assert res.energies[-1] < 1e-20 and len(res.history) == res.steps + 1


@pytest.mark.parametrize("name", ["harmonic", "hertz", "two-body"])
def test_pairwise_forces_are_minus_the_energy_gradient(name):
    pos, rad, box, walls, _ = slab(n=40)
    pos[:, 2] = np.clip(pos[:, 2], 0.3, 2.7)          # push some into the plates
    ff = pairwise_force_fn(rad, box, PairwiseLaw(name), walls, skin=0.5)
    F, _ = ff(pos)
    rng = np.random.default_rng(0)
    h = 1e-6
    for i in rng.choice(len(pos), 8, replace=False):
        for k in range(3):
            p, m = pos.copy(), pos.copy()
            p[i, k] += h
            m[i, k] -= h
            fd = -(ff(p)[1] - ff(m)[1]) / (2 * h)
            assert fd == pytest.approx(F[i, k], rel=1e-5, abs=1e-8)
    assert np.any(np.abs(F) > 1e-3)


def test_fire_converges_on_a_small_harmonic_packing():
    pos, rad, box = bidisperse(64, seed=2)
    res = fire_relax(pairwise_force_fn(rad, box, "harmonic"), FireState.start(pos))
    assert res.converged and res.residual < 1e-10
    # independent check: brute-force contacts at the returned positions
    F, U = pairwise_force_fn(rad, box, "harmonic", method="brute")(res.positions)
    assert np.max(np.linalg.norm(F, axis=1)) < 1e-10
    assert U > 0                                       # φ = 0.70 is above jamming: stressed
    assert res.energies[-1] < res.energies[0]


def test_each_bubble_step_is_capped():
    pos, rad, box = bidisperse(60, phi=0.8, seed=4)
    params = FireParams(max_step=0.02, dt_start=0.5, dt_max=1.0)
    seen = []
    fire_relax(pairwise_force_fn(rad, box, "harmonic"), FireState.start(pos, params), params,
               max_steps=60, observer=lambda step, st, r: seen.append(st.positions.copy()))
    steps = np.linalg.norm(np.diff(np.array(seen), axis=0), axis=2)   # (steps, N)
    assert steps.max() <= 0.02 * (1 + 1e-12)
    assert np.isclose(steps.max(), 0.02)              # the cap binds here...
    assert np.any((steps > 0) & (steps < 0.019))      # ...per bubble, not by a global scale


def test_unconverged_is_explicit():
    pos, rad, box = bidisperse(50, seed=5)
    for res in (fire_relax(pairwise_force_fn(rad, box, "harmonic"), FireState.start(pos),
                           max_steps=10),
                fire_relax_pairwise(pos, rad, box, "harmonic", max_steps=10)):
        assert res.converged is False and res.steps == 10 and res.state.step == 10
        assert len(res.history) == 11 and res.residual == res.history[-1] > 1e-10


def test_fused_path_equals_generic_path():
    pos, rad, box = bidisperse(120, seed=6)
    gen = fire_relax(pairwise_force_fn(rad, box, "harmonic"), FireState.start(pos))
    fus = fire_relax_pairwise(pos, rad, box, "harmonic")
    assert gen.converged and fus.converged
    assert np.max(np.abs(gen.positions - fus.positions)) < 1e-8
    assert abs(gen.steps - fus.steps) <= 2
    assert fus.info["energy"] == pytest.approx(gen.energies[-1], rel=1e-10)


def test_fused_equals_generic_with_walls_and_body_forces():
    pos, rad, box, walls, body = slab()
    law = PairwiseLaw("hertz")
    gen = fire_relax(pairwise_force_fn(rad, box, law, walls, body), FireState.start(pos))
    fus = fire_relax_pairwise(pos, rad, box, law, walls, body)
    assert gen.converged and fus.converged
    assert np.max(np.abs(gen.positions - fus.positions)) < 1e-8
    # the body forces are balanced by the top plate: total wall force = −Σ body
    F, _ = pairwise_force_fn(rad, box, law, walls)(fus.positions)
    assert np.allclose(F.sum(axis=0), -body.sum(axis=0), atol=1e-9)


@pytest.mark.parametrize("name", ["two-body", "harmonic", "hertz"])
def test_fused_pairwise_forces_equal_the_obvious_path(name):
    """FusedPairwiseForces (the prerelax stage's force function) gives the forces and
    energy of pairwise_force_fn (contact table, np.add.at) at every call along a path that
    moves bubbles past skin/2 (list rebuilt: new contacts), with walls and body forces
    (brute list) and in a periodic bidisperse packing (cell list, bubbles renumbered)."""
    pos_s, rad_s, box_s, walls, body = slab()
    pos_b, rad_b, box_b = bidisperse(300, seed=2)
    rng = np.random.default_rng(4)
    for pos, rad, box, w, b in ((pos_s, rad_s, box_s, walls, body),
                                (pos_b, rad_b, box_b, None, None)):
        law = PairwiseLaw(name)
        fused = FusedPairwiseForces(rad, box, law, w, b, skin=0.3)
        ref = pairwise_force_fn(rad, box, law, w, b, method="brute")
        x = pos.copy()
        for step in range(6):
            F, U = fused(x)
            F0, U0 = ref(x)
            assert np.max(np.abs(F - F0)) < 1e-12 * max(1.0, np.max(np.abs(F0)))
            assert U == pytest.approx(U0, rel=1e-12)
            x = x + rng.normal(scale=0.06, size=x.shape)      # ~0.1 per step: rebuilds
        assert fused.n_builds >= 2 and np.any(np.abs(F0) > 1e-3)


def test_fused_pairwise_forces_do_not_depend_on_the_thread_count():
    from numba import get_num_threads, set_num_threads
    two = require_two_threads()
    pos, rad, box = bidisperse(400, seed=9)
    old = get_num_threads()
    out = []
    try:
        for t in (1, two):
            set_num_threads(t)
            out.append(FusedPairwiseForces(rad, box, "two-body")(pos))
    finally:
        set_num_threads(old)
    assert np.array_equal(out[0][0], out[1][0]) and out[0][1] == out[1][1]


def test_two_threads_give_the_same_state():
    pos, rad, box = bidisperse(100, seed=7)
    one = fire_relax_pairwise(pos, rad, box, "harmonic", threads=1)
    two = fire_relax_pairwise(pos, rad, box, "harmonic", threads=2)
    assert one.converged and two.converged
    assert np.max(np.abs(one.positions - two.positions)) < 1e-9


def test_restart_is_bit_identical_generic():
    pos, rad, box = bidisperse(60, seed=8)
    full = fire_relax(pairwise_force_fn(rad, box, "harmonic"), FireState.start(pos))
    part = fire_relax(pairwise_force_fn(rad, box, "harmonic"), FireState.start(pos),
                      max_steps=137)
    assert not part.converged
    rest = fire_relax(pairwise_force_fn(rad, box, "harmonic"), part.state)
    assert rest.converged and rest.state.step == full.state.step
    assert np.array_equal(rest.positions, full.positions)
    assert np.array_equal(rest.state.velocities, full.state.velocities)
    assert np.array_equal(rest.history[1:], full.history[138:])


def test_restart_is_bit_identical_fused_and_observer():
    pos, rad, box = bidisperse(80, seed=9)
    full = fire_relax_pairwise(pos, rad, box, "harmonic")
    part = fire_relax_pairwise(pos, rad, box, "harmonic", max_steps=201)
    calls = []
    rest = fire_relax_pairwise(None, rad, box, "harmonic", state=part.state,
                               observer=lambda s, st, r: calls.append(s), every=100)
    assert rest.converged and rest.state.step == full.state.step
    assert np.array_equal(rest.positions, full.positions)
    assert calls[0] == 300 and all(c % 100 == 0 for c in calls[:-1])
    assert calls[-1] == full.state.step
    assert np.array_equal(rest.history, full.history[201:])


def test_non_finite_forces_and_bad_arguments():
    with pytest.raises(ConvergenceError, match="non-finite"):
        fire_relax(lambda x: (np.full_like(x, np.nan), None), FireState.start(np.zeros((2, 3))))
    with pytest.raises(InputError, match="dt_start"):
        FireParams(dt_start=2.0, dt_max=1.0)
    with pytest.raises(InputError, match="f_dec"):
        FireParams(f_dec=1.5)
    with pytest.raises(InputError, match="force_tol"):
        fire_relax(lambda x: (-x, None), FireState.start(np.zeros((2, 3))), force_tol=0)
    with pytest.raises(InputError, match="law"):
        fire_relax_pairwise(np.zeros((2, 3)), [1, 1], Box.open(), 3)


def test_generic_observer_interval_and_final_call():
    pos, rad, box = bidisperse(40, seed=10)
    calls = []
    res = fire_relax(pairwise_force_fn(rad, box, "harmonic"), FireState.start(pos),
                     observer=lambda s, st, r: calls.append((s, r)), every=50)
    assert res.converged
    assert [s for s, _ in calls[:-1]] == list(range(0, res.steps, 50))
    assert calls[-1] == (res.steps, res.residual)
    assert all(r == res.history[s] for s, r in calls)


def test_fire_module_still_exports_the_fused_pairwise_names():
    import mwsim.engine.fire as fire
    import mwsim.engine.fused_pairwise as fused
    from mwsim.geometry import neighbours
    for name in ("FusedPairwiseForces", "fire_relax_pairwise", "pairwise_force_fn",
                 "PAIRWISE_SKIN", "PAIR_CHUNKS"):
        assert getattr(fire, name) is getattr(fused, name)
    assert fire.PAIRWISE_SKIN is neighbours.PAIRWISE_SKIN == 0.3
    assert neighbours.DEFAULT_SKIN == 0.2


def _ulps(a, b):
    """|a − b| in units in the last place of b."""
    return abs(a - b) / np.spacing(abs(b))


def test_fused_paths_are_pinned_bit_for_bit():
    """Steps, list builds and bits of the fused paths for the harmonic law (its kernels use
    IEEE-exact +, −, ×, ÷ and √ only): fire_relax_pairwise on 1, 2 and 3 chunks
    and with walls and body forces, FusedPairwiseForces with body forces. A change of the
    pair kernel's summation order shows here, in the trajectory (steps, builds, the
    positions' bits). The relaxation's final energy is a diagnostic sum that numba/LLVM
    releases may round differently inside the parallel region: it is pinned to 2 ulp."""
    pos, rad, box = bidisperse(200, seed=11)
    for threads, energy in ((1, "0x1.820fc352862bap-3"), (2, "0x1.820fc352862bap-3"),
                            (3, "0x1.820fc352862b6p-3")):
        r = fire_relax_pairwise(pos, rad, box, "harmonic", threads=threads)
        assert (r.steps, r.info["n_builds"]) == (893, 33)
        assert r.state.positions.sum().hex() == "0x1.e08cbc3bced34p+10"
        assert _ulps(r.info["energy"], float.fromhex(energy)) <= 2
    F, U = FusedPairwiseForces(rad, box, "harmonic", None, [0, 0, 0.01])(pos)
    assert ((F * F).sum().hex(), U.hex()) == ("0x1.0f9ff6741e4c4p+6", "0x1.89ee35f3dfdc0p+4")
    pos, rad, box, walls, body = slab()
    for threads, energy in ((1, "0x1.9f5cc1d73524ep+2"), (2, "0x1.9f5cc1d73524dp+2")):
        r = fire_relax_pairwise(pos, rad, box, "harmonic", walls, body, threads=threads)
        assert (r.steps, r.info["n_builds"]) == (503, 23)
        assert r.state.positions.sum().hex() == "0x1.bd568b4f7ed12p+8"
        assert _ulps(r.info["energy"], float.fromhex(energy)) <= 2
    F, U = FusedPairwiseForces(rad, box, "harmonic", walls, body)(pos)
    assert ((F * F).sum().hex(), U.hex()) == ("0x1.09a01e4230936p+7", "0x1.e02818a672c8ep+4")
