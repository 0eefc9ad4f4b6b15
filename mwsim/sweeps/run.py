"""The client side of a sweep: Dask client or LocalCluster, submission, retries, progress."""

from __future__ import annotations

import os
import sys
import uuid

import numpy as np

from mwsim.errors import InputError
from mwsim.sweeps.points import _load_base, _normalize_vary, grid, make_points
from mwsim.sweeps.worker import (DONE_STATUSES, TRAJECTORY_MODES, _empty_record, _point_task,
                                read_record, record_path, write_json_atomic)
from mwsim.sweeps.table import (SweepTable, _row, plot_sweep, write_summary_csv,
                                write_summary_h5)


def machine_workers() -> int:
    """Worker processes of the default LocalCluster: the CPUs this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:      # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def local_cluster(n_workers: int | None = None, threads_per_worker: int = 1, **kwargs):
    """A ``distributed.LocalCluster`` of worker processes, one thread each.

    NUMBA_NUM_THREADS=1 in each worker (the points are the parallelism); ``n_workers``
    default :func:`machine_workers`; the cluster's log is silenced (``silence_logs``): a
    point's failure is in its record.
    """
    import logging

    from distributed import LocalCluster

    env = {"NUMBA_NUM_THREADS": "1"}
    env.update(kwargs.pop("env", {}))
    kwargs.setdefault("dashboard_address", ":0")
    # the cluster's own log (workers killed at shutdown, heartbeats to a scheduler that
    # closed first) stays off stderr: what happened to each point is in its record
    kwargs.setdefault("silence_logs", logging.CRITICAL)
    kwargs.setdefault("processes", True)
    return LocalCluster(n_workers=n_workers or machine_workers(),
                        threads_per_worker=threads_per_worker, env=env, **kwargs)


def _warn_validity(table: SweepTable) -> None:
    """A ValidityWarning naming the points with contacts past f = 1 (outside the MW range)."""
    import warnings

    from mwsim.errors import ValidityWarning

    past = [r for r in table.rows if (r.get("contacts_above_1") or 0) > 0]
    if past:
        shown = "; ".join(", ".join(f"{k}={r[k]!r}" for k in table.varied) or f"point {r['index']}"
                          for r in past[:5])
        more = f" and {len(past) - 5} more" if len(past) > 5 else ""
        warnings.warn(ValidityWarning(
            f"{len(past)} sweep point(s) have contacts above f = 1, outside the Morse-Witten "
            f"validity range (column contacts_above_1): {shown}{more}"), stacklevel=3)


def _import_distributed():
    try:
        import distributed
    except ImportError:
        raise InputError("sweeps need dask.distributed, the dask extra: pip install -e "
                         "'.[dask]' in the mwsim clone") from None
    return distributed


class SweepRun:
    """A submitted sweep: ``futures`` (point key → Dask future of its latest attempt, whose
    result is the point's record; points done already have none); :meth:`table` waits for
    every point (retrying failures) and writes the summary. With ``keep_futures`` False
    each future is released as soon as its record is stored.

    Use as a context manager or call :meth:`close` to release a cluster it started.
    """

    def __init__(self, specs, out_dir, varied, zip_mode, client, owned, retries, mode,
                 progress, point_function, plot, keep_futures=True):
        self.specs = specs
        self.out_dir = out_dir
        self.varied = varied
        self.zip_mode = zip_mode
        self.client = client
        self._owned = owned
        self.retries = retries
        self.mode = mode
        self.progress = progress
        self.point_function = point_function
        self.plot = plot
        self.keep_futures = keep_futures
        self.records: dict[str, dict] = {}
        self.skipped = 0
        self.futures = {}
        self._attempts = {}
        self._unique = {}
        for s in specs:
            self._unique.setdefault(s.key, s)
        for key, s in self._unique.items():
            rec = read_record(out_dir, key)
            if rec is not None and rec.get("status") in DONE_STATUSES:
                self.records[key] = rec
        self.skipped = len(self.records)
        for key, s in self._unique.items():
            if key not in self.records:
                self.futures[key] = self._submit(s)

    def _submit(self, spec):
        n = self._attempts.get(spec.key, 0) + 1
        self._attempts[spec.key] = n
        tag = uuid.uuid4().hex[:8]      # unique: concurrent sweeps never share a task
        return self.client.submit(_point_task, spec, self.out_dir, self.mode,
                                  self.point_function, n,
                                  key=f"mwsim-point-{spec.key}-{n}-{tag}", pure=False)

    def _failure(self, spec, exc) -> dict:
        rec = _empty_record(spec)
        rec["error"] = f"{type(exc).__name__}: {exc}"
        rec["attempts"] = self._attempts[spec.key]
        return rec

    def table(self) -> SweepTable:
        """Wait for every point (retrying failed ones), write summary.csv/.h5, return it."""
        from distributed import as_completed
        from tqdm import tqdm

        bar = tqdm(total=len(self._unique), initial=self.skipped, unit="point", file=sys.stderr,
                   disable=not self.progress, dynamic_ncols=True, desc="sweep")
        failed = retried = 0
        bar.set_postfix_str("failed 0")
        by_future = {f: self._unique[k] for k, f in self.futures.items()}
        pending = as_completed(list(by_future))
        try:
            for fut in pending:
                spec = by_future.pop(fut)
                try:
                    rec = fut.result()
                except (KeyboardInterrupt, SystemExit):
                    raise
                except BaseException as exc:  # noqa: BLE001 - KilledWorker, cancelled, ...
                    rec = self._failure(spec, exc)
                if not self.keep_futures:
                    fut.release()           # the record is on disk; free the worker
                if rec["status"] == "failed" and self._attempts[spec.key] <= self.retries:
                    new = self._submit(spec)
                    by_future[new] = spec
                    self.futures[spec.key] = new
                    pending.add(new)
                    retried += 1
                    bar.set_postfix_str(f"failed {failed}, retried {retried}")
                    continue
                rec["attempts"] = self._attempts[spec.key]
                self.records[spec.key] = rec
                write_json_atomic(record_path(self.out_dir, spec.key), rec)
                if rec["status"] == "failed":
                    failed += 1
                    bar.set_postfix_str(f"failed {failed}, retried {retried}", refresh=False)
                bar.update(1)
        finally:
            bar.close()
        return self._summary()

    def _summary(self) -> SweepTable:
        rows = [_row(s, self.records[s.key]) for s in self.specs]
        table = SweepTable(rows, self.varied, self.zip_mode)
        _warn_validity(table)
        table.futures = self.futures
        table.csv_path = os.path.join(self.out_dir, "summary.csv")
        table.h5_path = os.path.join(self.out_dir, "summary.h5")
        write_summary_csv(table, table.csv_path)
        write_summary_h5(table, table.h5_path)
        if self.plot:
            table.plot_paths = plot_sweep(table, os.path.join(self.out_dir, "plots"))
        return table

    def close(self):
        """Close the client (and the LocalCluster) when this run started them."""
        if self._owned:
            _close(self.client)
            self._owned = False

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def submit(scenario, vary=None, *, zip: bool = False, output: str = "sweep",
           scheduler: str | None = None, client=None, n_workers: int | None = None,
           retries: int = 2, trajectory: str = "full", progress: bool = False,
           plot: bool = False, point_function=None, keep_futures: bool = True) -> SweepRun:
    """Validate and submit a sweep; return its :class:`SweepRun` (arguments as :func:`sweep`)."""
    if not (isinstance(retries, (int, np.integer)) and not isinstance(retries, bool)
            and retries >= 0):
        raise InputError(f"retries must be an integer ≥ 0, got {retries!r}")
    if trajectory not in TRAJECTORY_MODES:
        raise InputError(f"trajectory {trajectory!r} not allowed; allowed: {', '.join(TRAJECTORY_MODES)}")
    if n_workers is not None and not (isinstance(n_workers, int) and n_workers >= 1):
        raise InputError(f"n_workers must be an integer ≥ 1, got {n_workers!r}")
    if client is not None and scheduler is not None:
        raise InputError("give either scheduler (an address) or client, not both")
    base = _load_base(scenario)
    items = _normalize_vary(vary)
    specs = make_points(base, grid(items, zip))
    out_dir = os.path.abspath(os.fspath(output))
    os.makedirs(os.path.join(out_dir, "points"), exist_ok=True)
    write_json_atomic(os.path.join(out_dir, "sweep.json"),
                      {"scenario": base.source, "vary": [[k, v] for k, v in items], "zip": bool(zip),
                       "points": len(specs)})
    distributed = _import_distributed()
    owned = client is None
    if client is None:
        if scheduler:
            try:
                client = distributed.Client(scheduler)
            except (OSError, TimeoutError, ValueError) as exc:
                raise InputError(f"--scheduler {scheduler!r}: cannot connect ({exc})") from None
        else:
            client = distributed.Client(local_cluster(n_workers))
    try:
        return SweepRun(specs, out_dir, [k for k, _ in items], bool(zip), client, owned,
                        int(retries), trajectory, progress, point_function, plot,
                        keep_futures)
    except BaseException:
        if owned:
            _close(client)
        raise


def _close(client) -> None:
    """Close ``client`` and the LocalCluster it owns (a remote cluster stays up)."""
    from distributed import LocalCluster

    cluster = client.cluster
    client.close()
    if isinstance(cluster, LocalCluster):
        cluster.close()


def sweep(scenario, vary=None, *, zip: bool = False, output: str = "sweep",
          scheduler: str | None = None, client=None, n_workers: int | None = None,
          retries: int = 2, trajectory: str = "full", progress: bool = False,
          plot: bool = False, futures: bool = False, point_function=None):
    """Run a parameter sweep of ``scenario`` on Dask; return its :class:`SweepTable`.

    Parameters
    ----------
    scenario : path of a scenario file (TOML) or a mwsim.scenes.schema.Scenario.
    vary : ``["capillary.tilt_deg=0:30:5", "capillary.confinement=0.83,0.91"]`` (the CLI
        syntax, module docstring) or ``{"capillary.tilt_deg": [0, 10, 20]}``.
    zip : pair the lists element-wise instead of the Cartesian product (default False).
    output : folder of the results (default "sweep"): points/<key>.h5 and .json,
        summary.csv, summary.h5, sweep.json, plots/.
    scheduler : address of a running Dask scheduler (``tcp://host:8786``), used as it is;
        default None: a LocalCluster of :func:`machine_workers` processes × 1 thread
        (``n_workers`` to change), closed at the end.
    client : an existing distributed.Client to use instead (not closed).
    retries : how many times a failed point is resubmitted (default 2).
    trajectory : "full" (default), "final" (the relaxed frame only) or "none".
    progress : a tqdm bar over points on stderr, failures counted as they happen.
    plot : write plots/ for one- and two-parameter sweeps (:func:`plot_sweep`).
    futures : keep the Dask futures (latest attempt per point) in ``table.futures``;
        they hold the points' records while the client that ran them is open (pass
        ``client=`` to keep it open).
    point_function : callable(scenario, trajectory_path, mode) -> PointOutcome run on the
        workers instead of :func:`run_point` (it must be importable there).

    Notes
    -----
    A re-run with the same output folder skips the points already done (module docstring).
    To get the futures before the points finish, use :func:`submit`.
    """
    run = submit(scenario, vary, zip=zip, output=output, scheduler=scheduler, client=client,
                 n_workers=n_workers, retries=retries, trajectory=trajectory, progress=progress,
                 plot=plot, point_function=point_function, keep_futures=futures)
    with run:
        table = run.table()
    if not futures:
        table.futures = None
    return table


