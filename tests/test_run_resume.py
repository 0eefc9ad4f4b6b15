"""`mwsim run --resume` after kill -9 ends in the state of an uninterrupted run (1e-10)."""

import json
import signal
import subprocess
import sys
import time

import numpy as np

from mwsim.io.h5md import read_frame

from cli_runs import SCENARIO, frames, mwsim

def test_sigkill_then_resume_equals_uninterrupted(tmp_path):
    scen = tmp_path / "train.toml"
    scen.write_text(SCENARIO)
    ref = mwsim("run", str(scen), "-o", str(tmp_path / "ref.h5"), "--json", "--quiet")
    assert ref.returncode == 0, ref.stderr
    ref_js = json.loads(ref.stdout)
    n_ref = frames(tmp_path / "ref.h5")
    assert n_ref > 20

    killed = tmp_path / "killed.h5"
    proc = subprocess.Popen([sys.executable, "-m", "mwsim.cli", "run", str(scen), "-o",
                             str(killed), "--quiet"], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    t0 = time.time()
    while frames(killed) < n_ref // 3 and time.time() - t0 < 120 and proc.poll() is None:
        time.sleep(0.02)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    n_killed = frames(killed)
    assert 0 < n_killed < n_ref, "the run must be killed mid-way"
    last = read_frame(killed, -1)
    np.testing.assert_array_equal(last.positions, read_frame(tmp_path / "ref.h5", n_killed - 1).positions)

    res = mwsim("run", str(scen), "-o", str(killed), "--resume", "--json", "--quiet")
    assert res.returncode == 0, res.stderr
    js = json.loads(res.stdout)
    assert js["converged"] and js["iterations"] == ref_js["iterations"]
    for a, b in zip(js["bubbles"], ref_js["bubbles"]):
        np.testing.assert_allclose(a["position"], b["position"], rtol=0, atol=1e-10)
        np.testing.assert_allclose([c["force"] for c in a["contacts"]],
                                   [c["force"] for c in b["contacts"]], rtol=0, atol=1e-10)
    assert frames(killed) == n_ref
    np.testing.assert_allclose(read_frame(killed, -1).positions,
                               read_frame(tmp_path / "ref.h5", -1).positions, rtol=0, atol=1e-10)


def test_resume_refuses_a_file_of_another_scenario(tmp_path):
    scen = tmp_path / "train.toml"
    scen.write_text(SCENARIO)
    assert mwsim("run", str(scen), "-o", str(tmp_path / "t.h5"), "--quiet").returncode == 0
    other = tmp_path / "other.toml"
    other.write_text(SCENARIO.replace("count = 6", "count = 7"))
    r = mwsim("run", str(other), "-o", str(tmp_path / "t.h5"), "--resume", "--quiet")
    assert r.returncode == 2 and "different scenario" in r.stderr
    r = mwsim("run", str(scen), "-o", str(tmp_path / "none.h5"), "--resume", "--quiet")
    assert r.returncode == 2 and "does not exist" in r.stderr
