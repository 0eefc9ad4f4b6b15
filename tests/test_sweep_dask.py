"""Sweeps on a LocalCluster (2 worker processes × 1 thread): the checks of docs/sweeps.md.

Same numbers as the points run one by one (and the buoyancy carried by the end cap,
N (4π/3) Bo sin β, in every point's trajectory); resume skips finished points; a point that
raises is recorded, retried a bounded number of times, and the rest finish; a worker
killed by SIGKILL mid-task loses no finished result and the sweep completes.
"""

import json
import math
import os
import signal
import sys
import warnings

import numpy as np
import pytest

distributed = pytest.importorskip("distributed")

from mwsim.io.h5md import read_static  # noqa: E402
from mwsim.scenes.scenario import apply_overrides  # noqa: E402
from mwsim.scenes.schema import load  # noqa: E402
from mwsim.sweeps import read_summary_csv, run_point, sweep  # noqa: E402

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
N, BOND = 3, 0.05


@pytest.fixture(scope="module")
def client():
    import cloudpickle

    # the point functions below travel by value: workers need not import this test file
    cloudpickle.register_pickle_by_value(sys.modules[__name__])
    from mwsim.sweeps import local_cluster

    cluster = local_cluster(2, silence_logs=50)
    c = distributed.Client(cluster)
    c.run(_warm_up)              # load the engine (numba cache) once per worker
    yield c
    c.close()
    cluster.close()


def _warm_up():
    import mwsim.engine.relax  # noqa: F401
    import mwsim.runner  # noqa: F401


@pytest.fixture
def train(tmp_path):
    path = tmp_path / "train.toml"
    path.write_text(TRAIN)
    return str(path)


# point functions run on the workers (callable(scenario, trajectory, mode) -> PointOutcome)

def _log_call(scenario, log_dir):
    tilt = scenario.config["capillary"]["tilt_deg"]
    with open(os.path.join(log_dir, f"calls-{tilt:g}"), "a") as fh:
        fh.write(f"{os.getpid()}\n")


def counting(log_dir):
    def point(scenario, trajectory, mode):
        _log_call(scenario, log_dir)
        return run_point(scenario, trajectory, mode)
    return point


def raising_at(tilt, log_dir):
    def point(scenario, trajectory, mode):
        _log_call(scenario, log_dir)
        if scenario.config["capillary"]["tilt_deg"] == tilt:
            raise RuntimeError(f"boom at tilt {tilt}")
        return run_point(scenario, trajectory, mode)
    return point


def killing_worker_at(tilt, log_dir):
    """SIGKILL the worker process the first time the point at ``tilt`` runs."""
    def point(scenario, trajectory, mode):
        _log_call(scenario, log_dir)
        marker = os.path.join(log_dir, "killed")
        if scenario.config["capillary"]["tilt_deg"] == tilt and not os.path.exists(marker):
            open(marker, "w").close()
            os.kill(os.getpid(), signal.SIGKILL)
        return run_point(scenario, trajectory, mode)
    return point


def calls(log_dir, tilt):
    path = os.path.join(log_dir, f"calls-{tilt:g}")
    return len(open(path).read().split()) if os.path.exists(path) else 0


def cap_force(trajectory):
    """Σ of the contact forces on the wall named "cap" in the last frame (γR0)."""
    from mwsim.io.h5md import read_frame, read_static

    names = list(read_static(trajectory)["walls"][0])
    fr = read_frame(trajectory, -1)
    cap = names.index("cap")
    return float(fr.contacts["force"][fr.contacts["wall"] == cap].sum())


# ---------------------------------------------------------------------------

def test_sweep_on_cluster_equals_points_run_one_by_one(client, train, tmp_path):
    out = tmp_path / "out"
    table = sweep(train, ["capillary.tilt_deg=30:90:60", "capillary.confinement=0.91,1.0"],
                  client=client, output=str(out), futures=True, plot=True)
    assert len(table) == 4 and table.all_converged
    assert table["capillary.tilt_deg"] == [30, 30, 90, 90]
    assert sorted(table.futures) == sorted(r["key"] for r in table.rows)
    for row in table.rows:      # the handed-back futures hold the same records
        assert table.futures[row["key"]].result()["residual"] == row["residual"]
    base = load(train)
    for row in table.rows:
        over = {k: row[k] for k in table.varied}
        sc = apply_overrides(base.text, over, base.source, base.base_dir)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            alone = run_point(sc, str(tmp_path / f"alone-{row['index']}.h5"), "full")
        res = alone.result
        assert row["converged"] and row["residual"] < 1e-9
        assert row["residual"] == pytest.approx(res.residual, rel=1e-9, abs=1e-14)
        assert row["iterations"] == res.iterations
        assert row["n_contacts"] == len(res.contacts)
        assert row["axial_lengths"] == pytest.approx(list(res.axial_length), rel=1e-12)
        assert row["energy"] == pytest.approx(res.energy, rel=1e-12)
        assert row["worker"] in client.scheduler_info()["workers"]
        # physics of the stored trajectory: the cap carries the axial buoyancy of the train
        traj = os.path.join(out, row["trajectory"])
        record = json.load(open(out / "points" / f"{row['key']}.json"))
        assert read_static(traj)["frames"] == record["frames"] >= 1
        beta = math.radians(row["capillary.tilt_deg"])
        assert cap_force(traj) == pytest.approx(N * 4 * math.pi / 3 * BOND * math.sin(beta),
                                                rel=1e-6)
    csv_rows = read_summary_csv(table.csv_path)
    assert [float(r["residual"]) for r in csv_rows] == [r["residual"] for r in table.rows]
    assert os.path.exists(table.h5_path)
    assert sorted(os.path.basename(p) for p in table.plot_paths) == sorted(
        f"heatmap_{o}.png" for o in ("residual", "energy", "max_force", "mean_force",
                                     "axial_length_mean", "iterations", "wall_s"))


def test_resume_skips_finished_points(client, train, tmp_path):
    out, logs = str(tmp_path / "out"), str(tmp_path)
    first = sweep(train, ["capillary.tilt_deg=30,60"], client=client, output=out,
                  point_function=counting(logs), trajectory="final")
    stamps = {r["key"]: os.stat(os.path.join(out, "points", r["key"] + ".json")).st_mtime_ns
              for r in first.rows}
    # 60.0 is 60 once resolved: done already; 90 is new
    second = sweep(train, ["capillary.tilt_deg=30,60.0,90"], client=client, output=out,
                   point_function=counting(logs), trajectory="final")
    assert [calls(logs, t) for t in (30, 60, 90)] == [1, 1, 1]
    assert second.all_converged and len(second) == 3
    assert [r["key"] for r in second.rows[:2]] == [r["key"] for r in first.rows]
    for r in first.rows:
        assert os.stat(os.path.join(out, "points", r["key"] + ".json")).st_mtime_ns == stamps[r["key"]]
    assert second.rows[0]["residual"] == first.rows[0]["residual"]


def test_a_point_that_raises_is_recorded_and_the_rest_finish(client, train, tmp_path):
    out, logs = str(tmp_path / "out"), str(tmp_path)
    table = sweep(train, ["capillary.tilt_deg=30,60,90"], client=client, output=out,
                  point_function=raising_at(60, logs), retries=2, trajectory="none")
    status = {r["capillary.tilt_deg"]: r for r in table.rows}
    assert status[30]["status"] == status[90]["status"] == "ok"
    bad = status[60]
    assert bad["status"] == "failed" and "RuntimeError: boom at tilt 60" in bad["error"]
    assert bad["attempts"] == 3 and calls(logs, 60) == 3        # 1 + retries, then it stops
    assert calls(logs, 30) == calls(logs, 90) == 1
    assert table.failed == 1
    stored = json.load(open(os.path.join(out, "points", bad["key"] + ".json")))
    assert stored["status"] == "failed" and "boom" in stored["error"]
    csv_bad = [r for r in read_summary_csv(table.csv_path) if r["capillary.tilt_deg"] == "60"]
    assert csv_bad[0]["status"] == "failed" and csv_bad[0]["residual"] == ""
    # a re-run retries the failed point only
    again = sweep(train, ["capillary.tilt_deg=30,60,90"], client=client, output=out,
                  point_function=counting(logs), trajectory="none")
    assert again.all_converged and calls(logs, 60) == 4 and calls(logs, 30) == 1


def test_a_killed_worker_loses_no_finished_result(client, train, tmp_path):
    out, logs = str(tmp_path / "out"), str(tmp_path)
    tilts = [15, 30, 45, 60, 75, 90]
    table = sweep(train, {"capillary.tilt_deg": tilts}, client=client, output=out,
                  point_function=killing_worker_at(60, logs), trajectory="final")
    assert os.path.exists(os.path.join(logs, "killed"))
    assert table.all_converged and len(table) == 6
    # the killed point ran twice (Dask rescheduled it); every finished point exactly once
    assert calls(logs, 60) == 2
    assert [calls(logs, t) for t in tilts if t != 60] == [1] * 5
    for r in table.rows:
        rec = json.load(open(os.path.join(out, "points", r["key"] + ".json")))
        assert rec["status"] == "ok" and rec["residual"] == r["residual"]
        beta = math.radians(r["capillary.tilt_deg"])
        assert cap_force(os.path.join(out, r["trajectory"])) == pytest.approx(
            N * 4 * math.pi / 3 * BOND * math.sin(beta), rel=1e-6)
    assert not [f for f in os.listdir(os.path.join(out, "points")) if ".tmp-" in f]
    client.wait_for_workers(2, timeout=60)


def test_cli_uses_the_given_scheduler_unchanged(client, train, tmp_path, capsys):
    from mwsim.cli import main

    out = tmp_path / "cli"
    before = sorted(client.scheduler_info()["workers"])
    code = main(["sweep", train, "--vary", "capillary.tilt_deg=30,90", "--vary",
                 "gravity.bond=0.05,0.1", "--zip", "--scheduler", client.scheduler.address,
                 "-o", str(out), "--plot", "--trajectory", "none", "--json"])
    assert code == 0
    rows = json.loads(capsys.readouterr().out)
    assert [(r["capillary.tilt_deg"], r["gravity.bond"]) for r in rows] == [(30, 0.05), (90, 0.1)]
    assert (out / "plots" / "sweep.png").exists() and (out / "summary.csv").exists()
    assert sorted(client.scheduler_info()["workers"]) == before     # not scaled, not closed
    assert client.submit(sum, [1, 2]).result() == 3
    assert main(["sweep", train, "--vary", "capillary.tilt=1,2", "--scheduler",
                 client.scheduler.address, "-o", str(out)]) == 2
    assert "unknown key" in capsys.readouterr().err


def test_default_local_cluster_and_validity_warning(train, tmp_path):
    from mwsim.errors import ValidityWarning

    # no scheduler, no client: a LocalCluster of its own (1 worker here), closed at the end
    with pytest.warns(ValidityWarning, match=r"1 sweep point\(s\).*gravity.bond=0.5"):
        table = sweep(train, {"model.k": [10.0], "gravity.bond": [0.05, 0.5]}, n_workers=1,
                      output=str(tmp_path / "o"), trajectory="none")
    assert table.all_converged
    assert [r["contacts_above_1"] > 0 for r in table.rows] == [False, True]
    assert len({r["worker"] for r in table.rows}) == 1
    # stiff harmonic walls (k = 10 γR0²): f past 1 at Bo = 0.5, where the cap carries
    # N (4π/3) Bo = 6.3 γR0 spread over its contacts
    assert table.rows[1]["max_force"] > 1.0 > table.rows[0]["max_force"]
