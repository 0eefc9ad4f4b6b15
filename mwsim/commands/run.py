"""``mwsim run FILE [-o traj.h5] [--json] [--quiet] [--resume]``: run a scenario file."""

from __future__ import annotations

import json
import sys


def register(sub):
    """Add ``mwsim run`` (a scenario file: relax, write the trajectory, report) to the CLI."""
    p = sub.add_parser("run", help="run a scenario file (TOML)",
                       description="Build the scene of a scenario file, relax it, write its "
                                   "trajectory and report. Exit status 0 when converged (also "
                                   "with forces past f = 1, reported under validity), 1 when "
                                   "the run did not converge or the model has no solution, 2 "
                                   "for bad input.")
    p.add_argument("file", help="scenario file (TOML, see docs/scenarios.md)")
    p.add_argument("-o", "--output", metavar="TRAJ.h5",
                   help="output file: the H5MD trajectory (default: [output] trajectory)")
    p.add_argument("--json", action="store_true", help="print one JSON object (the run --json contract)")
    p.add_argument("--quiet", action="store_true", help="no progress bar and no summary")
    p.add_argument("--resume", action="store_true",
                   help="continue the trajectory from its last complete frame")
    p.add_argument("--every", type=int, default=None, metavar="N", help="frame interval (default: [output] every)")
    p.set_defaults(func=main)


def main(args) -> int:
    """Run the scenario of ``args``; exit status 0, or 2 for bad input or no solution."""
    from mwsim.runner import outcome_json, run_scenario, summary_text
    from mwsim.scenes.schema import load

    scenario = load(args.file)
    if args.every is not None and args.every < 1:
        from mwsim.errors import InputError
        raise InputError(f"--every must be ≥ 1, got {args.every}")
    outcome = run_scenario(scenario, trajectory=args.output, every=args.every, resume=args.resume,
                           progress=not args.quiet and not args.json and sys.stderr.isatty())
    if args.json:
        print(json.dumps(outcome_json(outcome), indent=1, allow_nan=False))
    if not args.quiet and not args.json:
        print(summary_text(outcome))
    elif args.json and not args.quiet:
        print(summary_text(outcome), file=sys.stderr)
    return 0 if outcome.ok else 1
