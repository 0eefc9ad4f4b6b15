"""The model error of the laws of bubbles against Surface Evolver (mwsim.models.model_error).

* The shipped table is the one the repository's SE sweep gives (docs/evolver/cells.json,
  ``python docs/evolver/model_error.py``).
* It is an upper estimate where the answer is known exactly: a bubble between two plates,
  whose exact solution (mwsim.models.mw_extended_plates) Morse-Witten and the extended
  law are compared with on a fine grid of plate displacements, far finer than the sweep's
  eight plate points.
* Every SE residual of the sweep lies under the estimate of its own class at its own f.
* ``mwsim run --json``: every contact carries ``model_error``, ``validity`` the scene's
  largest and the contact sides beyond the calibrated range; null for the harmonic law;
  a scene beyond the range says so (null estimates, a count, a ValidityWarning).
"""

import json
import math
from pathlib import Path

import numpy as np
import pytest

from mwsim import relax
from mwsim.cli import main
from mwsim.errors import ValidityWarning
from mwsim.models import morse_witten as mw
from mwsim.models import mw_extended as ext
from mwsim.models.model_error import calibrate, estimate, residuals, shipped_table
from mwsim.models.mw_extended_plates import plate_force
from mwsim.scenes.builders import periodic_lattice

CELLS = Path(__file__).parents[1] / "docs" / "evolver" / "cells.json"
POINTS = json.loads(CELLS.read_text())["points"]


def test_shipped_table_is_the_sweeps():
    made, shipped = calibrate(POINTS), shipped_table()
    assert made["classes"] == shipped["classes"] and made["laws"].keys() == shipped["laws"].keys()
    for law, classes in made["laws"].items():
        for name, cell in classes.items():
            other = shipped["laws"][law][name]
            np.testing.assert_allclose(cell["f_max"], other["f_max"], rtol=1e-12)
            np.testing.assert_allclose(cell["estimate"], other["estimate"], rtol=1e-12)
            assert cell["groups"] == other["groups"] and cell["unsolved"] == other["unsolved"]


PLATES = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, -1.0]])


@pytest.mark.parametrize("law, solve", [
    ("morse-witten", lambda x: mw.solve_bubble(PLATES, [x, x], warn=False).forces[0]),
    ("mw-extended", lambda x: ext.solve_bubble(PLATES, [x, x])[0])])
def test_estimate_covers_the_exact_plate_solution(law, solve):
    top = shipped_table()["laws"][law]["2"]["f_max"][-1]
    checked = 0
    for x in np.linspace(-0.004, -0.3, 75):
        exact = plate_force(x)
        if exact > top:
            break
        err = abs(solve(x) / exact - 1.0)
        bound = estimate(law, 2, exact)
        assert err <= bound * (1 + 1e-9), (x, exact, err, bound)     # equal at SE points
        checked += 1
    assert checked > 40
    # beyond the last calibration point there is no estimate
    assert math.isnan(estimate(law, 2, 1.01 * top))


def test_every_residual_lies_under_its_estimate():
    for r in residuals(POINTS):
        if r["error"] is None:
            continue
        n = {"2": 2, "3-8": 6, "9+": 12}[r["class"]]
        # the estimate is the running largest of these residuals: equal up to the
        # round-off of the solves, which differs between machines in the last bits
        assert abs(r["error"]) <= estimate(r["law"], n, r["f_max"]) * (1 + 1e-12) + 1e-15, r


FCC = """
[scene]
kind = "periodic"
[lattice]
type = "fcc"
cells = [1, 1, 1]
gas_fraction = {phi}
[model]
name = "{model}"
"""


def run_json(tmp_path, capsys, phi, model):
    (tmp_path / "s.toml").write_text(FCC.format(phi=phi, model=model))
    assert main(["run", str(tmp_path / "s.toml"), "-o", "", "--json", "--quiet"]) == 0
    return json.loads(capsys.readouterr().out)


def fcc_mw_residuals():
    """(f_max, |e|) of Morse-Witten at the SE fcc cell's points."""
    return [(r["f_max"], abs(r["error"])) for r in residuals(POINTS)
            if r["law"] == "morse-witten" and r["kind"] == "fcc" and r["error"] is not None]


def test_run_reports_the_model_error_of_every_contact(tmp_path, capsys):
    js = run_json(tmp_path, capsys, 0.80, "morse-witten")
    f = js["validity"]["max_force"]
    errs = [c["model_error"] for b in js["bubbles"] for c in b["contacts"]]
    assert len(errs) == 4 * 12 and len(set(errs)) == 1         # equal contacts, one class
    # at least the SE error of every fcc point at the same or a smaller deformation, and
    # of the first one beyond it
    below = [e for fm, e in fcc_mw_residuals() if fm <= f]
    above = min((fm, e) for fm, e in fcc_mw_residuals() if fm > f)
    assert errs[0] >= max(below + [above[1]])
    assert js["validity"]["model_error"] == errs[0]
    assert js["validity"]["model_error_uncalibrated"] == 0


def test_harmonic_law_has_no_model_error(tmp_path, capsys):
    js = run_json(tmp_path, capsys, 0.80, "harmonic")
    assert all(c["model_error"] is None for b in js["bubbles"] for c in b["contacts"])
    assert js["validity"]["model_error"] is None
    assert js["validity"]["model_error_uncalibrated"] == 0


def test_beyond_the_calibrated_range_the_run_says_so(tmp_path, capsys):
    # fcc under MW at φ = 0.84, past the SE fcc cell's last point (f = 0.277)
    (tmp_path / "s.toml").write_text(FCC.format(phi=0.84, model="morse-witten"))
    assert main(["run", str(tmp_path / "s.toml"), "-o", "", "--json"]) == 0
    out = capsys.readouterr()                       # the summary with its warnings: stderr
    js = json.loads(out.out)
    assert js["validity"]["max_force"] > max(fm for fm, _ in fcc_mw_residuals())
    assert all(c["model_error"] is None for b in js["bubbles"] for c in b["contacts"])
    assert js["validity"]["model_error"] is None
    assert js["validity"]["model_error_uncalibrated"] == 4 * 12
    assert "calibrated range of the morse-witten law's error model" in out.err
    with pytest.warns(ValidityWarning, match="calibrated range"):        # and from the API
        relax(periodic_lattice("fcc", (1, 1, 1), 0.84), "morse-witten")
