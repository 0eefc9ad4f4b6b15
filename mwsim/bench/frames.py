"""The frames section of ``mwsim bench``: what trajectory frames cost on the user's path.

Each method of the section against LAMMPS (mwsim.bench.peers: the bidisperse harmonic
yardstick start, harmonic FIRE, harmonic L-BFGS, Morse-Witten after the two-body stage,
each to max |F| < 1e-10 γR0) runs through ``mwsim run FILE --json --quiet`` in a process
of its own, once without a trajectory and once with ``-o`` and the scenario's default
frames (``[output] every = "auto"``, docs/scenarios.md), in alternating order from one
start to the next (a drift of the machine's load favours neither). Figures per start:

* ``overhead``: the run's own wall time (``wall_s`` of the JSON: set-up, relaxation,
  frames) with frames over that without, minus 1;
* ``frames`` and ``megabytes``: the frames written and the file's size;
* ``same_run``: both runs took the same steps to the same final positions, bit for bit
  (frames observe the run, they do not change it).

Per method and size: the median overhead ± its standard error (1.2533 s/√n) over the
starts. The target: at most FRAMES_TARGET (a few per cent) for every method.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np

from mwsim.bench.compression import stats
from mwsim.bench.peers import METHODS, run_mwsim, write_scenarios
from mwsim.errors import InputError

#: the frames' share of a run that the target allows
FRAMES_TARGET = 0.05


def run_once(toml, threads: int, trajectory: str | None) -> dict:
    """``mwsim run`` of ``toml`` in its own process (:func:`mwsim.bench.peers.run_mwsim`),
    with ``-o trajectory`` or none."""
    return run_mwsim(toml, threads, args=("-o", trajectory, "--force") if trajectory else ())


def one_start(method: str, toml, seed: int, threads: int, work: Path) -> dict:
    """The row of one method and start: both runs, in the order the seed's parity gives."""
    from mwsim.io.h5md import read_static

    traj = work / f"{Path(toml).stem}.h5"
    order = (None, traj) if seed % 2 == 0 else (traj, None)
    runs = {bool(t): run_once(toml, threads, t) for t in order}
    with_frames, without = runs[True], runs[False]
    return {"method": method, "seed": int(seed), "threads": int(threads),
            "wall_s_frames": with_frames["wall_s"], "wall_s_none": without["wall_s"],
            "overhead": with_frames["wall_s"] / without["wall_s"] - 1.0,
            "steps": with_frames["steps"],
            "frames": int(read_static(str(traj))["frames"]),
            "megabytes": os.path.getsize(traj) / 1e6,
            "same_run": bool(with_frames["steps"] == without["steps"]
                             and np.array_equal(with_frames["positions"],
                                                without["positions"]))}


def frames_section(sizes=(4096,), seeds=(0, 1), threads: int = 1, workdir=None,
                   methods=METHODS, progress=None) -> dict:
    """The section's dict: ``rows`` (one per size, method and start: :func:`one_start`
    with ``N``), ``summary`` (per size and method: overhead, frames and megabytes as
    :func:`mwsim.bench.compression.stats`, the starts whose two runs were the same run),
    ``target`` and ``met`` (every method's median overhead within it), the set-up."""
    import tempfile

    if not sizes or min(sizes) < 2 or not seeds or threads < 1:
        raise InputError(f"frames section: sizes ≥ 2, one seed or more and threads ≥ 1, "
                         f"got {sizes}, {seeds}, {threads}")
    t0 = time.perf_counter()
    rows = []
    with tempfile.TemporaryDirectory(prefix="mwsim-bench-frames-") as tmp:
        work = Path(workdir or tmp)
        warm = write_scenarios(work / "warm", 64, 12345, methods)
        for m in methods:                           # numba's cache warm for every method
            run_once(warm[m], threads, work / "warm" / f"{m}.h5")
        for N in sizes:
            for seed in seeds:
                tomls = write_scenarios(work / f"N{N}-s{seed}", N, seed, methods)
                for m in methods:
                    rows.append({"N": int(N), **one_start(m, tomls[m], seed, threads,
                                                          work / f"N{N}-s{seed}")})
                if progress is not None:
                    progress(f"frames N={N} seed={seed}")
    summary = []
    for N in sizes:
        for m in methods:
            rs = [r for r in rows if r["N"] == N and r["method"] == m]
            summary.append({"N": int(N), "method": m, "starts": len(rs),
                            "overhead": stats([r["overhead"] for r in rs]),
                            "frames": stats([r["frames"] for r in rs]),
                            "megabytes": stats([r["megabytes"] for r in rs]),
                            "same_run": sum(r["same_run"] for r in rs)})
    met = all(s["overhead"]["median"] <= FRAMES_TARGET for s in summary)
    return {"sizes": [int(n) for n in sizes], "seeds": [int(s) for s in seeds],
            "threads": int(threads), "methods": list(methods), "rows": rows,
            "summary": summary, "target": FRAMES_TARGET, "met": bool(met),
            "seconds": time.perf_counter() - t0}


def markdown(sec: dict) -> str:
    """The section's text in the report: the overhead per method and size, how it is
    measured, every start."""
    def med(st, fmt=".3g"):
        se = "" if st["median_se"] is None else f" ± {st['median_se']:{fmt}}"
        return f"{st['median']:{fmt}}{se}"

    lines = ["| N | method | starts | overhead: median ± se | frames | MB | same run | "
             f"≤ {sec['target']:.0%} |", "|" + "---|" * 8]
    for s in sec["summary"]:
        ok = "yes" if s["overhead"]["median"] <= sec["target"] else "no"
        lines.append(f"| {s['N']} | {s['method']} | {s['starts']} | "
                     f"{s['overhead']['median']:+.1%}"
                     + ("" if s["overhead"]["median_se"] is None
                        else f" ± {s['overhead']['median_se']:.1%}")
                     + f" | {med(s['frames'], '.0f')} | {med(s['megabytes'])} | "
                     f"{s['same_run']}/{s['starts']} | {ok} |")
    lines.append(
        "\nEach method of the section against LAMMPS on the yardstick start, through "
        "`mwsim run FILE --json --quiet` in a process of its own, once without a "
        "trajectory and once with `-o` and the default frames (`[output] every = "
        "\"auto\"`: a frame once the time since the last is 99 times what writing it "
        f"took), in alternating order; {sec['threads']} numba thread(s), numba's cache "
        "warm. Overhead: the run's own wall time with frames over that without, minus 1; "
        "medians over the starts ± 1.2533 s/√n. Same run: both runs took the same steps "
        "to the same positions, bit for bit.")
    lines += ["\nEvery start:\n", "| N | method | seed | wall s, frames | wall s, none | "
              "overhead | steps | frames | MB | same run |", "|" + "---|" * 10]
    for r in sec["rows"]:
        lines.append(f"| {r['N']} | {r['method']} | {r['seed']} | {r['wall_s_frames']:.3g} | "
                     f"{r['wall_s_none']:.3g} | {r['overhead']:+.1%} | {r['steps']} | "
                     f"{r['frames']} | {r['megabytes']:.3g} | {r['same_run']} |")
    return "\n".join(lines)
