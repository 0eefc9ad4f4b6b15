"""``mwsim experiment``: simulate the paper's capillary trains and draw Figs. 6–7 in spirit."""

from __future__ import annotations

import json
import os
import sys


def register(sub):
    """Add the ``experiment`` subcommand to *sub* (its ``func`` is :func:`main`)."""
    p = sub.add_parser(
        "experiment", help="reproduce the square-capillary bubble-train experiment",
        description="Simulate every bubble train of the paper's experiment (W_C/2R0 = 1.0, "
                    "0.93, 0.91, 0.83; tilts 0–30°; Bo 0.044–0.087) with the Morse-Witten "
                    "engine and draw per-bubble f(n) against the simulated L_B/2R0 over the "
                    "theory curves (Bo → 0, two-body, Appendix A). The paper's measured points "
                    "are not available: every point drawn is simulated.")
    p.add_argument("-o", "--output", "--output-dir", dest="output_dir", default="experiment",
                   metavar="DIR", help="output folder for the figures and results.json "
                                       "(default: ./experiment)")
    p.add_argument("--tilts", default=None, metavar="LIST",
                   help="tilts in degrees, comma-separated (default 0,5,...,30)")
    p.add_argument("--quick", action="store_true", help="tilts 0,15,30 only")
    p.add_argument("--json", action="store_true", help="print the per-train results as JSON")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=main)


def _tilts(args):
    from mwsim.errors import InputError

    if args.tilts is None:
        return (0.0, 15.0, 30.0) if args.quick else None
    try:
        vals = tuple(float(v) for v in args.tilts.split(","))
    except ValueError:
        raise InputError(f"--tilts: expected comma-separated degrees, got {args.tilts!r}") from None
    if not all(0.0 <= v <= 90.0 for v in vals):
        raise InputError(f"--tilts: every tilt must lie in [0, 90] degrees, got {args.tilts!r}")
    return vals


def main(args) -> int:
    """Simulate the trains of *args*, write results.json and two figures; returns the exit status.

    0 when every train converged, 1 otherwise.
    """
    from mwsim import experiment as ex

    tilts = _tilts(args)
    specs = ex.plan() if tilts is None else ex.plan(tilts=tilts)
    os.makedirs(args.output_dir, exist_ok=True)
    results = ex.run_experiment(specs, progress=sys.stderr.isatty() and not (args.json or args.quiet))
    rows = ex.results_json(results)
    with open(os.path.join(args.output_dir, "results.json"), "w") as fh:
        json.dump({"simulated_trains": rows,
                   "note": "simulated with mwsim (Morse-Witten engine); no measured data"},
                  fh, indent=1, allow_nan=False)
    f6 = ex.figure_force_length(results, os.path.join(args.output_dir, "force_length.png"))
    f7 = ex.figure_gravity(results, os.path.join(args.output_dir, "gravity.png"))
    bad = [r for r in results if not r.converged]
    if args.json:
        print(json.dumps(rows, indent=1, allow_nan=False))
    else:
        total = sum(r.wall_s for r in results)
        n = sum(r.spec.count for r in results)
        print(f"{len(results)} trains, {n} bubbles simulated in {total:.1f} s "
              f"({len(results) - len(bad)} converged)")
        above = sum(int((r.f_paper > 1).sum()) for r in results)
        if above:
            print(f"{above} bubble(s) with f > 1: past the Morse-Witten validity range "
                  f"(hollow markers)")
        for r in bad:
            print(f"not converged: W_C/2R0 = {r.spec.confinement}, β = {r.spec.tilt_deg}°: "
                  f"{r.error or r.reason}")
        print(f"figures: {f6}, {f7}")
    return 0 if not bad else 1
