"""`mwsim experiment`: every simulated train bubble agrees with Appendix A; figures drawn."""

import json
import math

import numpy as np
import pytest

from mwsim import experiment as ex


def test_plan_keeps_trains_in_the_solvable_range():
    from mwsim.theory.capillary import validity_limit

    specs = ex.plan()
    assert {s.confinement for s in specs} == {1.0, 0.93, 0.91, 0.83}
    assert {s.tilt_deg for s in specs} == set(ex.TILTS_DEG)
    for s in specs:
        top = s.count * 4 * math.pi / 3 * s.bond * math.sin(math.radians(s.tilt_deg))
        assert top < validity_limit(s.confinement) and 1 <= s.count <= 20
        assert 0.04 < s.bond < 0.09           # the paper's 0.044–0.087
    paper_a = next(s for s in specs if s.confinement == 1.0)
    paper_b = next(s for s in specs if s.confinement == 0.91)
    assert paper_a.width_mm == 0.775 and paper_a.bond == pytest.approx(0.0432, abs=1e-3)
    assert paper_b.width_mm == 1.0 and paper_b.bond == pytest.approx(0.0868, abs=1e-3)


def test_cli_runs_and_each_bubble_matches_appendix_a(tmp_path, capsys):
    from mwsim.cli import main
    from mwsim.theory import appendix_a

    rc = main(["experiment", "--tilts", "20", "-o", str(tmp_path)])
    out = capsys.readouterr().out
    assert rc == 0, out
    assert (tmp_path / "force_length.png").stat().st_size > 10_000
    assert (tmp_path / "gravity.png").stat().st_size > 10_000
    data = json.loads((tmp_path / "results.json").read_text())
    assert "no measured data" in data["note"]
    for train in data["simulated_trains"]:
        assert train["converged"]
        c, Bo, beta = train["confinement"], train["bond"], train["tilt_deg"]
        for b in train["bubbles"]:     # the bottom one has a free pole, the top one the cap
            sol = appendix_a.solve_train_bubble(b["n"], c, Bo, beta, warn=False)
            assert b["L_B_over_2R0"] == pytest.approx(sol.L_B_over_2R0, rel=3e-5)
            # the paper's force calculation in closed form: the film below bubble n carries
            # the buoyancy of n − 1 bubbles, the one above of n; f is their mean
            unit = 4.0 * math.pi / 3.0 * Bo * math.sin(math.radians(beta))
            assert b["f"] == pytest.approx((b["n"] - 0.5) * unit, rel=1e-12)
