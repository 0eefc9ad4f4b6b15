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
