"""The frames section of ``mwsim bench`` (mwsim.bench.frames) at N = 64, one start: every
method through ``mwsim run`` with the default frames and without, in processes of their
own. Independent of the section's own figures: the two runs of each method are the same
run (frames observe it), the trajectory holds the first frame at step 0 and the final
one at the run's last step, and the report prints the section."""

import numpy as np
import pytest

from mwsim.bench import frames
from mwsim.bench.peers import METHODS


@pytest.fixture(scope="module")
def section(frames_section_tiny):
    return frames_section_tiny


def test_every_method_runs_the_same_with_frames_and_without(section):
    assert [r["method"] for r in section["rows"]] == list(METHODS)
    for r in section["rows"]:
        assert r["same_run"], r
        assert r["frames"] >= 2 and r["megabytes"] > 0
        assert r["wall_s_frames"] > 0 and r["wall_s_none"] > 0
    assert {s["method"] for s in section["summary"]} == set(METHODS)


def test_the_trajectory_holds_the_first_and_the_final_frame(tmp_path):
    from mwsim.bench.peers import write_scenarios
    from mwsim.io.h5md import read_frame, read_static

    toml = write_scenarios(tmp_path, 64, 3, ("harmonic-fire",))["harmonic-fire"]
    run = frames.run_once(toml, 1, tmp_path / "t.h5")
    n = read_static(str(tmp_path / "t.h5"))["frames"]
    assert read_frame(str(tmp_path / "t.h5"), 0).step == 0
    last = read_frame(str(tmp_path / "t.h5"), n - 1)
    assert last.step == run["steps"]
    # the JSON gives lengths in the scenario's unit (R0 times its length, 1 up to round-off)
    np.testing.assert_allclose(last.positions, run["positions"], rtol=1e-14, atol=1e-13)


def test_report_prints_the_section(section):
    text = frames.markdown(section)
    assert "| 64 | harmonic-fire | 1 |" in text and "Every start" in text


def test_bad_sizes_are_refused():
    from mwsim.errors import InputError

    with pytest.raises(InputError, match="frames section"):
        frames.frames_section((), (0,))
