"""``mwsim run --resume`` of a ``[dynamics]`` run.

A run stopped by Ctrl-C after k frames (KeyboardInterrupt raised as frame k is about to
be written: the k frames before are complete, as a real Ctrl-C leaves them) and resumed
gives the uninterrupted run bit for bit: every frame's time, step and positions, the
final state, the step counts. Each frame stores what the next step depends on: time,
positions, the controller's next step, the rejected-step count and the force field's
state before the frame's evaluation, so the frame is evaluated again to the same bits
and the integration goes on as it did.

Physics beside, independent of the engine:

* three harmonic bubbles (k = 1) in a column, released in turn from the top every τ: up
  to the second release the two lower bubbles stay where they are and the top one's
  distance ℓ to the middle one solves the linear equation
  drag ℓ̇ = (k/σ)(1 − ℓ/σ) + F_b (F_b = (4π/3) Bo the buoyancy), so
  ℓ(t) = ℓ* − (ℓ* − ℓ0) exp(−k t/(σ² drag)), ℓ* = σ + F_b σ²/k;
* two Morse-Witten bubbles pushed together: equal and opposite forces and equal drags
  keep their centre of mass where it was.
"""

import math
import shutil

import numpy as np
import pytest

import mwsim.dynamics.run as dynamics_run
from cli_runs import read_frames, run_stopping
from mwsim.io.h5md import read_static, truncate_copy

BOND, DRAG, K, RELEASE = 0.05, 1.0, 1.0, 1.0
COLUMN = f"""
[scene]
kind = "custom"
[bubbles]
file = "bubbles.csv"
[gravity]
bond = {BOND}
direction = [0, 0, -1]
[model]
name = "harmonic"
k = {K}
[dynamics]
drag = {DRAG}
duration = 1.2
every = 10
tolerance = 1e-5
release_interval = {RELEASE}
"""
COLUMN_CSV = "x,y,z,radius\n0,0,0,1.0\n0,0,1.7,1.0\n0,0,3.4,1.0\n"

PAIR = """
[scene]
kind = "custom"
[bubbles]
file = "bubbles.csv"
[model]
name = "morse-witten"
[dynamics]
drag = 2.0
duration = 0.2
every = 3
tolerance = 3e-5
"""
PAIR_CSV = "x,y,z,radius\n0,0,0,1.0\n1.9,0,0,1.0\n"


def write(folder, text, csv):
    folder.mkdir(exist_ok=True)
    (folder / "s.toml").write_text(text)
    (folder / "bubbles.csv").write_text(csv)
    return folder


def run(folder, *extra, stop_after=None, monkeypatch=None):
    """(exit status, --json object) of ``mwsim run`` in ``folder``; ``stop_after``: Ctrl-C
    once that many frames are written."""
    return run_stopping(folder, dynamics_run, *extra, stop_after=stop_after,
                        monkeypatch=monkeypatch)


def assert_same_run(again, full, folder, full_folder):
    for key in ("time", "steps", "rejected_steps", "residual", "converged"):
        assert again[key] == full[key]
    assert [b["position"] for b in again["bubbles"]] == [b["position"] for b in full["bubbles"]]
    mine, theirs = read_frames(folder / "t.h5"), read_frames(full_folder / "t.h5")
    assert [f.step for f in mine] == [f.step for f in theirs]
    assert [f.time for f in mine] == [f.time for f in theirs]       # the time axis goes on
    for a, b in zip(mine, theirs):
        np.testing.assert_array_equal(a.positions, b.positions)
        np.testing.assert_array_equal(a.contacts["force"], b.contacts["force"])


def interrupted_and_resumed(text, csv, tmp_path, monkeypatch, k):
    folder = write(tmp_path / "cut", text, csv)
    code, out = run(folder, stop_after=k, monkeypatch=monkeypatch)
    assert code == 130
    assert "continue with" in out["error"] and out["error"].endswith("--resume")
    assert read_static(str(folder / "t.h5"))["frames"] == k
    code, again = run(folder, "--resume")
    assert code == 0
    return folder, again


@pytest.fixture(scope="module")
def column_run(tmp_path_factory):
    folder = write(tmp_path_factory.mktemp("column"), COLUMN, COLUMN_CSV)
    code, out = run(folder)
    assert code == 0
    return folder, out


def test_column_with_held_bubbles_resumes_bit_for_bit(column_run, tmp_path, monkeypatch):
    """Cut at t ≈ 0.4 τ, before the second bubble's release at τ: the resumed run releases
    it at the same time and retraces the uninterrupted one."""
    full_folder, full = column_run
    folder, again = interrupted_and_resumed(COLUMN, COLUMN_CSV, tmp_path, monkeypatch, 4)
    assert_same_run(again, full, folder, full_folder)
    fb = 4.0 * math.pi / 3.0 * BOND
    sigma, ell0 = 2.0, 1.7
    ell_star = sigma + fb * sigma ** 2 / K
    early = [f for f in read_frames(folder / "t.h5") if f.time <= RELEASE]
    assert len(early) > 4
    for f in early:
        np.testing.assert_array_equal(f.positions[:2, 2], [0.0, 1.7])   # held
        ell = f.positions[2, 2] - f.positions[1, 2]
        ref = ell_star - (ell_star - ell0) * math.exp(-K * f.time / (sigma ** 2 * DRAG))
        assert ell == pytest.approx(ref, abs=1e-4)


@pytest.mark.parametrize("scheme", ["heun", "rosenbrock"])
def test_morse_witten_pair_resumes_bit_for_bit(tmp_path, monkeypatch, scheme):
    """The MW inner solve's warm start and the neighbour list are restored from the
    frame, so the resumed forces are the uninterrupted ones to the bit, under either time
    step (the L-stable one builds its stage matrix from the restored evaluation)."""
    text = PAIR + f'scheme = "{scheme}"\n'
    full_folder = write(tmp_path / "full", text, PAIR_CSV)
    code, full = run(full_folder)
    assert code == 0
    folder, again = interrupted_and_resumed(text, PAIR_CSV, tmp_path, monkeypatch, 2)
    assert_same_run(again, full, folder, full_folder)
    for f in read_frames(folder / "t.h5"):
        assert f.positions[:, 0].mean() == pytest.approx(0.95, abs=1e-12)


def test_a_file_with_only_its_first_frame_starts_again(tmp_path):
    """A lone bubble rising at F_b/drag (closed form): the file cut to its first frame
    (no integrator state yet) resumes as a fresh run."""
    text = COLUMN.replace("release_interval = 1.0", "release_interval = 0.0")
    csv = "x,y,z,radius\n0,0,0,1.0\n"
    full_folder = write(tmp_path / "full", text, csv)
    code, full = run(full_folder)
    assert code == 0
    folder = write(tmp_path / "first", text, csv)
    shutil.copy(full_folder / "t.h5", folder / "t.h5")
    truncate_copy(str(folder / "t.h5"), 1, lock=False).close()
    code, again = run(folder, "--resume")
    assert code == 0
    assert_same_run(again, full, folder, full_folder)
    v = 4.0 * math.pi / 3.0 * BOND / DRAG
    for f in read_frames(folder / "t.h5"):
        np.testing.assert_allclose(f.positions[0], [0.0, 0.0, v * f.time], atol=1e-12)


def test_resume_refuses_a_file_of_another_scenario_or_without_frames(column_run, tmp_path):
    full_folder, _ = column_run
    folder = write(tmp_path / "other", COLUMN.replace("drag = 1.0", "drag = 2.0"),
                   COLUMN_CSV)
    shutil.copy(full_folder / "t.h5", folder / "t.h5")
    code, out = run(folder, "--resume")
    assert code == 2 and "written by a different scenario" in out["error"]
    folder = write(tmp_path / "empty", COLUMN, COLUMN_CSV)
    shutil.copy(full_folder / "t.h5", folder / "t.h5")
    truncate_copy(str(folder / "t.h5"), 0, lock=False).close()
    code, out = run(folder, "--resume")
    assert code == 2 and "holds no complete frame" in out["error"]
