"""mwsim bench: the shear and dynamics sections on tiny configurations.

Structure and honesty of the report only, never timings: the strains are the protocol's
(k × 1e-3), both laws walk the same strains, the rates follow their definitions
(accepted steps × N / wall seconds), the target is judged only from a measured shear to
strain 1 (a shortened run is "not measured", its time to strain 1 labelled extrapolated).
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from mwsim.bench import dynamics as dy
from mwsim.bench import report
from mwsim.bench import shear as sh

TINY = dict(shear_sizes=(24,), shear_strain=0.003, shear_starts=2, shear_threads=1,
            dynamics_sizes=(16,), dynamics_starts=2, dynamics_duration=0.1,
            dynamics_threads=1)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """The two sections alone on TINY, and their report files."""
    data = report.run_bench(quick=True, progress=False, sections=("shear", "dynamics"),
                            **TINY)
    out = tmp_path_factory.mktemp("shear_dynamics")
    return data, report.write_report(data, out)


def _numbers(obj):
    if isinstance(obj, dict):
        for v in obj.values():
            yield from _numbers(v)
    elif isinstance(obj, list):
        for v in obj:
            yield from _numbers(v)
    elif isinstance(obj, (int, float)) and not isinstance(obj, bool):
        yield obj


def test_json_holds_both_sections_with_finite_numbers(tiny):
    data, paths = tiny
    back = json.loads(open(paths["json"]).read())
    for name in ("shear", "dynamics"):
        assert "error" not in back[name], back[name]
        assert all(math.isfinite(v) for v in _numbers(back[name]))
        assert len(back[name]["load_average"]) == 3 and back[name]["threads"] == 1
    assert set(back["shear"]) >= {"rows", "summary", "threads", "step", "strain",
                                  "gas_fraction", "polydispersity", "target"}
    assert set(back["dynamics"]) >= {"rows", "summary", "laws", "duration", "drag",
                                     "tolerance", "compressed"}


def test_shear_walks_the_protocols_strains_under_both_laws(tiny):
    sec = tiny[0]["shear"]
    assert sec["step"] == sh.STEP == 1e-3 and sec["strain"] == 0.003
    assert [(r["N"], r["seed"]) for r in sec["rows"]] == [(24, 0), (24, 1)]
    for r in sec["rows"]:
        mw, harm = r["mw"], r["harmonic"]
        assert mw["model"] == "morse-witten" and harm["model"] == "harmonic"
        assert mw["stopped"]["reason"] == "end"
        # strain 0 is the first state; then k × 1e-3, the same under both laws
        for run in (mw, harm):
            assert run["states"] == 4 and len(run["per_state"]) == 3
            np.testing.assert_allclose([s["strain"] for s in run["per_state"]],
                                       1e-3 * np.arange(1, 4), rtol=0, atol=1e-15)
            assert run["first_state_seconds"] + run["shear_seconds"] <= run["seconds"]
            assert run["shear_seconds"] == pytest.approx(
                sum(s["seconds"] for s in run["per_state"]))
            assert run["iterations"] == sum(s["iterations"] for s in run["per_state"])
            assert 0 < run["cpu_seconds"]
        assert r["ratio"] == pytest.approx(mw["shear_seconds"] / harm["shear_seconds"])
    (s,) = sec["summary"]
    pooled = [p["seconds"] for r in sec["rows"] for p in r["mw"]["per_state"]]
    assert s["mw_seconds_per_state"]["n"] == 6
    assert s["mw_seconds_per_state"]["median"] == pytest.approx(np.median(pooled))
    assert s["ratio"]["median"] == pytest.approx(np.median([r["ratio"] for r in sec["rows"]]))


def test_shortened_shear_is_not_measured_and_its_total_is_extrapolated(tiny):
    sec = tiny[0]["shear"]
    (s,) = sec["summary"]
    tt = s["mw_to_target"]
    assert tt["measured"] is False and "extrapolated" in tt["how"]
    # first state + 1000 steps × the run's mean seconds per state, median over starts
    est = [r["mw"]["first_state_seconds"] + 1000 * r["mw"]["shear_seconds"] / 3
           for r in sec["rows"]]
    assert tt["seconds"]["median"] == pytest.approx(np.median(est))
    assert s["target"]["judged"] is False and s["target"]["met"] is None
    assert "extrapolated" in s["target"]["why"] and "N = 24" in s["target"]["why"]
    assert "2 start(s)" in s["target"]["why"]


def _row(strain_reached, reason, seconds=100.0):
    return {"seconds": seconds, "first_state_seconds": 10.0, "shear_seconds": 90.0,
            "per_state": [{}] * 900, "strain_reached": strain_reached,
            "stopped": {"reason": reason, "message": ""}}


def _summary(rows, strain=1.0, N=1000, threads=2, step=1e-3):
    out = {"N": N, "step": step, "strain": strain, "threads": threads, "starts": len(rows),
           "mw_to_target": sh.to_target(rows, strain, step)}
    return out, sh.judge(out)


def test_target_is_judged_only_on_a_measured_shear_to_strain_one():
    out, j = _summary([_row(1.0, "end", 500.0), _row(1.0, "end", 700.0),
                       _row(1.0, "end", 550.0)])
    assert out["mw_to_target"]["measured"] and j["judged"] and j["why"] == ""
    assert j["met"] is True                                    # median 550 s ≤ 600 s
    out, j = _summary([_row(1.0, "end", 650.0), _row(1.0, "end", 500.0),
                       _row(1.0, "end", 700.0)])
    assert j["judged"] and j["met"] is False                   # median 650 s > 600 s
    # one measured shear is one sample: not judged
    out, j = _summary([_row(1.0, "end", 500.0)])
    assert out["mw_to_target"]["measured"] and not j["judged"] and j["met"] is None
    assert "1 start(s)" in j["why"]
    # a start that lost its MW solution before strain 1: not measured, extrapolated
    out, j = _summary([_row(1.0, "end"), _row(0.9, "no_solution")])
    assert not out["mw_to_target"]["measured"] and j["met"] is None
    # first state + 1000 steps × 90 s / 900 states
    assert out["mw_to_target"]["seconds"]["median"] == pytest.approx(10.0 + 100.0)
    for kw, word in ((dict(strain=0.1), "extrapolated"), (dict(N=512), "N = 512"),
                     (dict(threads=4), "4 threads"), (dict(step=2e-3), "step 0.002")):
        out, j = _summary([_row(1.0, "end")] * 3, **kw)
        assert not j["judged"] and j["met"] is None and word in j["why"]


def test_dynamics_rates_follow_their_definitions(tiny):
    sec = tiny[0]["dynamics"]
    assert sec["laws"] == list(dy.LAWS) and sec["duration"] == 0.1
    assert [(r["N"], r["seed"], r["model"]) for r in sec["rows"]] == [
        (16, seed, m) for seed in (0, 1) for m in dy.LAWS]
    for r in sec["rows"]:
        assert r["steps"] >= 1 and r["seconds"] > 0 and r["cpu_seconds"] > 0
        assert r["bubble_steps_per_second"] == pytest.approx(16 * r["steps"] / r["seconds"])
        assert r["evaluations_per_second"] == pytest.approx(r["evaluations"] / r["seconds"])
        assert r["evaluations"] >= 2 * r["steps"]       # Heun–Euler: two per accepted step
    assert [(s["model"], s["N"], s["starts"]) for s in sec["summary"]] == [
        (m, 16, 2) for m in dy.LAWS]
    for s in sec["summary"]:
        runs = [r for r in sec["rows"] if r["model"] == s["model"]]
        assert s["bubble_steps_per_second"]["median"] == pytest.approx(
            np.median([r["bubble_steps_per_second"] for r in runs]))


def test_a_failed_integration_is_a_row_and_the_other_laws_still_run(monkeypatch):
    from mwsim.errors import ModelValidityError

    real = dy.timed_integration

    def failing(scene, model, duration):
        if model == "mw-extended":
            raise ModelValidityError("no solution here")
        return real(scene, model, duration)

    monkeypatch.setattr(dy, "timed_integration", failing)
    sec = dy.dynamics_section((16,), (0,), 0.02, 1)
    failed = [r for r in sec["rows"] if "error" in r]
    assert [r["model"] for r in failed] == ["mw-extended"]
    assert "no solution here" in failed[0]["error"]
    assert [s["model"] for s in sec["summary"]] == [m for m in dy.LAWS if m != "mw-extended"]
    assert "| mw-extended | 16 | 0 | failed: ModelValidityError: no solution here" in \
        dy.markdown(sec)


def test_markdown_renders_both_sections_before_the_notes(tiny):
    md = open(tiny[1]["markdown"]).read()
    shear_title, dyn_title = (f"## {report.OWN_TEXT[n][0]}" for n in ("shear", "dynamics"))
    notes = md.index("## How to read these figures")
    assert md.index(shear_title) < md.index(dyn_title) < notes
    shear_part = md[md.index(shear_title):md.index(dyn_title)]
    assert "| 24 | 2 | 1 | 0.003 " in shear_part and "| extrapolated | not measured |" in \
        shear_part and "Not judged: N = 24" in shear_part
    dyn_part = md[md.index(dyn_title):notes]
    for m in dy.LAWS:
        assert f"| {m} | 16 | 2 | " in dyn_part
    assert "load average at its end" in shear_part and "load average at its end" in dyn_part


def test_full_and_quick_configurations():
    full, quick = report.bench_config(False), report.bench_config(True)
    assert full["shear_sizes"] == (sh.TARGET_N,) and full["shear_strain"] == sh.TARGET_STRAIN
    assert quick["shear_strain"] < 1.0 and max(quick["shear_sizes"]) < sh.TARGET_N
    assert 1000 in full["dynamics_sizes"] and {"shear", "dynamics"} <= set(report.SECTIONS)


@pytest.mark.parametrize("argv, word", [(["--shear-strain", "0"], "--shear-strain"),
                                        (["--shear-starts", "0"], "--shear-starts"),
                                        (["--shear-sizes", "0"], "--shear-sizes"),
                                        (["--shear-threads", "0"], "--shear-threads"),
                                        (["--dynamics-duration", "-1"], "--dynamics-duration"),
                                        (["--dynamics-sizes", "a"], "--dynamics-sizes"),
                                        (["--dynamics-starts", "0"], "--dynamics-starts")])
def test_cli_bad_options_exit_2_with_message(argv, word, capsys, tmp_path):
    from mwsim.cli import main

    assert main(["bench", "--quick", "-o", str(tmp_path), *argv]) == 2
    err = capsys.readouterr().err
    assert "mwsim bench: error" in err and word in err
