"""``[output] every = "auto"``, a relaxation's default: frames cost at most FRAME_SHARE of
the run (mwsim.runner.FrameThrottle), whatever a frame weighs against a step; a fixed
``every`` keeps its fixed interval; a run resumed from a file written so retraces the
uninterrupted run."""

import numpy as np
import pytest

from cli_runs import SCENARIO as TRAIN
from mwsim.io.h5md import read_frame, read_static
from mwsim.runner import AUTO_EVERY, FrameThrottle, frame_interval, run_scenario
from mwsim.scenes.schema import ScenarioError, load, loads


class Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


def test_throttle_keeps_the_frames_share_of_the_time():
    clock = Clock()
    throttle = FrameThrottle(0.02, clock)
    assert throttle.due()                       # the first frame (its time is set-up)
    throttle.wrote(5.0)
    assert throttle.due()
    throttle.wrote(0.01)                        # 10 ms: the next after 49 × 10 ms
    clock.t = 0.489
    assert not throttle.due()
    clock.t = 0.491
    assert throttle.due()
    # a long run of frames each taking w, written whenever due on a grid of small steps:
    # writing takes at most the share of the time
    clock, written, w = Clock(), 0.0, 0.003
    throttle = FrameThrottle(0.02, clock)
    for _ in range(200_000):
        if throttle.due():
            clock.t += w
            written += w
            throttle.wrote(w)
        clock.t += 1e-4                         # one frame point's worth of steps
    assert written / clock.t == pytest.approx(0.02, rel=0.01)


#: the shared 6-bubble train (tests/cli_runs.py) without its [output] table
SCENARIO = TRAIN[:TRAIN.index("[output]")]


def test_every_is_auto_unless_given(tmp_path):
    assert frame_interval(loads(SCENARIO, "s.toml", str(tmp_path)))[0] == AUTO_EVERY
    assert frame_interval(loads(SCENARIO, "s.toml", str(tmp_path)))[1] is not None
    fixed = loads(SCENARIO + "[output]\nevery = 7\n", "s.toml", str(tmp_path))
    assert frame_interval(fixed) == (7, None)
    assert frame_interval(loads(SCENARIO, "s.toml", str(tmp_path)), 3) == (3, None)      # --every
    auto = loads(SCENARIO + '[output]\nevery = "auto"\n', "s.toml", str(tmp_path))
    assert frame_interval(auto)[0] == AUTO_EVERY


@pytest.mark.parametrize("value, allowed", [('"often"', 'must be an integer or "auto"'),
                                            ("0", "must be ≥ 1"), ("2.5", "integer")])
def test_bad_every_names_the_key_and_what_is_allowed(tmp_path, value, allowed):
    with pytest.raises(ScenarioError) as info:
        loads(SCENARIO + f"[output]\nevery = {value}\n", "s.toml", str(tmp_path))
    assert "[output] every" in str(info.value) and allowed in str(info.value)


PACKING = """
[scene]
kind = "periodic"
[bubbles]
count = 1000
radii = [1.0, 1.4]
[packing]
gas_fraction = 0.70
seed = 4
[model]
name = "harmonic"
[solver]
method = "fire"
force_tol = 1e-10
"""


def test_auto_frames_take_a_small_share_and_a_resume_retraces_the_run(tmp_path, monkeypatch):
    """1000 bidisperse bubbles relax by FIRE from random centres in a few thousand steps,
    tens of microseconds each, while a frame (about 0.4 MB) takes milliseconds: "auto"
    writes far fewer frames than every 10th iteration would, the first and the final
    among them, at increasing steps on the 10-step grid (the share itself:
    test_throttle_keeps_the_frames_share_of_the_time). A run stopped after its second
    frame and resumed ends in the bits of the uninterrupted run."""
    import mwsim.io.h5md as h5md

    path = tmp_path / "s.toml"
    path.write_text(PACKING)
    sc = load(path)
    ref = run_scenario(sc, trajectory=str(tmp_path / "ref.h5"))
    assert ref.error is None and ref.result.converged, ref.error or ref.result.reason
    frames = read_static(str(tmp_path / "ref.h5"))["frames"]
    steps = [read_frame(str(tmp_path / "ref.h5"), i).step for i in range(frames)]
    assert steps[0] == 0 and steps[-1] == ref.result.iterations
    assert np.all(np.diff(steps[:-1]) > 0) and np.all(np.diff(steps[:-1]) % AUTO_EVERY == 0)
    assert 3 <= frames < ref.result.iterations / AUTO_EVERY / 4

    class Killed(Exception):
        pass

    append = h5md.TrajectoryWriter.append

    def dying_append(self, frame):
        append(self, frame)
        if self.frames >= 2:
            raise Killed

    part = str(tmp_path / "part.h5")
    with monkeypatch.context() as m:
        m.setattr(h5md.TrajectoryWriter, "append", dying_append)
        with pytest.raises(Killed):
            run_scenario(sc, trajectory=part)
    done = run_scenario(sc, trajectory=part, resume=True)
    assert done.error is None, done.error
    assert done.result.iterations == ref.result.iterations
    np.testing.assert_array_equal(done.result.positions, ref.result.positions)
    np.testing.assert_array_equal(read_frame(part, -1).positions,
                                  read_frame(str(tmp_path / "ref.h5"), -1).positions)

