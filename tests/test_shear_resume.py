"""``mwsim run --resume`` of an athermal quasi-static shear run ([protocol] kind = "shear").

A run stopped by Ctrl-C after k states (KeyboardInterrupt raised as state k is about to
be recorded: the rows and frames of the k states before are written, as a real Ctrl-C
leaves them) and
resumed gives the uninterrupted run:

* the states after the cut bit for bit (strain, stress, pressure, z): the walk goes on
  from the last frame's positions and tilted box, re-wrapped as stored, with its contact
  forces as the warm start, exactly the uninterrupted run's inputs;
* the states before the cut evaluated again from their frames (at equilibrium already):
  stresses to 1e-9 of the stress scale (the relaxation's force_tol is 1e-10 γR0);
* the summary (yield stress, peak, events with their contact swaps) of all states: the
  events across the cut count the swaps from the stored contact table of the last frame.

The physics beside: the fcc crystal under Morse-Witten, cut before the tilt re-wraps at
γ = 1/2 and resumed across it, stays the affinely strained lattice (a Bravais lattice),
and a disordered harmonic packing's resumed summary holds plastic events with contact
swaps.
"""

import contextlib
import io
import json
import shutil

import numpy as np
import pytest

import mwsim.protocols.run as protocol_run
from mwsim.cli import main
from mwsim.io.h5md import frame_box, read_frame, read_observables, read_static
from mwsim.theory import lattices as lat
from protocol_scenes import fcc_shear

PACKING = """
[scene]
kind = "periodic"
[bubbles]
count = 16
radii = [1.0, 1.4]
[packing]
seed = 1
[model]
name = "harmonic"
[solver]
method = "lbfgs"
[protocol]
kind = "shear"
gas_fraction = [0.75]
strain = [0.2, 0.35]
step = 0.05
"""

FCC_MW = fcc_shear("0.76", (0.45, 0.55), 0.05, "morse-witten")


def run(folder, *extra, stop_after=None, monkeypatch=None):
    """(exit status, --json object, stderr) of ``mwsim run`` in ``folder``; ``stop_after``:
    Ctrl-C once that many states are recorded (as the next one is about to be)."""
    if stop_after is not None:
        calls = [0]
        row = protocol_run.state_row

        def interrupt(state):
            calls[0] += 1
            if calls[0] > stop_after:
                raise KeyboardInterrupt
            return row(state)

        monkeypatch.setattr(protocol_run, "state_row", interrupt)
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(["run", str(folder / "s.toml"), "-o", str(folder / "t.h5"), "--json",
                     "--quiet", *extra])
    if stop_after is not None:
        monkeypatch.undo()
    return code, json.loads(out.getvalue()), err.getvalue()


@pytest.fixture(scope="module")
def packing_run(tmp_path_factory):
    folder = tmp_path_factory.mktemp("packing")
    (folder / "s.toml").write_text(PACKING)
    code, out, _ = run(folder)
    assert code == 0
    return folder, out


def interrupted_and_resumed(full_folder, tmp_path, monkeypatch, k):
    shutil.copy(full_folder / "s.toml", tmp_path / "s.toml")
    code, out, _ = run(tmp_path, "--force", stop_after=k, monkeypatch=monkeypatch)
    assert code == 130
    assert "continue with" in out["error"] and out["error"].endswith("--resume")
    assert f"at state {k - 1}" in out["error"]
    assert read_static(str(tmp_path / "t.h5"))["frames"] == k
    code, again, _ = run(tmp_path, "--resume")
    assert code == 0
    return again


def assert_same_states(again, full, k, atol):
    assert [s["strain"] for s in again["states"]] == [s["strain"] for s in full["states"]]
    for i, (a, b) in enumerate(zip(again["states"], full["states"])):
        if i >= k:                                  # relaxed after the resume: exact
            assert a["stress"] == b["stress"] and a["pressure"] == b["pressure"]
            assert a["z"] == b["z"] and a["force_histogram"] == b["force_histogram"]
        else:                                       # evaluated again from the frame
            np.testing.assert_allclose(a["stress"], b["stress"], rtol=0, atol=atol)
            assert a["z"] == b["z"]
    assert again["stopped"]["reason"] == full["stopped"]["reason"] == "end"


def assert_same_summary(again, full, atol):
    s, f = again["shear"], full["shear"]
    assert s["yield_stress"] == pytest.approx(f["yield_stress"], abs=atol)
    assert s["peak_stress"] == pytest.approx(f["peak_stress"], abs=atol)
    assert s["peak_strain"] == f["peak_strain"]
    assert [e["strain"] for e in s["events"]] == [e["strain"] for e in f["events"]]
    assert [e["swaps"] for e in s["events"]] == [e["swaps"] for e in f["events"]]
    np.testing.assert_allclose([e["stress_drop"] for e in s["events"]],
                               [e["stress_drop"] for e in f["events"]], rtol=0, atol=atol)


def test_interrupted_packing_resumes_to_the_uninterrupted_run(packing_run, tmp_path,
                                                              monkeypatch):
    """Cut after γ = 0.25, just before the plastic event at γ = 0.3: the swaps of that
    event compare the last frame's stored contacts with the first state relaxed after
    the resume."""
    k = 2
    folder, full = packing_run
    assert full["shear"]["events"] and any(e["swaps"] for e in full["shear"]["events"])
    again = interrupted_and_resumed(folder, tmp_path, monkeypatch, k)
    scale = max(abs(v) for s in full["states"] for row in s["stress"] for v in row)
    assert_same_states(again, full, k, 1e-9 * scale)
    assert_same_summary(again, full, 1e-9 * scale)
    path = str(tmp_path / "t.h5")
    rows = read_observables(path)
    assert rows["step"].tolist() == list(range(len(full["states"])))
    np.testing.assert_array_equal(rows["pressure"], [s["pressure"] for s in full["states"]])
    for i in (k - 1, k):                     # the box of each frame: tilt γ L_y, re-wrapped
        box = frame_box(read_frame(path, i))
        L = box.lengths
        xy = (full["states"][i]["strain"] * L[1] + 0.5 * L[0]) % L[0] - 0.5 * L[0]
        assert box.tilt[0] == pytest.approx(xy, abs=1e-12)


def test_morse_witten_fcc_resumes_across_the_tilt_flip(tmp_path, monkeypatch):
    """fcc cut at γ = 0.45 and resumed across the tilt re-wrap at γ = 1/2 (the warm
    start's image shifts remapped from the frame's contacts): the states after the cut are
    the uninterrupted run's bit for bit, and every state is the affinely strained lattice
    (a Bravais lattice, each bubble a centre of inversion: its centres stay at x0 + γ y0
    modulo the state's box)."""
    from mwsim.scenes.builders import periodic_lattice

    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "s.toml").write_text(FCC_MW)
    code, full, _ = run(tmp_path / "full")
    assert code == 0 and len(full["states"]) == 3
    (tmp_path / "cut").mkdir()
    again = interrupted_and_resumed(tmp_path / "full", tmp_path / "cut", monkeypatch, 1)
    scale = max(abs(v) for s in full["states"] for row in s["stress"] for v in row)
    assert_same_states(again, full, 1, 1e-9 * scale)
    assert_same_summary(again, full, 1e-9 * scale)
    x0 = periodic_lattice("fcc", (1, 1, 1), 0.76).positions
    path = str(tmp_path / "cut" / "t.h5")
    tilts = []
    for i, s in enumerate(again["states"]):
        frame = read_frame(path, i)
        edges = frame_box(frame).edges
        u = (frame.positions - x0 @ lat.voigt_gradient(5, s["strain"]).T) @ np.linalg.inv(edges)
        np.testing.assert_allclose(u, np.rint(u), rtol=0, atol=1e-9)
        tilts.append(edges[1, 0])
    assert tilts[0] > 0 > tilts[1]              # re-wrapped into [-Lx/2, Lx/2) at 0.5


def test_resume_refuses_another_scenario_and_every_above_one(packing_run, tmp_path):
    folder, _ = packing_run
    shutil.copy(folder / "t.h5", tmp_path / "t.h5")
    (tmp_path / "s.toml").write_text(PACKING.replace("step = 0.05", "step = 0.1"))
    code, out, _ = run(tmp_path, "--resume")
    assert code == 2 and "written by a different scenario" in out["error"]
    (tmp_path / "s.toml").write_text(PACKING)
    code, out, _ = run(tmp_path, "--resume", "--every", "2")
    assert code == 2 and "one frame per state" in out["error"]
