"""``mwsim run --resume`` of a ``[protocol] kind = "flow"`` run.

A flow run stopped by Ctrl-C after k frames (KeyboardInterrupt raised as frame k + 1 is
about to be written: the k frames before are complete, as a real Ctrl-C leaves them) and
resumed gives the uninterrupted run bit for bit: the states of both rates (stress,
stress_error, pressure, z), the ``"flow"`` summary, and every frame's step, time, box,
positions, contact forces and /series samples. Cut mid-rate, at the end of the first rate
and after the first frame; under a harmonic law and under Morse-Witten.

Physics of the resumed file, independent of the engine:

* each frame's box is the Lees-Edwards box of its strain, tilt xy = L_y γ(t) re-wrapped
  into [−L_x/2, L_x/2), γ(t) = γ̇_1 t in the first rate and 0.3 + γ̇_2 (t − 0.3/γ̇_1) in
  the second;
* the stress sample stored with each frame is the virial −(1/V) Σ_c F_c d_c ⊗ d_c / |d_c|
  of the frame's own contacts (d_c = x_b + s·edges − x_a), and its z is 2 × contacts / N;
* each state's stress and z are the time averages of its rate's samples over the window
  (the trapezoid rule over the samples, interpolated at the window's ends).
"""

import shutil

import h5py
import numpy as np
import pytest

import mwsim.dynamics.flow_run as flow_run
import mwsim.dynamics.shear_flow as shear_flow
from cli_runs import flow_scenario, read_frames, run_stopping
from mwsim.io.h5md import frame_box, read_static, truncate_copy

RATES, WINDOW = (0.2, 0.4), (0.1, 0.3)
SCENARIO = flow_scenario(RATES, WINDOW, step=0.1)
MW = flow_scenario(RATES, WINDOW, model="morse-witten")
STATE_KEYS = ("shear_rate", "strain", "stress", "stress_error", "pressure", "pressure_error",
              "z", "time", "steps", "rejected_steps")


pytestmark = pytest.mark.usefixtures("one_numba_thread")


def write(folder, text=SCENARIO):
    folder.mkdir(exist_ok=True)
    (folder / "s.toml").write_text(text)
    return folder


def run(folder, *extra, stop_after=None, monkeypatch=None):
    """(exit status, --json object) of ``mwsim run`` in ``folder``; ``stop_after``: Ctrl-C
    once that many frames are written."""
    return run_stopping(folder, flow_run, *extra, stop_after=stop_after,
                        monkeypatch=monkeypatch)


def frames(folder):
    return read_frames(folder / "t.h5")


def nothing_computed_again(monkeypatch):
    """A resumed run neither relaxes the start nor shears quasi-statically again."""
    def refuse(*args, **kwargs):
        raise AssertionError("computed again on --resume")

    monkeypatch.setattr(shear_flow, "_relaxed_start", refuse)
    monkeypatch.setattr(flow_run, "_quasistatic_yield_stress", refuse)


def cut_and_resume(tmp_path, monkeypatch, k, text=SCENARIO):
    folder = write(tmp_path / f"cut{k}", text)
    code, out = run(folder, stop_after=k, monkeypatch=monkeypatch)
    assert code == 130
    assert "continue with" in out["error"] and out["error"].endswith("--resume")
    assert read_static(str(folder / "t.h5"))["frames"] == k
    nothing_computed_again(monkeypatch)
    code, again = run(folder, "--resume")
    monkeypatch.undo()
    assert code == 0, again
    return folder, again


def assert_same_run(again, full, folder, full_folder):
    assert [{k: s[k] for k in STATE_KEYS} for s in again["states"]] == \
        [{k: s[k] for k in STATE_KEYS} for s in full["states"]]
    for key in ("flow", "time", "steps", "rejected_steps", "residual", "stopped"):
        assert again[key] == full[key]
    assert [b["position"] for b in again["bubbles"]] == [b["position"] for b in full["bubbles"]]
    mine, theirs = frames(folder), frames(full_folder)
    assert [f.step for f in mine] == [f.step for f in theirs]
    assert [f.time for f in mine] == [f.time for f in theirs]
    for a, b in zip(mine, theirs):
        np.testing.assert_array_equal(a.positions, b.positions)
        np.testing.assert_array_equal(a.box, b.box)
        np.testing.assert_array_equal(a.contacts["force"], b.contacts["force"])
        for name in b.series:
            np.testing.assert_array_equal(a.series[name], b.series[name])


def assert_flow_physics(folder, out):
    """The module docstring's three checks on the (resumed) trajectory."""
    fs = frames(folder)
    L = frame_box(fs[0]).lengths
    t1 = WINDOW[1] / RATES[0]
    for f in fs:
        gamma = RATES[0] * f.time if f.time <= t1 else WINDOW[1] + RATES[1] * (f.time - t1)
        xy = (gamma * L[1] + 0.5 * L[0]) % L[0] - 0.5 * L[0]
        assert frame_box(f).tilt[0] == pytest.approx(xy, abs=1e-9)
        c = f.contacts
        d = (f.positions[c["b"]] + c["shift"] @ f.box - f.positions[c["a"]])
        ell = np.linalg.norm(d, axis=1)
        virial = -np.einsum("c,ci,cj->ij", c["force"] / ell, d, d) / float(np.prod(L))
        np.testing.assert_allclose(f.series["stress"][-1], virial, rtol=1e-9, atol=1e-15)
        assert f.series["z"][-1] == 2.0 * len(c["a"]) / len(f.positions)
    rows = {name: np.concatenate([f.series[name] for f in fs]) for name in fs[0].series}
    for j, (rate, state) in enumerate(zip(RATES, out["states"])):
        mine = rows["rate_index"] == j
        t, sigma, z = rows["time"][mine], rows["stress"][mine], rows["z"][mine]
        a, b = WINDOW[0] / rate, WINDOW[1] / rate
        grid = np.concatenate([[a], t[(t > a) & (t < b)], [b]])

        def mean(y):
            return np.trapezoid(np.interp(grid, t, y), grid) / (b - a)

        ref = [[mean(sigma[:, i, k]) for k in range(3)] for i in range(3)]
        np.testing.assert_allclose(state["stress"], ref, rtol=1e-9, atol=1e-14)
        assert state["z"] == pytest.approx(mean(z), rel=1e-12)


@pytest.fixture(scope="module")
def harmonic_run(tmp_path_factory):
    folder = write(tmp_path_factory.mktemp("full"))
    code, out = run(folder)
    assert code == 0, out
    return folder, out


def test_cut_mid_rate_resumes_bit_for_bit(harmonic_run, tmp_path, monkeypatch):
    full_folder, full = harmonic_run
    folder, again = cut_and_resume(tmp_path, monkeypatch, 3)
    assert_same_run(again, full, folder, full_folder)
    assert_flow_physics(folder, again)


def test_cut_between_rates_resumes_bit_for_bit(harmonic_run, tmp_path, monkeypatch):
    """The last complete frame ends the first rate: the second begins from it."""
    full_folder, full = harmonic_run
    end = [f.time for f in frames(full_folder)].index(WINDOW[1] / RATES[0])
    folder, again = cut_and_resume(tmp_path, monkeypatch, end + 1)
    assert_same_run(again, full, folder, full_folder)
    assert_flow_physics(folder, again)
    assert again["flow"]["quasistatic_yield_stress"] is not None


def test_cut_after_the_first_frame_starts_from_the_recorded_relaxed_start(
        harmonic_run, tmp_path, monkeypatch):
    full_folder, full = harmonic_run
    folder, again = cut_and_resume(tmp_path, monkeypatch, 1)
    assert_same_run(again, full, folder, full_folder)


def test_morse_witten_flow_resumes_bit_for_bit(tmp_path, monkeypatch):
    """The MW inner solve's warm start, renamed at each tilt flip, and the neighbour list
    of the sheared box are restored from the frame: the resumed forces are the
    uninterrupted ones to the bit."""
    full_folder = write(tmp_path / "full", MW)
    code, full = run(full_folder)
    assert code == 0, full
    n = len(frames(full_folder))
    folder, again = cut_and_resume(tmp_path, monkeypatch, n - 3, MW)
    assert_same_run(again, full, folder, full_folder)


def test_resume_refuses_another_scenario_a_file_without_frames_or_samples(harmonic_run,
                                                                          tmp_path):
    full_folder, _ = harmonic_run
    folder = write(tmp_path / "other", SCENARIO.replace("drag = 1.0", "drag = 2.0"))
    shutil.copy(full_folder / "t.h5", folder / "t.h5")
    code, out = run(folder, "--resume")
    assert code == 2 and "written by a different scenario" in out["error"]
    folder = write(tmp_path / "empty")
    shutil.copy(full_folder / "t.h5", folder / "t.h5")
    truncate_copy(str(folder / "t.h5"), 0, lock=False).close()
    code, out = run(folder, "--resume")
    assert code == 2 and "holds no complete frame" in out["error"]
    assert out["error"].endswith("run it again with --force")
    folder = write(tmp_path / "bare")
    shutil.copy(full_folder / "t.h5", folder / "t.h5")
    with h5py.File(folder / "t.h5", "r+") as f:
        del f["series"]
    code, out = run(folder, "--resume")
    assert code == 2 and "holds no /series" in out["error"]
    assert out["error"].endswith("run it again with --force")
