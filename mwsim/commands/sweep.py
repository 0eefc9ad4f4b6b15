"""``mwsim sweep FILE --vary table.key=VALUES [...]``: a parameter sweep on Dask (docs/sweeps.md).

    mwsim sweep FILE --vary capillary.confinement=0.83,0.91,0.93,1.0
                     --vary capillary.tilt_deg=0:30:5 [--zip] [--scheduler ADDRESS]
                     [-o DIR] [--plot] [--retries N] [--workers N]
                     [--trajectory full|final|none] [--quiet] [--json]

VALUES: ``v1,v2,...`` or ``start:stop:step`` (stop included when on the grid). Points: the
Cartesian product of the --vary lists, or with --zip their element-wise pairing. No
--scheduler: a LocalCluster of one single-threaded worker process per CPU; an address
(``tcp://host:8786``): that cluster, unchanged. Results under DIR (default ``sweep``):
points/<key>.h5 and .json, summary.csv, summary.h5, plots/ (see docs/sweeps.md). A re-run
skips the points already done. The summary counts the points by status (converged, no
solution, not converged, failed); warnings (contacts past f = 1) are summarised once each.
Exit status (mwsim.sweeps.table.exit_status): 0 when every point converged or has no
solution (the model has no equilibrium there: a result), 1 when some point did not converge
within its budget or failed, 2 for bad input.
"""

from __future__ import annotations

import json
import sys


def register(sub):
    """Add the ``sweep`` subcommand to *sub* (its ``func`` is :func:`main`)."""
    p = sub.add_parser("sweep", help="parameter sweep of a scenario on Dask",
                       description="Run a scenario file over a grid of overrides, each point a "
                                   "Dask task; write one trajectory per point and a summary "
                                   "table (CSV, HDF5). The summary counts the points by "
                                   "status: converged, no solution, not converged, failed. "
                                   "Exit status: 0 when every point converged or has no "
                                   "solution (the model has no equilibrium there, a result "
                                   "of the sweep); 1 when some point did not converge within "
                                   "its iteration budget or failed; 2 for bad input.")
    p.add_argument("file", help="scenario file (TOML, see docs/scenarios.md)")
    p.add_argument("--vary", action="append", default=[], metavar="TABLE.KEY=VALUES",
                   help="v1,v2,... or start:stop:step (stop included when on the grid); "
                        "repeat for more keys")
    p.add_argument("--zip", action="store_true",
                   help="pair the --vary lists element-wise instead of their Cartesian product")
    p.add_argument("--scheduler", metavar="ADDRESS", default=None,
                   help="address of a running Dask scheduler, e.g. tcp://host:8786 "
                        "(default: a LocalCluster on this machine)")
    p.add_argument("-o", "--output", metavar="DIR", default="sweep",
                   help="output folder for the results table and trajectories "
                        "(default: sweep)")
    p.add_argument("--plot", action="store_true",
                   help="plots for one- and two-parameter sweeps (DIR/plots)")
    p.add_argument("--retries", type=int, default=2, metavar="N",
                   help="resubmissions of a failed point (default: 2)")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="LocalCluster worker processes (default: one per CPU)")
    p.add_argument("--trajectory", choices=("full", "final", "none"), default="full",
                   help="per point: the whole H5MD trajectory (default), its final frame, "
                        "or none")
    p.add_argument("--quiet", action="store_true", help="no progress bar and no table")
    p.add_argument("--json", action="store_true",
                   help="print the summary rows as one JSON list")
    p.set_defaults(func=main)


def main(args) -> int:
    """Run the sweep of *args*, print its table; returns the exit status.

    0 when every point converged or has no solution, 1 when some did not converge or
    failed (:func:`mwsim.sweeps.table.exit_status`).
    """
    import warnings

    from mwsim.errors import InputError, ValidityWarning
    from mwsim.sweeps import sweep
    from mwsim.sweeps.table import exit_status

    if args.workers is not None and args.scheduler:
        raise InputError("--workers sizes the LocalCluster; it cannot be used with --scheduler")
    if args.workers is not None and args.workers < 1:
        raise InputError(f"--workers must be ≥ 1, got {args.workers}")
    if args.retries < 0:
        raise InputError(f"--retries must be ≥ 0, got {args.retries}")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", ValidityWarning)
        table = sweep(args.file, args.vary, zip=args.zip, output=args.output,
                      scheduler=args.scheduler, n_workers=args.workers, retries=args.retries,
                      trajectory=args.trajectory, plot=args.plot,
                      progress=not args.quiet and not args.json and sys.stderr.isatty())
    if args.json:
        print(json.dumps([{c: r.get(c) for c in table.columns} for r in table.rows],
                         indent=1, allow_nan=False))
    elif not args.quiet:
        print(table.text())
        print(f"{table.counts_text()}; summary: {table.csv_path}, {table.h5_path}",
              file=sys.stderr)
        for path in table.plot_paths:
            print(f"plot: {path}", file=sys.stderr)
        if args.plot and not table.plot_paths:
            print("--plot: nothing to plot (plots need one or two varied keys, or --zip, and "
                  "a point with results)", file=sys.stderr)
    for line in warning_lines(caught):
        print(line, file=sys.stderr)
    return exit_status(table)


def warning_lines(caught) -> list[str]:
    """One "mwsim sweep: warning: ..." line per distinct ValidityWarning (no file and line
    of mwsim's source: the warning is about the sweep's points); other warnings are
    re-issued as they came."""
    import warnings

    from mwsim.errors import ValidityWarning

    messages = {}
    for w in caught:
        if issubclass(w.category, ValidityWarning):
            messages.setdefault(str(w.message))
        else:
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    return [f"mwsim sweep: warning: {m}" for m in messages]
