"""``mwsim bench [--quick] [-o docs/]``: against LAMMPS, speed against error, scaling, model error.

The sizes, thread counts and number of starts of every section are flags (``--starts``,
``--peer-sizes``, ``--peer-threads``, ``--mw-target-sizes``, ``--yardstick-sizes``,
``--pair-sizes``, ``--mw-sizes``, ``--compression-*``, ``--shear-*``, ``--dynamics-*``),
so that the full protocol can be validated on small N first.

Writes ``benchmarks.md``, ``benchmarks.json`` and ``benchmarks/*.png`` into the output folder;
with ``--quick`` ``benchmarks-quick.md``, ``benchmarks-quick.json`` and
``benchmarks-quick/*.png``, so a quick run never replaces the full report
(mwsim.bench.report.report_stem). Progress goes to stderr.

``--merge`` puts the sections of this run into the report already in the output folder
in place of its own and keeps the others (each merged section names the machine and time
of the run that measured it): the report is brought up to date section by section.
``--merge-from FILE`` merges the sections of a report written elsewhere (its
``benchmarks.json``) without running anything (mwsim.bench.report.merge_reports).
"""

from __future__ import annotations

from mwsim.errors import InputError


def _floats(text, name):
    try:
        return tuple(float(t) for t in text.split(",") if t.strip())
    except ValueError:
        raise InputError(f"{name} must be comma-separated numbers, got {text!r}") from None


def _ints(text, name):
    try:
        return tuple(int(t) for t in text.split(",") if t.strip())
    except ValueError:
        raise InputError(f"{name} must be comma-separated integers, got {text!r}") from None


def register(sub):
    """Add the ``bench`` subcommand to the argparse subparsers ``sub``."""
    from mwsim.bench.report import SECTIONS

    p = sub.add_parser("bench", help="benchmarks: speed against error, scaling, model error",
                       description="Run the benchmarks and write benchmarks.md, "
                                   "benchmarks.json and the PNG plots (benchmarks/) into the "
                                   "output folder: the full report (N up to 10^5; hours, "
                                   "most of them the section against LAMMPS at N = 16384 "
                                   "over 8 starts on 1 and 2 threads). --quick: small sizes "
                                   "and mesh levels (N up to 4096), minutes; it writes "
                                   "benchmarks-quick.md, benchmarks-quick.json and "
                                   "benchmarks-quick/, beside the full report, never over it.")
    p.add_argument("--quick", action="store_true",
                   help="small sizes and mesh levels; writes benchmarks-quick.* (the full "
                        "report stays)")
    p.add_argument("-o", "--output", default="docs", metavar="DIR",
                   help="output folder of the report (default docs)")
    p.add_argument("--repeats", type=int, default=None,
                   help="timing repeats per figure (default 3; at least 1)")
    p.add_argument("--sections", default=None,
                   help=f"comma-separated subset of {','.join(SECTIONS)} (default all)")
    p.add_argument("--tols", default=None,
                   help="comma-separated force_tol values of the speed/error section")
    p.add_argument("--pair-sizes", default=None, help="comma-separated N, pairwise scaling")
    p.add_argument("--mw-sizes", default=None, help="comma-separated N, Morse-Witten scaling")
    p.add_argument("--yardstick-sizes", default=None,
                   help="comma-separated N, the fused pairwise yardstick table")
    p.add_argument("--starts", type=int, default=None,
                   help="starts (seeds 0 … S−1) of the LAMMPS and the MW-against-pairwise "
                        "sections (default 2 quick, 8 full: the targets' medians need ≥ 8)")
    p.add_argument("--peer-sizes", default=None,
                   help="comma-separated N of the section against LAMMPS (default 1024 "
                        "quick, 16384 full)")
    p.add_argument("--peer-threads", default=None,
                   help="comma-separated thread counts of the section against LAMMPS, "
                        "thread for thread (default 1 quick, 1,2 full)")
    p.add_argument("--mw-target-sizes", default=None,
                   help="comma-separated N of the MW-against-pairwise section (default 1000 "
                        "quick, 1000,4096 full)")
    p.add_argument("--compression-sizes", default=None,
                   help="comma-separated N of the compression section (default 64 quick, "
                        "4096 full)")
    p.add_argument("--compression-step", type=float, default=None,
                   help="gas-fraction step of the compression section (default 0.01 quick, "
                        "0.0025 full)")
    p.add_argument("--compression-threads", type=int, default=None,
                   help="numba threads of the compression section (default 2)")
    p.add_argument("--shear-sizes", default=None,
                   help="comma-separated N of the shear section (default 64 quick, 1000 full)")
    p.add_argument("--shear-strain", type=float, default=None,
                   help="final strain of the shear section, in steps of 1e-3 (default 0.01 "
                        "quick, 1.0 full; the target is judged only on a measured shear to "
                        "strain 1)")
    p.add_argument("--shear-starts", type=int, default=None,
                   help="starts (seeds 0 … S−1) of the shear section (default 2 quick, 3 full)")
    p.add_argument("--shear-threads", type=int, default=None,
                   help="numba threads of the shear section (default 1)")
    p.add_argument("--dynamics-sizes", default=None,
                   help="comma-separated N of the dynamics section (default 64,256 quick, "
                        "64,256,1000 full)")
    p.add_argument("--dynamics-starts", type=int, default=None,
                   help="starts (seeds 0 … S−1) of the dynamics section (default 2 quick, 3 "
                        "full)")
    p.add_argument("--dynamics-duration", type=float, default=None,
                   help="time integrated per run of the dynamics section, τ (default 0.5 "
                        "quick, 2 full)")
    p.add_argument("--dynamics-threads", type=int, default=None,
                   help="numba threads of the dynamics section (default 1)")
    p.add_argument("--extended-cost-sizes", default=None,
                   help="comma-separated packing N of the extended_cost section (default 64 "
                        "quick, 256,1000 full)")
    p.add_argument("--extended-cost-starts", type=int, default=None,
                   help="starts (seeds 0 … S−1) of the extended_cost section (default 2 "
                        "quick, 6 full)")
    p.add_argument("--frames-sizes", default=None,
                   help="comma-separated N of the frames section (default 1024 quick, 4096 "
                        "full)")
    p.add_argument("--merge", action="store_true",
                   help="put the sections of this run into the report already in the output "
                        "folder, in place of its own, and keep its other sections")
    p.add_argument("--merge-from", default=None, metavar="FILE",
                   help="merge the sections of the report FILE (a benchmarks.json written "
                        "elsewhere) into the report in the output folder; runs nothing")
    p.add_argument("--quiet", "--no-progress", dest="no_progress", action="store_true",
                   help="no progress bar on stderr")
    p.set_defaults(func=main)


def main(args) -> int:
    """Run the benchmark and write the report; 1 when a section failed, else 0."""
    import math
    import os

    from mwsim.bench.report import (SECTIONS, merge_reports, read_report, report_paths,
                                    run_bench, write_report)

    if os.path.exists(args.output) and not os.path.isdir(args.output):
        raise InputError(f"-o/--output {args.output!r} exists and is not a folder: give a "
                         f"folder for the report (benchmarks.md, benchmarks.json, "
                         f"benchmarks/*.png; with --quick benchmarks-quick.*)")
    if args.merge_from is not None:
        new = read_report(args.merge_from)
        base = read_report(report_paths(args.output, bool(new.get("quick")))["json"])
        return _written(write_report(merge_reports(base, new), args.output), new)
    base = read_report(report_paths(args.output, args.quick)["json"]) if args.merge else None
    over = {}
    if args.repeats is not None:
        if args.repeats < 1:
            raise InputError(f"--repeats must be ≥ 1, got {args.repeats}")
        over["repeats"] = args.repeats
    if args.sections is not None:
        secs = tuple(s.strip() for s in args.sections.split(",") if s.strip())
        bad = [s for s in secs if s not in SECTIONS]
        if not secs or bad:
            raise InputError(f"--sections: {args.sections!r} is not a subset of "
                             f"{','.join(SECTIONS)}")
        over["sections"] = secs
    if args.tols is not None:
        over["tols"] = _floats(args.tols, "--tols")
    if args.pair_sizes is not None:
        over["pair_sizes"] = _ints(args.pair_sizes, "--pair-sizes")
    if args.mw_sizes is not None:
        over["mw_sizes"] = _ints(args.mw_sizes, "--mw-sizes")
    for flag in ("yardstick_sizes", "peer_sizes", "peer_threads", "mw_target_sizes",
                 "compression_sizes", "shear_sizes", "dynamics_sizes", "frames_sizes",
                 "extended_cost_sizes"):
        text = getattr(args, flag)
        if text is not None:
            values = _ints(text, "--" + flag.replace("_", "-"))
            if not values or min(values) < 1:
                raise InputError(f"--{flag.replace('_', '-')} must be integers ≥ 1, got "
                                 f"{text!r}")
            over[flag] = values
    if args.compression_step is not None:
        if not 0 < args.compression_step < 1:
            raise InputError(f"--compression-step must lie in (0, 1), got {args.compression_step}")
        over["compression_step"] = args.compression_step
    if args.compression_threads is not None:
        if args.compression_threads < 1:
            raise InputError(f"--compression-threads must be ≥ 1, got {args.compression_threads}")
        over["compression_threads"] = args.compression_threads
    if args.shear_strain is not None:
        if not (math.isfinite(args.shear_strain) and args.shear_strain >= 0.002):
            raise InputError(f"--shear-strain must be a number ≥ 0.002 (two steps of 1e-3), "
                             f"got {args.shear_strain}")
        over["shear_strain"] = args.shear_strain
    if args.dynamics_duration is not None:
        if not (math.isfinite(args.dynamics_duration) and args.dynamics_duration > 0):
            raise InputError(f"--dynamics-duration must be a number > 0 (τ), got "
                             f"{args.dynamics_duration}")
        over["dynamics_duration"] = args.dynamics_duration
    for flag in ("shear_starts", "shear_threads", "dynamics_starts", "dynamics_threads",
                 "extended_cost_starts"):
        value = getattr(args, flag)
        if value is not None:
            if value < 1:
                raise InputError(f"--{flag.replace('_', '-')} must be ≥ 1, got {value}")
            over[flag] = value
    if args.starts is not None:
        if args.starts < 1:
            raise InputError(f"--starts must be ≥ 1, got {args.starts}")
        over["starts"] = args.starts
    data = run_bench(quick=args.quick, progress=not args.no_progress, **over)
    report = data if base is None else merge_reports(base, data)
    return _written(write_report(report, args.output), data)


def _written(paths, data) -> int:
    """Print what was written and which of ``data``'s sections failed; the exit status
    (1 when one did)."""
    from mwsim.bench.report import SECTIONS

    print(f"wrote {paths['markdown']}, {paths['json']}")
    for f in paths["figures"].values():
        print(f"figure: {f}")
    failed = [n for n in SECTIONS if isinstance(data.get(n), dict) and "error" in data[n]]
    for n in failed:
        print(f"section {n} failed: {data[n]['error']}")
    return 1 if failed else 0
