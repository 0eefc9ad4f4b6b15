r"""The report's headline: ``mwsim run`` on scenario files against LAMMPS, same start, same run.

Protocol (docs/performance.md, "Against LAMMPS"). For each size N and start (seed):

* the yardstick start (mwsim.bench.yardstick.yardstick_packing: 50:50 radii 0.5 / 0.7,
  uniform random positions, periodic cube at φ = 0.70) in the units of a scenario file,
  R0 = the mean radius: every length divided by it (radii 5/6 and 7/6 for even N), so that
  the force tolerance 1e-10 γR0 means the same for both codes;
* written as a custom scenario (a CSV of x, y, z, radius and one TOML per method,
  :func:`write_scenarios`): ``harmonic-fire`` (harmonic law, k = 1, FIRE),
  ``harmonic-lbfgs`` (the same, L-BFGS) and ``morse-witten`` (the two-body stage, then
  L-BFGS), each to max_i |F_i| < 1e-10 γR0, no trajectory;
* the scene each TOML builds (``mwsim.scenes``) written as a LAMMPS data file and relaxed by
  LAMMPS's FIRE (mwsim.bench.lammps), alternating with ``mwsim run FILE --json`` in a fresh
  interpreter, thread for thread: LAMMPS serial against NUMBA_NUM_THREADS = 1, LAMMPS on
  T OpenMP threads (``-sf omp``) against NUMBA_NUM_THREADS = T.

Timed: **time to solution** = the wall time of the subprocess, process start included for
both codes (numba's on-disk cache warm: every method runs once on a small packing first);
**per-step cost** (µs per particle-step) = the relaxation's own time / (steps · N): LAMMPS's
loop time, mwsim's ``wall_s`` (its scene built and relaxed, imports excluded). Checked: both
final packings are relaxed (max |F_i| < 1e-10); their harmonic energies
Σ (k/2)(1 − d/σ)² (γR0², :func:`harmonic_energy`, computed here from the final positions)
are near each other (two FIRE paths from one start end in nearby minima, not the same one);
LAMMPS's energy of mwsim's relaxed packing (``run 0``) equals :func:`harmonic_energy` of it,
which pins the coefficient conversion of :func:`mwsim.bench.lammps.harmonic_cut_coefficients`.

Memory (:func:`memory_peak`): the Morse-Witten scenario's relaxation (two-body stage,
preconditioned L-BFGS) in a subprocess, after a warm-up run of the same scenario kind on a
small packing: the tracemalloc peak and the growth of ru_maxrss during the relaxation,
per bubble (bytes).

Summaries (:func:`summarize`): per (N, threads, code) the median, mean and standard error of
the mean over the starts of the time to solution, the per-step cost and the steps; per start
the ratios mwsim / LAMMPS of both, and their median, mean and standard error. The targets of
docs/performance.md ("The targets") are judged from these numbers by :func:`targets`.

Command line (the memory probe the section runs): ``python -m mwsim.bench.peers memory
WARM.toml FILE.toml`` prints one JSON object.
"""

from __future__ import annotations

import json
import os
import resource
import subprocess
import sys
import time
import tracemalloc
from pathlib import Path

import numpy as np

#: the codes and methods of one start, in the order they run (LAMMPS first on even seeds,
#: last on odd ones, so that a drift of the machine's load does not favour one code)
METHODS = ("harmonic-fire", "harmonic-lbfgs", "morse-witten")
LAMMPS = "lammps-fire"
#: stiffness of the harmonic law on both sides (γR0²): the yardstick's E = ½(1 − d/σ)²
K_HARMONIC = 1.0
FORCE_TOL = 1e-10
MAX_STEPS = 1_000_000
#: the packing on which every method runs once before timing (numba's cache warm, the
#: lmp program's pages in memory)
WARM_UP_N = 256
WARM_UP_SEED = 12345
#: targets (docs/performance.md "The targets"): ratios to LAMMPS's FIRE, thread for thread
TARGET_PAIR_PER_STEP = 1.0
TARGET_PAIR_SOLUTION = 1.0
TARGET_MW_SOLUTION = 3.0
TARGET_MW_BYTES = 2048.0
#: the size the targets are set at
TARGET_N = 16_384
#: the number of starts a median for the MW target needs
TARGET_STARTS = 8

_SOLVER = {"harmonic-fire": ("harmonic", "fire", None),
           "harmonic-lbfgs": ("harmonic", "lbfgs", None),
           "morse-witten": ("morse-witten", "lbfgs", "two-body")}


def bench_start(N: int, seed: int = 0):
    """(positions, radii, box length) of the yardstick start in R0 = the mean radius."""
    from mwsim.bench.yardstick import yardstick_packing

    pos, rad, box = yardstick_packing(N, seed)
    scale = 1.0 / float(np.mean(rad))
    return pos * scale, rad * scale, float(box.lengths[0]) * scale


def scenario_text(method: str, csv_name: str, box_length: float, label: str) -> str:
    """The TOML of one method on the packing of ``csv_name`` (a periodic cube of side
    ``box_length`` R0): model, solver, force_tol 1e-10 γR0, no trajectory."""
    model, solver, prerelax = _SOLVER[method]
    lines = ["# mwsim bench: the yardstick start (docs/performance.md, \"Against LAMMPS\")",
             "[scene]", 'kind = "custom"', f'name = "{label} {method}"',
             "[bubbles]", f'file = "{csv_name}"',
             "[box]", f"periodic = [{box_length!r}, {box_length!r}, {box_length!r}]",
             "[model]", f'name = "{model}"']
    if model == "harmonic":
        lines.append(f"k = {K_HARMONIC!r}")
    lines += ["[solver]", f'method = "{solver}"', f"force_tol = {FORCE_TOL!r}",
              f"max_steps = {MAX_STEPS}"]
    if prerelax:
        lines.append(f'prerelax = "{prerelax}"')
    return "\n".join(lines) + "\n"


def write_scenarios(folder, N: int, seed: int = 0, methods=METHODS) -> dict:
    """Write ``yardstick-N<N>-s<seed>.csv`` and one ``…-<method>.toml`` per method into
    ``folder``; {method: path of its TOML}."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    pos, rad, L = bench_start(N, seed)
    stem = f"yardstick-N{int(N)}-s{int(seed)}"
    rows = ["x,y,z,radius"] + [f"{x!r},{y!r},{z!r},{r!r}"
                               for (x, y, z), r in zip(pos.tolist(), rad.tolist())]
    (folder / f"{stem}.csv").write_text("\n".join(rows) + "\n")
    out = {}
    for m in methods:
        path = folder / f"{stem}-{m}.toml"
        path.write_text(scenario_text(m, f"{stem}.csv", L, f"yardstick N={N} seed={seed}"))
        out[m] = str(path)
    return out


def scenario_packing(toml_path):
    """(positions, radii, box length) of the scene a scenario file builds (R0), exactly the
    numbers ``mwsim run`` starts from."""
    from mwsim.scenes.scenario import build_scene
    from mwsim.scenes.schema import load

    scene = build_scene(load(toml_path))
    return scene.positions, scene.radii, float(scene.box.lengths[0])


def harmonic_energy(positions, radii, box_length: float, k: float = K_HARMONIC) -> float:
    """Σ over pairs with d < σ = R_i + R_j of (k/2)(1 − d/σ)² (γR0²) in the periodic cube
    of side ``box_length``, the minimum image by scipy's periodic k-d tree: the energy
    both codes minimize, computed independently of either."""
    from scipy.spatial import cKDTree

    L = float(box_length)
    pos = np.mod(np.asarray(positions, dtype=float), L)
    pos[pos >= L] = 0.0
    rad = np.asarray(radii, dtype=float)
    pairs = cKDTree(pos, boxsize=L).query_pairs(2.0 * rad.max(), output_type="ndarray")
    if pairs.size == 0:
        return 0.0
    i, j = pairs[:, 0], pairs[:, 1]
    d = pos[i] - pos[j]
    d -= L * np.round(d / L)
    dist = np.sqrt(np.einsum("ij,ij->i", d, d))
    sigma = rad[i] + rad[j]
    over = np.clip(1.0 - dist / sigma, 0.0, None)
    return float(0.5 * k * np.sum(over * over))


def _mwsim_env(threads: int) -> dict:
    env = dict(os.environ)
    env["NUMBA_NUM_THREADS"] = str(int(threads))
    env.pop("NUMBA_DISABLE_JIT", None)
    return env


#: the ``mwsim`` command in a fresh interpreter (the console script's body, without the
#: launcher in front of it)
MWSIM_COMMAND = (sys.executable, "-c", "import sys; from mwsim.cli import main; "
                                       "sys.exit(main())")


def run_mwsim(toml_path, threads: int = 1, timeout: float | None = None, args=()) -> dict:
    """``mwsim run FILE --json --quiet [args]`` in a subprocess on ``threads`` numba
    threads: ``seconds`` its wall time (time to solution, process start included),
    ``wall_s`` the run's own time, ``steps`` (iterations), converged, residual (γR0), the
    final positions and radii (R0) and, for the harmonic law, their energy
    (:func:`harmonic_energy`)."""
    cmd = [*MWSIM_COMMAND, "run", str(toml_path), "--json", "--quiet", *map(str, args)]
    t0 = time.perf_counter()
    out = subprocess.run(cmd, env=_mwsim_env(threads), capture_output=True, text=True,
                         timeout=timeout, cwd=str(Path(toml_path).parent))
    seconds = time.perf_counter() - t0
    try:
        js = json.loads(out.stdout)
    except ValueError:
        tail = " | ".join((out.stdout + out.stderr).strip().splitlines()[-5:])
        how = (f"was killed by signal {-out.returncode}" if out.returncode < 0
               else f"exited {out.returncode}")
        raise RuntimeError(f"mwsim run {toml_path} {how}: {tail or 'no output'}") from None
    if "error" in js:
        raise RuntimeError(f"mwsim run {toml_path}: {js['error']}")
    pos = np.array([b["position"] for b in js["bubbles"]], dtype=float)
    rad = np.array([b["radius"] for b in js["bubbles"]], dtype=float)
    N = pos.shape[0]
    steps = int(js["iterations"])
    return {"N": N, "threads": int(threads), "seconds": seconds, "wall_s": float(js["wall_s"]),
            "steps": steps, "converged": bool(js["converged"]),
            "fmax": js["residual"], "exit_status": out.returncode,
            "us_per_particle_step": float(js["wall_s"]) / (max(steps, 1) * N) * 1e6,
            "positions": pos, "radii": rad}


def _lammps_row(install, toml, work, threads):
    from mwsim.bench.lammps import run_lammps

    pos, rad, L = scenario_packing(toml)
    row = run_lammps(pos, rad, L, work, k=K_HARMONIC, force_tol=FORCE_TOL, threads=threads,
                     install=install)
    row["code"] = LAMMPS
    return row


def _mwsim_row(method, toml, threads, box_length):
    row = run_mwsim(toml, threads)
    pos, rad = row.pop("positions"), row.pop("radii")
    if method.startswith("harmonic"):
        row["energy"] = harmonic_energy(pos, rad, box_length)
    row["code"] = f"mwsim-{method}"
    return row, pos, rad


def energy_check(install, positions, radii, box_length, work) -> dict:
    """LAMMPS's energy (``run 0``) of a packing against :func:`harmonic_energy` of it
    (γR0²): equal to round-off when the pair coefficients match mwsim's law."""
    from mwsim.bench.lammps import run_lammps

    lam = run_lammps(positions, radii, box_length, work, k=K_HARMONIC, minimize=False,
                     install=install)
    ref = harmonic_energy(positions, radii, box_length)
    return {"lammps": lam["energy"], "reference": ref,
            "rel_diff": abs(lam["energy"] - ref) / abs(ref) if ref else abs(lam["energy"])}


def memory_peak(warm_toml, toml, timeout: float | None = None) -> dict:
    """The Morse-Witten relaxation's peak memory, measured in a subprocess
    (:func:`_memory_probe`): bytes per bubble of the tracemalloc peak and of the ru_maxrss
    growth during the relaxation."""
    cmd = [sys.executable, "-m", "mwsim.bench.peers", "memory", str(warm_toml), str(toml)]
    out = subprocess.run(cmd, env=_mwsim_env(1), capture_output=True, text=True,
                         timeout=timeout)
    if out.returncode != 0:
        tail = " | ".join((out.stdout + out.stderr).strip().splitlines()[-5:])
        raise RuntimeError(f"memory probe exited {out.returncode}: {tail}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def _memory_probe(warm_toml, toml) -> dict:
    """Run ``warm_toml`` (kernels loaded), then ``toml`` under tracemalloc, in this process."""
    import warnings

    from mwsim.runner import run_scenario
    from mwsim.scenes.schema import load

    warnings.simplefilter("ignore")
    run_scenario(load(warm_toml), trajectory="")
    scenario = load(toml)
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    tracemalloc.start()
    try:
        outcome = run_scenario(scenario, trajectory="")
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    rss1 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    N = int(outcome.result.positions.shape[0])
    return {"N": N, "traced_bytes_per_bubble": peak / N,
            "rss_growth_bytes_per_bubble": (rss1 - rss0) / N,
            "converged": bool(outcome.result.converged), "steps": int(outcome.result.iterations)}


def _stats(values) -> dict:
    """Median, mean, standard error of the mean (None for one value) and the values."""
    v = np.asarray([x for x in values if x is not None], dtype=float)
    if v.size == 0:
        return {"n": 0, "median": None, "mean": None, "se": None}
    se = float(v.std(ddof=1) / np.sqrt(v.size)) if v.size > 1 else None
    return {"n": int(v.size), "median": float(np.median(v)), "mean": float(v.mean()),
            "se": se}


def summarize(rows) -> dict:
    """Per "N/threads/code": stats (:func:`_stats`) of seconds (time to solution),
    us_per_particle_step and steps over the starts; for mwsim's codes also of the per-start
    ratios to LAMMPS's FIRE on the same start and threads (``ratio_seconds``,
    ``ratio_per_step``)."""
    by = {}
    for r in rows:
        by.setdefault((r["N"], r["threads"], r["code"]), []).append(r)
    lam = {(r["N"], r["threads"], r["seed"]): r for r in rows if r["code"] == LAMMPS}
    out = {}
    for (N, th, code), rs in by.items():
        ent = {"N": N, "threads": th, "code": code,
               "converged": sum(bool(r["converged"]) for r in rs),
               "seconds": _stats(r["seconds"] for r in rs),
               "us_per_particle_step": _stats(r["us_per_particle_step"] for r in rs),
               "steps": _stats(r["steps"] for r in rs)}
        if code != LAMMPS:
            pairs = [(r, lam[(N, th, r["seed"])]) for r in rs if (N, th, r["seed"]) in lam]
            ent["ratio_seconds"] = _stats(a["seconds"] / b["seconds"] for a, b in pairs)
            ent["ratio_per_step"] = _stats(a["us_per_particle_step"] / b["us_per_particle_step"]
                                           for a, b in pairs)
        out[f"{N}/{th}/{code}"] = ent
    return out


def _verdict(value, limit, what):
    if value is None:
        return {"status": "not measured", "value": None, "limit": limit, "what": what}
    return {"status": "met" if value <= limit else "not met", "value": value, "limit": limit,
            "what": what}


def targets(summary: dict, memory: list, sizes, threads) -> list:
    """The speed targets of docs/performance.md judged from the section's own numbers, one
    entry per (target, threads): status "met" / "not met" / "not measured", the value and
    the limit. Judged at TARGET_N when it was measured, else at the largest size (and
    said so in ``what``)."""
    N = TARGET_N if TARGET_N in sizes else max(sizes)
    at = "" if N == TARGET_N else f" (at N = {N}, not the target's {TARGET_N})"
    out = []
    for th in threads:
        def get(code, key):
            e = summary.get(f"{N}/{th}/{code}")
            return None if e is None or key not in e else e[key]["median"]

        tag = f"{th} thread{'s' if th > 1 else ''}"
        out.append(dict(_verdict(get("mwsim-harmonic-fire", "ratio_per_step"),
                                 TARGET_PAIR_PER_STEP,
                                 f"pairwise FIRE per particle-step / LAMMPS's, median, {tag}{at}"),
                        target="pairwise FIRE per step", threads=th))
        best = [v for v in (get("mwsim-harmonic-fire", "ratio_seconds"),
                            get("mwsim-harmonic-lbfgs", "ratio_seconds")) if v is not None]
        out.append(dict(_verdict(min(best) if best else None, TARGET_PAIR_SOLUTION,
                                 f"pairwise time to solution (best method) / LAMMPS FIRE's, "
                                 f"median, {tag}{at}"),
                        target="pairwise time to solution", threads=th))
        e = summary.get(f"{N}/{th}/mwsim-morse-witten")
        v = _verdict(get("mwsim-morse-witten", "ratio_seconds"), TARGET_MW_SOLUTION,
                     f"Morse-Witten time to solution / LAMMPS FIRE's, median over "
                     f"{e['ratio_seconds']['n'] if e else 0} starts, {tag}{at}")
        if e and e["ratio_seconds"]["n"] < TARGET_STARTS and v["status"] != "not measured":
            v["what"] += f"; fewer than the {TARGET_STARTS} starts the target asks for"
            v["status"] = "not measured"
        out.append(dict(v, target="Morse-Witten time to solution", threads=th))
    mem = ([m for m in memory if m.get("N") == N] or memory[-1:] or [None])[0]
    where = f", N = {mem['N']}" if mem else ""
    out.append(dict(_verdict(mem["traced_bytes_per_bubble"] if mem else None, TARGET_MW_BYTES,
                             f"Morse-Witten bytes per bubble at the relaxation's peak "
                             f"(tracemalloc){where}"),
                    target="Morse-Witten memory", threads=None))
    return out


def peers_section(sizes=(1024,), seeds=(0, 1), threads=(1,), workdir=None, methods=METHODS,
                  progress=None) -> dict:
    """Run the protocol of the module docstring; a JSON-ready dict: ``rows`` (one per start,
    threads and code, raw), ``summary`` (:func:`summarize`), ``energy_checks``,
    ``memory``, ``targets`` (:func:`targets`), ``lammps`` (version, OPENMP) or
    ``lammps_skipped`` (the reason). The scenario files, data files and LAMMPS inputs go to
    ``workdir`` (kept, and named in the result as ``workdir``), or to a temporary folder
    removed at the end."""
    import tempfile

    if workdir is not None:
        return _peers(sizes, seeds, threads, Path(workdir), methods, progress)
    with tempfile.TemporaryDirectory(prefix="mwsim-bench-peers-") as tmp:
        out = _peers(sizes, seeds, threads, Path(tmp), methods, progress)
    del out["workdir"]
    return out


def _peers(sizes, seeds, threads, work, methods, progress) -> dict:
    from mwsim.bench.lammps import LammpsUnavailable, find_lammps

    sizes = [int(n) for n in sizes]
    seeds = [int(s) for s in seeds]
    threads = [int(t) for t in threads]
    if not sizes or not seeds or not threads or min(threads) < 1 or min(sizes) < 2:
        raise ValueError(f"peers: sizes ≥ 2, seeds and threads ≥ 1 are needed, got "
                         f"{sizes}, {seeds}, {threads}")
    try:
        install, skipped = find_lammps(), None
    except LammpsUnavailable as exc:
        install, skipped = None, str(exc)
    lam_threads = [t for t in threads if install and (t == 1 or install.has_openmp)]
    out = {"workdir": str(work), "sizes": sizes, "seeds": seeds, "threads": threads,
           "methods": list(methods), "rows": [], "energy_checks": [], "memory": []}
    if install:
        out["lammps"] = {"version": install.version, "openmp": install.has_openmp}
        if len(lam_threads) < len(threads):
            out["lammps_threads_skipped"] = "this LAMMPS has no OPENMP package"
    else:
        out["lammps_skipped"] = skipped
    warm = write_scenarios(work / "warm-up", WARM_UP_N, WARM_UP_SEED, methods)
    for th in threads:
        for m in methods:
            run_mwsim(warm[m], th)
        if th in lam_threads:
            _lammps_row(install, warm[methods[0]], work / "warm-up" / "lammps", th)
    for N in sizes:
        for seed in seeds:
            files = write_scenarios(work / f"N{N}", N, seed, methods)
            L = scenario_packing(files[methods[0]])[2]
            for th in threads:
                order = [LAMMPS, *methods] if seed % 2 == 0 else [*methods, LAMMPS]
                relaxed = None
                for code in order:
                    if code == LAMMPS:
                        if th not in lam_threads:
                            continue
                        row = _lammps_row(install, files[methods[0]],
                                          work / f"N{N}" / f"lammps-s{seed}-t{th}", th)
                    else:
                        row, pos, rad = _mwsim_row(code, files[code], th, L)
                        if code == "harmonic-fire":
                            relaxed = (pos, rad)
                    row.update(seed=seed)
                    out["rows"].append(row)
                if install and relaxed is not None and th == threads[0]:
                    chk = energy_check(install, *relaxed, L,
                                       work / f"N{N}" / f"lammps-s{seed}-energy")
                    out["energy_checks"].append(dict(chk, N=N, seed=seed))
                if progress:
                    progress(f"peers N={N} seed={seed} threads={th}")
        if "morse-witten" in methods:
            files = write_scenarios(work / f"N{N}", N, seeds[0], methods)
            out["memory"].append(memory_peak(warm["morse-witten"], files["morse-witten"]))
    out["summary"] = summarize(out["rows"])
    out["targets"] = targets(out["summary"], out["memory"], sizes, threads)
    out["load_average"] = list(os.getloadavg()) if hasattr(os, "getloadavg") else []
    return out


def main(argv=None) -> int:
    """``python -m mwsim.bench.peers memory WARM.toml FILE.toml``: one JSON line."""
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 3 or argv[0] != "memory":
        print("usage: python -m mwsim.bench.peers memory WARM.toml FILE.toml", file=sys.stderr)
        return 2
    print(json.dumps(_memory_probe(argv[1], argv[2])))
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
