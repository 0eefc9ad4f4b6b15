"""H5MD layout, round trip, and survival of a writer killed with SIGKILL."""

import os
import signal
import subprocess
import sys
import textwrap
import time

import h5py
import numpy as np
import pytest

from mwsim.io.h5md import Frame, TrajectoryWriter, read_frame, read_static, summarize, truncate_copy


def make_frame(step, n=4, m=3):
    rng = np.random.default_rng(step)
    return Frame(step=step, positions=rng.normal(size=(n, 3)),
                 contacts={"a": np.arange(m), "b": np.r_[np.arange(1, m), -1], "wall": np.r_[[-1] * (m - 1), 0],
                           "shift": np.zeros((m, 3), int), "force": rng.uniform(size=m),
                           "x_a": -rng.uniform(size=m), "x_b": -rng.uniform(size=m), "gap": -rng.uniform(size=m)},
                 observables={"energy": 1.0 * step, "residual": 1e-3 / (step + 1), "pressure": None,
                              "max_force": 0.5},
                 restart={"velocities": rng.normal(size=(n, 3)), "dt": 0.1, "alpha": 0.05,
                          "n_since_negative": step, "step": step})


def test_layout_and_round_trip(tmp_path):
    p = tmp_path / "t.h5"
    with TrajectoryWriter(p, np.ones(4), [5.0, 0, 0], (["cap"], [[0, 0, 3]], [[0, 0, -1]]),
                          scenario_text="[scene]\nkind = 'custom'\n", parameters={"model": "harmonic"}) as w:
        frames = [make_frame(s) for s in (0, 10, 20)]
        for fr in frames:
            w.append(fr)
    with h5py.File(p, "r") as f:
        assert tuple(f["h5md"].attrs["version"]) == (1, 1)
        assert f["h5md/creator"].attrs["name"] == "mwsim" and "name" in f["h5md/author"].attrs
        assert f["particles/bubbles/position/value"].shape == (3, 4, 3)
        assert list(f["particles/bubbles/box"].attrs["boundary"]) == [b"periodic", b"none", b"none"]
        edges = f["particles/bubbles/box/edges"]
        assert edges["value"].shape == (3, 3, 3)
        np.testing.assert_array_equal(edges["value"][1], np.diag([5.0, 0, 0]))
        np.testing.assert_array_equal(edges["step"][()], [0, 10, 20])
        np.testing.assert_array_equal(edges["time"][()], [0.0, 10.0, 20.0])
        assert f["particles/bubbles/position/value"].chunks is not None
        for name in ("energy", "residual", "pressure", "max_force"):
            assert f[f"observables/{name}/value"].shape == (3,)
        assert "scenario" in f["parameters"].attrs
    back = read_frame(p, 1)
    np.testing.assert_array_equal(back.positions, frames[1].positions)
    for k in frames[1].contacts:
        np.testing.assert_array_equal(back.contacts[k], frames[1].contacts[k])
    assert back.observables["pressure"] is None and back.observables["energy"] == 10.0
    np.testing.assert_array_equal(back.restart["velocities"], frames[1].restart["velocities"])
    assert back.restart["n_since_negative"] == 10 and back.step == 10
    np.testing.assert_array_equal(back.box, np.diag([5.0, 0, 0]))
    st = read_static(p)
    assert st["walls"][0] == ["cap"] and st["parameters"]["model"] == "harmonic"
    np.testing.assert_array_equal(st["box_edges"], [5.0, 0, 0])
    assert "box_edges" not in st["parameters"]
    assert summarize(p)["frames"] == 3


def test_a_frame_box_is_stored_per_frame(tmp_path):
    """A box that changes between frames (compression, shear) is kept frame by frame."""
    p = tmp_path / "b.h5"
    sheared = np.array([[4.0, 0, 0], [0.5, 4.0, 0], [0, 0, 3.9]])
    with TrajectoryWriter(p, np.ones(4), [4.0, 4.0, 4.0]) as w:
        w.append(make_frame(0))
        fr = make_frame(1)
        fr.box = sheared
        w.append(fr)
    np.testing.assert_array_equal(read_frame(p, 0).box, np.diag([4.0, 4.0, 4.0]))
    np.testing.assert_array_equal(read_frame(p, 1).box, sheared)
    w = truncate_copy(p, 2)
    w.close()
    np.testing.assert_array_equal(read_frame(p, 1).box, sheared)


def write_static_box_layout(path, frames):
    """A file in the layout with a time-independent box: ``box/edges`` one (3,) dataset."""
    with TrajectoryWriter(path, np.ones(4), [5.0, 6.0, 0], parameters={"model": "mw"}) as w:
        for fr in frames:
            w.append(fr)
    with h5py.File(path, "r+") as f:
        box = f["particles/bubbles/box"]
        del box["edges"]
        box.create_dataset("edges", data=np.array([5.0, 6.0, 0]))
        del f["parameters"].attrs["box_edges"]


def test_files_with_a_time_independent_box_still_read_and_resume(tmp_path):
    p = tmp_path / "old.h5"
    frames = [make_frame(s) for s in (0, 10)]
    write_static_box_layout(p, frames)
    st = read_static(p)
    np.testing.assert_array_equal(st["box_edges"], [5.0, 6.0, 0])
    assert st["frames"] == 2 and st["parameters"] == {"model": "mw", "mwsim_version":
                                                      st["parameters"]["mwsim_version"]}
    back = read_frame(p, 1)
    np.testing.assert_array_equal(back.positions, frames[1].positions)
    np.testing.assert_array_equal(back.box, np.diag([5.0, 6.0, 0]))
    assert summarize(p)["box_edges"] == [5.0, 6.0, 0]
    w = truncate_copy(p, 1)                  # resuming rewrites it in the current layout
    w.append(make_frame(20))
    w.close()
    with h5py.File(p, "r") as f:
        assert f["particles/bubbles/box/edges/value"].shape == (2, 3, 3)
    assert read_static(p)["frames"] == 2
    np.testing.assert_array_equal(read_frame(p, -1).box, np.diag([5.0, 6.0, 0]))


WRITER = textwrap.dedent("""
    import sys, numpy as np
    sys.path.insert(0, {tests!r})
    from test_io_h5md import make_frame
    from mwsim.io.h5md import TrajectoryWriter
    w = TrajectoryWriter({path!r}, np.ones(4), [0, 0, 0])
    print("ready", flush=True)
    s = 0
    while True:
        w.append(make_frame(s)); s += 1
""")


def test_file_survives_sigkill_and_resumes_from_its_last_complete_frame(tmp_path):
    p = str(tmp_path / "k.h5")
    code = WRITER.format(tests=os.path.dirname(__file__), path=p)
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE)
    assert proc.stdout.readline().strip() == b"ready"
    time.sleep(1.0)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    st = read_static(p)
    n = st["frames"]
    assert n > 2
    last = read_frame(p, -1)
    ref = make_frame(last.step)
    np.testing.assert_array_equal(last.positions, ref.positions)
    np.testing.assert_array_equal(last.contacts["force"], ref.contacts["force"])
    w = truncate_copy(p)
    w.append(make_frame(last.step + 1))
    w.close()
    assert read_static(p)["frames"] == n + 1
    np.testing.assert_array_equal(read_frame(p, -1).positions, make_frame(last.step + 1).positions)
    with h5py.File(p, "r") as f:          # a cleanly closed file again
        assert f["h5md"].attrs["frames"] == n + 1
