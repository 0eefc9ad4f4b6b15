"""mwsim bench: the report machinery on a tiny configuration.

No timed assertion: timings are only checked to be positive, finite numbers with an error.
"""

from __future__ import annotations

import json
import math
import os
import re

import numpy as np
import pytest

from mwsim.bench import report
from mwsim.errors import InputError

TINY = dict(tols=(1e-3, 1e-9), repeats=2, pair_sizes=(64, 128), mw_sizes=(32, 64),
            pair_full_max=128, mw_full_max=32, pair_steps=30, mw_steps=3,
            yardstick_sizes=(64,), evolver_lengths=(1.9,), evolver_level=0,
            packing_count=16, train_count=2, starts=2, peer_sizes=(64,), peer_threads=(1,),
            mw_target_sizes=(64,), compression_sizes=(32,), compression_step=0.02,
            compression_threads=1, shear_sizes=(32,), shear_strain=0.005,
            dynamics_sizes=(16, 32), dynamics_duration=0.2, extended_cost_sizes=(16,),
            extended_cost_starts=1)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory, peers_section_tiny, frames_section_tiny):
    """The tiny report; its peers and frames sections are the ones
    tests/test_bench_peers.py and tests/test_bench_frames.py check (one start instead of
    TINY's two: each of their runs is a process of its own)."""
    sections = tuple(s for s in report.SECTIONS if s not in ("peers", "frames"))
    data = report.run_bench(quick=True, progress=False, sections=sections, **TINY)
    data["peers"] = peers_section_tiny
    data["frames"] = frames_section_tiny
    out = tmp_path_factory.mktemp("bench")
    paths = report.write_report(data, out)
    return data, paths, out


def _numbers(obj):
    if isinstance(obj, dict):
        for v in obj.values():
            yield from _numbers(v)
    elif isinstance(obj, list):
        for v in obj:
            yield from _numbers(v)
    elif isinstance(obj, (int, float)) and not isinstance(obj, bool):
        yield obj


def test_json_has_every_section_with_numbers_and_errors(tiny):
    data, paths, _ = tiny
    with open(paths["json"]) as fh:
        text = fh.read()
    assert "NaN" not in text and "Infinity" not in text
    back = json.loads(text)
    for name in report.SECTIONS:
        assert name in back, name
        assert "error" not in back[name], back[name]
        assert all(math.isfinite(v) for v in _numbers(back[name]))
    assert back["machine"]["cores"] >= 1 and len(back["machine"]["load_average"]) == 3
    for r in back["speed_error"]["rows"]:
        assert r["seconds"] > 0 and r["seconds_std"] >= 0 and r["repeats"] == 2
    for model in ("pairwise", "morse-witten"):
        rows = back["scaling"][model]["rows"]
        assert [r["N"] for r in rows] == list(TINY["pair_sizes" if model == "pairwise"
                                                   else "mw_sizes"])
        for r in rows:
            assert r["seconds_per_step"] > 0 and r["seconds_per_step_std"] >= 0
            assert r["bytes_per_bubble"] > 0
        full = [r for r in rows if "full_seconds" in r]
        limit = TINY["pair_full_max" if model == "pairwise" else "mw_full_max"]
        assert [r["N"] for r in full] == [r["N"] for r in rows if r["N"] <= limit]
        assert all(r["full_converged"] and r["full_residual"] < 1e-10 for r in full)
        assert back["scaling"][model]["growth"]["seconds_per_step"] is not None


def test_markdown_names_every_figure_and_figures_exist(tiny):
    data, paths, out = tiny
    md = open(paths["markdown"]).read()
    linked = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", md)
    expected = set(report.FIGURES) - ({"evolver"} if data["evolver"].get("skipped") else set())
    assert set(paths["figures"]) == expected
    for name in expected:
        rel = f"benchmarks-quick/{report.FIGURES[name]}"
        assert rel in linked
        png = out / rel
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "nan" not in md.lower().replace("nano", "")
    assert data["machine"]["cpu"] in md and "load average" in md
    assert "LAMMPS" in md


def test_speed_error_converges_to_the_closed_form(tiny):
    """The relaxed unit cell and train reproduce eqs. XBF4/XCf3 to about force_tol, and the
    force error does not grow when force_tol shrinks."""
    from mwsim.theory.capillary import axial_length

    sec = tiny[0]["speed_error"]
    # the closed form's f_B is the force whose isolated length (eq. XBF4) is the period
    f_B = sec["closed_form"]["f_B"]
    assert float(axial_length(f_B, sec["confinement"], warn=False)) == pytest.approx(
        sec["period"] / 2, rel=1e-12)
    by = {}
    for r in sec["rows"]:
        assert r["converged"] and r["residual"] < r["force_tol"]
        # a residual r on a bubble moves its contact forces by O(r)
        assert r["err_force"] < 20 * r["force_tol"]
        by.setdefault((r["count"], r["method"]), []).append(r)
    for rows in by.values():
        rows.sort(key=lambda r: -r["force_tol"])
        assert rows[-1]["err_force"] <= rows[0]["err_force"]
        assert rows[-1]["err_force"] < 1e-8
    cell = [r for r in sec["rows"] if r["count"] == 1]
    assert all(r["err_L_B"] < 1e-12 for r in cell)   # L_B is the period in the unit cell
    # the model's error beside it: the MW estimate of the cell's geometry class (4 walls,
    # 2 films) at the closed form's largest f, which no force_tol changes
    from mwsim.models.model_error import estimate
    f_max = max(sec["closed_form"]["f_B"], sec["closed_form"]["f_C"])
    want = float(estimate("morse-witten", 6, f_max))
    for r in sec["rows"]:
        assert r["model_error"] == pytest.approx(want, rel=1e-12)


def test_model_error_sections(tiny):
    sec = tiny[0]["model_error"]
    for cv in sec["capillary_closed_form"]["curves"]:
        assert len(cv["f_B"]) == len(cv["L_B_mw"]) == len(cv["f_C_two_body"])
        # the two-body law has no wall coupling: a visible error, not a tiny one
        assert cv["max_err_L_B"] > 1e-3 and cv["max_rel_err_f_C"] > 1e-2
        # MW lengths shorten as f_B grows on the stable branch (eq. XBF4)
        assert np.all(np.diff(cv["L_B_mw"]) < 0)
    pack = sec["engine"]["packing"]
    assert pack["reference_converged"]
    for m, e in pack["models"].items():
        assert e["converged"], m
        assert math.isfinite(e["rel_pressure_err"]) and math.isfinite(e["max_abs_force_err"])
    train = sec["engine"]["capillary_train"]["models"]
    assert all(e["contacts_ref"] == e["contacts"] for e in train.values())


def test_evolver_section_matches_mw_or_says_why(tiny):
    sec = tiny[0]["evolver"]
    if sec["skipped"]:
        assert "Evolver" in sec["note"]
        if os.environ.get("CI"):
            pytest.fail(f"the Evolver section was skipped in CI: {sec['note']}")
        pytest.skip(f"Evolver section skipped: {sec['note']}")
    (row,) = sec["rows"]
    assert row["level"] == 0 and row["facets_full"] > 0
    for g in row["groups"].values():
        # level 0 (128 facets): MW's own error, −0.21 f ≈ 4 % (docs/evolver.md), plus the
        # coarse mesh's ≈ 10 %; Evolver is deterministic, so this bound has little slack
        assert g["force_vw"] > 0 and abs(g["rel_err_mw"]) < 0.16


def test_evolver_absent_is_a_note(monkeypatch):
    import mwsim.evolver.run as run

    def missing(explicit=None):
        raise run.EvolverNotFound("no evolver on PATH")

    monkeypatch.setattr(run, "find_evolver", missing)
    sec = report.evolver_section((1.9,), 0)
    assert sec["skipped"] and "no evolver on PATH" in sec["note"]
    assert "Skipped" in report._md_evolver(sec)


def test_growth_exponent_recovers_a_power_law():
    N = np.array([100, 300, 1000, 3000, 10000])
    rng = np.random.default_rng(0)
    t = 2e-6 * N**1.3 * np.exp(rng.normal(0, 0.02, N.size))
    g = report.growth_exponent(N, t)
    assert g["exponent"] == pytest.approx(1.3, abs=3 * g["exponent_err"] + 1e-12)
    assert 0 < g["exponent_err"] < 0.05
    assert report.growth_exponent([100], [1.0]) is None


def test_finite_json_has_no_nan():
    out = report._finite_json({"a": float("nan"), "b": [np.float64(np.inf), np.int64(3)],
                               "c": np.bool_(True)})
    assert out == {"a": None, "b": [None, 3], "c": True}
    json.dumps(out, allow_nan=False)


@pytest.mark.parametrize("bad", [dict(tols=(2.0,)), dict(tols=("x",)), dict(repeats=0),
                                 dict(sections=("nope",)), dict(colour="red"),
                                 dict(pair_sizes=(4,))])
def test_bad_options_raise_input_error(bad):
    with pytest.raises(InputError):
        if "pair_sizes" in bad:
            report.scaling(bad["pair_sizes"], (32,))
        else:
            report.bench_config(True, **bad)


@pytest.mark.parametrize("argv, word", [(["--repeats", "0"], "--repeats"),
                                        (["--sections", "speed,oops"], "--sections"),
                                        (["--tols", "abc"], "--tols"),
                                        (["--tols", "5"], "tols"),
                                        (["--starts", "0"], "--starts"),
                                        (["--peer-threads", "0"], "--peer-threads"),
                                        (["--peer-sizes", "a"], "--peer-sizes"),
                                        (["--compression-sizes", "0"], "--compression-sizes"),
                                        (["--compression-step", "0"], "--compression-step"),
                                        (["--compression-threads", "0"],
                                         "--compression-threads")])
def test_cli_bad_options_exit_2_with_message(argv, word, capsys, tmp_path):
    from mwsim.cli import main

    assert main(["bench", "--quick", "-o", str(tmp_path), *argv]) == 2
    err = capsys.readouterr().err
    assert "mwsim bench: error" in err and word in err


def test_cli_output_must_be_a_folder(tmp_path, capsys):
    from mwsim.cli import main

    f = tmp_path / "file.txt"
    f.write_text("x")
    assert main(["bench", "--quick", "-o", str(f)]) == 2
    assert "--output" in capsys.readouterr().err


def test_cli_writes_the_report(tmp_path, capsys):
    from mwsim.cli import main

    rc = main(["bench", "--quick", "-o", str(tmp_path), "--sections", "speed_error",
               "--tols", "1e-4", "--repeats", "1", "--no-progress"])
    assert rc == 0
    data = json.loads((tmp_path / "benchmarks-quick.json").read_text())
    assert data["config"]["sections"] == ["speed_error"] and data["quick"] is True
    assert (tmp_path / "benchmarks-quick" / "speed_error.png").is_file()
    assert "benchmarks-quick/speed_error.png" in (tmp_path / "benchmarks-quick.md").read_text()


def test_quick_report_never_replaces_the_full_one(tmp_path, capsys):
    """`mwsim bench --quick -o DIR` writes benchmarks-quick.*: a full report in DIR (the
    committed docs/benchmarks.md, .json and figures) stays as it was."""
    from mwsim.cli import main

    full = {"benchmarks.md": "# full\n", "benchmarks.json": "{}",
            "benchmarks/speed_error.png": "png"}
    for name, text in full.items():
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_text(text)
    rc = main(["bench", "--quick", "-o", str(tmp_path), "--sections", "speed_error",
               "--tols", "1e-4", "--repeats", "1", "--no-progress"])
    assert rc == 0
    for name, text in full.items():
        assert (tmp_path / name).read_text() == text
    assert (tmp_path / "benchmarks-quick.md").is_file()
    assert "benchmarks-quick.md" in capsys.readouterr().out
    assert report.report_stem({"quick": False}) == "benchmarks"


def test_mw_rows_above_the_tile_base_start_from_copies_of_its_relaxed_packing(monkeypatch):
    """N = base · t³ above MW_TILE_BASE: t³ copies of the relaxed base packing (same
    positions in each copy); other sizes: their own relaxed yardstick."""
    from mwsim.bench import measure
    from mwsim.bench.yardstick import relaxed_yardstick

    monkeypatch.setattr(measure, "MW_TILE_BASE", 64)
    sc, how = measure._mw_start(512)
    assert sc.n_bubbles == 512 and how.startswith("2³ copies") and "64" in how
    base = relaxed_yardstick(64, 0)
    np.testing.assert_array_equal(sc.positions[:64], base.positions)
    np.testing.assert_allclose(sc.positions[64:128] - base.positions,
                               np.broadcast_to([0, 0, base.box.lengths[0]], (64, 3)), atol=1e-12)
    sc2, how2 = measure._mw_start(100)
    assert sc2.n_bubbles == 100 and how2 == "relaxed yardstick"


def test_engine_mw_two_body_start_row():
    """python -m mwsim.bench.engine_mw --method two-body+lbfgs: the MW re-relaxation of the
    yardstick with a two-body stage first converges to 1e-10 and reports that stage."""
    from mwsim.bench.engine_mw import format_rows, run_one

    row = run_one(64, 0, "two-body+lbfgs", memory=False)
    assert row["mw_converged"] and row["mw_residual"] < 1e-10
    assert row["pre_steps"] > 0 and row["mw_steps"] > 0
    assert row["ms_per_step"] * row["mw_steps"] < 1e3 * row["mw_seconds"]
    line = format_rows([row]).splitlines()[-1]
    assert "two-body+lbfgs" in line and f"| {row['pre_steps']} |" in line
    assert row["pair_threads"] == 1 and f"| {row['threads']} | 1 | {row['pair_steps']} |" in line


def test_engine_mw_pairwise_threads(capsys):
    """--pair-threads 2: the pairwise time is the two-thread yardstick relaxation (its own
    path), and MW starts from that run's packing; fewer than one thread is refused."""
    from mwsim.bench.engine_mw import main, run_one
    from mwsim.bench.yardstick import relax_yardstick

    row = run_one(64, 0, "lbfgs", memory=False, pair_threads=2)
    assert row["pair_threads"] == 2 and row["mw_converged"]
    assert row["pair_steps"] == relax_yardstick(64, 0, 2).result.steps
    with pytest.raises(SystemExit) as exc:
        main(["--sizes", "64", "--pair-threads", "0"])
    assert exc.value.code == 2 and "--pair-threads" in capsys.readouterr().err


def test_engine_mw_summary_over_seeds():
    """engine_mw --seeds: the summary is mean ± sample sd over the seeds' rows, then the
    ratio's standard error and median, the ratio of the total times and the count under 5
    (three starts: 10, 14 and 3 with pairwise times 0.5, 0.5 and 2)."""
    from mwsim.bench.engine_mw import summarize

    rows = [dict(N=1000, method="lbfgs", seed=i, mw_steps=s, mw_seconds=t,
                 pair_seconds=t / q, ratio=q)
            for i, (s, t, q) in enumerate(((1000, 5.0, 10.0), (2000, 7.0, 14.0),
                                           (600, 6.0, 3.0)))]
    line = summarize(rows).splitlines()[-1]
    sd = np.std([10.0, 14.0, 3.0], ddof=1)
    assert line == (f"| 1000 | lbfgs | 3 | 1200 ± 721 | 6.0 ± 1.0 | 9.0 ± {sd:.1f} | "
                    f"{sd / np.sqrt(3):.2f} | 10.00 | {18.0 / 3.0:.2f} | 1 of 3 |")


def test_engine_mw_paired_comparison_of_methods():
    """compare_methods: each method against the first at the same N, start by start:
    mean ± se of ln(ratio / ratio of the first method) over the seeds both ran."""
    from mwsim.bench.engine_mw import compare_methods

    rows = []
    for seed, (qa, qb) in enumerate(((4.0, 2.0), (6.0, 6.0), (5.0, 2.5))):
        rows.append(dict(N=1000, method="lbfgs", seed=seed, mw_steps=400, ratio=qa))
        rows.append(dict(N=1000, method="two-body+lbfgs", seed=seed, mw_steps=300, ratio=qb))
    rows.append(dict(N=1000, method="two-body+lbfgs", seed=9, mw_steps=1, ratio=100.0))
    d = np.log([0.5, 1.0, 0.5])                   # seed 9 has no partner: left out
    line = compare_methods(rows).splitlines()[-1]
    assert line == (f"| 1000 | two-body+lbfgs against lbfgs | 3 | 400 → 300 | "
                    f"{d.mean():+.3f} ± {d.std(ddof=1) / np.sqrt(3):.3f} |")
    assert compare_methods(rows[:1]) == ""


def test_mw_target_over_several_starts_in_both_conventions(tiny):
    """The MW / pairwise benchmark: every start of every size relaxed under MW to 1e-10 from
    its own relaxed yardstick (different starts: different pairwise paths), the ratio taken
    against the one-thread pairwise time and thread for thread, the per-start data kept."""
    data, _, _ = tiny
    sec = data["mw_target"]
    assert sec["target"] == report.MW_TARGET_RATIO == 5.0
    assert [(r["N"], r["seed"]) for r in sec["rows"]] == [(64, 0), (64, 1)]
    for r in sec["rows"]:
        assert r["mw_converged"] and r["mw_residual"] < 1e-10
        assert r["mw_prerelax_steps"] > 0 and r["mw_steps"] > 0      # MW_FULL's two stages
        if r["threads"] == 1:
            assert r["pairwise_steps_threads"] == r["pairwise_steps"]
    assert sec["rows"][0]["pairwise_steps"] != sec["rows"][1]["pairwise_steps"]
    (s,) = sec["summary"]
    assert s["starts"] == 2 and s["converged"] == 2
    assert s["convention"]["n"] == s["thread_for_thread"]["n"] == 2
    assert s["convention"]["se"] is not None
    assert report.bench_config(True, starts=8)["starts"] == 8
    with pytest.raises(InputError):
        report.bench_config(True, starts=0)


@pytest.fixture(scope="module")
def compression_report(tmp_path_factory):
    """The compression section alone on the tiny configuration, and its report files."""
    data = report.run_bench(quick=True, progress=False, **{**TINY,
                                                          "sections": ("compression",)})
    out = tmp_path_factory.mktemp("compression")
    return data, report.write_report(data, out)


def test_compression_section_walks_both_laws_over_the_same_gas_fractions(
        compression_report):
    data, paths = compression_report
    from mwsim.bench import compression as cp

    back = json.loads(open(paths["json"]).read())
    assert "error" not in back["compression"], back["compression"]
    assert all(math.isfinite(v) for v in _numbers(back["compression"]))
    assert set(paths["figures"]) == {"compression"}
    assert os.path.getsize(paths["figures"]["compression"]) > 0
    assert "benchmarks-quick/compression.png" in open(paths["markdown"]).read()
    sec = data["compression"]
    assert sec["threads"] == 1 and sec["step"] == 0.02 and sec["start"] == cp.START
    assert [(r["N"], r["seed"]) for r in sec["rows"]] == [(32, 0), (32, 1)]
    for r in sec["rows"]:
        mw, two = r["mw"], r["two_body"]
        assert mw["stopped"]["reason"] == "no_solution"      # to the end of MW solvability
        assert mw["states"] == len(mw["per_state"]) == two["states"] >= 2
        # the protocol's gas fractions: start + k·step, the same under both laws
        k = np.arange(mw["states"])
        for run in (mw, two):
            phi = [s["gas_fraction"] for s in run["per_state"]]
            np.testing.assert_allclose(phi, cp.START + 0.02 * k, rtol=0, atol=1e-12)
            assert all(s["seconds"] > 0 and s["iterations"] >= 0 for s in run["per_state"])
            assert sum(s["seconds"] for s in run["per_state"]) <= run["seconds"]
        assert r["ratio"] == pytest.approx(mw["seconds"] / two["seconds"])
    (s,) = sec["summary"]
    assert s["seeds"] == 2 and s["mw_complete"] == 2
    assert s["mw_seconds"]["median"] == pytest.approx(
        np.median([r["mw"]["seconds"] for r in sec["rows"]]))
    assert s["targets"]["judged"] is False and s["targets"]["mw_seconds_met"] is None
    assert "N = 32" in s["targets"]["why"] and "1 thread" in s["targets"]["why"]
    cfg = report.bench_config(True)
    assert cfg["compression_sizes"] == (64,) and cfg["compression_step"] == 0.01
    assert report.bench_config(False)["compression_step"] == cp.STEP
    full = report.bench_config(False)
    assert full["compression_sizes"] == (cp.TARGET_N,) and full["starts"] >= cp.MIN_SEEDS


def _summary(N=4096, threads=2, seeds=4, complete=4, mw=(500.0, 550.0, 610.0, 590.0),
             ratio=(3.0, 4.0, 6.0, 4.5)):
    from mwsim.bench.compression import stats

    return {"N": N, "threads": threads, "seeds": seeds, "mw_complete": complete,
            "mw_seconds": stats(mw), "ratio": stats(ratio)}


@pytest.mark.parametrize("summary, judged, mw_met, ratio_met", [
    (_summary(), True, True, True),               # medians 570 s ≤ 600 s and 4.25 ≤ 5
    (_summary(mw=(620.0, 650.0, 590.0, 700.0)), True, False, True),     # median 635 s
    (_summary(ratio=(5.5, 4.0, 6.0, 5.2)), True, True, False),           # median 5.35
    (_summary(N=1024), False, None, None),
    (_summary(threads=1), False, None, None),
    (_summary(seeds=3, complete=3, mw=(1.0, 2.0, 3.0), ratio=(1.0, 1.0, 1.0)), False, None,
     None),
    (_summary(complete=3), False, None, None),    # one MW run stopped short of the end
])
def test_compression_targets_are_judged_on_the_medians(summary, judged, mw_met, ratio_met):
    from mwsim.bench.compression import judge

    out = judge(summary)
    assert (out["judged"], out["mw_seconds_met"], out["ratio_met"]) == (judged, mw_met,
                                                                        ratio_met)
    assert bool(out["why"]) is not judged


def test_median_error_of_the_compression_stats():
    from mwsim.bench.compression import stats

    st = stats([1.0, 2.0, 3.0, 10.0])
    assert st["median"] == 2.5 and st["mean"] == 4.0
    sd = np.std([1.0, 2.0, 3.0, 10.0], ddof=1)
    assert st["se"] == pytest.approx(sd / 2) and st["median_se"] == pytest.approx(
        math.sqrt(math.pi / 2) * sd / 2)
    assert stats([7.0])["median_se"] is None


def test_compression_times_the_users_protocol():
    from mwsim.bench.compression import compression_start, timed_compression
    from mwsim.protocols import compress

    scene = compression_start(32, 3)
    row, timed = timed_compression(scene, "morse-witten", (0.66, 0.70), 0.02)
    user = compress(scene, "morse-witten", gas_fraction=(0.66, 0.70), step=0.02)
    assert row["states"] == len(user.states) == 3 and row["model"] == user.model
    for s, u, r in zip(timed.states, user.states, row["per_state"]):
        assert s.gas_fraction == u.gas_fraction == r["gas_fraction"]
        assert s.pressure == u.pressure and s.iterations == u.iterations == r["iterations"]
    assert row["stopped"]["reason"] == user.stopped.reason == "end"


def test_merge_replaces_the_sections_measured_and_keeps_the_others(tiny, compression_report):
    """A report brought up to date section by section: the compression section of a
    second run in place of the report's own, stamped with that run's machine; every
    other section, and the header, exactly as they were."""
    base, _paths, _out = tiny
    new, _ = compression_report
    merged = report.merge_reports(base, new)
    for name in report.SECTIONS:
        if name != "compression" and name in base:
            assert merged[name] == base[name]
    assert {k: v for k, v in merged["compression"].items() if k != "merged"} \
        == new["compression"]
    assert merged["compression"]["merged"] == {"machine": new["machine"],
                                               "config": new["config"]}
    assert (merged["machine"], merged["config"]) == (base["machine"], base["config"])
    text = report.render_report(merged, {})
    section = text[text.index("## A full Morse-Witten compression"):]
    section = section[:section.index("\n## ", 1)]
    assert f"run at {new['machine']['utc']} UTC" in section
    assert text.count("Measured by a separate run") == 1
    failed = {**new, "compression": {"error": "RuntimeError: no"}}
    assert report.merge_reports(base, failed)["compression"] == base["compression"]
    with pytest.raises(InputError, match="quick report and a full one"):
        report.merge_reports({**base, "quick": False}, new)
    with pytest.raises(InputError, match="none of the report's sections"):
        report.merge_reports(base, {"quick": True, "machine": {}, "config": {}})


def test_cli_merge_from_a_report_written_elsewhere(tiny, compression_report, tmp_path,
                                                   capsys):
    """`mwsim bench --merge-from FILE -o DIR` runs nothing and writes DIR's report with
    FILE's sections in it; `--merge` with no report in DIR exits 2 before running."""
    from mwsim.cli import main

    base, _paths, _out = tiny
    new, new_paths = compression_report
    report.write_report(base, tmp_path)
    assert main(["bench", "--merge-from", new_paths["json"], "-o", str(tmp_path)]) == 0
    written = json.loads((tmp_path / "benchmarks-quick.json").read_text())
    assert written["compression"]["merged"]["machine"] == new["machine"]
    assert written["speed_error"] == base["speed_error"]
    assert "Measured by a separate run" in (tmp_path / "benchmarks-quick.md").read_text()
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main(["bench", "--quick", "--merge", "--sections", "speed_error",
                 "-o", str(empty)]) == 2
    assert "no report to merge into" in capsys.readouterr().err
    assert not any(empty.iterdir())


def test_a_section_stored_by_an_older_mwsim_says_so_instead_of_failing(tiny, tmp_path):
    """A merge keeps sections written by an older mwsim, whose data may lack a key the
    report reads now: that section's text says which key and how to measure it again,
    its figure is left out, and the rest of the report is written."""
    import copy

    base, _paths, _out = tiny
    old = copy.deepcopy(base)
    del old["mw_target"]["threads"]
    del old["speed_error"]["rows"]
    paths = report.write_report(old, tmp_path)
    text = (tmp_path / "benchmarks-quick.md").read_text()
    for name, key in (("mw_target", "threads"), ("speed_error", "rows")):
        assert (f"lack '{key}'; measure it again with `mwsim bench --sections {name} "
                f"--merge`") in text
    assert "speed_error" not in paths["figures"] and "scaling" in paths["figures"]
    assert text.count("Not rendered") == 2
