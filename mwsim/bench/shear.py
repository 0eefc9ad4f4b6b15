"""The shear section of ``mwsim bench``: athermal quasi-static shear under Morse-Witten, timed.

A polydisperse packing (:func:`mwsim.scenes.builders.random_packing`, radii 1 + p·ξ with
p = POLYDISPERSITY, a uniform random start quenched by harmonic FIRE at gas fraction
GAS_FRACTION) is sheared by :func:`mwsim.protocols.shear.shear`, the code ``mwsim run``
executes on a ``[protocol] kind = "shear"`` scenario: the first state is the relaxation
at strain 0 (under Morse-Witten a full relaxation from the harmonic quench), then one
state per strain step to ``strain`` (docs/shear.md). The same packing is then sheared
under the harmonic law over the same strains (up to the last state the MW run reached).
Every run is timed whole (wall clock, numba compiled beforehand) and state by state (the
seconds since the state before and the L-BFGS iterations of its relaxation).

Figures per size (over every state after the first of every start; the first state is
given apart, since it is a relaxation from far away, not a strain step):

* ``mw_seconds_per_state``: median ± its standard error (1.2533 s/√n over the pooled
  states; successive states are correlated, so this error is a lower bound);
* ``mw_to_target``: the time of a shear from strain 0 to TARGET_STRAIN in steps of
  ``step`` — measured (the whole protocol, first state included) where every start ran
  that far, else extrapolated as first state + (TARGET_STRAIN/step) × the mean seconds
  per state, and labelled so;
* ``ratio``: per start, MW seconds / harmonic seconds over the same strain steps (first
  states excluded), median ± se.

The target: at N = TARGET_N, steps of TARGET_STEP to strain TARGET_STRAIN on at most
TARGET_THREADS numba threads (a 2-core machine), over at least MIN_STARTS starts, the
median MW shear (whole protocol) within TARGET_SECONDS. :func:`judge` says whether a size's summary meets it, and never
judges an extrapolation. Units: seconds of wall clock, strains dimensionless.
"""

from __future__ import annotations

import math
import time

import numpy as np

from mwsim.bench.compression import stats
from mwsim.errors import InputError

#: the packing: gas fraction of the harmonic quench and polydispersity p of the radii
GAS_FRACTION = 0.70
POLYDISPERSITY = 0.1
#: the laws: the many-body law timed against the harmonic law on the same packing
LAWS = ("morse-witten", "harmonic")
#: the strain step of the section (the target's)
STEP = 1e-3
#: the target: N, strain step, final strain, numba threads at most, seconds
TARGET_N = 1000
TARGET_STEP = 1e-3
TARGET_STRAIN = 1.0
TARGET_THREADS = 2
TARGET_SECONDS = 600.0
#: the starts a judgement needs (one shear is one sample of a chaotic path)
MIN_STARTS = 3
#: the size of the warm-up shear (where the cell-list kernels compile too)
WARM_UP_N = 256


def shear_start(N: int, seed: int):
    """The polydisperse harmonic-quenched packing of ``N`` bubbles for ``seed``."""
    from mwsim.scenes.builders import random_packing

    return random_packing(int(N), GAS_FRACTION, POLYDISPERSITY, seed=int(seed))


def timed_shear(scene, model: str, strain: float, step: float) -> dict:
    """``mwsim.protocols.shear.shear(scene, model, (0, strain), step)`` timed: {"model",
    "seconds" (the whole protocol), "cpu_seconds" (its process CPU time, every thread:
    on a shared machine the part of the wall time the run had a core), "first_state_seconds", "first_state_iterations",
    "shear_seconds" (the states after the first), "states", "strain_reached",
    "iterations" (after the first state), "per_state" [{"strain", "seconds",
    "iterations"}] (after the first state), "stopped" {"reason", "message"}}."""
    from mwsim.protocols.shear import shear

    per_state = []
    clock = [0.0]

    def observer(state):
        now = time.perf_counter()
        per_state.append({"strain": float(state.strain), "seconds": now - clock[0],
                          "iterations": int(state.iterations)})
        clock[0] = now

    t0, cpu0 = time.perf_counter(), time.process_time()
    clock[0] = t0
    result = shear(scene, model, strain=(0.0, float(strain)), step=float(step),
                   observer=observer)
    seconds, cpu = time.perf_counter() - t0, time.process_time() - cpu0
    first, rest = (per_state[:1], per_state[1:])
    return {"model": result.model, "seconds": seconds, "cpu_seconds": cpu,
            "first_state_seconds": first[0]["seconds"] if first else None,
            "first_state_iterations": first[0]["iterations"] if first else None,
            "shear_seconds": float(sum(s["seconds"] for s in rest)),
            "states": len(per_state),
            "strain_reached": per_state[-1]["strain"] if per_state else None,
            "iterations": int(sum(s["iterations"] for s in rest)),
            "per_state": rest,
            "stopped": {"reason": result.stopped.reason, "message": result.stopped.message}}


def reached_target(run: dict, strain: float, step: float) -> bool:
    """Whether ``run`` (a :func:`timed_shear` row) is a measured shear to TARGET_STRAIN
    in steps of TARGET_STEP: asked for that, and ended at its stop value."""
    return (math.isclose(strain, TARGET_STRAIN) and math.isclose(step, TARGET_STEP)
            and run["stopped"]["reason"] == "end")


def to_target(mw_rows, strain: float, step: float) -> dict:
    """The time of a shear to TARGET_STRAIN in steps of ``step`` from ``mw_rows`` (the MW
    :func:`timed_shear` rows of one size): {"seconds" (median over the starts), "measured",
    "how"}; measured only where every row is (:func:`reached_target`), else extrapolated
    from each row's first state and mean seconds per state."""
    if all(reached_target(r, strain, step) for r in mw_rows):
        return {"seconds": stats([r["seconds"] for r in mw_rows]), "measured": True,
                "how": f"measured: the whole shear to strain {TARGET_STRAIN:g}"}
    n_steps = int(math.ceil(TARGET_STRAIN / step - 1e-9))
    est = [r["first_state_seconds"] + n_steps * r["shear_seconds"] / len(r["per_state"])
           for r in mw_rows if r["per_state"]]
    return {"seconds": stats(est) if est else None, "measured": False,
            "how": (f"extrapolated, not measured: first state + {n_steps} × the mean "
                    f"seconds per state of a run to strain {strain:g}")}


def judge(summary: dict) -> dict:
    """The target of one size's ``summary`` (keys N, step, strain, threads, starts,
    mw_to_target): {"judged", "why", "met"}; ``met`` None where it cannot be judged
    (another N, step or thread count, fewer than MIN_STARTS starts, or a time that is
    extrapolated, not measured)."""
    why = []
    if summary["N"] != TARGET_N:
        why.append(f"N = {summary['N']}, the target is set at N = {TARGET_N}")
    if not math.isclose(summary["step"], TARGET_STEP):
        why.append(f"step {summary['step']:g}, the target is set at {TARGET_STEP:g}")
    if summary["threads"] > TARGET_THREADS:
        why.append(f"{summary['threads']} threads, the target allows {TARGET_THREADS}")
    if summary["starts"] < MIN_STARTS:
        why.append(f"{summary['starts']} start(s), the target needs ≥ {MIN_STARTS}")
    tt = summary["mw_to_target"]
    if not tt["measured"]:
        why.append(f"the time to strain {TARGET_STRAIN:g} is extrapolated (runs to strain "
                   f"{summary['strain']:g}, or stopped before), not measured")
    judged = not why
    return {"judged": judged, "why": "; ".join(why),
            "met": (tt["seconds"]["median"] <= TARGET_SECONDS) if judged else None}


def _check(sizes, seeds, strain, threads):
    sizes = tuple(int(n) for n in sizes)
    if not sizes or min(sizes) < 8:
        raise InputError(f"shear sizes must be integers ≥ 8, got {sizes!r}")
    if not seeds:
        raise InputError("shear needs at least one start (seed)")
    strain = float(strain)
    if not (math.isfinite(strain) and strain >= 2 * STEP):
        raise InputError(f"shear strain must be a number ≥ {2 * STEP:g}, got {strain!r}")
    if not (isinstance(threads, (int, np.integer)) and threads >= 1):
        raise InputError(f"shear threads must be an integer ≥ 1, got {threads!r}")
    return sizes, tuple(int(s) for s in seeds), strain


def _warm_up(N: int):
    """Compile the protocol's kernels under both laws (two strain steps of a packing of
    ``N`` bubbles)."""
    scene = shear_start(N, 0)
    for model in LAWS:
        timed_shear(scene, model, 2 * STEP, STEP)


def _size_summary(N, rows, threads, strain, step) -> dict:
    """The summary of one size's rows, with its target's judgement."""
    mw = [r["mw"] for r in rows]
    paired = [r for r in rows if r["ratio"] is not None]
    pooled = [s for r in mw for s in r["per_state"]]
    out = {"N": N, "starts": len(rows), "threads": threads, "strain": strain, "step": step,
           "mw_complete": sum(r["stopped"]["reason"] == "end" for r in mw),
           "mw_strain_reached": stats([r["strain_reached"] or 0.0 for r in mw]),
           "mw_seconds": stats([r["seconds"] for r in mw]),
           "mw_first_state_seconds": stats([r["first_state_seconds"] or 0.0 for r in mw]),
           "mw_seconds_per_state": stats([s["seconds"] for s in pooled]) if pooled else None,
           "mw_iterations_per_state": stats([s["iterations"] for s in pooled])
           if pooled else None,
           "harmonic_seconds_per_state": stats([s["seconds"] for r in rows if r["harmonic"]
                                                for s in r["harmonic"]["per_state"]])
           if paired else None,
           "ratio": stats([r["ratio"] for r in paired]) if paired else None,
           "mw_to_target": to_target(mw, strain, step)}
    out["target"] = judge(out)
    return out


def shear_section(sizes=(TARGET_N,), seeds=(0,), strain: float = TARGET_STRAIN,
                  threads: int = 1, progress=None) -> dict:
    """The section (module docstring): per size and start the MW shear from strain 0 to
    ``strain`` in steps of STEP and the harmonic one over the same strains, on
    ``threads`` numba threads (at most numba's configured count). Returns {"rows",
    "summary", "threads", "step", "strain", "gas_fraction", "polydispersity", "target",
    "load_average"}; each row {"N", "seed", "mw", "harmonic" (None when MW reached no
    strain step), "ratio"}."""
    import numba

    from mwsim.bench.measure import load_average

    sizes, seeds, strain = _check(sizes, seeds, strain, threads)
    T = min(int(threads), int(numba.config.NUMBA_NUM_THREADS))
    before = numba.get_num_threads()
    numba.set_num_threads(T)
    try:
        _warm_up(min(WARM_UP_N, max(sizes)))
        rows, summary = [], []
        for N in sizes:
            per = []
            for seed in seeds:
                scene = shear_start(N, seed)
                mw = timed_shear(scene, LAWS[0], strain, STEP)
                harm = None
                if mw["per_state"]:         # the same strains, up to MW's last state
                    harm = timed_shear(scene, LAWS[1], mw["strain_reached"], STEP)
                ratio = (mw["shear_seconds"] / harm["shear_seconds"]
                         if harm and harm["shear_seconds"] > 0 else None)
                per.append({"N": N, "seed": seed, "threads": T, "mw": mw,
                            "harmonic": harm, "ratio": ratio})
                if progress:
                    progress(f"shear N={N} seed={seed}")
            rows += per
            summary.append(_size_summary(N, per, T, strain, STEP))
    finally:
        numba.set_num_threads(before)
    return {"rows": rows, "summary": summary, "threads": T, "step": STEP, "strain": strain,
            "gas_fraction": GAS_FRACTION, "polydispersity": POLYDISPERSITY,
            "target": {"N": TARGET_N, "step": TARGET_STEP, "strain": TARGET_STRAIN,
                       "threads": TARGET_THREADS, "min_starts": MIN_STARTS,
                       "seconds": TARGET_SECONDS},
            "load_average": load_average()}


def _median(st, fmt=".3g"):
    """"median ± its standard error" ("—" for none; the median alone for one value)."""
    if st is None:
        return "—"
    if st["median_se"] is None:
        return f"{st['median']:{fmt}}"
    return f"{st['median']:{fmt}} ± {st['median_se']:{fmt}}"


def markdown(sec: dict) -> str:
    """The section's text in the report: the summary table, how it is measured, every
    run."""
    t = sec["target"]
    lines = ["| N | starts | threads | strain (reached) | MW s per state: median ± se | "
             "L-BFGS iterations per state | MW first state s | harmonic s per state | "
             "MW / harmonic | MW to strain 1, s | how | "
             f"≤ {t['seconds']:g} s |", "|" + "---|" * 12]
    for s in sec["summary"]:
        j, tt = s["target"], s["mw_to_target"]
        verdict = ({True: "yes", False: "no"}[j["met"]] if j["judged"]
                   else "not judged" if tt["measured"] else "not measured")
        lines.append(
            f"| {s['N']} | {s['starts']} | {s['threads']} | {s['strain']:g} "
            f"({s['mw_strain_reached']['min']:g}–{s['mw_strain_reached']['max']:g}) | "
            f"{_median(s['mw_seconds_per_state'])} | "
            f"{_median(s['mw_iterations_per_state'], '.0f')} | "
            f"{_median(s['mw_first_state_seconds'])} | "
            f"{_median(s['harmonic_seconds_per_state'])} | {_median(s['ratio'], '.2f')} | "
            f"{_median(tt['seconds'], '.0f')} | "
            f"{'measured' if tt['measured'] else 'extrapolated'} | {verdict} |")
    why = [f"N = {s['N']}: {s['target']['why']}" for s in sec["summary"]
           if not s["target"]["judged"]]
    lines.append(
        f"\nAthermal quasi-static simple shear through `mwsim.protocols.shear.shear` (the "
        f"code `mwsim run` executes on a `[protocol] kind = \"shear\"` scenario): a "
        f"polydisperse packing (p = {sec['polydispersity']:g}, a random start quenched by "
        f"harmonic FIRE at φ = {sec['gas_fraction']:g}) relaxed under Morse-Witten at "
        f"strain 0 (the first state, timed apart), then sheared in steps of {sec['step']:g} "
        f"to strain {sec['strain']:g}, each state relaxed by L-BFGS to 1e-10 γR0; the "
        f"harmonic law on the same packing over the same strains beside it. "
        f"{sec['threads']} numba thread(s), compilation excluded. Per-state figures pool "
        f"every state after the first over the starts (median ± 1.2533 s/√n; successive "
        f"states are correlated, so the error is a lower bound). The ratio is per start, "
        f"MW / harmonic seconds over the same strain steps. \"MW to strain 1\" is measured "
        f"only where every start ran the whole shear to strain {t['strain']:g}; otherwise "
        f"it is first state + {int(round(t['strain'] / t['step']))} × the mean seconds per "
        f"state, an extrapolation. The target: at N = {t['N']}, steps of {t['step']:g} to "
        f"strain {t['strain']:g}, ≤ {t['threads']} threads, over ≥ {t['min_starts']} starts, "
        f"the median MW shear within {t['seconds']:g} s, judged only from measured runs."
        + (" Not judged: " + "; ".join(why) + "." if why else ""))
    lines += ["\nEvery run (iterations: those of the states after the first):\n",
              "| N | seed | MW s | MW CPU s | MW first state s | MW states | MW iterations | "
              "stopped | harmonic s | harmonic iterations | MW / harmonic |",
              "|" + "---|" * 11]
    for r in sec["rows"]:
        mw, harm = r["mw"], r["harmonic"]
        reached = "—" if mw["strain_reached"] is None else f"{mw['strain_reached']:g}"
        first = "—" if mw["first_state_seconds"] is None else f"{mw['first_state_seconds']:.3g}"
        ratio = "—" if r["ratio"] is None else f"{r['ratio']:.2f}"
        harmonic = (f"{harm['seconds']:.3g} | {harm['iterations']}" if harm else "— | —")
        cpu = "—" if mw.get("cpu_seconds") is None else f"{mw['cpu_seconds']:.3g}"
        lines.append(f"| {r['N']} | {r['seed']} | {mw['seconds']:.3g} | {cpu} | {first} | "
                     f"{mw['states']} | {mw['iterations']} | {mw['stopped']['reason']} "
                     f"(strain {reached}) | {harmonic} | {ratio} |")
    lines.append("\nMW CPU s: the process CPU time of the MW run; below its wall time "
                 "where the run waited for a core.")
    early = [f"N = {r['N']}, seed {r['seed']}: {r['mw']['stopped']['message']}"
             for r in sec["rows"] if r["mw"]["stopped"]["reason"] != "end"]
    if early:
        lines.append("\nMW runs that ended before their stop strain: " + "; ".join(early)
                     + ".")
    return "\n".join(lines)
