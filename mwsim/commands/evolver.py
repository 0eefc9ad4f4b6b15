"""``mwsim evolver``: Surface Evolver cross-check of single-bubble scenes (docs/evolver.md).

    mwsim evolver export SCENE -o bubble.fe [--full]
    mwsim evolver run SCENE [--levels N] [--json] [--full] [--eps EPS] [--timeout S]

SCENE is a scenario TOML file of one of the single-bubble forms (capillary unit cell,
isolated bubble in a capillary, bubble between plates, bubble in a cuboid cell).
"""

from __future__ import annotations

import json
import sys


def register(subparsers) -> None:
    """Add the ``evolver`` subcommand (actions ``export``, ``run``) to *subparsers*."""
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
    ru.set_defaults(func=_run)
    p.set_defaults(func=lambda args: (p.print_help(), 2)[1])


def _export(args) -> int:
    from mwsim.evolver import cell_from_scenario, write_datafile

    cell = cell_from_scenario(args.scene)
    write_datafile(cell, args.output, octant=not args.full)
    print(f"wrote {args.output}: {cell.kind}, planes "
          f"{', '.join(p.name for p in cell.planes)}; open it with "
          f"`evolver {args.output}` and type mw_run(2) to run levels 0..2")
    return 0


def _run(args) -> int:
    from mwsim.evolver import cell_from_scenario, format_result, run_cell

    cell = cell_from_scenario(args.scene)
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
