"""The jamming search when trials near φ_J do not converge (mwsim.protocols.targets).

Near φ_J a relaxation slows without bound (critical slowing down), and in packings of
thousands of bubbles a trial within ~1e-5 of φ_J outlasts the step budget. The 32-bubble
harmonic bidisperse packing of the other jamming tests is put in that situation here:
every trial within BAND of its φ_J (found first with the full budget) gets a budget of
SHORT_BUDGET steps, so the real engine returns those relaxations unconverged. The search
must decide nothing from them:

* every such trial is kept with ``converged`` false and listed in ``jamming["undecided"]``;
* the final bracket φ_J ± uncertainty is two converged states, jammed above
  (Π > JAMMED_PRESSURE) and unjammed below, and holds the φ_J of the full budget;
* a narrow band costs the bracket little (the probes beside an undecided middle
  decide), a wide one widens it to about the band, never below it;
* ``mwsim run --resume`` of a run cut at or after an undecided trial gives the
  uninterrupted run, bit for bit in every decision (its rows store ``converged``).
"""

import contextlib
import shutil

import numpy as np
import pytest

import mwsim.protocols.targets as targets
from mwsim.io.h5md import read_observables, truncate_copy
from mwsim.protocols import jamming
from mwsim.protocols.packing import gas_fraction
from mwsim.protocols.targets import JAMMED_PRESSURE
from mwsim.scenes.builders import random_packing
from protocol_scenes import bidisperse_harmonic
from test_protocol_resume_targets import run_json

#: too few steps for a jammed trial of this packing to converge (it takes hundreds)
SHORT_BUDGET = 3
WIDTH = 1e-4


def packing():
    """The scene of bidisperse_harmonic("jamming", 0.72, 0.55) ([packing] seed 3)."""
    return random_packing(32, 0.72, mixture=([1.0, 1.4], [0.5, 0.5]), seed=3)


def search(**kw):
    return jamming(packing(), "harmonic", gas_fraction=(0.72, 0.55), step=0.03, **kw)


@pytest.fixture(scope="module")
def reference():
    """φ_J and its uncertainty with the full step budget."""
    run = search(width=WIDTH)
    assert run.stopped.reason == "jammed" and run.jamming["undecided"] == []
    assert all(s.converged for s in run.states)
    return run.jamming["gas_fraction"], run.jamming["uncertainty"]


@contextlib.contextmanager
def slow_near(phi_j, band):
    """Every relaxation of the protocols within ``band`` of ``phi_j`` gets SHORT_BUDGET
    steps."""
    real = targets.relax_warm

    def relax_warm(scene, law, options, previous=None):
        if abs(gas_fraction(scene) - phi_j) < band:
            options = options.replace(max_steps=SHORT_BUDGET)
        return real(scene, law, options, previous)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(targets, "relax_warm", relax_warm)
        yield


def bracket_states(states, phi_j, err):
    """The states at the two ends of the bracket φ_J ± err."""
    by_phi = {s.gas_fraction: s for s in states if s.converged}
    above = by_phi[min(by_phi, key=lambda p: abs(p - (phi_j + err)))]
    below = by_phi[min(by_phi, key=lambda p: abs(p - (phi_j - err)))]
    return above, below


@pytest.mark.parametrize("band", [3e-4, 4e-3])
def test_undecided_trials_decide_nothing(reference, band):
    ref, ref_err = reference
    with slow_near(ref, band):
        run = search(width=WIDTH)
    j = run.jamming
    assert run.stopped.reason == "jammed" and "decided nothing" in run.stopped.message
    undecided = [s for s in run.states if not s.converged]
    assert undecided and j["undecided"] == [s.gas_fraction for s in undecided]
    assert all(abs(s.gas_fraction - ref) < band for s in undecided)
    phi_j, err = j["gas_fraction"], j["uncertainty"]
    above, below = bracket_states(run.states, phi_j, err)
    # both ends are converged trials, 2 err apart, jammed above and not below
    assert above.gas_fraction - below.gas_fraction == pytest.approx(2 * err, rel=1e-9)
    assert above.pressure > JAMMED_PRESSURE >= below.pressure
    np.testing.assert_array_less(np.abs(above.result.residual_forces), 1e-10)
    # the bracket holds the φ_J of the full budget
    assert phi_j - err <= ref + ref_err and ref - ref_err <= phi_j + err
    # no converged trial lies inside the band, so the bracket is at least the band;
    # the probes beside undecided middles keep it within a few bands
    assert band <= err <= 3 * band


BAND = 3e-4


@pytest.fixture(scope="module")
def slowed_run(reference, tmp_path_factory):
    folder = tmp_path_factory.mktemp("undecided")
    (folder / "s.toml").write_text(bidisperse_harmonic("jamming", 0.72, 0.55))
    with slow_near(reference[0], BAND):
        code, out = run_json(folder)
    assert code == 0 and out["jamming"]["undecided"]
    return folder, out


def _cut(states, where):
    """Frames kept: up to the first undecided state ("at"), or up to the first jammed
    state the walk went on from after it ("past": the undecided frames before it are
    evaluated again where they stopped)."""
    first = next(i for i, s in enumerate(states) if not s["converged"])
    if where == "at":
        return first + 1
    return 1 + next(i for i in range(first, len(states)) if states[i]["converged"]
                    and states[i]["pressure"] > JAMMED_PRESSURE)


@pytest.mark.parametrize("where", ["at", "past"])
def test_resume_replays_undecided_trials(reference, slowed_run, tmp_path, where):
    folder, full = slowed_run
    k = _cut(full["states"], where)
    shutil.copy(folder / "s.toml", tmp_path / "s.toml")
    shutil.copy(folder / "t.h5", tmp_path / "t.h5")
    truncate_copy(str(tmp_path / "t.h5"), k, lock=False).close()
    with slow_near(reference[0], BAND):
        code, again = run_json(tmp_path, "--resume")
    assert code == 0
    assert again["jamming"] == full["jamming"]
    assert len(again["states"]) == len(full["states"])
    for a, b in zip(again["states"], full["states"]):
        assert (a["gas_fraction"], a["pressure"], a["converged"]) == \
            (b["gas_fraction"], b["pressure"], b["converged"])
        np.testing.assert_allclose(a["stress"], b["stress"], rtol=0, atol=1e-9)
    rows = read_observables(str(tmp_path / "t.h5"))
    assert rows["converged"].tolist() == [float(s["converged"]) for s in full["states"]]
