"""Run Surface Evolver on an :class:`~mwsim.evolver.datafile.EvolverCell` and read its forces.

Refinement schedule (Evolver procedures written into the datafile's ``read`` section):

* level 0: the initial mesh (16 facets per octant), relaxed;
* level L ≥ 1: ``r`` (refine: 4× facets), ``u`` (equiangulate), ``V`` (vertex averaging),
  ``u``, then gradient steps (conjugate gradient, ``g`` in chunks of ``MW_CHUNK`` steps until
  the energy changes by less than ``tol`` relative over a chunk), then Hessian polishing
  (``hessian_seek`` interleaved with ``g``, since Hessian steps do not release vertices
  from one-sided constraints);
* after each level, for each plane group (planes carrying equal forces by symmetry), the
  force by virtual work: the group's planes are moved outward by +ε and −ε on the converged
  mesh, the mesh re-converged, and F = −(S/m) (E₊ − E₋)/(2ε) (central difference of
  F = −dE/dw; S = 8 copies of the octant mesh in the bubble, m planes in the group).

The cross-check is F_pA = p·A: the bubble pressure times the area of the facets whose three
vertices lie on the plane (closer than CONTACT_GAP). The pressure is taken by virtual work too,
p = dE/dV (central difference in the target volume, ±DV_REL relative, re-converged): Evolver's
own volume multiplier (reported as ``pressure``, the median of five readings) is off by 0.3–5 %
on some steps when vertices hit or leave a wall. With a zero
contact angle the surface leaves the plane tangentially, so linear facets overestimate the
contact region and p·A is biased high on moderate meshes; the energy and so the virtual-work
force converge cleanly: judge convergence on F_vw.

Every volume is checked at the end of each step: a run whose volume is not 4π/3 (to 1e-8)
is an error, not a result.
"""

from __future__ import annotations

import math
import os
import shutil
import subprocess
import tempfile
import time
import warnings
from dataclasses import asdict, dataclass, field
from pathlib import Path

from mwsim.errors import ConvergenceError, InputError, MwsimError, ValidityWarning

#: binaries searched on PATH, in order, when MWSIM_EVOLVER is not set (Debian package evolver-nox)
EVOLVER_BINARIES = ("evolver", "evolver-nox-d", "evolver-nox-ld")
#: gradient steps per convergence chunk
MW_CHUNK = 20
#: default relative energy change per chunk at which a mesh counts as converged
DEFAULT_TOL = 1e-10
#: default chunk budget per convergence
DEFAULT_MAX_CHUNKS = 150
#: default virtual-work displacement of a plane (R0)
DEFAULT_EPS = 1e-3
#: relative change of the target volume for the pressure p = dE/dV by central difference
DV_REL = 1e-3
#: a vertex closer than this to a plane (R0) is on it (contact area)
CONTACT_GAP = 1e-7
#: relative volume error beyond which a result is rejected
VOLUME_RTOL = 1e-8
#: factor by which the mesh error of the virtual-work force shrinks per refinement level
#: (about 3 on the plates, the cube and the fcc cell, docs/evolver.md)
MESH_ERROR_RATIO = 3.0


class EvolverNotFound(MwsimError, FileNotFoundError):
    """No Surface Evolver binary was found (install the Debian package evolver-nox)."""


class EvolverFailed(MwsimError, RuntimeError):
    """Surface Evolver exited with an error or produced no usable output."""


def find_evolver(explicit: str | None = None) -> str:
    """Path of the Surface Evolver binary: ``explicit``, $MWSIM_EVOLVER, or the first of
    EVOLVER_BINARIES on PATH. Raises EvolverNotFound."""
    for cand in (explicit, os.environ.get("MWSIM_EVOLVER")):
        if cand:
            found = shutil.which(cand)
            if not found:
                raise EvolverNotFound(f"Surface Evolver binary {cand!r} not found")
            return found
    for name in EVOLVER_BINARIES:
        found = shutil.which(name)
        if found:
            return found
    raise EvolverNotFound("Surface Evolver not found (tried "
                          f"{', '.join(EVOLVER_BINARIES)}): apt-get install evolver-nox")


# --------------------------------------------------------------------------- procedures

def schedule_procedures(cell, *, octant: bool = True, tol: float = DEFAULT_TOL,
                        max_chunks: int = DEFAULT_MAX_CHUNKS, eps: float = DEFAULT_EPS,
                        polish: int = 1) -> str:
    """Evolver command text (``read`` section) defining the refinement schedule (lengths in R0).

    ``mw_run(n)`` runs levels 0..n and prints one ``MWSIM ...`` line per result.
    """
    from mwsim.evolver.datafile import group_parameter

    groups = list(cell.groups)
    L = [
        "// --- mwsim refinement schedule: mw_run(levels) ---",
        f"mw_tol := {tol!r}",
        f"mw_max_chunks := {int(max_chunks)}",
        f"mw_eps := {eps!r}",
        f"mw_npolish := {int(polish)}",
        f"mw_dv := {DV_REL!r}",
        "mw_v0 := 0",
        "mw_chunks := 0",
        "// volume projection to 1e-10 (Evolver's default 1e-4 lets the line search trade",
        "// volume for energy when vertices hit a wall); vertices within 1e-9 of a one-sided",
        "// constraint count as on it (no hit/release chatter at round-off)",
        "target_tolerance := 1e-10",
        "constraint_tolerance := 1e-9",
        "procedure mw_volume_guard() {",
        "  local mw_it;",
        "  mw_it := 0;",
        f"  while (mw_it < 200 and abs(body[1].volume - body[1].target) > "
        f"{VOLUME_RTOL / 10!r}*body[1].target) do {{ g 1; mw_it += 1 }};",
        "}",
        "procedure mw_chunks_until(real mw_rtol, integer mw_cap) {",
        "  local mw_e0;",
        "  local mw_it;",
        "  mw_it := 0;",
        "  mw_e0 := total_energy + 1;",
        "  while (mw_it < mw_cap and abs(mw_e0 - total_energy) > mw_rtol*abs(total_energy)) do {",
        f"    mw_e0 := total_energy; g {MW_CHUNK}; mw_volume_guard(); mw_it += 1;",
        "  };",
        "  mw_chunks += mw_it;",
        "}",
        "// vertices move freely: motion along the vertex normals only (normal_motion)",
        "// converges faster but pins the contact line and biases the virtual work",
        "procedure mw_converge() {",
        "  mw_chunks_until(mw_tol, mw_max_chunks);",
        "}",
        "procedure mw_polish() {",
        "  local mw_k;",
        "  mw_k := 0;",
        "  while (mw_k < mw_npolish) do { hessian_seek; g 5; mw_k += 1 };",
        "  mw_converge();",
        "}",
    ]
    # contact areas: facets whose three vertices hit the plane's constraint
    L.append("procedure mw_areas() {")
    L.append("  local mw_nh;")
    L.append("  local mw_a;")
    L.append("  local mw_nv;")
    for k, p in enumerate(cell.planes):
        g = groups.index(p.group)
        nx, ny, nz = (repr(float(c)) for c in p.normal)
        on = (f"({nx})*vv.x + ({ny})*vv.y + ({nz})*vv.z > {group_parameter(g)} - "
              f"{CONTACT_GAP!r}")
        L.append(f"  mw_a := 0; foreach facet ff do {{ mw_nh := 0; foreach ff.vertex vv do "
                 f"{{ if {on} then mw_nh += 1 }}; "
                 f"if mw_nh == 3 then mw_a += ff.area }};")
        L.append(f"  mw_nv := 0; foreach vertex vv do {{ if {on} then mw_nv += 1 }};")
        L.append(f'  printf "MWSIM area {k + 1} %.17g %d\\n", mw_a, mw_nv;')
    L.append("}")
    L.append("procedure mw_virtual_work() {")
    L.append("  local mw_ep;")
    L.append("  local mw_em;")
    L.append("  local mw_ch;")
    for g, _ in enumerate(groups):
        d = group_parameter(g)
        L += [f"  mw_chunks := 0; {d} := {d} + mw_eps; recalc; mw_converge(); "
              f"mw_ep := total_energy;",
              f"  {d} := {d} - 2*mw_eps; recalc; mw_converge(); mw_em := total_energy; "
              f"mw_ch := mw_chunks;",
              f'  printf "MWSIM vw {g + 1} %.17g %.17g %.17g %d %.17g\\n", mw_ep, mw_em, '
              f'mw_eps, mw_ch, body[1].volume*mw_scale;',
              f"  {d} := {d} + mw_eps; recalc; mw_converge();"]
    # pressure by virtual work too: p = dE/dV, central difference in the target volume
    L += ["  mw_chunks := 0; mw_v0 := body[1].target;",
          "  body[1].target := mw_v0*(1 + mw_dv); mw_converge(); mw_ep := total_energy;",
          "  body[1].target := mw_v0*(1 - mw_dv); mw_converge(); mw_em := total_energy;",
          "  mw_ch := mw_chunks; body[1].target := mw_v0; mw_converge();",
          '  printf "MWSIM dedv %.17g %.17g %.17g %d\\n", mw_ep, mw_em, mw_v0*mw_dv, mw_ch;']
    L.append("}")
    L += [
        "procedure mw_report(integer lev) {",
        "  local mw_k;",
        '  printf "MWSIM level %d %d %d %.17g %.17g %.17g %d %.6f\\n", lev, facet_count, '
        "vertex_count, total_energy*mw_scale, body[1].volume*mw_scale, body[1].pressure, "
        "mw_chunks, clock;",
        '  printf "MWSIM mesh %.17g %.17g %.17g %.17g %.17g %.17g %.17g\\n", avg(edge, length), '
        "max(vertex, x), max(vertex, y), max(vertex, z), -min(vertex, x), -min(vertex, y), "
        "-min(vertex, z);",
        "  // the volume multiplier is now and then off by a few % at one step when a vertex",
        "  // hits or leaves a wall: read it on five single steps, take the median in Python",
        "  mw_k := 0;",
        "  while (mw_k < 5) do { g 1; mw_volume_guard(); "
        'printf "MWSIM pressure %.17g\\n", body[1].pressure; mw_k += 1 };',
        "  mw_areas();",
        "}",
        "procedure mw_level(integer lev) {",
        "  mw_chunks := 0;",
        "  if lev > 0 then { r; u; V; u; };",
        "  mw_converge();",
        "  if lev > 0 then mw_polish();",
        "  mw_report(lev);",
        "  mw_virtual_work();",
        '  printf "MWSIM done %d %.6f\\n", lev, clock;',
        "}",
        "procedure mw_run(integer nlev) {",
        "  local mw_lev;",
        "  quiet on;",
        "  conj_grad on;",
        "  mw_lev := 0;",
        "  while (mw_lev <= nlev) do { mw_level(mw_lev); mw_lev += 1 };",
        "  quiet off;",
        "}",
    ]
    return "\n".join(L)


# --------------------------------------------------------------------------- results

@dataclass
class PlaneResult:
    """Force on one plane at one refinement level (forces in γR0, area in R0²)."""

    name: str
    group: str
    distance: float
    x: float
    area: float
    force_pA: float
    force_vw: float
    force_mw: float | None = None

    @property
    def rel_diff_mw(self) -> float | None:
        """(F_MW − F_vw)/F_vw, the Morse-Witten error relative to Evolver (None if no MW
        prediction or no force)."""
        if self.force_mw is None or self.force_vw == 0:
            return None
        return (self.force_mw - self.force_vw) / self.force_vw


@dataclass
class LevelResult:
    """One refinement level of a run.

    Mesh size (facets of the mesh, and of the whole bubble), energy (γR0², whole bubble),
    volume (R0³), pressure (γ/R0: Evolver's volume multiplier, median of five readings;
    ``pressure_vw`` = dE/dV by central difference, used for p·A), gradient chunks of its
    last relaxation, wall time (s) since the start of the run and of this level alone
    (virtual work included), mean edge length (R0), the bubble's half-extent along x, y, z
    (R0; along a free axis, 1 + x of the free pole), per-plane forces.
    """

    level: int
    facets: int
    facets_full: int
    vertices: int
    energy: float
    volume: float
    pressure: float
    chunks: int
    wall_time: float
    pressure_vw: float = float("nan")
    level_time: float = 0.0
    edge_length: float = 0.0
    extent: tuple[float, float, float] = (0.0, 0.0, 0.0)
    planes: list[PlaneResult] = field(default_factory=list)

    @property
    def pressure_scaling(self) -> float:
        """Pressure from the energy and the virtual-work forces alone: the surface energy is
        homogeneous of degree 2 in lengths, so 2E = 3pV − Σ F_w d_w (Euler), i.e.
        p = (2E + Σ_w F_w d_w)/(3V). Agrees with ``pressure_vw`` = dE/dV when the mesh is
        converged; a check on the virtual-work forces and the energy."""
        return (2.0 * self.energy + sum(p.force_vw * p.distance for p in self.planes)) / (
            3.0 * self.volume)


@dataclass
class EvolverResult:
    """All levels of one run, the cell it ran on and the Morse-Witten predictions."""

    kind: str
    label: str
    octant: bool
    eps: float
    levels: list[LevelResult]
    mw_forces: dict[str, float | None]
    mw_note: str = ""
    evolver: str = ""
    log_tail: str = ""

    @property
    def final(self) -> LevelResult:
        """The finest (last) refinement level."""
        return self.levels[-1]

    def to_dict(self) -> dict:
        """The result as a JSON-ready dict (units as in the dataclasses), without the log."""
        d = asdict(self)
        d.pop("log_tail")
        for lev, lev_d in zip(self.levels, d["levels"]):
            lev_d["pressure_scaling"] = lev.pressure_scaling
            for p, p_d in zip(lev.planes, lev_d["planes"]):
                p_d["rel_diff_mw"] = p.rel_diff_mw
        return d


def group_force(level: LevelResult, group: str) -> float:
    """Virtual-work force (γR0) on each plane of *group* at *level*."""
    for p in level.planes:
        if p.group == group:
            return p.force_vw
    raise InputError(f"no plane group {group!r} at level {level.level}; groups: "
                     f"{', '.join(sorted({p.group for p in level.planes}))}")


def extrapolated_force(result: EvolverResult, group: str) -> tuple[float, float]:
    """(F_∞, δF): the virtual-work force of *group* extrapolated to an infinitely fine mesh
    from the last two levels, and the mesh error of the finest level (γR0).

    With the mesh error shrinking by r = MESH_ERROR_RATIO per level (Richardson),
    F_∞ = F_L + (F_L − F_{L−1})/(r − 1) and δF = |F_L − F_{L−1}|/(r − 1). Needs two levels.
    """
    if len(result.levels) < 2:
        raise InputError("extrapolated_force needs at least two refinement levels")
    fine = group_force(result.levels[-1], group)
    coarse = group_force(result.levels[-2], group)
    step = (fine - coarse) / (MESH_ERROR_RATIO - 1.0)
    return fine + step, abs(step)


# --------------------------------------------------------------------------- MW prediction

def morse_witten_forces(cell) -> tuple[dict[str, float | None], str]:
    """Morse-Witten forces on each plane: solve_bubble with the plane directions and
    x = distance − 1 (paper eq. interactionlaw). Returns (forces by plane name, note);
    forces are None where the model has no solution (note says why)."""
    import numpy as np

    from mwsim.models.morse_witten import solve_bubble

    normals = np.array([p.normal for p in cell.planes], dtype=float)
    x = np.array([p.x for p in cell.planes], dtype=float)
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", ValidityWarning)
            sol = solve_bubble(normals, x)
    except MwsimError as exc:
        return {p.name: None for p in cell.planes}, f"no Morse-Witten solution: {exc}"
    note = "; ".join(str(w.message) for w in caught if issubclass(w.category, ValidityWarning))
    return {p.name: float(f) for p, f in zip(cell.planes, sol.forces)}, note


# --------------------------------------------------------------------------- running

def run_cell(cell, levels: int = 2, *, octant: bool = True, eps: float = DEFAULT_EPS,
             tol: float = DEFAULT_TOL, max_chunks: int = DEFAULT_MAX_CHUNKS,
             polish: int = 1, evolver: str | None = None, timeout: float | None = None,
             workdir=None, progress=None) -> EvolverResult:
    """Run the refinement schedule on ``cell`` for levels 0..``levels``.

    Parameters
    ----------
    levels : last refinement level (level L has 16·4^L facets per octant, or
        divisions²·4^L for a cell with other level-0 divisions; default 2).
    octant : mesh the octant with mirror planes (default) or the whole bubble.
    eps : virtual-work displacement of each plane, in R0 (default 1e-3).
    tol : relative energy change per chunk of 20 gradient steps that ends a relaxation
        (default 1e-10); ``max_chunks`` caps the chunks per relaxation (default 150).
    polish : number of hessian_seek steps per level (default 1).
    evolver : binary to run (default: find_evolver()).
    timeout : seconds before Evolver is stopped (ConvergenceError); None: no limit.
    workdir : folder for the datafile and log (default: a temporary folder).
    progress : callable(str) receiving each result line as it arrives.

    Notes
    -----
    Raises EvolverNotFound, EvolverFailed (Evolver error or volume off 4π/3 by more than
    1e-8 relative), ConvergenceError (timeout).
    """
    from mwsim.evolver.datafile import write_datafile

    _check_run_args(levels, eps, tol, max_chunks, polish, cell)
    exe = find_evolver(evolver)
    tmp = None
    if workdir is None:
        tmp = tempfile.TemporaryDirectory(prefix="mwsim-evolver-")
        workdir = tmp.name
    workdir = Path(workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    try:
        fe = workdir / "bubble.fe"
        write_datafile(cell, fe, octant=octant, tol=tol, max_chunks=max_chunks, eps=eps,
                       polish=polish)
        cmd = workdir / "run.cmd"
        cmd.write_text(f"mw_run({int(levels)});\nquit\n")
        lines, stamps, log = _stream(exe, fe, cmd, timeout, progress)
    finally:
        if tmp is not None:
            tmp.cleanup()
    result = _parse(cell, lines, stamps, octant, eps)
    result.evolver = exe
    result.log_tail = log[-4000:]
    if len(result.levels) != levels + 1:
        raise EvolverFailed(f"Surface Evolver stopped after {len(result.levels)} of "
                            f"{levels + 1} levels; end of its output:\n{log[-2000:]}")
    return result


def _check_run_args(levels, eps, tol, max_chunks, polish, cell):
    if isinstance(levels, bool) or not isinstance(levels, int) or not 0 <= levels <= 6:
        raise InputError(f"levels = {levels!r}: allowed an integer 0..6 (level L has "
                         f"16·4^L facets per octant)")
    if not (isinstance(eps, (int, float)) and 0 < eps < 0.1):
        raise InputError(f"eps = {eps!r}: allowed a virtual-work displacement 0 < eps < 0.1 R0")
    if min(p.distance for p in cell.planes) <= eps if cell.planes else False:
        raise InputError(f"eps = {eps!r} is not smaller than every plane distance")
    if not (isinstance(tol, (int, float)) and 0 < tol < 1e-3):
        raise InputError(f"tol = {tol!r}: allowed 0 < tol < 1e-3 (relative energy change)")
    if isinstance(max_chunks, bool) or not isinstance(max_chunks, int) or max_chunks < 1:
        raise InputError(f"max_chunks = {max_chunks!r}: allowed an integer ≥ 1")
    if isinstance(polish, bool) or not isinstance(polish, int) or polish < 0:
        raise InputError(f"polish = {polish!r}: allowed an integer ≥ 0")


def _stream(exe, fe, cmd, timeout, progress):
    t0 = time.perf_counter()
    proc = subprocess.Popen([exe, "-x", "-f", str(cmd), str(fe)], stdin=subprocess.DEVNULL,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            cwd=str(fe.parent), bufsize=1)
    lines, stamps, log = [], [], []
    import threading
    timer = None
    timed_out = threading.Event()
    if timeout is not None:
        def _kill():
            timed_out.set()
            proc.kill()
        timer = threading.Timer(timeout, _kill)
        timer.start()
    try:
        for raw in proc.stdout:
            log.append(raw)
            if raw.startswith("MWSIM "):
                lines.append(raw.split())
                stamps.append(time.perf_counter() - t0)
                if progress is not None:
                    progress(raw.rstrip())
        proc.wait()
    finally:
        if timer is not None:
            timer.cancel()
    text = "".join(log)
    if timed_out.is_set():
        raise ConvergenceError(f"Surface Evolver did not finish within {timeout} s")
    errors = [ln for ln in text.splitlines() if "ERROR" in ln or "syntax error" in ln]
    if proc.returncode != 0 or errors:
        raise EvolverFailed(f"Surface Evolver failed (exit {proc.returncode}): "
                            f"{'; '.join(errors[:3])}\n{text[-2000:]}")
    return lines, stamps, text


def _parse(cell, lines, stamps, octant, eps) -> EvolverResult:
    import numpy as np

    scale = 8 if octant else 1
    groups = cell.groups
    group_names = list(groups)
    mw, note = morse_witten_forces(cell)
    levels: list[LevelResult] = []
    areas: dict[int, float] = {}
    touching: dict[int, int] = {}
    pressures: list[float] = []
    for parts, stamp in zip(lines, stamps):
        tag = parts[1]
        if tag == "level":
            lev, nf, nv = (int(v) for v in parts[2:5])
            energy, volume, pressure = (float(v) for v in parts[5:8])
            levels.append(LevelResult(lev, nf, nf * scale, nv, energy, volume, pressure,
                                      int(parts[8]), stamp))
            areas, touching = {}, {}
            pressures = []
            _check_volume(volume, cell.volume, f"level {lev}")
        elif tag == "mesh":
            vals = [float(v) for v in parts[2:9]]
            levels[-1].edge_length = vals[0]
            # half-extent: in the octant the max coordinate; full bubble: half the span
            levels[-1].extent = tuple(vals[1 + a] if octant else 0.5 * (vals[1 + a] + vals[4 + a])
                                      for a in range(3))
        elif tag == "pressure":
            pressures.append(float(parts[2]))
            levels[-1].pressure = float(np.median(pressures))
        elif tag == "area":
            areas[int(parts[2]) - 1] = float(parts[3])
            touching[int(parts[2]) - 1] = int(parts[4])
        elif tag == "vw":
            g = int(parts[2]) - 1
            ep, em, e, = (float(v) for v in parts[3:6])
            _check_volume(float(parts[7]), cell.volume, f"virtual work of {group_names[g]!r}")
            members = groups[group_names[g]]
            force_vw = -(scale / len(members)) * (ep - em) / (2.0 * e)
            if not any(touching.get(cell.planes.index(q), 0) for q in members):
                force_vw = 0.0      # no vertex on any plane of the group: untouched
            lev = levels[-1]
            p = lev.pressure
            # octant: the mesh holds 1/S of the bubble, so S·(area in the mesh) is the area
            # of all the group's planes together, shared equally (mirror images)
            area_group = scale * sum(areas.get(cell.planes.index(q), 0.0) for q in members)
            area = area_group / len(members)
            for q in members:
                lev.planes.append(PlaneResult(q.name, q.group, q.distance, q.x, area, p * area,
                                              force_vw, mw.get(q.name)))
        elif tag == "dedv":
            ep, em, dv = (float(v) for v in parts[2:5])
            lev = levels[-1]
            lev.pressure_vw = (ep - em) / (2.0 * dv)
            for q in lev.planes:
                q.force_pA = lev.pressure_vw * q.area
        elif tag == "done":
            previous = levels[-2].wall_time if len(levels) > 1 else 0.0
            levels[-1].wall_time = stamp
            levels[-1].level_time = stamp - previous
    for lev in levels:
        order = {q.name: k for k, q in enumerate(cell.planes)}
        lev.planes.sort(key=lambda r: order[r.name])
    return EvolverResult(cell.kind, cell.label, octant, eps, levels, mw, note)


def _check_volume(volume, target, where):
    if not math.isfinite(volume) or abs(volume - target) > VOLUME_RTOL * target:
        raise EvolverFailed(f"{where}: bubble volume {volume!r} differs from 4π/3 = "
                            f"{target!r} by more than {VOLUME_RTOL:g} relative")


def format_result(result: EvolverResult) -> str:
    """Human-readable table: per level facets, energy, wall time; per plane F_vw, F_pA,
    F_MW and the relative MW difference."""
    out = [f"Surface Evolver: {result.kind}" + (f" ({result.label})" if result.label else "")
           + f", {'octant with mirror planes' if result.octant else 'full bubble'}, "
           f"virtual-work eps = {result.eps:g} R0"]
    if result.mw_note:
        out.append(f"Morse-Witten: {result.mw_note}")
    out.append(f"{'level':>5} {'facets':>8} {'energy/γR0²':>16} {'pressure':>10} "
               f"{'time/s':>8}  plane: x  F_vw  F_pA  F_MW  (F_MW−F_vw)/F_vw  (pressure = dE/dV)")
    for lev in result.levels:
        out.append(f"{lev.level:>5} {lev.facets_full:>8} {lev.energy:>16.10f} "
                   f"{lev.pressure_vw:>10.6f} {lev.wall_time:>8.2f}")
        seen = set()
        for p in lev.planes:
            if p.group in seen:
                continue
            seen.add(p.group)
            names = ",".join(q.name for q in lev.planes if q.group == p.group)
            mw = "—" if p.force_mw is None else f"{p.force_mw:.5f}"
            rd = "—" if p.rel_diff_mw is None else f"{p.rel_diff_mw:+.3%}"
            out.append(f"{'':>44}{names}: x={p.x:+.4f} F_vw={p.force_vw:.5f} "
                       f"F_pA={p.force_pA:.5f} F_MW={mw} ({rd})")
    return "\n".join(out)
