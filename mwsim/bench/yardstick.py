"""The pairwise yardstick: FIRE on the bidisperse harmonic packing the field benchmarks with.

Problem (docs/performance.md, "The problem"): N spheres, 50:50 radii 0.5 / 0.7 (the first N//2 small),
uniform random positions (``numpy.random.default_rng(seed)``) in a periodic cube at packing
fraction φ = Σ (4/3)πR³ / L³ = 0.70; E = ½(1 − r/σ)² for r < σ = R_i + R_j (harmonic, k = 1);
FIRE (``mwsim.engine.fire.fire_relax_pairwise``, default FireParams) to max_i |F_i| < 1e-10.

Timings exclude numba compilation: every thread count is warmed up on a small packing first.
Speed is reported as µs per particle-step = seconds / (steps · N), as mean ± standard
deviation over repeats, with the fastest repeat alongside, in wall-clock time and in process
CPU time (time.process_time: on a shared machine, the CPU time of a one-thread run is the
honest per-core figure; with two threads it also counts the threads' spin-waiting). The load
average at the end of each row is printed too.
Memory per bubble is the tracemalloc peak of a separate run of MEMORY_STEPS = 2000 steps
divided by N (every array the fast path uses is allocated by numpy, which tracemalloc sees;
none grows along a relaxation), with the growth of ru_maxrss.

API
---
``yardstick_packing(N, seed=0, phi=0.70) -> (positions, radii, box)``  the random start.
``relax_yardstick(N, seed=0, threads=1, force_tol=1e-10, params=None) -> YardstickRelaxed``
    ``.positions, .radii, .box, .result`` (FireResult), ``.seconds``; the start of its
    Morse-Witten re-relaxation (mwsim.bench.engine_mw).
``relaxed_yardstick(N, seed=0)`` the same, one thread, computed once per process;
``tiled_yardstick(N, tiles, seed=0) -> (positions, radii, box)`` tiles³ copies of it.
``run_yardstick(sizes=(1000, 4096, 16384), threads=(1, 2), repeats=3, seed=0) -> list[dict]``
``format_table(rows) -> str`` (markdown).
Command line: ``python -m mwsim.bench.yardstick [--sizes 1000,4096,16384] [--threads 1,2]
[--repeats 3] [--seed 0]``.
"""

from __future__ import annotations

import argparse
import os
import platform
import resource
import sys
import time
import tracemalloc
from dataclasses import dataclass

import numpy as np

from mwsim.errors import InputError

SMALL, LARGE = 0.5, 0.7
PHI = 0.70


@dataclass
class YardstickRelaxed:
    """A relaxed yardstick: positions (wrapped into the box) and radii (0.5, 0.7; the
    lengths' unit), the periodic box, the FireResult, and the relaxation's wall and
    process CPU seconds."""

    positions: np.ndarray
    radii: np.ndarray
    box: object
    result: object
    seconds: float
    cpu_seconds: float = float("nan")


def yardstick_packing(N: int, seed: int = 0, phi: float = PHI):
    """Random start: radii 0.5 (first N//2) and 0.7, uniform positions in a cube at φ."""
    from mwsim.geometry import Box

    N = int(N)
    if N < 2:
        raise InputError(f"yardstick N must be ≥ 2, got {N}")
    if not 0 < phi < 1.5:
        raise InputError(f"yardstick packing fraction phi must lie in (0, 1.5), got {phi}")
    radii = np.where(np.arange(N) < N // 2, SMALL, LARGE).astype(np.float64)
    L = (np.sum(4.0 / 3.0 * np.pi * radii**3) / phi) ** (1.0 / 3.0)
    rng = np.random.default_rng(seed)
    positions = rng.uniform(0.0, L, size=(N, 3))
    return positions, radii, Box.periodic_cube(L)


def relax_yardstick(N: int, seed: int = 0, threads: int = 1, force_tol: float = 1e-10,
                    params=None, max_steps: int = 1_000_000) -> YardstickRelaxed:
    """Relax the yardstick packing with the fused pairwise FIRE; positions wrapped into the box."""
    from mwsim.engine.fused_pairwise import fire_relax_pairwise

    pos, rad, box = yardstick_packing(N, seed)
    c0 = time.process_time()
    t0 = time.perf_counter()
    res = fire_relax_pairwise(pos, rad, box, "harmonic", force_tol=force_tol, params=params,
                              threads=threads, max_steps=max_steps)
    seconds = time.perf_counter() - t0
    cpu = time.process_time() - c0
    return YardstickRelaxed(box.wrap(res.positions), rad, box, res, seconds, cpu)


#: relaxed packings of this process by (N, seed), one-thread runs only (deterministic):
#: the report's Morse-Witten scaling rows start from the packings its yardstick rows relaxed
_RELAXED: dict = {}
#: steps of the (separate) tracemalloc run that measures memory: the fused FIRE's arrays
#: are allocated at the start and at each list build, none grows along a relaxation
MEMORY_STEPS = 2000


def relaxed_yardstick(N: int, seed: int = 0) -> YardstickRelaxed:
    """``relax_yardstick(N, seed)`` (one thread), computed once per process."""
    key = (int(N), int(seed))
    if key not in _RELAXED:
        _RELAXED[key] = relax_yardstick(N, seed)
    return _RELAXED[key]


def tiled_yardstick(N: int, tiles: int, seed: int = 0):
    """(positions, radii, box) of tiles³ copies of the relaxed N-packing side by side in a
    periodic cube tiles times as wide: every bubble has the same neighbours as in the
    original periodic packing, so it is exactly as relaxed, with tiles³ N bubbles."""
    from mwsim.geometry import Box

    if not (isinstance(tiles, (int, np.integer)) and tiles >= 1):
        raise InputError(f"tiles must be an integer ≥ 1, got {tiles!r}")
    base = relaxed_yardstick(N, seed)
    L = float(base.box.lengths[0])
    shifts = np.array([(i, j, k) for i in range(tiles) for j in range(tiles)
                       for k in range(tiles)], dtype=np.float64) * L
    pos = (base.positions[None, :, :] + shifts[:, None, :]).reshape(-1, 3)
    radii = np.tile(base.radii, tiles ** 3)
    return pos, radii, Box.periodic_cube(tiles * L)


def _warm_up(threads):
    for th in threads:
        relax_yardstick(256, seed=12345, threads=th)


def _memory_per_bubble(N, seed, threads):
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    tracemalloc.start()
    try:
        relax_yardstick(N, seed, threads, max_steps=MEMORY_STEPS)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    rss1 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak / N, (rss1 - rss0) * 1024 / N


def run_yardstick(sizes=(1000, 4096, 16384), threads=(1, 2), repeats: int = 3, seed: int = 0,
                  verbose: bool = False) -> list[dict]:
    """Time the yardstick; one row per (N, threads): FIRE steps, wall seconds and µs per
    particle-step (mean ± sd over ``repeats``, best), CPU µs, list builds, the final energy
    Σ ½(1 − r/σ)², memory in bytes per bubble. Compilation excluded (warm-up first)."""
    _warm_up(threads)
    rows = []
    for N in sizes:
        for th in threads:
            per = []
            cpu_per = []
            secs = []
            steps = None
            for _ in range(repeats):
                out = relax_yardstick(N, seed, th)
                if not out.result.converged:
                    raise RuntimeError(f"yardstick N={N} threads={th} did not converge "
                                       f"(residual {out.result.residual:g})")
                steps = out.result.steps
                if th == 1:
                    _RELAXED.setdefault((int(N), int(seed)), out)
                secs.append(out.seconds)
                per.append(out.seconds / (steps * N) * 1e6)
                cpu_per.append(out.cpu_seconds / (steps * N) * 1e6)
            mem, rss = _memory_per_bubble(N, seed, th)
            row = dict(N=N, threads=th, steps=steps, seconds=float(np.mean(secs)),
                       seconds_std=float(np.std(secs, ddof=1)) if repeats > 1 else 0.0,
                       us_per_particle_step=float(np.mean(per)),
                       us_std=float(np.std(per, ddof=1)) if repeats > 1 else 0.0,
                       us_best=float(np.min(per)), repeats=repeats,
                       cpu_us=float(np.mean(cpu_per)),
                       cpu_us_std=float(np.std(cpu_per, ddof=1)) if repeats > 1 else 0.0,
                       load=os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan"),
                       n_builds=out.result.info["n_builds"], residual=out.result.residual,
                       energy=out.result.info["energy"], bytes_per_bubble=mem,
                       rss_bytes_per_bubble=rss)
            rows.append(row)
            if verbose:
                print(_row_line(row), flush=True)
    return rows


def cpu_model() -> str:
    """The CPU's model name (/proc/cpuinfo where it exists, else what platform reports)."""
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return cpu


def machine_description() -> str:
    """One line: CPU, cores, Python, numba and its threading layer, load average now."""
    cpu = cpu_model()
    import numba
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    return (f"{cpu}, {os.cpu_count()} cores, Python {platform.python_version()}, "
            f"numba {numba.__version__} (threading layer {numba.config.THREADING_LAYER}), "
            f"load average {load:.1f} at the end of the run")


def _row_line(r) -> str:
    return (f"| {r['N']} | {r['threads']} | {r['steps']} | {r['seconds']:.2f} ± "
            f"{r['seconds_std']:.2f} | {r['us_per_particle_step']:.3f} ± {r['us_std']:.3f} | "
            f"{r['us_best']:.3f} | {r['cpu_us']:.3f} ± {r['cpu_us_std']:.3f} | {r['n_builds']} | "
            f"{r['bytes_per_bubble']:.0f} | {r['rss_bytes_per_bubble']:.0f} | {r['load']:.1f} |")


def format_table(rows) -> str:
    """The rows of :func:`run_yardstick` as a markdown table (times s and µs, memory bytes)."""
    head = ("| N | threads | FIRE steps | wall s (mean ± sd) | wall µs / particle-step (mean ± sd) "
            "| best wall µs / p-step | CPU µs / p-step (mean ± sd) | list builds | traced bytes / "
            "bubble | ru_maxrss growth bytes / bubble | load avg |\n"
            "|---|---|---|---|---|---|---|---|---|---|---|")
    return "\n".join([head] + [_row_line(r) for r in rows])


def main(argv=None) -> int:
    """Command line (see the module docstring); prints the table; 0 when rows were timed."""
    ap = argparse.ArgumentParser(prog="python -m mwsim.bench.yardstick",
                                 description="FIRE on the bidisperse harmonic yardstick packing.")
    ap.add_argument("--sizes", default="1000,4096,16384", help="comma-separated N")
    ap.add_argument("--threads", default="1,2", help="comma-separated thread counts")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    try:
        sizes = [int(s) for s in args.sizes.split(",") if s]
        threads = [int(s) for s in args.threads.split(",") if s]
    except ValueError:
        raise InputError(f"--sizes/--threads must be comma-separated integers, got "
                         f"{args.sizes!r} / {args.threads!r}") from None
    if args.repeats < 1:
        raise InputError(f"--repeats must be ≥ 1, got {args.repeats}")
    print("timings exclude numba compilation (warm-up on N=256 first)")
    print(format_table([]).splitlines()[0])
    print(format_table([]).splitlines()[1])
    rows = run_yardstick(sizes, threads, args.repeats, args.seed, verbose=True)
    print()
    print(machine_description())
    return 0 if rows else 1


if __name__ == "__main__":
    sys.exit(main())
