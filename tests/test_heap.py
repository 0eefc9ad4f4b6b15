"""mwsim.engine.heap: the memory a step frees stays for the next step (glibc's malloc).

Each check runs in a fresh interpreter: the settings are process-wide and once set stay.
"""

import json
import os
import subprocess
import sys

import pytest

from mwsim.engine import heap

pytestmark = pytest.mark.skipif(heap._glibc() is None, reason="needs glibc's mallopt")

# 24 arrays of 1 MiB held together, then freed: the pattern of an MW step's working arrays
# (many mid-sized arrays alive at once, all freed at its end). Page faults per round.
_CHURN = """
import json, resource
import numpy as np
from mwsim.engine.heap import retain_freed_memory
first, again = retain_freed_memory(), retain_freed_memory()
def one_round():
    arrays = [np.ones(131072) for _ in range(24)]
    del arrays
one_round()
f0 = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for _ in range(10):
    one_round()
faults = (resource.getrusage(resource.RUSAGE_SELF).ru_minflt - f0) / 10
print(json.dumps({"first": first, "again": again, "faults": faults}))
"""


def _churn(retain: bool) -> dict:
    env = dict(os.environ)
    if retain:
        env.pop(heap.ENV_VAR, None)
    else:
        env[heap.ENV_VAR] = "0"
    out = subprocess.run([sys.executable, "-c", _CHURN], env=env, capture_output=True,
                         text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_freed_memory_is_reused_without_page_faults():
    """24 MiB freed and allocated again: without the settings glibc trims the heap and
    every round faults all its pages in again; with them the heap is kept and a round
    takes (almost) none."""
    plain = _churn(retain=False)
    kept = _churn(retain=True)
    assert plain["first"] is False and plain["again"] is False      # opted out
    assert kept["first"] is True and kept["again"] is True          # applied once, stays
    if plain["faults"] < 24 * 256 / 4:
        pytest.skip(f"this malloc does not trim the heap ({plain['faults']} faults a round)")
    assert kept["faults"] < 0.02 * plain["faults"], (kept, plain)


def test_relax_applies_the_setting_a_force_field_does_not():
    """The heap setting is relax's (RelaxOptions.retain_heap, default True), not a side
    effect of building a ForceField; retain_heap=False leaves malloc as it is."""
    code = ("import json; import mwsim, numpy as np\n"
            "from mwsim.engine import heap\n"
            "from mwsim.engine.relax import ForceField, relax\n"
            "sc = mwsim.Scene(np.zeros((1, 3)), np.ones(1))\n"
            "ForceField(sc, 'harmonic')\n"
            "built = heap._state['applied']\n"
            "relax(sc, 'harmonic', retain_heap=False)\n"
            "opted_out = heap._state['applied']\n"
            "relax(sc, 'harmonic')\n"
            "print(json.dumps([built, opted_out, heap._state['applied']]))\n")
    env = {k: v for k, v in os.environ.items() if k != heap.ENV_VAR}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                         text=True, check=True)
    assert json.loads(out.stdout.strip().splitlines()[-1]) == [False, False, True]
