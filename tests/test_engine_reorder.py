"""relax in a space-filling-curve numbering (``reorder``): the results come back in the
scene's own numbering, and match a run in that numbering."""

import numpy as np
import pytest

from mwsim.engine.relax import SPATIAL_ORDER_MIN, _reorders, relax
from mwsim.engine.state import Scene
from mwsim.errors import InputError, ModelValidityError
from mwsim.geometry import Box
from mwsim.geometry.order import spatial_order
from mwsim.scenes.builders import periodic_lattice, random_packing
from mwsim.theory import lattices as lat


def _by_key(table):
    """{(a, b, wall, shift): row} of a contact table."""
    return {(int(a), int(b), int(w), tuple(int(v) for v in s)): i
            for i, (a, b, w, s) in enumerate(zip(table.a, table.b, table.wall, table.shift))}


def test_spatial_order_is_a_local_permutation():
    rng = np.random.default_rng(0)
    L = 20.0
    pos = rng.uniform(0, L, (4000, 3))
    box = Box.periodic_cube(L)
    order = spatial_order(pos, box)
    assert sorted(order.tolist()) == list(range(4000))
    # consecutive bubbles are neighbours in space: far closer than in the random numbering
    def mean_step(p):
        d = np.diff(p, axis=0)
        d -= L * np.round(d / L)
        return np.linalg.norm(d, axis=1).mean()
    assert mean_step(pos[order]) < 0.25 * mean_step(pos)
    # a function of the positions in the box: the same order for images shifted by L
    assert np.array_equal(spatial_order(pos + L * rng.integers(-2, 3, (4000, 3)), box), order)
    # open axes span the positions' own range
    assert sorted(spatial_order(pos, Box.open()).tolist()) == list(range(4000))


def test_reordered_relax_gives_the_result_in_the_scene_numbering():
    sc = random_packing(30, 0.74, 0.1, seed=4)
    steps = []
    r1 = relax(sc, "mw", method="newton", reorder=False)
    r2 = relax(sc, "mw", method="newton", reorder=True,
               observer=lambda step, x, res: steps.append((step, np.array(x))))
    assert r2.info["reordered"] and "reordered" not in r1.info
    assert spatial_order(sc.positions, sc.box).tolist() != list(range(30))   # a real renumbering
    assert r1.converged and r2.converged
    # the observer saw the scene's numbering: the first call is the scene itself
    assert steps[0][0] == 0 and np.array_equal(steps[0][1], sc.positions)
    # the same packing, bubble by bubble (up to a rigid translation: periodic box)
    d = r2.positions - r1.positions
    assert np.allclose(d, d.mean(axis=0), atol=1e-8)
    assert np.allclose(r2.scene.positions, r2.positions) and np.array_equal(r2.radii, sc.radii)
    assert np.allclose(r2.bubble_energy, r1.bubble_energy, atol=1e-10)
    assert np.abs(r2.residual_forces).max() < 1e-10
    assert r2.energy == pytest.approx(r1.energy, rel=1e-10)
    # the same contacts, each with the same orientation (a < b), forces and sides
    k1, k2 = _by_key(r1.contacts), _by_key(r2.contacts)
    assert set(k1) == set(k2) and len(k2) == len(r2.contacts)
    t1, t2 = r1.contacts, r2.contacts
    assert np.all(t2.a[t2.b >= 0] <= t2.b[t2.b >= 0])
    for key, i in k1.items():
        j = k2[key]
        assert t2.force[j] == pytest.approx(t1.force[i], abs=1e-9)
        assert np.allclose(t2.normal[j], t1.normal[i], atol=1e-8)
        for side in ("f_a", "f_b", "x_a", "x_b", "gap", "distance"):
            assert getattr(t2, side)[j] == pytest.approx(getattr(t1, side)[i], abs=1e-8)
    assert np.all(np.diff(t2.a) >= 0)                       # rows sorted by bubble a
    assert r2.validity.n_above == r1.validity.n_above


def test_a_reordered_run_names_the_scenes_bubbles():
    sc = random_packing(30, 0.74, 0.1, seed=4)
    r = relax(sc, "mw", method="lbfgs", reorder=True, max_steps=2, warn=False)
    assert not r.converged
    mag = np.linalg.norm(r.residual_forces, axis=1)
    assert r.reason.endswith(f"at bubble {int(np.argmax(mag))}")
    # no solution: the error of a run in the scene's numbering, word for word
    x_t = lat.displacement(lat.turning_force("fcc"), "fcc")
    crystal = periodic_lattice("fcc", (2, 2, 2), lat.gas_fraction(x_t - 0.005, "fcc"))
    crystal = crystal.with_positions(crystal.positions + 1e-3 * np.random.default_rng(1)
                                     .standard_normal(crystal.positions.shape))
    errors = []
    for reorder in (False, True):
        with pytest.raises(ModelValidityError) as info:
            relax(crystal, "mw", reorder=reorder)
        errors.append((str(info.value), info.value.bubble))
    assert errors[0] == errors[1]


def test_when_relax_reorders():
    big = Scene(np.random.default_rng(0).uniform(0, 40, (SPATIAL_ORDER_MIN, 3)), 0.5,
                box=Box.periodic_cube(40.0))
    small = Scene(big.positions[:100], 0.5, box=Box.periodic_cube(40.0))
    assert _reorders(None, big, None, None, None)
    assert not _reorders(None, small, None, None, None)
    assert _reorders(True, small, None, None, None) and not _reorders(False, big, None, None, None)
    # trajectory frames and restarts keep the scene's numbering
    assert not _reorders(None, big, None, None, lambda *a: None)
    assert not _reorders(None, big, None, object(), None)
    with pytest.raises(InputError, match="reorder=True cannot"):
        _reorders(True, small, None, object(), None)
    with pytest.raises(InputError, match="reorder must be"):
        relax(small, "harmonic", reorder="yes")
