"""``mwsim analyze``: from a capillary photograph (or grey profile) to L_B, R0 and f(n).

    mwsim analyze IMAGE|PROFILE.csv --width W_C --pixel-size S --tilt-deg T
                  [--gamma γ] [--density ρ] [--zero-tilt IMAGE | --radius R0]
                  [--bottom left|right|top|bottom] [--axis-deg A] [--first-n N]
                  [-o DIR] [--no-plots] [--json]

Units: lengths in mm, pixel size in mm per pixel, γ in N/m (default 0.034), density in
kg/m³ (default 1000), tilt in degrees. Writes into DIR (default: the current folder)
``<stem>_bubbles.csv``, ``<stem>_analysis.json``, ``<stem>_profile.png`` (borders on the
profile) and ``<stem>_forces.png`` (f(n) over the MW and two-body curves); prints a
table. Exit code 0 on success (warnings on stderr), 2 on bad input, including a picture
whose bubble lengths are all physically impossible for the R0 and scale given (the
message names the inputs likely wrong: ``mwsim.analysis.pipeline.check_lengths_possible``).
"""

from __future__ import annotations

import math
import os
import sys
import warnings

from mwsim.errors import InputError


def _positive(name):
    def parse(text):
        try:
            v = float(text)
        except ValueError:
            raise InputError(f"{name} must be a number, got {text!r}") from None
        if not (math.isfinite(v) and v > 0):
            raise InputError(f"{name} must be > 0, got {text!r}")
        return v
    return parse


def register(subparsers) -> None:
    """Add the ``analyze`` subcommand to *subparsers* (its ``func`` is :func:`run`)."""
    p = subparsers.add_parser(
        "analyze", help="measure L_B, R0 and f(n) on a capillary photograph or grey profile",
        description="Measure the bubble lengths L_B on the centre-line grey profile of a "
                    "bubble train in a square capillary (the border is the central bright "
                    "spot of each film's triple), R0 from a zero-tilt measurement (exact "
                    "isolated-bubble relation and the paper's cubic fit) and the forces "
                    "f(n) from the buoyancy of the bubbles below. Lengths in mm.")
    p.add_argument("input", metavar="IMAGE|PROFILE.csv",
                   help="PNG/TIFF photograph, or CSV with columns position,grey (position in px)")
    p.add_argument("--width", required=True, type=str, metavar="W_C",
                   help="capillary inner width W_C, mm")
    p.add_argument("--pixel-size", required=True, type=str, metavar="S",
                   help="pixel size, mm per pixel")
    p.add_argument("--tilt-deg", required=True, type=str, metavar="T",
                   help="tilt β of the capillary, degrees (0 horizontal, 90 vertical)")
    p.add_argument("--gamma", type=str, default="0.034", help="surface tension, N/m (default 0.034)")
    p.add_argument("--density", type=str, default="1000",
                   help="liquid density, kg/m³ (default 1000)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--zero-tilt", metavar="IMAGE",
                   help="the same train at β = 0 (image or profile CSV), for R0 per bubble")
    g.add_argument("--radius", type=str, metavar="R0", help="bubble radius R0, mm")
    p.add_argument("--bottom", choices=("left", "right", "top", "bottom"),
                   help="image end holding the bottom bubble n = 1 (default: left for a "
                        "horizontal capillary, bottom for a vertical one; for a profile: left "
                        "= smallest position)")
    p.add_argument("--axis-deg", type=str, metavar="A",
                   help="capillary direction in the image, degrees counter-clockwise from the "
                        "image x axis (default: found automatically)")
    p.add_argument("--first-n", type=int, metavar="N",
                   help="index of the lowest bubble seen, when the image shows part of a train")
    p.add_argument("-o", "--output", "--out", dest="out", default=".", metavar="DIR",
                   help="output folder for the CSV, JSON and PNG files (default: .)")
    p.add_argument("--json", action="store_true",
                   help="print the analysis as one JSON object (as in <stem>_analysis.json) "
                        "instead of the table")
    p.add_argument("--no-plots", action="store_true", help="write no PNG figures")
    p.set_defaults(func=run)


def _check_file(path, name):
    if not os.path.isfile(path):
        raise InputError(f"{name} {path!r} does not exist or is not a file")


def run(args) -> int:
    """Measure the photograph or profile of *args*, write the results; returns the exit status 0.

    Bad input raises :class:`~mwsim.errors.InputError` (exit status 2 through the CLI).
    """
    import json

    from mwsim.analysis.pipeline import AnalysisWarning, _json_default, analyze
    width = _positive("--width")(args.width)
    pixel = _positive("--pixel-size")(args.pixel_size)
    gamma = _positive("--gamma")(args.gamma)
    density = _positive("--density")(args.density)
    try:
        tilt = float(args.tilt_deg)
    except ValueError:
        raise InputError(f"--tilt-deg must be a number of degrees, got {args.tilt_deg!r}") from None
    if not (0.0 <= tilt <= 90.0):
        raise InputError(f"--tilt-deg must lie in [0, 90] (0 horizontal, 90 vertical), got "
                         f"{args.tilt_deg!r}")
    radius = _positive("--radius")(args.radius) if args.radius is not None else None
    axis = None
    if args.axis_deg is not None:
        try:
            axis = float(args.axis_deg)
        except ValueError:
            raise InputError(f"--axis-deg must be a number of degrees, got {args.axis_deg!r}") from None
        if not math.isfinite(axis):
            raise InputError(f"--axis-deg must be finite, got {args.axis_deg!r}")
    if args.first_n is not None and args.first_n < 1:
        raise InputError(f"--first-n must be ≥ 1, got {args.first_n}")
    _check_file(args.input, "IMAGE|PROFILE.csv")
    if args.zero_tilt is not None:
        _check_file(args.zero_tilt, "--zero-tilt")
    from mwsim.errors import ValidityWarning
    with warnings.catch_warnings():
        # both are collected in result.warnings and printed below
        warnings.simplefilter("ignore", AnalysisWarning)
        warnings.simplefilter("ignore", ValidityWarning)
        result = analyze(args.input, width, pixel, tilt, gamma, density,
                         zero_tilt=args.zero_tilt, radius_mm=radius, bottom=args.bottom,
                         axis_deg=axis, first_n=args.first_n)
    os.makedirs(args.out, exist_ok=True)
    stem = os.path.splitext(os.path.basename(args.input))[0]
    base = os.path.join(args.out, stem)
    result.write_csv(base + "_bubbles.csv")
    result.write_json(base + "_analysis.json")
    written = [base + "_bubbles.csv", base + "_analysis.json"]
    if not args.no_plots:
        result.plot_profile(base + "_profile.png")
        result.plot_forces(base + "_forces.png")
        written += [base + "_profile.png", base + "_forces.png"]
    if args.json:
        print(json.dumps(result.to_dict(), indent=1, default=_json_default))
    else:
        _print_table(result)
    for w in result.warnings:
        print(f"mwsim analyze: warning: {w}", file=sys.stderr)
    print("wrote " + ", ".join(written), file=sys.stderr if args.json else sys.stdout)
    return 0


def _fmt(v, spec):
    return "-" if v is None else format(v, spec)


def _print_table(result) -> None:
    print(f"{result.measurement.profile.source}: {len(result.bubbles)} segment(s), "
          f"{len(result.measurement.valid)} measured bubble(s); R0 ({result.R0_source}) "
          f"exact {result.R0_mean_exact_mm:.4f} mm, fit {result.R0_mean_fit_mm:.4f} mm; "
          f"W_C/2R0 = {result.confinement:.4f}; Bo = {result.bond_exact:.4g}")
    print(f"{'n':>4} {'kind':>13} {'L_B/mm':>8} {'R0/mm':>7} {'L_B/2R0':>8} {'f(n)':>7} "
          f"{'f_MW(L)':>8}  flags")
    for b in result.bubbles:
        print(f"{b.n:>4} {b.kind:>13} {b.L_B_mm:8.4f} {_fmt(b.R0_exact_mm, '7.4f')} "
              f"{_fmt(b.length_over_2R0('exact'), '8.4f')} {_fmt(b.f, '7.4f')} "
              f"{_fmt(b.f_mw_from_length, '8.4f')}  {';'.join(b.flags)}")
