"""Morse-Witten re-relaxation of the pairwise yardstick packing (docs/performance.md).

Protocol: the yardstick (mwsim.bench.yardstick: 50:50 radii 0.5/0.7, periodic cube at
φ = 0.70, uniform random start with numpy default_rng(seed), harmonic FIRE to 1e-10) is
relaxed first with the fused pairwise FIRE (timed: the pairwise time; on one thread, the
one-core figure the target is set on, or ``--pair-threads``). Its relaxed positions are
then relaxed again under morse-witten with ``mwsim.relax`` (radii as bubble radii, gas
fraction 0.70, force_tol 1e-10) by one of the methods: "fire"; "newton": FIRE to
max |r| = NEWTON_START = 1e-5, then Newton (dense below 3000 unknowns, Newton–Krylov
above); "lbfgs": L-BFGS on the radial residual, mwsim.engine.lbfgs; "two-body+lbfgs":
``relax(..., method="lbfgs", prerelax="two-body")``, the two-body law relaxed first by
L-BFGS to PRERELAX_TOL = 1e-3, then MW L-BFGS from there, both stages in the MW time and
the two-body steps in their own column (the protocol of the report's full MW
relaxations, docs/engine.md "Performance").

Reported: steps (FIRE or L-BFGS steps + Newton iterations), total seconds, ms per step and
µs per bubble-step (of the MW stage), the ratio MW time / pairwise time (target ≤ 5), and
memory per bubble (tracemalloc peak / N of a separate MW run of MEMORY_STEPS = 300 steps,
since tracemalloc slows the run it watches; target ≤ 2 KB). Compilation is excluded (a
warm-up on N = 256, where both neighbour lists use cells).

Command line: ``python -m mwsim.bench.engine_mw [--sizes 1000,4096] [--method lbfgs,fire,newton]
[--max-steps 200000] [--seed 0] [--seeds 0,1,2]``: with several seeds (yardstick starts) a
summary gives MW steps, seconds and the ratio as mean ± sd over them, the ratio's standard
error and median, Σ MW s / Σ pairwise s and the starts under 5 (:func:`summarize`), and with
several methods each one against the first, start by start (:func:`compare_methods`).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
import tracemalloc

import numba
import numpy as np

from mwsim.bench.measure import MW_TARGET_RATIO

#: residual at which method "newton" hands over from FIRE to Newton
NEWTON_START = 1e-5
#: size of the compile-first run: above BRUTE_BELOW, so the cell-list kernels compile too
WARM_UP_N = 256
#: steps of the (separate) tracemalloc run that measures the peak memory
MEMORY_STEPS = 300
METHODS = ("lbfgs", "fire", "newton", "two-body+lbfgs")


def _mw_scene(relaxed):
    from mwsim.engine.state import Scene
    return Scene(relaxed.positions, relaxed.radii, box=relaxed.box, r0=1.0)


def run_one(N: int, seed: int = 0, method: str = "fire", max_steps: int = 200_000,
            memory: bool = True, pair_threads: int = 1) -> dict:
    """One row: pairwise yardstick time (on ``pair_threads`` threads, one by default: the
    figure the yardstick target is set on), then the MW re-relaxation's time (on numba's
    threads) and memory. The MW start is the packing of that pairwise run. Times in s
    (wall; ``mw_cpu_seconds`` process CPU), ``ms_per_step`` and ``us_per_bubble_step`` of
    the MW stage, memory in bytes per bubble, forces f in γR."""
    from mwsim.bench.yardstick import relax_yardstick
    from mwsim.engine.relax import relax

    pw = relax_yardstick(N, seed, int(pair_threads))
    scene = _mw_scene(pw)
    c0 = time.process_time()
    t0 = time.perf_counter()
    extra = {"newton_start": NEWTON_START} if method == "newton" else {}
    outer = method
    if method == "two-body+lbfgs":
        outer, extra = "lbfgs", {"prerelax": "two-body"}
    res = relax(scene, "morse-witten", method=outer, max_steps=max_steps, warn=False, **extra)
    seconds = time.perf_counter() - t0
    cpu = time.process_time() - c0
    peak = float("nan")
    if memory:
        # a second, shorter run under tracemalloc (which slows every numpy allocation, so
        # the timed run above goes without it); the per-step arrays do not grow along a
        # relaxation, so MEMORY_STEPS steps reach the same peak
        tracemalloc.start()
        try:
            relax(scene, "morse-witten", method=outer, max_steps=min(max_steps, MEMORY_STEPS),
                  warn=False, **extra)
            peak = tracemalloc.get_traced_memory()[1]
        finally:
            tracemalloc.stop()
    steps = max(res.iterations, 1)
    # per MW step: the MW stage's own time (a two-body stage is in mw_seconds, not here)
    stage = seconds - res.info.get("prerelax", {}).get("seconds", 0.0)
    return dict(N=N, seed=seed, method=method, threads=numba.get_num_threads(),
                pair_threads=int(pair_threads),
                pair_steps=pw.result.steps, pair_seconds=pw.seconds,
                mw_steps=res.iterations, mw_converged=res.converged, mw_residual=res.residual,
                pre_steps=int(res.info.get("prerelax", {}).get("steps", 0)),
                mw_seconds=seconds, mw_cpu_seconds=cpu, ms_per_step=stage / steps * 1e3,
                us_per_bubble_step=stage / (steps * N) * 1e6,
                ratio=seconds / pw.seconds, bytes_per_bubble=peak / N,
                contacts_per_bubble=2 * len(res.contacts) / N,
                max_f=res.validity.worst, n_above=res.validity.n_above,
                inner_iterations=res.info["inner_iterations"],
                newton_iterations=res.info["newton_iterations"],
                load=os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan"))


def format_rows(rows) -> str:
    """The rows of :func:`run_one` as a markdown table (times s, ms and µs as headed)."""
    head = ("| N | seed | method | threads | pairwise threads | pairwise steps | pairwise s | "
            "two-body steps | MW steps | MW s | ms/step | µs/bubble-step | MW/pairwise | "
            "bytes/bubble | converged | max f | load |")
    sep = "|" + "---|" * 17
    lines = [head, sep]
    for r in rows:
        lines.append(f"| {r['N']} | {r.get('seed', 0)} | {r['method']} | {r['threads']} | "
                     f"{r.get('pair_threads', 1)} | {r['pair_steps']} | {r['pair_seconds']:.2f} | "
                     f"{r.get('pre_steps', 0) or '–'} | "
                     f"{r['mw_steps']} | {r['mw_seconds']:.2f} | {r['ms_per_step']:.2f} | "
                     f"{r['us_per_bubble_step']:.2f} | {r['ratio']:.2f} | "
                     f"{r['bytes_per_bubble']:.0f} | {r['mw_converged']} "
                     f"({r['mw_residual']:.1e}) | {r['max_f']:.3f} | {r['load']:.1f} |")
    return "\n".join(lines)


#: the target for MW / pairwise (the report's, one constant)
TARGET_RATIO = MW_TARGET_RATIO


def summarize(rows) -> str:
    """Per (N, method) over the seeds: MW steps, MW seconds and MW / pairwise as mean ± sd,
    then the ratio's standard error and median, the ratio of the total times
    Σ MW s / Σ pairwise s (the estimator of E[T_MW] / E[T_pair]) and how many starts are
    under TARGET_RATIO. The MW relaxation's path (which rearrangements, which local
    minimum) changes from one start to the next, and so do its steps: one start is one
    sample."""
    from mwsim.bench.measure import mean_std

    groups = _groups(rows)
    lines = ["| N | method | seeds | MW steps | MW s | MW / pairwise | standard error | median | "
             f"Σ MW / Σ pairwise | under {TARGET_RATIO:g} |", "|" + "---|" * 10]
    for (N, method), rs in groups.items():
        def pm(key, fmt):
            mean, sd = mean_std([r[key] for r in rs])
            return f"{mean:{fmt}} ± {sd:{fmt}}"
        q = np.array([r["ratio"] for r in rs], dtype=float)
        se = _standard_error(q)
        total = sum(r["mw_seconds"] for r in rs) / sum(r["pair_seconds"] for r in rs)
        lines.append(f"| {N} | {method} | {len(rs)} | {pm('mw_steps', '.0f')} | "
                     f"{pm('mw_seconds', '.1f')} | {pm('ratio', '.1f')} | {se:.2f} | "
                     f"{np.median(q):.2f} | {total:.2f} | "
                     f"{int((q < TARGET_RATIO).sum())} of {q.size} |")
    return "\n".join(lines)


def _standard_error(values) -> float:
    """Standard error of the mean of ``values`` (nan for a single value)."""
    v = np.asarray(values, dtype=float)
    return float(v.std(ddof=1) / np.sqrt(v.size)) if v.size > 1 else float("nan")


def _groups(rows) -> dict:
    """Rows by (N, method), in the order they came."""
    groups: dict = {}
    for r in rows:
        groups.setdefault((r["N"], r["method"]), []).append(r)
    return groups


def compare_methods(rows) -> str:
    """Each method against the first one at the same N, start by start over the seeds both
    ran: the mean of ln(ratio_method / ratio_first) ± its standard error (a paired
    comparison: the spread between starts, much larger than most changes, cancels), and
    the MW steps of both. Empty when no N has two methods."""
    groups = _groups(rows)
    lines = []
    for N in dict.fromkeys(n for n, _m in groups):
        methods = [m for n, m in groups if n == N]
        first = {r["seed"]: r for r in groups[(N, methods[0])]}
        for method in methods[1:]:
            other = {r["seed"]: r for r in groups[(N, method)]}
            seeds = sorted(set(first) & set(other))
            if not seeds:
                continue
            d = np.log([other[s]["ratio"] / first[s]["ratio"] for s in seeds])
            se = _standard_error(d)
            a = np.mean([first[s]["mw_steps"] for s in seeds])
            b = np.mean([other[s]["mw_steps"] for s in seeds])
            lines.append(f"| {N} | {method} against {methods[0]} | {len(seeds)} | {a:.0f} → "
                         f"{b:.0f} | {d.mean():+.3f} ± {se:.3f} |")
    if not lines:
        return ""
    return "\n".join(["| N | methods | seeds | MW steps (mean) | ln of the ratio's change, "
                      "mean ± se |", "|" + "---|" * 5] + lines)


def main(argv=None) -> int:
    """Command line (see the module docstring); prints the tables; returns 0."""
    ap = argparse.ArgumentParser(prog="python -m mwsim.bench.engine_mw", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", default="1000,4096")
    ap.add_argument("--method", default="lbfgs,fire,newton",
                    help="comma-separated: lbfgs, fire, newton, two-body+lbfgs (default the "
                         "first three)")
    ap.add_argument("--max-steps", type=int, default=200_000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--seeds", default="",
                    help="comma-separated yardstick seeds (overrides --seed); with more than "
                         "one, a summary over them follows the table (mean ± sd)")
    ap.add_argument("--threads", type=int, default=0,
                    help="numba threads for the MW kernels (default: numba's, all cores)")
    ap.add_argument("--pair-threads", type=int, default=1,
                    help="threads of the pairwise yardstick FIRE (default 1: the "
                         "one-core figure of the target; 2 compares thread for thread)")
    ap.add_argument("--no-memory", action="store_true", help="skip tracemalloc (it slows numpy)")
    a = ap.parse_args(argv)
    if a.threads > 0:
        numba.set_num_threads(min(a.threads, numba.config.NUMBA_NUM_THREADS))
    if a.pair_threads < 1:
        ap.error(f"--pair-threads must be ≥ 1, got {a.pair_threads}")
    methods = [m.strip() for m in a.method.split(",") if m.strip()]
    bad = [m for m in methods if m not in METHODS]
    if bad:
        ap.error(f"--method {','.join(bad)} not allowed; allowed: {', '.join(METHODS)}")
    try:
        seeds = [int(x) for x in a.seeds.split(",") if x.strip()] or [a.seed]
    except ValueError:
        ap.error(f"--seeds must be comma-separated integers, got {a.seeds!r}")
    for m in methods:
        # compile everything first, the cell-list paths too (N ≥ BRUTE_BELOW = 128; at
        # N = 64 both neighbour lists are brute force, and the first timed row would
        # hold the cell list's compilation)
        run_one(WARM_UP_N, seeds[0], m, memory=False, pair_threads=a.pair_threads)
    rows = []
    for N in (int(x) for x in a.sizes.split(",")):
        for seed in seeds:
            for m in methods:
                rows.append(run_one(N, seed, m, a.max_steps, memory=not a.no_memory,
                                    pair_threads=a.pair_threads))
                print(format_rows(rows[-1:]).splitlines()[-1], flush=True)
    print(format_rows(rows))
    if len(seeds) > 1:
        print()
        print(summarize(rows))
        paired = compare_methods(rows)
        if paired:
            print()
            print(paired)
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
