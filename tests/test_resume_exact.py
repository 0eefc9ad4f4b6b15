"""Kill and resume: a run continued from its last trajectory frame retraces the
uninterrupted one bit for bit, for every model and for FIRE and L-BFGS, on periodic
packings large enough for the cell list (whose candidate order depends on where it was
built) and long enough for it to rebuild many times between frames."""

import numpy as np
import pytest

import mwsim.io.h5md as h5md
from mwsim.io.h5md import read_frame, read_static
from mwsim.runner import run_scenario
from mwsim.scenes.builders import random_packing
from mwsim.scenes.schema import load


class Killed(Exception):
    """Stands for the process being killed right after a frame was written."""


def scenario(tmp_path, model, method, count, relaxed, every, max_steps=20000):
    """A custom periodic scene of ``count`` bidisperse bubbles at φ = 0.70 (random centres,
    or a harmonic equilibrium when ``relaxed``: a Morse-Witten start), from a CSV."""
    sc = random_packing(count, 0.70, bidisperse=(1.0, 1.4), seed=4, relax_pairwise=relaxed)
    rows = [",".join(repr(float(v)) for v in (*p, r)) for p, r in zip(sc.positions, sc.radii)]
    (tmp_path / "bubbles.csv").write_text("x,y,z,radius\n" + "\n".join(rows) + "\n")
    L = float(sc.box.lengths[0])
    text = f"""
[scene]
kind = "custom"
[bubbles]
file = "bubbles.csv"
[box]
periodic = [{L!r}, {L!r}, {L!r}]
[model]
name = "{model}"
[solver]
method = "{method}"
force_tol = 1e-10
max_steps = {max_steps}
[output]
every = {every}
"""
    path = tmp_path / f"{model}-{method}.toml"
    path.write_text(text)
    return load(path)


def killed_after(monkeypatch, frames):
    """Make the trajectory writer raise Killed once ``frames`` frames are written."""
    append = h5md.TrajectoryWriter.append

    def dying_append(self, frame):
        append(self, frame)
        if self.frames >= frames:
            raise Killed
    monkeypatch.setattr(h5md.TrajectoryWriter, "append", dying_append)


def kill_and_resume(tmp_path, monkeypatch, sc, kill_frame):
    ref = run_scenario(sc, trajectory=str(tmp_path / "ref.h5"))
    assert ref.error is None, ref.error
    n_ref = read_static(str(tmp_path / "ref.h5"))["frames"]
    assert n_ref > kill_frame + 2
    part = str(tmp_path / "part.h5")
    with monkeypatch.context() as m:
        killed_after(m, kill_frame)
        with pytest.raises(Killed):
            run_scenario(sc, trajectory=part)
    assert read_static(part)["frames"] == kill_frame
    done = run_scenario(sc, trajectory=part, resume=True)
    assert done.error is None, done.error
    return ref, done, n_ref, part


def assert_same_run(tmp_path, ref, done, n_ref, part):
    a, b = done.result, ref.result
    assert a.converged == b.converged and a.iterations == b.iterations, (a.reason, b.reason)
    assert a.reason == b.reason
    np.testing.assert_array_equal(a.positions, b.positions)
    np.testing.assert_array_equal(a.contacts.force, b.contacts.force)
    assert read_static(part)["frames"] == n_ref
    np.testing.assert_array_equal(read_frame(part, -1).positions,
                                  read_frame(str(tmp_path / "ref.h5"), -1).positions)


@pytest.mark.parametrize("model", ["harmonic", "hertz", "two-body"])
def test_fire_resume_of_a_pairwise_packing_is_exact(tmp_path, monkeypatch, model):
    """160 bubbles from random centres, 1200 FIRE steps: the cell list rebuilds between
    frames, so a resumed run that built it at the frame's positions would sum its
    contacts in another order."""
    sc = scenario(tmp_path, model, "fire", 160, relaxed=False, every=100, max_steps=1200)
    ref, done, n_ref, part = kill_and_resume(tmp_path, monkeypatch, sc, kill_frame=4)
    assert ref.result.iterations == 1200 or ref.result.converged
    assert_same_run(tmp_path, ref, done, n_ref, part)


def test_fire_resume_of_a_morse_witten_packing_is_exact(tmp_path, monkeypatch):
    """Morse-Witten from a harmonic equilibrium: the restart also holds the inner solve's
    warm start (the previous contact table and its forces), margins and tolerance."""
    sc = scenario(tmp_path, "morse-witten", "fire", 130, relaxed=True, every=50, max_steps=600)
    ref, done, n_ref, part = kill_and_resume(tmp_path, monkeypatch, sc, kill_frame=5)
    assert_same_run(tmp_path, ref, done, n_ref, part)


@pytest.mark.parametrize("model", ["morse-witten", "harmonic"])
def test_lbfgs_resume_retraces_the_uninterrupted_run(tmp_path, monkeypatch, model):
    """The frames of an L-BFGS run hold its pairs (s, y), step cap and stall counters: a
    run killed at step 10 and resumed ends where the uninterrupted one does, with the
    same step count and reason (the preconditioned MW stage included)."""
    sc = scenario(tmp_path, model, "lbfgs", 130, relaxed=model == "morse-witten", every=5)
    ref, done, n_ref, part = kill_and_resume(tmp_path, monkeypatch, sc, kill_frame=3)
    assert read_frame(part, 2).step == 10
    assert ref.result.info["lbfgs_steps"] > 20
    assert_same_run(tmp_path, ref, done, n_ref, part)
    assert done.result.info["lbfgs_steps"] == ref.result.info["lbfgs_steps"]


def test_sigkill_of_an_lbfgs_run_then_resume_is_exact(tmp_path):
    """A real kill -9 in the middle of an L-BFGS run (the CLI in a subprocess), resumed:
    the same steps, reason and final positions as the uninterrupted run."""
    import json
    import signal
    import subprocess
    import sys
    import time

    from mwsim.runner import outcome_json

    sc = scenario(tmp_path, "harmonic", "lbfgs", 130, relaxed=False, every=5)
    ref = outcome_json(run_scenario(sc, trajectory=str(tmp_path / "ref.h5")))
    n_ref = read_static(str(tmp_path / "ref.h5"))["frames"]
    killed = tmp_path / "killed.h5"
    cmd = [sys.executable, "-m", "mwsim.cli", "run", str(sc.source), "-o", str(killed)]
    proc = subprocess.Popen([*cmd, "--quiet"], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)

    def frames():
        try:
            return read_static(str(killed))["frames"]
        except Exception:
            return 0
    t0 = time.time()
    while frames() < n_ref // 3 and time.time() - t0 < 300 and proc.poll() is None:
        time.sleep(0.02)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert 0 < frames() < n_ref, "the run must be killed mid-way"
    res = subprocess.run([*cmd, "--resume", "--json", "--quiet"], capture_output=True,
                         text=True)
    assert res.returncode == 0, res.stderr
    js = json.loads(res.stdout)
    assert js["iterations"] == ref["iterations"] and js["reason"] == ref["reason"]
    for a, b in zip(js["bubbles"], ref["bubbles"]):
        np.testing.assert_allclose(a["position"], b["position"], rtol=0, atol=1e-12)
    assert frames() == n_ref


def test_a_file_without_the_new_restart_data_still_resumes(tmp_path, monkeypatch):
    """A trajectory holding only the FIRE state and the frame's forces (the layout before
    the force field's state was stored) resumes from its last frame, to round-off."""
    import h5py

    sc = scenario(tmp_path, "harmonic", "fire", 160, relaxed=False, every=100, max_steps=1200)
    ref, _, _, _ = kill_and_resume(tmp_path, monkeypatch, sc, kill_frame=4)
    old = str(tmp_path / "old.h5")
    with monkeypatch.context() as m:
        killed_after(m, 4)
        with pytest.raises(Killed):
            run_scenario(sc, trajectory=old)
    with h5py.File(old, "r+") as f:
        r = f["restart"]
        for name in [k for k in r if k.startswith(("ff_", "nl_", "lbfgs_"))] + [
                "kind", "arrays", "array_count"]:
            del r[name]
    done = run_scenario(sc, trajectory=old, resume=True)
    assert done.error is None and done.result.iterations == ref.result.iterations
    np.testing.assert_allclose(done.result.positions, ref.result.positions, rtol=0, atol=1e-8)


def test_resume_in_the_preconditioned_stage_after_a_stall_is_exact(tmp_path, monkeypatch):
    """A harmonic L-BFGS run whose plain stage is made to stall (patience 3 steps) goes on
    with the contact-stiffness preconditioner from the stalled point; frames then record
    the preconditioned stage. Killed three frames into that stage and resumed, the run
    retraces the uninterrupted one: the same steps, reason and final positions, the plain
    stage not run again."""
    import dataclasses

    import h5py

    from mwsim.models.law import ContactLaw

    lbfgs_params = ContactLaw.lbfgs_params
    # a tight CG (1e-2) lets the preconditioned stage stall as well, so that FIRE follows
    # it and the resumed run crosses both hand-overs
    monkeypatch.setattr(ContactLaw, "lbfgs_params",
                        lambda self: dataclasses.replace(lbfgs_params(self), patience=3,
                                                         precondition_rtol=1e-2))

    sc = scenario(tmp_path, "harmonic", "lbfgs", 130, relaxed=False, every=2,
                  max_steps=700)
    ref = run_scenario(sc, trajectory=str(tmp_path / "ref.h5"))
    n_ref = read_static(str(tmp_path / "ref.h5"))["frames"]
    with h5py.File(tmp_path / "ref.h5", "r") as f:
        flags = f["restart/lbfgs_preconditioned"][:n_ref].tolist()
    first = flags.index(1)          # the preconditioned stage's first frame
    assert first > 0 and not any(flags[:first]) and all(flags[first:first + 4])
    assert ref.result.info["lbfgs_precon_iterations"] > 0
    # patience 3 stalls the preconditioned stage too: FIRE goes on (up to max_steps), and
    # its frames carry the L-BFGS steps of both stages
    assert ref.result.info["fire_steps"] > 0
    part = str(tmp_path / "part.h5")
    with monkeypatch.context() as m:
        killed_after(m, first + 3)
        with pytest.raises(Killed):
            run_scenario(sc, trajectory=part)
    done = run_scenario(sc, trajectory=part, resume=True)
    assert done.error is None, done.error
    assert_same_run(tmp_path, ref, done, n_ref, part)
    assert done.result.info["lbfgs_steps"] == ref.result.info["lbfgs_steps"]
    assert done.result.info["fire_steps"] == ref.result.info["fire_steps"]
