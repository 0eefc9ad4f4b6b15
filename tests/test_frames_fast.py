"""A trajectory frame's contact arrays come from one numba pass over the evaluation
(mwsim.runner._loaded_contacts): the rows and values of the general contact table
(mwsim.engine.results.contact_table), and at equilibrium under buoyancy the wall rows
carry the bubbles' whole buoyancy (force balance of the packing, eq. of Newton's third law
summed over bubbles: Σ_wall F_c = Σ_b F_buoy,b)."""

import numpy as np

from mwsim.engine.relax import ForceField, relax
from mwsim.engine.results import contact_table
from mwsim.engine.state import Scene
from mwsim.geometry import Wall
from mwsim.models import get_law
from mwsim.runner import _frame_from, frame_contacts


def _column_under_a_ceiling(n=40, seed=3):
    """Bubbles of radii 0.8–1.2 in a loose column under a ceiling at z = 6, with buoyancy."""
    rng = np.random.default_rng(seed)
    pos = np.column_stack([rng.uniform(0, 6, n), rng.uniform(0, 6, n), rng.uniform(0, 6, n)])
    radii = rng.uniform(0.8, 1.2, n)
    return Scene(pos, radii, walls=[Wall("ceiling", [0.0, 0.0, 6.0], [0.0, 0.0, -1.0])],
                 bond=0.05, gravity=(0.0, 0.0, -1.0))


def _frames(scene, law, every=10):
    ff = ForceField(scene, law)
    seen = []

    def observer(step, state, ev, residual):
        general = contact_table(scene, ev)
        frame = _frame_from(step, state, ev, residual, scene, ff)
        seen.append((general, frame))
    res = relax(scene, law, method="fire", force_tol=1e-9, every=every, force_field=ff,
                frame_observer=observer)
    return res, seen


def test_frame_rows_are_the_general_contact_table():
    scene = _column_under_a_ceiling()
    _, seen = _frames(scene, get_law("harmonic").for_scene(scene))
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


def test_wall_rows_of_the_last_frame_carry_the_buoyancy():
    scene = _column_under_a_ceiling()
    res, seen = _frames(scene, get_law("harmonic").for_scene(scene))
    assert res.converged
    c = seen[-1][1].contacts
    lift = float(np.sum(scene.body_forces()[:, 2]))
    assert lift > 0
    np.testing.assert_allclose(np.sum(c["force"][c["wall"] >= 0]), lift, rtol=0,
                               atol=1e-8 * len(scene.radii))
