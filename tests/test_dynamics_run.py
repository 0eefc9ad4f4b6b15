"""``mwsim run`` of a scenario with a ``[dynamics]`` table: the scene is integrated in time,
the trajectory carries t in τ, ``--json`` adds time, steps and rejected_steps; bad values
of the table are exit-2 errors naming table, key, value and what is allowed."""

import json
import math

import h5py
import numpy as np
import pytest

from mwsim.cli import main

BOND, DRAG, DURATION = 0.06, 2.0, 3.0

SCENARIO = f"""
[scene]
kind = "custom"
[bubbles]
file = "one.csv"
[gravity]
bond = {BOND}
direction = [0, 0, -1]
[model]
name = "morse-witten"
[dynamics]
drag = {DRAG}
duration = {DURATION}
every = 2
"""


def _write(tmp_path, text=SCENARIO):
    (tmp_path / "one.csv").write_text("x,y,z,radius\n0,0,0,1.0\n")
    path = tmp_path / "rise.toml"
    path.write_text(text)
    return str(path)


def test_dynamics_table_integrates_in_time(tmp_path, capsys):
    """A lone bubble rises at F_buoy/drag = (4π/3) Bo/drag (closed form): the final
    position in --json and every frame of the trajectory (z = v t, t in τ)."""
    traj = str(tmp_path / "rise.h5")
    rc = main(["run", _write(tmp_path), "--json", "--quiet", "-o", traj])
    assert rc == 0
    js = json.loads(capsys.readouterr().out)
    v = 4.0 * math.pi / 3.0 * BOND / DRAG
    assert js["time"] == pytest.approx(DURATION)
    assert js["steps"] >= 1 and js["rejected_steps"] == 0
    assert js["converged"] is True and js["residual"] == pytest.approx(DRAG * v)
    assert js["bubbles"][0]["position"] == pytest.approx([0.0, 0.0, v * DURATION], abs=1e-12)
    assert js["units"]["time"].startswith("tau")
    with h5py.File(traj, "r") as f:
        t = f["particles/bubbles/position/time"][:]
        z = f["particles/bubbles/position/value"][:, 0, 2]
        assert f["parameters"].attrs["time_unit"] == "tau"
        assert "eta*R0/gamma" in f["parameters"].attrs["time_unit_definition"]
    assert t[0] == 0.0 and t[-1] == pytest.approx(DURATION) and np.all(np.diff(t) > 0)
    np.testing.assert_allclose(z, v * t, atol=1e-12)


@pytest.mark.parametrize("line, words", [
    ("drag = 0", "[dynamics] drag = 0.0: must be > 0"),
    ("pair_drag = -1", "[dynamics] pair_drag = -1.0: must be ≥ 0"),
    ("wall_drag = -0.5", "[dynamics] wall_drag = -0.5: must be ≥ 0"),
    ("duration = 0", "[dynamics] duration = 0.0: must be > 0"),
    ("tolerance = -1e-6", "[dynamics] tolerance = -1e-06: must be > 0"),
    ("every = 0", "[dynamics] every = 0: must be ≥ 1"),
    ("release_interval = -1", "[dynamics] release_interval = -1.0: must be ≥ 0"),
    ("speed = 1", "[dynamics] speed: unknown key"),
])
def test_bad_dynamics_values_exit_2_naming_key_and_allowed(tmp_path, capsys, line, words):
    key = line.split(" = ")[0]
    lines = [ln for ln in SCENARIO.splitlines() if not ln.startswith(f"{key} =")]
    text = "\n".join(lines) + f"\n{line}\n"
    rc = main(["run", _write(tmp_path, text), "--json", "--quiet"])
    assert rc == 2
    assert words in json.loads(capsys.readouterr().out)["error"]


def test_dynamics_without_duration_is_refused(tmp_path, capsys):
    text = SCENARIO.replace(f"duration = {DURATION}\n", "")
    rc = main(["run", _write(tmp_path, text), "--json", "--quiet"])
    assert rc == 2
    assert "[dynamics] duration: is required" in json.loads(capsys.readouterr().out)["error"]


def test_finished_dynamics_run_resumes_to_the_same_end(tmp_path, capsys):
    """--resume of a run that reached ``duration``: its last frame is the end, nothing is
    integrated again, and the report is the uninterrupted run's (the lone bubble at
    z = v t, closed form)."""
    scenario = _write(tmp_path)
    traj = str(tmp_path / "rise.h5")
    assert main(["run", scenario, "--json", "--quiet", "-o", traj]) == 0
    full = json.loads(capsys.readouterr().out)
    rc = main(["run", scenario, "--json", "--quiet", "-o", traj, "--resume"])
    assert rc == 0
    again = json.loads(capsys.readouterr().out)
    for key in ("time", "steps", "rejected_steps", "bubbles", "residual"):
        assert again[key] == full[key]
    v = 4.0 * math.pi / 3.0 * BOND / DRAG
    assert again["bubbles"][0]["position"] == pytest.approx([0.0, 0.0, v * DURATION],
                                                            abs=1e-12)
    with h5py.File(traj, "r") as f:
        t = f["particles/bubbles/position/time"][:]
    assert t[-1] == pytest.approx(DURATION) and np.all(np.diff(t) > 0)


def test_interrupted_dynamics_run_says_to_resume():
    from argparse import Namespace

    from mwsim.commands.run import interrupted_line
    from mwsim.runner import RunInterrupted

    stop = RunInterrupted(12, 3, "rise.h5")
    line = interrupted_line(Namespace(file="rise.toml", output=None), stop)
    assert "at step 12 (3 complete frame(s) in rise.h5)" in line
    assert line.endswith("mwsim run rise.toml --resume")
