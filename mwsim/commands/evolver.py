"""``mwsim evolver``: Surface Evolver cross-check of single-bubble scenes (docs/evolver.md).

    mwsim evolver export SCENE -o bubble.fe [--full]
    mwsim evolver run SCENE [--levels N] [--json] [--full] [--eps EPS] [--timeout S]
    mwsim evolver cell KIND [--x X | --gap G --spacing S | --confinement W [--period P]]
                            [run options] [--export FILE.fe]

SCENE is a scenario TOML file of one of the single-bubble forms (capillary unit cell,
isolated bubble in a capillary, bubble between plates, bubble in a cuboid cell). KIND is a
cell of mwsim.evolver.cells: plates, cube, fcc, bcc (contact displacement --x), square,
hexagonal (monolayers: --gap, --spacing), capillary (--confinement W_C/2R0, --period L_B/R0;
no period: the isolated bubble).
"""

from __future__ import annotations

import json
import sys

from mwsim.evolver.cells import KIND_PARAMETERS as KIND_OPTIONS


def register(subparsers) -> None:
    """Add the ``evolver`` subcommand (actions ``export``, ``run``, ``cell``) to *subparsers*."""
    p = subparsers.add_parser(
        "evolver", help="Surface Evolver cross-check of a single-bubble scene",
        description="Write or run a Surface Evolver datafile for one bubble confined by "
                    "planes (zero contact angle, volume 4π/3, tension γ): forces by virtual "
                    "work per refinement level, against p·A and Morse-Witten.")
    sub = p.add_subparsers(dest="evolver_command", metavar="ACTION")
    ex = sub.add_parser("export", help="write the .fe datafile")
    ex.add_argument("scene", help="scenario TOML file")
    ex.add_argument("-o", "--output", default="bubble.fe", metavar="FILE.fe",
                    help="output file: the Evolver datafile (default bubble.fe)")
    ex.add_argument("--full", action="store_true",
                    help="mesh the whole bubble instead of the octant with mirror planes")
    ex.set_defaults(func=_export)
    ru = sub.add_parser("run", help="run the refinement schedule and report forces")
    ru.add_argument("scene", help="scenario TOML file")
    _add_run_options(ru)
    ru.set_defaults(func=_run)
    ce = sub.add_parser("cell", help="run (or export) a symmetric cell: plates, capillary, "
                                     "cube, fcc, bcc, square or hexagonal monolayer",
                        description="One bubble in a symmetric cell of mwsim.evolver.cells, "
                                    "run like `evolver run` (docs/evolver.md).")
    ce.add_argument("kind", metavar="KIND", choices=list(KIND_OPTIONS),
                    help=f"cell kind: {', '.join(KIND_OPTIONS)}")
    ce.add_argument("--x", type=float, default=None,
                    help="contact displacement x = d − 1 of each plane (R0; plates, cube, "
                         "fcc, bcc; plates: gap 2(1 + x))")
    ce.add_argument("--gap", type=float, default=None, help="monolayers: plate gap (R0)")
    ce.add_argument("--spacing", type=float, default=None,
                    help="monolayers: lattice spacing, nearest-neighbour distance (R0)")
    ce.add_argument("--confinement", type=float, default=None,
                    help="capillary: W_C/2R0, the walls' distance from the axis (R0)")
    ce.add_argument("--period", type=float, default=None,
                    help="capillary: L_B/R0, films with the neighbours at ±period/2 "
                         "(absent: an isolated bubble in the capillary)")
    ce.add_argument("--export", default=None, metavar="FILE.fe",
                    help="write the Evolver datafile instead of running it")
    _add_run_options(ce)
    ce.set_defaults(func=_cell)
    p.set_defaults(func=lambda args: (p.print_help(), 2)[1])


def _add_run_options(ru) -> None:
    ru.add_argument("--levels", type=int, default=2,
                    help="last refinement level (16·4^L facets per octant; default 2)")
    ru.add_argument("--json", action="store_true", help="print one JSON object")
    ru.add_argument("--quiet", action="store_true", help="no per-level progress lines on stderr")
    ru.add_argument("--full", action="store_true",
                    help="mesh the whole bubble instead of the octant (8× slower)")
    ru.add_argument("--eps", type=float, default=1e-3,
                    help="virtual-work displacement of each plane in R0 (default 1e-3)")
    ru.add_argument("--timeout", type=float, default=None, help="seconds before giving up")
    ru.add_argument("--evolver", default=None,
                    help="Evolver binary (default $MWSIM_EVOLVER, evolver, evolver-nox-d)")


def _export(args) -> int:
    from mwsim.evolver import cell_from_scenario, write_datafile

    cell = cell_from_scenario(args.scene)
    write_datafile(cell, args.output, octant=not args.full)
    print(f"wrote {args.output}: {cell.kind}, planes "
          f"{', '.join(p.name for p in cell.planes)}; open it with "
          f"`evolver {args.output}` and type mw_run(2) to run levels 0..2")
    return 0


def _run(args) -> int:
    from mwsim.evolver import cell_from_scenario

    return _run_and_report(cell_from_scenario(args.scene), args)


def cell_from_options(args):
    """The cell of ``mwsim evolver cell KIND`` from its options; InputError names the
    option, its value and what is allowed (mwsim.evolver.cells.cell_of_kind)."""
    from mwsim.evolver import cell_of_kind

    return cell_of_kind(args.kind, flag=lambda name: f"--{name}",
                        **{o: getattr(args, o) for o in CELL_OPTIONS})


#: the parameter options of ``mwsim evolver cell``, one per parameter of any kind
CELL_OPTIONS = ("x", "gap", "spacing", "confinement", "period")


def _cell(args) -> int:
    from mwsim.evolver import write_datafile

    cell = cell_from_options(args)
    if args.export:
        write_datafile(cell, args.export, octant=not args.full)
        print(f"wrote {args.export}: {cell.label}, planes "
              f"{', '.join(p.name for p in cell.planes)}; open it with "
              f"`evolver {args.export}` and type mw_run({args.levels}) to run levels "
              f"0..{args.levels}")
        return 0
    return _run_and_report(cell, args)


def _run_and_report(cell, args) -> int:
    from mwsim.evolver import format_result, run_cell

    def progress(line):
        parts = line.split()
        if parts[1] == "level":
            print(f"  level {parts[2]}: {int(parts[3])} facets in the mesh, energy "
                  f"{float(parts[5]):.8f}; virtual work ...", file=sys.stderr, flush=True)

    progress = None if args.json or args.quiet else progress
    result = run_cell(cell, levels=args.levels, octant=not args.full, eps=args.eps,
                      evolver=args.evolver, timeout=args.timeout, progress=progress)
    if args.json:
        print(json.dumps(result.to_dict(), indent=1))
    else:
        print(format_result(result))
    return 0
