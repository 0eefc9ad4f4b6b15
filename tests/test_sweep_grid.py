"""Sweep points without Dask: --vary parsing, product/zip grids, scenario keys, summary files."""

import csv
import json
import math

import numpy as np
import pytest

from mwsim.errors import InputError
from mwsim.scenes.schema import load, loads
from mwsim.sweeps import (grid, make_points, parse_range, parse_vary, read_summary_csv,
                          scenario_key, write_summary_csv, write_summary_h5)
from mwsim.sweeps.points import PointSpec
from mwsim.sweeps.table import SweepTable, _row

TRAIN = """
[scene]
kind = "capillary_train"
[bubbles]
count = 3
[capillary]
confinement = 0.91
tilt_deg = 90.0
[gravity]
bond = 0.05
[model]
name = "harmonic"
[solver]
method = "fire"
force_tol = 1e-9
"""


@pytest.fixture
def scenario(tmp_path):
    path = tmp_path / "train.toml"
    path.write_text(TRAIN)
    return load(str(path))


# --- ranges and lists ------------------------------------------------------

def test_range_includes_stop_on_the_grid_despite_round_off():
    # 0.1 * 3 = 0.30000000000000004 > 0.3: the tolerance keeps 0.3, the rounding prints it
    assert parse_range("0:0.3:0.1") == [0.0, 0.1, 0.2, 0.3]
    assert parse_range("0.83:1.0:0.01")[-1] == 1.0
    assert len(parse_range("0.83:1.0:0.01")) == 18


def test_range_excludes_stop_off_the_grid_and_keeps_ints():
    assert parse_range("0:1:0.3") == [0.0, 0.3, 0.6, 0.9]
    r = parse_range("0:30:5")
    assert r == [0, 5, 10, 15, 20, 25, 30] and all(type(v) is int for v in r)
    assert parse_range("0:29:5") == [0, 5, 10, 15, 20, 25]
    assert all(type(v) is float for v in parse_range("0:30:5.0"))


def test_range_counts_down_with_a_negative_step():
    assert parse_range("30:0:-10") == [30, 20, 10, 0]
    assert parse_range("1:1:0.5") == [1]


@pytest.mark.parametrize("text, words", [
    ("0:30:0", "non-zero"), ("0:30:-5", "cannot be reached"), ("0:30", "start:stop:step"),
    ("a:3:1", "numbers"), ("0:1e9:1", "more than"),
])
def test_bad_ranges_name_the_problem(text, words):
    with pytest.raises(InputError, match=words):
        parse_range(text)


def test_vary_lists_keep_types():
    key, vals = parse_vary("capillary.confinement=0.83,0.91,1")
    assert key == "capillary.confinement" and vals == [0.83, 0.91, 1]
    assert type(vals[2]) is int
    assert parse_vary("model.name=harmonic,hertz") == ("model.name", ["harmonic", "hertz"])
    assert parse_vary("capillary.end_cap=true,false")[1] == [True, False]
    assert parse_vary("capillary.tilt_deg=0:30:15") == ("capillary.tilt_deg", [0, 15, 30])


@pytest.mark.parametrize("spec, words", [
    ("capillary.tilt_deg", "expected table.key="), ("tilt_deg=1,2", "table.key"),
    ("capillary.tilt_deg=", "no values"), ("capillary.tilt_deg=1,,2", "empty value"),
    ("capillary.tilt_deg=1,nan", "finite"),
])
def test_bad_vary_specs(spec, words):
    with pytest.raises(InputError, match=words):
        parse_vary(spec)


# --- grids -----------------------------------------------------------------

def test_product_is_cartesian_first_key_slowest():
    pts = grid(["capillary.confinement=0.83,0.91,0.93,1.0", "capillary.tilt_deg=0:30:5"])
    assert len(pts) == 4 * 7
    assert pts[0] == {"capillary.confinement": 0.83, "capillary.tilt_deg": 0}
    assert pts[1] == {"capillary.confinement": 0.83, "capillary.tilt_deg": 5}
    assert pts[7] == {"capillary.confinement": 0.91, "capillary.tilt_deg": 0}
    assert len({tuple(p.items()) for p in pts}) == 28


def test_zip_pairs_element_wise_and_checks_lengths():
    pts = grid({"capillary.tilt_deg": [0, 10, 20], "gravity.bond": [0.1, 0.2, 0.3]}, zip_mode=True)
    assert pts == [{"capillary.tilt_deg": t, "gravity.bond": b}
                   for t, b in [(0, 0.1), (10, 0.2), (20, 0.3)]]
    with pytest.raises(InputError, match="one length"):
        grid(["capillary.tilt_deg=0,10", "gravity.bond=0.1,0.2,0.3"], zip_mode=True)
    with pytest.raises(InputError, match="twice"):
        grid(["capillary.tilt_deg=0,10", "capillary.tilt_deg=5"])
    assert grid(None) == [{}]


# --- keys ------------------------------------------------------------------

def test_equivalent_spellings_share_a_key(scenario):
    specs = make_points(scenario, grid({"capillary.tilt_deg": [20, 20.0, 30]}))
    assert specs[0].key == specs[1].key != specs[2].key
    # a default left out and given explicitly, the model alias, and the trajectory path
    explicit = TRAIN.replace(
        "[solver]", '[output]\ntrajectory = "elsewhere.h5"\n[solver]\nmax_steps = 200000')
    assert scenario_key(loads(explicit)) == scenario_key(loads(TRAIN))
    mw = TRAIN.replace('"harmonic"', '"morse-witten"')
    assert scenario_key(loads(mw)) == scenario_key(loads(mw.replace('"morse-witten"', '"mw"')))
    assert scenario_key(loads(mw)) != scenario_key(loads(TRAIN))
    # a physical difference changes the key
    assert scenario_key(loads(TRAIN.replace("bond = 0.05", "bond = 0.06"))) != \
        scenario_key(loads(TRAIN))


def test_a_bad_point_is_an_input_error_naming_it(scenario):
    with pytest.raises(InputError, match=r"sweep point 1 \(capillary.tilt_deg=100\).*tilt_deg"):
        make_points(scenario, grid({"capillary.tilt_deg": [10, 100]}))
    with pytest.raises(InputError, match="unknown key"):
        make_points(scenario, grid({"capillary.tilts": [10]}))


# --- summary files ---------------------------------------------------------

def _record(i, **kw):
    rec = {"status": "ok", "converged": True, "residual": 1e-10 * (i + 1), "iterations": 10 + i,
           "energy": 0.5 * i, "pressure": None, "max_force": 0.2 + i, "mean_force": 0.1,
           "contacts_above_1": 0, "n_contacts": 3, "axial_length_min": 1.0,
           "axial_length_mean": 1.5, "axial_length_max": 2.0, "axial_lengths": [1.0, 1.5, 2.0],
           "bubble_max_forces": [0.1, 0.2, 0.3], "wall_s": 0.25, "worker": "tcp://w:1",
           "attempts": 1, "error": None, "trajectory": f"points/{i}.h5"}
    rec.update(kw)
    return rec


def test_summary_csv_and_h5_hold_every_point_without_nan(tmp_path):
    import h5py

    specs = [PointSpec(i, {"capillary.tilt_deg": t}, f"k{i}", "", "", ".")
             for i, t in enumerate([0, 45, 90])]
    recs = [_record(0), _record(1),
            _record(2, status="failed", converged=False, residual=None, energy=None,
                    error="RuntimeError: boom", axial_lengths=[], bubble_max_forces=[])]
    table = SweepTable([_row(s, r) for s, r in zip(specs, recs)], ["capillary.tilt_deg"])
    write_summary_csv(table, tmp_path / "s.csv")
    write_summary_h5(table, tmp_path / "s.h5")
    rows = read_summary_csv(tmp_path / "s.csv")
    assert [r["capillary.tilt_deg"] for r in rows] == ["0", "45", "90"]
    assert float(rows[1]["residual"]) == 2e-10 and rows[2]["residual"] == ""
    assert rows[0]["axial_lengths"] == "1;1.5;2" and rows[2]["error"] == "RuntimeError: boom"
    assert "nan" not in (tmp_path / "s.csv").read_text().lower()
    with h5py.File(tmp_path / "s.h5") as f:
        s, valid = f["summary"], f["summary_valid"]
        assert list(s["capillary.tilt_deg"][:]) == [0, 45, 90]
        assert s["residual"].dtype == np.float64 and np.isfinite(s["residual"][:]).all()
        assert list(valid["residual"][:]) == [True, True, False]
        assert list(valid["pressure"][:]) == [False] * 3
        assert "status" not in valid
        assert [v.decode() for v in s["status"][:]] == ["ok", "ok", "failed"]
        assert list(f["bubbles/k1/axial_lengths"][:]) == [1.0, 1.5, 2.0]
    col = table["residual"]
    assert col[0] == 1e-10 and math.isnan(col[2])      # the in-memory view marks missing
    assert table.failed == 1 and not table.all_converged


def _status_table(statuses):
    specs = [PointSpec(i, {"capillary.tilt_deg": 10 * i}, f"k{i}", "", "", ".")
             for i in range(len(statuses))]
    recs = [_record(i, status=s, converged=s == "ok") for i, s in enumerate(statuses)]
    return SweepTable([_row(sp, r) for sp, r in zip(specs, recs)], ["capillary.tilt_deg"])


def test_summary_counts_points_by_status_and_sets_the_exit_status():
    from mwsim.sweeps.table import exit_status

    table = _status_table(["ok", "ok", "ok", "no-solution"])
    assert table.counts_text() == "4 points: 3 converged, 1 no solution, 0 not converged, 0 failed"
    assert exit_status(table) == 0             # no solution is an answer of the model
    assert exit_status(_status_table(["ok", "not-converged"])) == 1
    assert exit_status(_status_table(["no-solution", "failed"])) == 1
    assert "1 failed" in _status_table(["ok", "failed"]).counts_text()


def test_cli_prints_counts_and_a_summarised_warning(monkeypatch, capsys, tmp_path):
    import warnings

    import mwsim.sweeps
    from mwsim.cli import main
    from mwsim.errors import ValidityWarning

    table = _status_table(["ok", "no-solution"])
    table.csv_path, table.h5_path = "s.csv", "s.h5"

    def fake_sweep(*args, **kwargs):
        for _ in range(2):
            warnings.warn(ValidityWarning("1 sweep point(s) have contacts above f = 1"))
        return table

    monkeypatch.setattr(mwsim.sweeps, "sweep", fake_sweep)
    code = main(["sweep", str(tmp_path / "x.toml"), "--vary", "capillary.tilt_deg=0,10"])
    err = capsys.readouterr().err
    assert code == 0
    assert "2 points: 1 converged, 1 no solution, 0 not converged, 0 failed" in err
    lines = [ln for ln in err.splitlines() if "above f = 1" in ln]
    assert lines == ["mwsim sweep: warning: 1 sweep point(s) have contacts above f = 1"]
    assert "ValidityWarning" not in err and ".py:" not in err
