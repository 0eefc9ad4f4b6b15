"""``mwsim run FILE [-o traj.h5] [--json] [--quiet] [--resume | --force]``: run a scenario file."""

from __future__ import annotations

import shlex
import sys


def register(sub):
    """Add ``mwsim run`` (a scenario file: relax, write the trajectory, report) to the CLI."""
    p = sub.add_parser("run", help="run a scenario file (TOML)",
                       description="Build the scene of a scenario file, relax it (or, with "
                                   "a [dynamics] table, integrate it in time), write its "
                                   "trajectory and report. Exit status 0 when converged (also "
                                   "with forces past f = 1, reported under validity), 1 when "
                                   "the run did not converge or the model has no solution, 2 "
                                   "for bad input or a trajectory that cannot be written "
                                   "(exists without --force, written by another run, full "
                                   "disk), 130 for Ctrl-C (the trajectory keeps its frames: "
                                   "continue with --resume).")
    p.add_argument("file", help="scenario file (TOML, see docs/scenarios.md)")
    p.add_argument("-o", "--output", metavar="TRAJ.h5",
                   help="output file: the H5MD trajectory (default: [output] trajectory)")
    p.add_argument("--json", action="store_true", help="print one JSON object (the run --json contract)")
    p.add_argument("--quiet", action="store_true", help="no progress bar and no summary")
    again = p.add_mutually_exclusive_group()
    again.add_argument("--resume", action="store_true",
                       help="continue the trajectory from its last complete frame")
    again.add_argument("--force", action="store_true",
                       help="overwrite an existing trajectory (refused without it)")
    p.add_argument("--every", type=int, default=None, metavar="N", help="frame interval (default: [output] every)")
    p.set_defaults(func=main, error_json=_error_json)


def _error_json(message: str) -> dict:
    from mwsim.runner import error_json

    return error_json(message)


def interrupted_line(args, stop) -> str:
    """The one line of a run stopped by Ctrl-C: how far it got (the step of a relaxation
    or a [dynamics] run, the state of a [protocol]), how to continue it."""
    unit = getattr(stop, "unit", "step")
    where = "before its first frame" if stop.step is None else f"at {unit} {stop.step}"
    if not stop.trajectory:
        return f"mwsim run: interrupted {where} (no trajectory written: nothing to resume)"
    again = ["mwsim", "run", args.file] + (["-o", args.output] if args.output else [])
    if not getattr(stop, "resumable", True):       # a [protocol] kind = "moduli" run
        return (f"mwsim run: interrupted {where}; a {getattr(stop, 'what', 'this')} run "
                f"cannot be resumed: start again with {shlex.join(again + ['--force'])}")
    if not stop.frames:
        return (f"mwsim run: interrupted {where}; {stop.trajectory} holds no complete "
                f"frame: start again with {shlex.join(again + ['--force'])}")
    return (f"mwsim run: interrupted {where} ({stop.frames} complete frame(s) in "
            f"{stop.trajectory}); continue with {shlex.join(again + ['--resume'])}")


def main(args) -> int:
    """Run the scenario of ``args``; exit status 0, 1 (not converged, no solution), 2 (bad
    input, unwritable trajectory) or 130 (Ctrl-C), see the parser's description."""
    from mwsim.cli import EXIT_INTERRUPTED, report_error
    from mwsim.runner import (RunInterrupted, json_text, outcome_json, run_scenario,
                              summary_text)
    from mwsim.scenes.schema import load

    scenario = load(args.file)
    if args.every is not None and args.every < 1:
        from mwsim.errors import InputError
        raise InputError(f"--every must be ≥ 1, got {args.every}")
    try:
        outcome = run_scenario(scenario, trajectory=args.output, every=args.every,
                               resume=args.resume, overwrite=args.force,
                               progress=not args.quiet and not args.json and sys.stderr.isatty())
    except RunInterrupted as stop:
        line = interrupted_line(args, stop)
        report_error(args, line, line.removeprefix("mwsim run: "))
        return EXIT_INTERRUPTED
    if args.json:
        print(json_text(outcome_json(outcome)))
    if not args.quiet and not args.json:
        print(summary_text(outcome))
    elif args.json and not args.quiet:
        print(summary_text(outcome), file=sys.stderr)
    return 0 if outcome.ok else 1
