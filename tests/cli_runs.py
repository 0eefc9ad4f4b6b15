"""Shared by the tests that run ``mwsim`` in subprocesses: a small capillary-train
scenario with frequent frames, the command line as a subprocess, and a trajectory's
complete frame count."""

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
