"""mwsim bench: the extended_cost section on a tiny configuration.

Structure and honesty only, never timings: the scenes are the shipped scenarios', both laws
relax every start to the tolerance, the cost per step is the run less its set-up over its
steps, the target is judged from the medians, the report renders every start.
"""

from __future__ import annotations

import math
import os
import tomllib

import numpy as np
import pytest

from mwsim.bench import extended_cost as xc
from mwsim.bench import report

SCENARIOS = os.path.join(os.path.dirname(__file__), os.pardir, "scenarios")


@pytest.fixture(scope="module")
def section():
    return xc.extended_cost_section(packing_sizes=(24,), seeds=(0, 1))


@pytest.mark.parametrize("name, toml", [
    ("capillary_train.toml", xc.TRAIN_TOML),
    ("random_packing.toml", xc.PACKING_TOML.format(count=2000, seed=7))])
def test_scenes_are_the_shipped_scenarios(name, toml):
    """The bench's scenes are the shipped scenario files' (every table but [output] and
    the names), so the section measures what users run."""
    with open(os.path.join(SCENARIOS, name), "rb") as fh:
        shipped = tomllib.load(fh)
    ours = tomllib.loads(toml)
    shipped.pop("output", None)
    shipped["scene"].pop("name", None)
    assert ours == shipped


def test_rows_relax_both_laws_and_costs_follow_their_definitions(section):
    assert [(r["scene"], r["seed"]) for r in section["rows"]] == [
        ("train", 0), ("train", 1), ("packing", 0), ("packing", 1)]
    assert {r["N"] for r in section["rows"] if r["scene"] == "packing"} == {24}
    for r in section["rows"]:
        assert r["method"] == ("newton" if r["scene"] == "train" else "lbfgs")
        for run, model in ((r["mw"], "morse-witten"), (r["extended"], "mw-extended")):
            assert run["model"] == model and run["converged"] and run["steps"] >= 1
            assert 0 < run["setup_seconds"] and 0 < run["seconds"]
            assert run["per_step_ms"] == pytest.approx(
                1e3 * max(run["seconds"] - run["setup_seconds"], 0.0) / run["steps"])
        assert r["ratio"] == pytest.approx(r["extended"]["per_step_ms"] / r["mw"]["per_step_ms"])
    for s in section["summary"]:
        rs = [r for r in section["rows"] if r["scene"] == s["scene"]]
        assert s["ratio"]["median"] == pytest.approx(np.median([r["ratio"] for r in rs]))
        assert s["converged"] == s["starts"] == 2
    assert section["met"] == all(s["ratio"]["median"] <= xc.EXTENDED_COST_TARGET
                                 for s in section["summary"])
    assert section["threads"] == 1


def test_markdown_gives_every_start(section):
    md = xc.markdown(section)
    assert md.count("| train | 12 | ") == 3 and md.count("| packing | 24 | ") == 3
    assert f"≤ {xc.EXTENDED_COST_TARGET:g}×" in md and "max_steps = 0" in md
    assert "extended_cost" in report.SECTIONS and "extended_cost" in report.RUN_ORDER
    assert all(math.isfinite(r["ratio"]) for r in section["rows"])


def test_bad_configuration_is_refused():
    from mwsim.errors import InputError
    with pytest.raises(InputError, match="extended_cost section"):
        xc.extended_cost_section(packing_sizes=(4,), seeds=(0,))
    with pytest.raises(InputError, match="extended_cost section"):
        xc.extended_cost_section(packing_sizes=(32,), seeds=())
