"""Trajectories stay safe: one writer per file, no silent overwrite, output paths checked
before any work, a full disk keeps the complete frames resumable, Ctrl-C ends in one line
(exit 130), and ``--json`` prints one object for every outcome."""

import errno
import json
import os
import resource
import signal
import socket
import subprocess
import sys
import time

import numpy as np
import pytest

from mwsim.cli import main
from mwsim.io.h5md import (TrajectoryLock, TrajectoryLockedError, TrajectoryWriter, read_frame,
                           read_static)

from cli_runs import SCENARIO, frames, mwsim, popen

OTHER = SCENARIO.replace("count = 6", "count = 7")


@pytest.fixture
def scen(tmp_path):
    path = tmp_path / "train.toml"
    path.write_text(SCENARIO)
    return path


def wait_for_frames(proc, path, n=1, timeout=180):
    t0 = time.time()
    while frames(path) < n and proc.poll() is None and time.time() - t0 < timeout:
        time.sleep(0.02)
    assert proc.poll() is None, "the run ended before it could be stopped: " + proc.stderr.read()
    assert frames(path) >= n


def run_json(capsys, *args):
    rc = main(["run", *map(str, args), "--json", "--quiet"])
    out = capsys.readouterr()
    return rc, json.loads(out.out), out.err


# --- one writer per trajectory --------------------------------------------------------------

def test_a_second_run_on_the_same_trajectory_is_refused_naming_the_first(tmp_path, scen):
    other = tmp_path / "other.toml"
    other.write_text(OTHER)
    traj = tmp_path / "t.h5"
    first = popen("run", str(scen), "-o", str(traj), "--quiet")
    try:
        wait_for_frames(first, traj)
        first.send_signal(signal.SIGSTOP)       # holds the file while the second one starts
        second = mwsim("run", str(other), "-o", str(traj), "--force", "--quiet")
        resumed = mwsim("run", str(scen), "-o", str(traj), "--resume", "--quiet")
    finally:
        first.send_signal(signal.SIGCONT)
    assert first.wait(timeout=300) == 0, first.stderr.read()
    for r in (second, resumed):
        assert r.returncode == 2, r.stderr
        assert f"being written by process {first.pid} on host {socket.gethostname()}" in r.stderr
        assert "Traceback" not in r.stderr
    static = read_static(traj)                  # the first run's scenario and frames only
    assert static["scenario"].strip() == SCENARIO.strip() and static["radii"].shape == (6,)
    assert static["frames"] > 10 and read_frame(traj, -1).positions.shape == (6, 3)
    assert not os.path.exists(str(traj) + ".lock")


def test_a_lock_of_a_process_that_ended_is_taken_over_with_a_note(tmp_path, scen, capsys):
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    traj = tmp_path / "t.h5"
    (tmp_path / "t.h5.lock").write_text(f"{dead.pid} {socket.gethostname()}\n")
    rc = main(["run", str(scen), "-o", str(traj)])
    out = capsys.readouterr().out
    assert rc == 0 and f"took over the lock {traj}.lock of process {dead.pid}" in out
    assert frames(traj) > 10 and not os.path.exists(str(traj) + ".lock")


def test_a_lock_held_on_another_host_or_by_a_live_process_is_refused(tmp_path):
    path = tmp_path / "t.h5"
    (tmp_path / "t.h5.lock").write_text("4242 other-host\n")
    with pytest.raises(TrajectoryLockedError, match="process 4242 on host other-host"):
        TrajectoryWriter(path, np.ones(2), [0, 0, 0])
    assert not path.exists()
    os.unlink(tmp_path / "t.h5.lock")
    with TrajectoryWriter(path, np.ones(2), [0, 0, 0]):
        with pytest.raises(TrajectoryLockedError, match=f"process {os.getpid()} "):
            TrajectoryLock(path).acquire()
    assert not (tmp_path / "t.h5.lock").exists()


# --- no silent overwrite --------------------------------------------------------------------

def test_a_rerun_is_refused_unless_force_or_resume(tmp_path, scen, capsys):
    traj = tmp_path / "t.h5"
    assert main(["run", str(scen), "-o", str(traj), "--quiet"]) == 0
    before = traj.read_bytes()
    assert main(["run", str(scen), "-o", str(traj), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "exists" in err and "--force" in err and "--resume" in err
    assert traj.read_bytes() == before
    assert main(["run", str(scen), "-o", str(traj), "--quiet", "--force"]) == 0
    assert main(["run", str(scen), "-o", str(traj), "--quiet", "--resume"]) == 0


# --- output paths checked before any work ---------------------------------------------------

def no_work(monkeypatch):
    def fail(*a, **k):
        raise AssertionError("the scene was built before the output path was checked")
    monkeypatch.setattr("mwsim.scenes.scenario.build_scene", fail)


@pytest.mark.parametrize("where, message", [("missing/t.h5", "does not exist"),
                                            ("folder", "is a directory")])
def test_run_checks_its_trajectory_path_before_any_work(tmp_path, scen, capsys, monkeypatch,
                                                        where, message):
    (tmp_path / "folder").mkdir()
    no_work(monkeypatch)
    rc, js, err = run_json(capsys, scen, "-o", tmp_path / where)
    assert rc == 2 and message in js["error"] and message in err
    assert err.count("\n") == 1 and "Traceback" not in err


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_run_refuses_a_read_only_folder(tmp_path, scen, capsys, monkeypatch):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    no_work(monkeypatch)
    rc, js, _ = run_json(capsys, scen, "-o", ro / "t.h5")
    assert rc == 2 and "not writable" in js["error"]


def test_a_read_only_folder_is_named(tmp_path, monkeypatch):
    from mwsim.errors import InputError
    from mwsim.io.paths import check_output_path

    monkeypatch.setattr(os, "access", lambda p, mode: False)
    with pytest.raises(InputError, match="is not writable"):
        check_output_path(tmp_path / "t.h5", "trajectory")


@pytest.mark.parametrize("where, message", [("missing/x.png", "does not exist"),
                                            ("folder", "is a directory")])
def test_render_checks_its_output_before_any_work(tmp_path, capsys, monkeypatch, where, message):
    (tmp_path / "folder").mkdir()
    traj = tmp_path / "t.h5"
    with TrajectoryWriter(traj, np.ones(2), [0, 0, 0]):
        pass
    monkeypatch.setitem(sys.modules, "mwsim.views.render", None)   # rendering must not start
    assert main(["render", str(traj), "-o", str(tmp_path / where)]) == 2
    err = capsys.readouterr().err
    assert message in err and "-o/--output" in err and err.count("\n") == 1


# --- a full disk ----------------------------------------------------------------------------

def test_a_full_disk_keeps_the_complete_frames_and_they_resume(tmp_path, scen, capsys,
                                                              monkeypatch):
    ref = tmp_path / "ref.h5"
    rc, ref_js, _ = run_json(capsys, scen, "-o", ref)
    assert rc == 0
    write = TrajectoryWriter._write
    k = 7

    def disk_fills_after_k_frames(self, frame):
        if self.frames >= k:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        write(self, frame)
    monkeypatch.setattr(TrajectoryWriter, "_write", disk_fills_after_k_frames)
    traj = tmp_path / "t.h5"
    rc, js, err = run_json(capsys, scen, "-o", traj)
    assert rc == 2 and "No space left on device" in js["error"] and "--resume" in js["error"]
    assert isinstance(js["validity"], dict) and err.count("\n") == 1
    assert frames(traj) == k and not os.path.exists(str(traj) + ".lock")
    np.testing.assert_array_equal(read_frame(traj, -1).positions, read_frame(ref, k - 1).positions)

    monkeypatch.setattr(TrajectoryWriter, "_write", write)
    rc, js, _ = run_json(capsys, scen, "-o", traj, "--resume")
    assert rc == 0 and js["converged"] and frames(traj) == frames(ref)
    for a, b in zip(js["bubbles"], ref_js["bubbles"]):
        np.testing.assert_allclose(a["position"], b["position"], rtol=0, atol=1e-10)


def limit_file_size(limit):
    def preexec():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)    # writes past the limit fail (EFBIG)
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
    return preexec


def test_a_real_write_failure_ends_in_one_message_not_a_crash(tmp_path, scen):
    """The operating system refuses the writes (a file-size limit, as a full disk does):
    exit 2 with one line, no segmentation fault, the complete frames resume."""
    ref = tmp_path / "ref.h5"
    assert mwsim("run", str(scen), "-o", str(ref), "--quiet").returncode == 0
    size, n_ref = ref.stat().st_size, frames(ref)
    for limit, kept in ((size - 4000, "complete frame(s) are kept"),
                        (40_000, "holds no complete frame")):
        traj = tmp_path / f"t{limit}.h5"
        r = mwsim("run", str(scen), "-o", str(traj), "--quiet", preexec_fn=limit_file_size(limit))
        assert r.returncode == 2, (r.returncode, r.stderr)
        assert "File too large" in r.stderr and kept in r.stderr
        assert r.stderr.count("\n") == 1, r.stderr
        assert not os.path.exists(str(traj) + ".lock")
    traj = tmp_path / f"t{size - 4000}.h5"
    assert 0 < frames(traj) < n_ref
    r = mwsim("run", str(scen), "-o", str(traj), "--quiet", "--resume")
    assert r.returncode == 0, r.stderr
    assert frames(traj) == n_ref
    np.testing.assert_allclose(read_frame(traj, -1).positions, read_frame(ref, -1).positions,
                               rtol=0, atol=1e-10)


# --- Ctrl-C ---------------------------------------------------------------------------------

def test_ctrl_c_exits_130_with_one_line_saying_how_to_resume(tmp_path, scen):
    traj = tmp_path / "t.h5"
    proc = popen("run", str(scen), "-o", str(traj), "--quiet", "--json")
    wait_for_frames(proc, traj, 2)
    proc.send_signal(signal.SIGSTOP)
    n = frames(traj)
    proc.send_signal(signal.SIGINT)             # delivered when it continues
    proc.send_signal(signal.SIGCONT)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    resume = f"mwsim run {scen} -o {traj} --resume"
    assert lines[0].startswith("mwsim run: interrupted at step ") and lines[0].endswith(resume)
    js = json.loads(out)
    assert js["error"].startswith("interrupted at step") and isinstance(js["validity"], dict)
    assert frames(traj) >= n and not os.path.exists(str(traj) + ".lock")
    r = mwsim(*resume.split()[1:], "--quiet")
    assert r.returncode == 0, r.stderr


# --- --json: one object for every outcome ---------------------------------------------------

def test_ctrl_c_that_numba_wraps_is_still_an_interrupt(tmp_path, scen, capsys, monkeypatch):
    """A Ctrl-C that arrives while numba loads a cached kernel reaches the run as a
    SystemError caused by the KeyboardInterrupt: it ends as an interrupt (exit 130, the
    resume line, the complete frames kept), not as a crash."""
    from mwsim.engine.forcefield import ForceField

    evaluate = ForceField.evaluate
    calls = [0]

    def ctrl_c_inside_numba(self, positions):
        calls[0] += 1
        if calls[0] == 40:
            try:
                raise KeyboardInterrupt
            except KeyboardInterrupt as exc:
                raise SystemError("returned a result with an exception set") from exc
        return evaluate(self, positions)
    monkeypatch.setattr(ForceField, "evaluate", ctrl_c_inside_numba)
    traj = tmp_path / "t.h5"
    rc = main(["run", str(scen), "-o", str(traj), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 130, err
    assert err.strip().startswith("mwsim run: interrupted at step ") and "--resume" in err
    assert "Traceback" not in err and not os.path.exists(str(traj) + ".lock")

    def not_an_interrupt(self, positions):
        raise SystemError("a real crash")
    monkeypatch.setattr(ForceField, "evaluate", not_an_interrupt)
    with pytest.raises(SystemError, match="a real crash"):
        main(["run", str(scen), "-o", str(tmp_path / "u.h5"), "--quiet"])


def test_json_bad_input_prints_one_error_object(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text(SCENARIO.replace("count = 6", "count = -1"))
    rc, js, err = run_json(capsys, bad)
    assert rc == 2 and js["error"] and "count" in js["error"] and "count" in err
    assert js["converged"] is False and js["bubbles"] == []
    # the same keys as a result's validity object (tests/test_scenarios_run.py), all empty
    assert set(js["validity"]) == {"max_force", "contacts_above_1", "bound", "margin",
                                   "max_overlap", "overlap_bound", "definiteness_margin",
                                   "definiteness_bubble", "definiteness_contacts",
                                   "model_error", "model_error_uncalibrated"}
    with pytest.raises(SystemExit) as exc:                              # a usage error
        main(["run", str(bad), "--json", "--every", "x"])
    assert exc.value.code == 2 and "error" in json.loads(capsys.readouterr().out)


def test_validity_is_an_object_when_the_model_has_no_solution(scen):
    from mwsim.runner import RunOutcome, outcome_json
    from mwsim.scenes.schema import load

    out = RunOutcome(load(scen), None, "morse-witten", None, 0.0,
                     error="ModelValidityError: no solution")
    js = outcome_json(out)
    assert js["validity"] == {"max_force": None, "contacts_above_1": 0, "bound": None,
                              "margin": None, "max_overlap": None,
                              "overlap_bound": None, "definiteness_margin": None,
                              "definiteness_bubble": None, "definiteness_contacts": [],
                              "model_error": None, "model_error_uncalibrated": 0}
    assert js["error"] == "ModelValidityError: no solution"


@pytest.mark.parametrize("content", [b"not a trajectory\n", None])
def test_resume_of_a_file_that_is_no_trajectory_says_so(tmp_path, capsys, scen, content):
    """--resume of a text file, or of an HDF5 file without mwsim's groups: exit 2 with a
    message naming the file and what to do, not an h5py traceback."""
    import h5py

    traj = tmp_path / "t.h5"
    if content is None:
        with h5py.File(traj, "w") as f:
            f.create_group("other")
    else:
        traj.write_bytes(content)
    rc, js, _ = run_json(capsys, scen, "-o", traj, "--resume")
    assert rc == 2
    assert f"{traj} is not an mwsim trajectory" in js["error"]
    assert "run it again with --force" in js["error"]
