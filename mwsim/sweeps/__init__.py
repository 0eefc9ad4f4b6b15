"""Parameter sweeps of a scenario on Dask (``mwsim sweep``, ``mwsim.sweep``; docs/sweeps.md).

Layout: :mod:`~mwsim.sweeps.points` (``--vary`` parsing, the grid, keys),
:mod:`~mwsim.sweeps.worker` (one point on a worker), :mod:`~mwsim.sweeps.run` (the client:
cluster, submission, retries, progress), :mod:`~mwsim.sweeps.table` (summary CSV/HDF5, plots).
The package is ``sweeps`` (not ``sweep``) so that ``mwsim.sweep`` stays the function.

A sweep is a list of *points*, each a set of dotted-key overrides of one scenario file
(``capillary.tilt_deg = 20``), built from ``--vary table.key=VALUES`` options:

* ``v1,v2,...`` a list (ints stay ints, ``true``/``false`` are booleans, anything else a
  number or, failing that, a string such as a model name);
* ``start:stop:step`` a range that includes ``stop`` when it falls on the grid (within
  1e-9 of a step, so ``0:0.3:0.1`` gives 0, 0.1, 0.2, 0.3); ints when start, stop and step
  are all ints.

The points are the Cartesian product of the lists (the first ``--vary`` varies slowest) or,
with ``zip=True``, their element-wise pairing (all lists of one length). Every point is
validated on the client before anything runs (a bad value is an
:class:`~mwsim.errors.InputError` naming the point) and keyed by :func:`scenario_key`, a
hash of the *resolved* scenario (defaults filled in, units converted), so that equivalent
spellings (``20`` and ``20.0``, a default given or left out) share one key and one result.

Each point is one Dask task (:func:`mwsim.sweeps.worker._point_task`) that runs the scenario
(:func:`run_point`, through :func:`mwsim.runner.run_scenario`) and writes, under the
output folder, ``points/<key>.h5`` (the H5MD trajectory, or only its final frame) and then
``points/<key>.json`` (the point's record), each atomically (a temporary file renamed with
``os.replace``) as soon as the point finishes. The record is the "done" marker: a re-run
skips every point whose record exists and did not fail, so an interrupted sweep resumes,
and a worker killed mid-task loses only the point it was running (Dask reschedules it;
a rescheduled task whose record appeared meanwhile returns that record without
recomputing). The client writes the same record again when the result arrives, so the
records also reach the output folder when the workers do not share its file system.

Outcomes of a point (column ``status``): ``ok`` (converged), ``not-converged`` (the
iteration budget ran out), ``no-solution`` (the Morse-Witten inner problem has no solution,
the error is recorded), ``failed`` (the point raised, or its worker died more often than
``distributed.scheduler.allowed-failures``). Only ``failed`` points are retried, at most
``retries`` times (default 2), and a failure never stops the other points; a re-run
retries them again. The three physical outcomes are deterministic and are not retried.

The summary table (:class:`SweepTable`; ``summary.csv`` and ``summary.h5`` in the output
folder) has one row per point, in sweep order: ``index``, ``key``, one column per varied
key (its dotted name), then ``status, converged, residual`` (γR0), ``iterations``,
``energy`` (γR0²), ``pressure`` (γ/R0; empty outside periodic and monolayer scenes),
``max_force`` and ``mean_force`` (dimensionless f = F/γR over the loaded contact sides),
``contacts_above_1``, ``n_contacts``, ``axial_length_min/mean/max`` (capillary scenes; the
scene's length unit, R0 unless ``[units]``), per-bubble summaries ``axial_lengths`` and
``bubble_max_forces`` (";"-joined in the CSV, one array per point in the HDF5), ``wall_s``
(the point's run time in s), ``worker`` (address of the Dask worker), ``attempts``,
``error`` and ``trajectory`` (relative to the output folder). The CSV leaves a missing value
empty; the HDF5 (``/summary/<column>``) stores it as 0 (or "") with a boolean mask
``/summary_valid/<column>`` for the columns that have missing values: never NaN.
"""

from __future__ import annotations

from mwsim.sweeps.points import (MAX_POINTS, RANGE_TOL, PointSpec, grid, make_points, parse_range,
                               parse_scalar, parse_vary, scenario_key)
from mwsim.sweeps.worker import (DONE_STATUSES, OUTPUT_COLUMNS, STATUSES, TRAJECTORY_MODES,
                                PointOutcome, outcome_record, read_record, run_point,
                                write_final_frame, write_json_atomic)
from mwsim.sweeps.run import SweepRun, local_cluster, machine_workers, submit, sweep
from mwsim.sweeps.table import (PLOT_OUTPUTS, SweepTable, plot_sweep, read_summary_csv,
                                write_summary_csv, write_summary_h5)

__all__ = ["sweep", "submit", "SweepRun", "SweepTable", "grid", "parse_vary", "parse_range",
           "parse_scalar", "scenario_key", "make_points", "PointSpec", "PointOutcome",
           "run_point", "outcome_record", "read_record", "write_final_frame",
           "write_json_atomic", "local_cluster", "machine_workers", "plot_sweep",
           "read_summary_csv", "write_summary_csv", "write_summary_h5", "STATUSES",
           "DONE_STATUSES", "TRAJECTORY_MODES", "OUTPUT_COLUMNS", "PLOT_OUTPUTS", "MAX_POINTS",
           "RANGE_TOL"]
