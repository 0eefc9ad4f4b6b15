"""Shared by the tests that run ``mwsim``: a small capillary-train scenario with frequent
frames, a small sheared-flow scenario, the command line as a subprocess, a trajectory's
complete frame count, and ``mwsim run --json`` in this process, interrupted after a number
of frames."""

import contextlib
import io
import json
import subprocess
import sys

from mwsim.io.h5md import read_static

SCENARIO = """
[scene]
kind = "capillary_train"
[bubbles]
count = 6
[capillary]
confinement = 0.93
tilt_deg = 60.0
end_cap = true
[gravity]
bond = 0.03
[model]
name = "morse-witten"
[solver]
method = "fire"
force_tol = 1e-10
[output]
every = 5
"""


def flow_scenario(rates, window, step=None, model="harmonic"):
    """``[protocol] kind = "flow"`` of 8 bidisperse bubbles at φ = 0.75 under overdamped
    dynamics: one state per shear rate, averaged over the strain window; ``step`` is the
    AQS strain step of the quasi-static yield stress (absent: the protocol's default)."""
    step_line = "" if step is None else f"step = {step}\n"
    return f"""
[scene]
kind = "periodic"
[bubbles]
count = 8
radii = [1.0, 1.4]
[packing]
seed = 2
[model]
name = "{model}"
[protocol]
kind = "flow"
gas_fraction = [0.75]
shear_rate = {list(rates)}
strain = {list(window)}
{step_line}[dynamics]
drag = 1.0
every = 10
tolerance = 1e-4
"""


def mwsim(*args, **kw):
    return subprocess.run([sys.executable, "-m", "mwsim.cli", *args], capture_output=True,
                          text=True, **kw)


def popen(*args, **kw):
    return subprocess.Popen([sys.executable, "-m", "mwsim.cli", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, **kw)


def frames(path):
    try:
        return read_static(path)["frames"]
    except Exception:
        return 0


def read_frames(path):
    """Every complete frame of the trajectory at ``path`` (mwsim.io.h5md.Frame)."""
    from mwsim.io.h5md import read_frame

    return [read_frame(str(path), i) for i in range(read_static(str(path))["frames"])]


def run_stopping(folder, module, *extra, stop_after=None, monkeypatch=None):
    """(exit status, --json object) of ``mwsim run s.toml -o t.h5 --json --quiet`` in
    ``folder``, in this process; ``stop_after``: Ctrl-C once that many frames are written
    (the frames ``module._frame`` builds: mwsim.dynamics.run or .flow_run)."""
    from mwsim.cli import main

    if stop_after is not None:
        calls = [0]
        frame = module._frame

        def interrupt(*args):
            calls[0] += 1
            if calls[0] > stop_after:
                raise KeyboardInterrupt
            return frame(*args)

        monkeypatch.setattr(module, "_frame", interrupt)
    out = io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(io.StringIO()):
        code = main(["run", str(folder / "s.toml"), "-o", str(folder / "t.h5"), "--json",
                     "--quiet", *extra])
    if stop_after is not None:
        monkeypatch.undo()
    return code, json.loads(out.getvalue())
