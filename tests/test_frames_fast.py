"""Trajectory frames of a fused pairwise run come from the fused kernels' own state: the
contacts the step's evaluation recorded on its own neighbour list (mwsim.engine.
fused_pairwise.FusedFire.loaded_contacts), with no force-field evaluation and no list
rebuild at a frame. References: the general path (a fresh ForceField evaluation at the
frame's positions: its own neighbour list, contact table and law solve,
mwsim.engine.results.contact_table), each bubble's force balance rebuilt from the frame's
rows (Newton's third law: r_b = F_buoy,b − Σ_c F_c u_{b,c}, docs/theory.md "An energy for
the engine"), and at equilibrium under buoyancy the wall rows carrying the bubbles' whole
buoyancy (Σ_wall F_c = Σ_b F_buoy,b)."""

import numpy as np
import pytest

from mwsim.engine.fire import FireState
from mwsim.engine.fused_pairwise import FusedFire
from mwsim.engine.relax import ForceField, relax
from mwsim.engine.results import contact_table
from mwsim.engine.state import Scene
from mwsim.geometry import Wall
from mwsim.models import get_law
from mwsim.runner import _frame_from, frame_contacts
from mwsim.scenes.builders import random_packing


def _column_under_a_ceiling(n=40, seed=3):
    """Bubbles of radii 0.8–1.2 in a loose column under a ceiling at z = 6, with buoyancy."""
    rng = np.random.default_rng(seed)
    pos = np.column_stack([rng.uniform(0, 6, n), rng.uniform(0, 6, n), rng.uniform(0, 6, n)])
    radii = rng.uniform(0.8, 1.2, n)
    return Scene(pos, radii, walls=[Wall("ceiling", [0.0, 0.0, 6.0], [0.0, 0.0, -1.0])],
                 bond=0.05, gravity=(0.0, 0.0, -1.0))


def _periodic_packing(n=300, seed=5):
    """A bidisperse (1 : 1.4) random start at φ = 0.70 in a periodic cube (cell list)."""
    return random_packing(n, 0.70, bidisperse=(1.0, 1.4), seed=seed, relax_pairwise=False)


SCENES = {"periodic packing": _periodic_packing, "walls and buoyancy": _column_under_a_ceiling}


def _frames(scene, law, every=10, method="fire", max_steps=100_000, force_tol=1e-9):
    """Run relax with the runner's frames; (result, [(frame, its force field's
    evaluations so far)], the force field)."""
    ff = ForceField(scene, law)
    seen = []

    def observer(step, state, ev, residual):
        seen.append((_frame_from(step, state, ev, residual, scene, ff), ff.n_evaluations))
    res = relax(scene, law, method=method, force_tol=force_tol, every=every, force_field=ff,
                frame_observer=observer, max_steps=max_steps, warn=False)
    return res, seen, ff


def _sorted_rows(c):
    """A frame's (or a table's) contact arrays with the rows sorted by identity."""
    order = np.lexsort((c["shift"][:, 2], c["shift"][:, 1], c["shift"][:, 0], c["b"],
                        c["wall"], c["a"]))
    return {k: np.asarray(v)[order] for k, v in c.items()}


def _assert_general(scene, law, frame):
    """The frame's contacts and observables against a fresh general evaluation there."""
    ev = ForceField(scene, law).evaluate(frame.positions)
    want = _sorted_rows(frame_contacts(contact_table(scene, ev)))
    got = _sorted_rows(frame.contacts)
    for key in ("a", "b", "wall", "shift"):
        np.testing.assert_array_equal(got[key], want[key], err_msg=key)
    for key in ("force", "x_a", "x_b", "gap"):
        np.testing.assert_allclose(got[key], want[key], rtol=1e-12, atol=1e-15, err_msg=key)
    obs = frame.observables
    np.testing.assert_allclose(obs["energy"], ev.energy, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(obs["residual"], ev.residual, rtol=1e-9, atol=1e-13)
    if obs["pressure"] is not None:
        np.testing.assert_allclose(obs["pressure"], np.sum(ev.forces * ev.contacts.distance)
                                   / (3.0 * scene.box.volume), rtol=1e-12)
    t = contact_table(scene, ev)
    np.testing.assert_allclose(obs["max_force"], max(t.f_a.max(initial=0.0),
                                                     t.f_b.max(initial=0.0)), rtol=1e-12)


def _balance(scene, frame) -> float:
    """max_b |r_b| rebuilt from the frame's rows: r_b = F_buoy,b − Σ_c F_c u_{b,c} with
    u from the frame's positions (a pair pushes a by −F n, b by +F n; a wall pushes a
    along the wall's normal)."""
    x = np.asarray(frame.positions)
    c = frame.contacts
    r = scene.body_forces().copy()
    pair = c["b"] >= 0
    a, b = c["a"][pair], c["b"][pair]
    M = scene.box.image_matrix              # (3,) lengths, or the (3, 3) edges if tilted
    img = c["shift"][pair] * M if M.ndim == 1 else c["shift"][pair] @ M
    d = x[b] + img - x[a]
    fn = (c["force"][pair] / np.linalg.norm(d, axis=1))[:, None] * d
    np.add.at(r, a, -fn)
    np.add.at(r, b, fn)
    w = ~pair
    np.add.at(r, c["a"][w], c["force"][w, None] * scene.walls.normals[c["wall"][w]])
    return float(np.sqrt((r * r).sum(axis=1)).max())


def test_frame_rows_are_the_general_contact_table():
    """Each frame's rows, value for value, those of the general evaluation of the same
    configuration on the same list (the frame's evaluation, made on demand)."""
    scene = _column_under_a_ceiling()
    law = get_law("harmonic").for_scene(scene)
    ff = ForceField(scene, law)
    seen = []

    def observer(step, state, ev, residual):
        frame = _frame_from(step, state, ev, residual, scene, ff)
        seen.append((contact_table(scene, ev), frame))
    relax(scene, law, method="fire", force_tol=1e-9, every=10, force_field=ff,
          frame_observer=observer)
    assert len(seen) > 3
    walls_seen = 0
    for general, frame in seen:
        want = frame_contacts(general)
        for key, value in want.items():
            np.testing.assert_array_equal(frame.contacts[key], value, err_msg=key)
            assert frame.contacts[key].dtype == np.asarray(value).dtype, key
        maxf = max(general.f_a.max(initial=0.0), general.f_b.max(initial=0.0))
        assert frame.observables["max_force"] == maxf
        walls_seen += int(np.sum(general.wall >= 0))
    assert walls_seen > 0


@pytest.mark.parametrize("name", sorted(SCENES))
def test_frames_are_those_of_the_general_path(name):
    """Contacts, energy, residual, pressure and largest f of every frame, against a
    fresh general evaluation of the frame's configuration."""
    scene = SCENES[name]()
    law = get_law("harmonic").for_scene(scene)
    _, seen, _ = _frames(scene, law, max_steps=300)
    assert len(seen) >= 10
    for frame, _ in seen[::3]:
        _assert_general(scene, law, frame)


@pytest.mark.parametrize("name", sorted(SCENES))
def test_each_bubble_balance_rebuilt_from_the_frame_is_its_residual(name):
    """Newton's third law over the frame's rows gives each bubble's residual: its largest
    is the residual the frame stores (that of the forces the step summed)."""
    scene = SCENES[name]()
    law = get_law("harmonic").for_scene(scene)
    _, seen, _ = _frames(scene, law, max_steps=300)
    for frame, _ in seen:
        np.testing.assert_allclose(_balance(scene, frame), frame.observables["residual"],
                                   rtol=1e-9, atol=1e-13)


def test_wall_rows_of_the_last_frame_carry_the_buoyancy():
    scene = _column_under_a_ceiling()
    res, seen, _ = _frames(scene, get_law("harmonic").for_scene(scene))
    assert res.converged
    c = seen[-1][0].contacts
    lift = float(np.sum(scene.body_forces()[:, 2]))
    assert lift > 0
    np.testing.assert_allclose(np.sum(c["force"][c["wall"] >= 0]), lift, rtol=0,
                               atol=1e-8 * len(scene.radii))


@pytest.mark.parametrize("method", ["fire", "lbfgs"])
def test_frames_of_a_fused_run_evaluate_no_force_field(method):
    """Frames every 10 steps cost no force-field evaluation (no contact table of all
    candidates, no list rebuild): the force field evaluates once, at the end; the frames
    still hold the general path's contacts."""
    scene = _periodic_packing()
    law = get_law("harmonic").for_scene(scene)
    res, seen, ff = _frames(scene, law, method=method, max_steps=400)
    assert len(seen) > 20
    assert [n for _, n in seen[:-1]] == [0] * (len(seen) - 1)
    assert ff.n_evaluations == 1                      # the final evaluation only
    _assert_general(scene, law, seen[len(seen) // 2][0])


def test_a_progress_observer_costs_no_evaluation():
    """An observer that reads only the step and residual (the progress bar of a run
    without a trajectory) makes the force field evaluate nothing before the end."""
    scene = _periodic_packing()
    law = get_law("harmonic").for_scene(scene)
    ff = ForceField(scene, law)
    steps = []
    relax(scene, law, method="fire", every=10, max_steps=200, force_field=ff, warn=False,
          frame_observer=lambda step, state, ev, residual: steps.append(ff.n_evaluations))
    assert len(steps) > 10 and set(steps[:-1]) == {0}
    assert ff.n_evaluations == 1


@pytest.mark.parametrize("chunks", [1, 8])
@pytest.mark.parametrize("record", [True, False])
def test_fused_fire_loaded_contacts_are_the_general_table(chunks, record):
    """FusedFire.loaded_contacts after an advance that recorded its last evaluation, and
    after one that did not (the pair kernel runs once more), in the serial loop and in
    fixed chunks: the general table of that configuration, row for row."""
    scene = _column_under_a_ceiling()
    law = get_law("harmonic").for_scene(scene)
    run = FusedFire(FireState.start(scene.positions, law.fire_params()), scene.radii,
                    scene.box, law.kernel_law(), scene.walls, scene.body_forces(),
                    chunks=chunks, fixed_body_chunk=True)
    run.advance(137, record=record)
    got = run.loaded_contacts()
    ev = ForceField(scene, law).evaluate(run.state.positions)
    t = contact_table(scene, ev)
    assert np.sum(t.wall >= 0) > 0 and np.sum(t.b >= 0) > 0
    for key in ("a", "b", "wall", "shift"):
        np.testing.assert_array_equal(getattr(got, key), getattr(t, key), err_msg=key)
    for key in ("force", "x_a", "x_b", "gap", "distance", "normal"):
        np.testing.assert_allclose(getattr(got, key), getattr(t, key), rtol=1e-12,
                                   atol=1e-15, err_msg=key)
    assert run.evaluations == 137 + 1                  # one per step and the start
