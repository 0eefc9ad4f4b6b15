r"""Regenerates docs/evolver/cells.json and docs/evolver/cells.png: Surface Evolver forces on
the symmetric one-bubble cells, from small deformation to f ≈ 1.5 γR0 (docs/evolver.md).

Each point is one run of ``mwsim evolver cell`` (mwsim.evolver.cells.cell_of_kind, then
mwsim.evolver.run_cell with the command's defaults: octant mesh, ε = 1e-3 R0, tol 1e-10),
stored with the cell's planes (normal, distance, group) so that any contact law can be
evaluated at SE's geometry later, the virtual-work force of each plane group per level,
F_∞ ± δF (mwsim.evolver.extrapolated_force over the last two levels), the volume per level,
the seconds it took and the command that reproduces it. A point where Evolver finds no
shape (an error, a volume off 4π/3, no convergence within the timeout) is stored as a
failure with its message, not dropped.

The grids. Forces in γR0; f the largest contact force of the bubble.

* plates, x = gap/2 − 1 from −0.01 to −0.3: f ≈ 0.017 to ≈ 1.6; the MW error is
  ≈ −0.21 f at small f, and MW's x(f) = (f/4π) ln(f/8π) has no turning point there.
* cube, x from −0.01 to −0.12: the cube's volume (2(1 + x))³ reaches 4π/3 at x ≈ −0.194,
  where the force diverges; MW turns at f = 8π/e³ ≈ 1.25 (x ≈ −0.099), SE goes on. Past
  x ≈ −0.12 the bubble fills the cube's corners and a level-3 run takes longer than the
  timeout, so the grid ends there (f ≈ 1).
* fcc, x from −0.005 to −0.06: the rhombic dodecahedron is full at x ≈ −0.095 (φ = 1); MW's
  lattice law turns at f ≈ 0.56 (x ≈ −0.05, φ ≈ 0.849), the cross-check of Höhler and
  Cohen-Addad reaches φ = 0.85 (x ≈ −0.045).
* bcc, x from −0.01 to −0.08 (the truncated octahedron is full at x ≈ −0.121); the 6
  square faces touch only at strong compression.
* square and hexagonal monolayers: gap from 1.95 to 1.40 at spacing 2.0 (the films with
  the images at x = 0, loaded through the coupling of the contacts), and spacing from
  1.95 to 1.75 at gap 1.9 (both contacts compressed).
* capillary cells at W_C/2R0 = 1.0, 0.93, 0.91, 0.83: the isolated bubble, then unit
  cells of decreasing L_B/2R0 down to near the volume limit 2W_C²L_B = 4π/3, through
  L_B/2R0 = W_C/2R0 (a cube: walls and films carry equal forces).

Level 3 (8192 facets of the whole bubble; bcc level 2 of 8 divisions, the same count) in
about 10–300 s per point on one core (a point still running after DEFAULT_TIMEOUT is
stored as failed: the sweep's budget, not a cell without a shape); the whole sweep in
about an hour and a quarter with ``-j 1``.
Points already in the JSON are not recomputed; ``-j N`` runs N points in parallel
processes (each Evolver run is one process).

Usage: python docs/evolver/cells.py [-j N] [--timeout S] [--budget S] [--only ID ...]
           (compute the missing points, or those whose id begins with one of the IDs, in
           that order; no new point is started after --budget seconds)
       python docs/evolver/cells.py --plot   (redraw the figure from the JSON)
"""

import argparse
import json
import sys
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from pathlib import Path

DATA = Path(__file__).with_name("cells.json")
FIGURE = Path(__file__).with_name("cells.png")
#: finest refinement level per cell kind (bcc starts from 8 divisions: its level 2 has the
#: facets of level 3 of the others)
LEVELS = {"bcc": 2}
DEFAULT_LEVELS = 3
#: seconds before a point is given up and stored as failed (the budget, not "no shape")
DEFAULT_TIMEOUT = 300.0


def _series():
    """The grids, one list of points per series (each from small to large deformation)."""
    out = [
        [{"kind": "plates", "x": x} for x in
         (-0.01, -0.02, -0.05, -0.1, -0.15, -0.2, -0.25, -0.3)],
        [{"kind": "cube", "x": x} for x in
         (-0.01, -0.02, -0.04, -0.06, -0.08, -0.1, -0.11, -0.12)],
        [{"kind": "fcc", "x": x} for x in (-0.005, -0.01, -0.02, -0.03, -0.04, -0.05, -0.06)],
        [{"kind": "bcc", "x": x} for x in (-0.01, -0.02, -0.04, -0.06, -0.08)],
    ]
    for kind in ("square", "hexagonal"):
        out.append([{"kind": kind, "gap": g, "spacing": 2.0} for g in (1.95, 1.8, 1.6, 1.4)])
        out.append([{"kind": kind, "gap": 1.9, "spacing": s} for s in (1.95, 1.85, 1.75)])
    capillary = {1.0: (0.95, 0.9, 0.85, 0.8),
                 0.93: (None, 1.1, 1.0, 0.93, 0.85),
                 0.91: (None, 1.1, 1.0, 0.91, 0.86, 0.8),
                 0.83: (None, 1.2, 1.05, 0.95, 0.83, 0.78)}
    for c, periods in capillary.items():
        out.append([{"kind": "capillary", "confinement": c,
                     "period": None if p is None else round(2.0 * p, 6)} for p in periods])
    return out


#: kinds whose strongly compressed points are slow (a bubble filling a polyhedron's
#: corners): after their first SLOW_AFTER points they run last
SLOW_KINDS = ("cube", "fcc", "bcc")
SLOW_AFTER = 3


def points():
    """All points, round-robin over the series so that a partial sweep covers every cell
    from small deformation upwards; the strongly compressed points of SLOW_KINDS last."""
    series = _series()
    fast, slow = [], []
    for k in range(max(len(s) for s in series)):
        for s in series:
            if k < len(s):
                (slow if s[k]["kind"] in SLOW_KINDS and k >= SLOW_AFTER else fast).append(s[k])
    return fast + slow


def parameters(point):
    """The cell parameters of *point* (R0), without the kind and the absent ones."""
    return {k: v for k, v in point.items() if k != "kind" and v is not None}


def point_id(point):
    """Key of a point in the JSON, e.g. ``cube x=-0.05``."""
    return " ".join([point["kind"], *(f"{k}={v:g}" for k, v in parameters(point).items())])


def levels_of(point):
    return LEVELS.get(point["kind"], DEFAULT_LEVELS)


def command(point, levels=None):
    """The command line that computes *point* alone (at its own levels by default)."""
    opts = " ".join(f"--{k} {v:g}" for k, v in parameters(point).items())
    levels = levels_of(point) if levels is None else levels
    return f"mwsim evolver cell {point['kind']} {opts} --levels {levels} --json"


def one_point(point, timeout=DEFAULT_TIMEOUT, levels=None):
    """Run Evolver on *point*: the stored record (see the module docstring); *levels*
    overrides the point's finest level (a check recomputes the first levels of a point)."""
    from mwsim.errors import ConvergenceError
    from mwsim.evolver import EvolverFailed, cell_of_kind, extrapolated_force, group_force
    from mwsim.evolver import run_cell

    cell = cell_of_kind(point["kind"], **parameters(point))
    levels = levels_of(point) if levels is None else levels
    record = {"id": point_id(point), "kind": point["kind"], "parameters": parameters(point),
              "cell": cell.kind, "label": cell.label, "levels": levels,
              "planes": [{"name": p.name, "normal": list(p.normal), "distance": p.distance,
                          "group": p.group, "kind": p.kind} for p in cell.planes],
              "command": command(point, levels)}
    t0 = time.perf_counter()
    try:
        result = run_cell(cell, levels=levels, timeout=timeout)
    except (EvolverFailed, ConvergenceError) as exc:
        record.update(status="failed", error=str(exc)[:1500],
                      seconds=round(time.perf_counter() - t0, 2))
        print(f"{record['id']}: failed after {record['seconds']} s: "
              f"{str(exc).splitlines()[0]}", flush=True)
        return record
    groups = {}
    for g in cell.groups:
        f_inf, err = extrapolated_force(result, g)
        groups[g] = {"force": [group_force(lev, g) for lev in result.levels],
                     "F_inf": f_inf, "dF": err,
                     "area": [next(p.area for p in lev.planes if p.group == g)
                              for lev in result.levels]}
    volumes = [lev.volume for lev in result.levels]
    record.update(
        status="ok", groups=groups,
        facets=[lev.facets_full for lev in result.levels],
        energy=[lev.energy for lev in result.levels],
        pressure=[lev.pressure_vw for lev in result.levels],
        volume=volumes,
        volume_rel_error=max(abs(v / cell.volume - 1.0) for v in volumes),
        seconds=round(time.perf_counter() - t0, 2))
    print(f"{record['id']}: {record['seconds']} s; "
          + "; ".join(f"{g} {v['F_inf']:.5f} ± {v['dF']:.1e}" for g, v in groups.items()),
          flush=True)
    return record


def load():
    """The stored records by id (empty if there is no JSON yet)."""
    if not DATA.exists():
        return {}
    return {r["id"]: r for r in json.loads(DATA.read_text())["points"]}


def save(records):
    """Write the records in the order of points() (unknown ids last)."""
    order = {point_id(p): k for k, p in enumerate(points())}
    rows = sorted(records.values(), key=lambda r: order.get(r["id"], len(order)))
    text = json.dumps({"description": "Surface Evolver forces on symmetric one-bubble cells "
                                      "(docs/evolver.md); made by docs/evolver/cells.py",
                       "units": "lengths R0, forces gamma*R0, energies gamma*R0^2, "
                                "pressures gamma/R0",
                       "points": rows}, indent=1)
    tmp = DATA.with_suffix(".json.tmp")
    tmp.write_text(text + "\n")
    tmp.replace(DATA)


def sweep(jobs, timeout, budget=None, only=None):
    """Compute every point not yet stored, *jobs* at a time, saving after each; no new point
    is started once *budget* seconds (None: no limit) have passed. *only*: ids (or id
    beginnings) to compute, in that order (None: every point, in the order of points())."""
    records = load()
    todo = [p for p in points() if point_id(p) not in records]
    if only:
        todo = [p for prefix in only for p in todo if point_id(p).startswith(prefix)]
        todo = list({point_id(p): p for p in todo}.values())
    print(f"{len(records)} points stored, {len(todo)} to compute", flush=True)
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        running = set()
        while todo or running:
            while todo and len(running) < jobs and (
                    budget is None or time.perf_counter() - t0 < budget):
                running.add(pool.submit(one_point, todo.pop(0), timeout))
            if not running:
                print(f"budget of {budget:g} s spent; {len(todo)} points left", flush=True)
                break
            done, running = wait(running, return_when=FIRST_COMPLETED)
            for fut in done:
                rec = fut.result()
                records[rec["id"]] = rec
                save(records)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("-j", "--jobs", type=int, default=1, help="parallel Evolver runs")
    ap.add_argument("--timeout", type=float, default=DEFAULT_TIMEOUT,
                    help="seconds per point before it counts as failed")
    ap.add_argument("--budget", type=float, default=None,
                    help="seconds after which no new point is started")
    ap.add_argument("--only", nargs="+", default=None, metavar="ID",
                    help="compute only the missing points whose id begins with one of these, "
                         "in this order (e.g. 'plates' 'cube x=-0.1')")
    ap.add_argument("--plot", action="store_true", help="only redraw the figure")
    args = ap.parse_args(argv)
    if not args.plot:
        sweep(args.jobs, args.timeout, args.budget, args.only)
    plot(load())
    return 0


def plot(records):
    """Draw FIGURE from the stored records (see draw)."""
    if records:
        draw(list(records.values()), FIGURE)


#: the panels of the figure: (title, kinds, abscissa)
PANELS = [("plates", "plates", "x"), ("cube", "cube", "x"), ("fcc", "fcc", "x"),
          ("bcc", "bcc", "x"), ("square monolayer", "square", "x of the varied planes"),
          ("hexagonal monolayer", "hexagonal", "x of the varied planes"),
          ("capillary cells", "capillary", "L_B/2R0")]


def rebuild_cell(record):
    """The EvolverCell of a stored record, from its stored planes alone."""
    from mwsim.evolver import EvolverCell, Plane

    return EvolverCell(record["cell"], tuple(Plane(p["name"], tuple(p["normal"]), p["distance"],
                                                   p["group"], p["kind"])
                                             for p in record["planes"]))


def mw_group_forces(record):
    """Morse-Witten force per group at the stored geometry (None where MW has no solution)."""
    from mwsim.evolver import morse_witten_forces

    forces, _ = morse_witten_forces(rebuild_cell(record))
    first = {}
    for p in record["planes"]:
        first.setdefault(p["group"], p["name"])
    return {g: forces[name] for g, name in first.items()}


def _abscissa(point):
    """(series label, abscissa) of a point in its panel."""
    kind, par = point["kind"], parameters(point)
    if kind in ("plates", "cube", "fcc", "bcc"):
        return "", par["x"]
    if kind in ("square", "hexagonal"):
        if par["spacing"] == 2.0:
            return "gap varied, spacing 2", par["gap"] / 2.0 - 1.0
        return f"spacing varied, gap {par['gap']:g}", par["spacing"] / 2.0 - 1.0
    if "period" not in par:
        return f"W_C/2R0 = {par['confinement']:g}", None
    return f"W_C/2R0 = {par['confinement']:g}", par["period"] / 2.0


def _mw_curve(series_points, samples=40):
    """MW force per group along a series, on a fine grid of its varied parameter."""
    import numpy as np

    first, last = series_points[0], series_points[-1]
    varied = [k for k in parameters(first) if parameters(first)[k] != parameters(last)[k]]
    if not varied:
        return None
    key = varied[0]
    grid = np.linspace(parameters(first)[key], parameters(last)[key], samples)
    out = {}
    for v in grid:
        point = {**first, key: float(v)}
        from mwsim.evolver import cell_of_kind
        cell = cell_of_kind(point["kind"], **parameters(point))
        rec = {"cell": cell.kind, "planes": [{"name": p.name, "normal": p.normal,
                                              "distance": p.distance, "group": p.group,
                                              "kind": p.kind} for p in cell.planes]}
        a = _abscissa(point)[1]
        for g, f in mw_group_forces(rec).items():
            out.setdefault(g, []).append((a, np.nan if f is None else f))
    return out


def draw(records, path):
    """SE's F_∞ ± δF against the displacement per cell with MW's curve (lines), and the
    relative error (F_MW − F_SE)/F_SE against F_SE."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    byid = {r["id"]: r for r in records}
    fig, axes = plt.subplots(2, 4, figsize=(17, 8.5))
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for ax, (title, kind, xlabel) in zip(axes.flat, PANELS):
        series = [s for s in _series() if s[0]["kind"] == kind]
        k = 0
        for s in series:
            label, _ = _abscissa(s[0])
            curve = _mw_curve([p for p in s if _abscissa(p)[1] is not None])
            done = [byid[point_id(p)] for p in s if point_id(p) in byid]
            ok = [r for r in done if r["status"] == "ok"]
            groups = list(dict.fromkeys(g for r in ok for g in r["groups"]))
            for g in groups:
                colour = colours[k % len(colours)]
                k += 1
                pts = [(_abscissa({"kind": kind, **r["parameters"]})[1], r["groups"][g])
                       for r in ok if g in r["groups"]]
                free = [(a, v) for a, v in pts if a is None]
                pts = [(a, v) for a, v in pts if a is not None]
                name = f"{label}: {g}" if label else g
                if pts:
                    ax.errorbar([a for a, _ in pts], [v["F_inf"] for _, v in pts],
                                yerr=[v["dF"] for _, v in pts], fmt="o", ms=4, color=colour,
                                label=f"SE {name}")
                for _, v in free:
                    ax.axhline(v["F_inf"], color=colour, ls=":", lw=1,
                               label=f"SE {label}, isolated: {g}")
                if curve and g in curve:
                    a, f = np.array(curve[g]).T
                    ax.plot(a, f, "-", color=colour, lw=1)
            for r in done:
                a = _abscissa({"kind": kind, **r["parameters"]})[1]
                if r["status"] != "ok" and a is not None:
                    ax.axvline(a, color="k", ls="--", lw=0.8)
        ax.set_title(f"{title} (lines: MW; dashed: no SE shape within the timeout)", fontsize=9)
        ax.set_xlabel(xlabel)
        ax.set_ylabel("force / γR0")
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=6)
    ax = axes.flat[-1]
    markers = dict(zip([p[1] for p in PANELS], "osD^vPX"))
    for r in records:
        if r["status"] != "ok":
            continue
        mw = mw_group_forces(r)
        for g, v in r["groups"].items():
            if mw[g] is None or v["F_inf"] < 1e-3:
                continue
            ax.errorbar(v["F_inf"], (mw[g] - v["F_inf"]) / v["F_inf"],
                        yerr=mw[g] * v["dF"] / v["F_inf"] ** 2, fmt=markers[r["kind"]],
                        ms=4, color=colours[list(markers).index(r["kind"])])
    for kind, m in markers.items():
        ax.plot([], [], m, color=colours[list(markers).index(kind)], label=kind)
    f = np.linspace(0.0, 1.6, 50)
    ax.plot(f, -0.21 * f, "k:", lw=1, label="−0.21 f (plates, small f)")
    ax.axhline(0.0, color="k", lw=0.5)
    ax.set_xlabel("F_SE / γR0 (F_∞)")
    ax.set_ylabel("(F_MW − F_SE)/F_SE")
    ax.set_title("Morse-Witten against Surface Evolver, every contact", fontsize=9)
    ax.legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    sys.exit(main())
