"""The dynamics section of ``mwsim bench``: bubble-steps per second of overdamped dynamics.

A polydisperse packing (:func:`mwsim.scenes.builders.random_packing`, radii 1 + p·ξ with
p = POLYDISPERSITY, quenched by harmonic FIRE at gas fraction GAS_FRACTION) is compressed
affinely to COMPRESSED (:func:`mwsim.protocols.packing.rescaled`), so that it is out of
equilibrium under every law, and integrated in time by :func:`mwsim.dynamics.integrate`
(the code ``mwsim run`` executes on a scenario with a ``[dynamics]`` table: Durian's
mean-field drag DRAG, no pair or wall drag, the error-controlled Heun–Euler step with
local error TOLERANCE) over DURATION τ, no frames kept. Each run is timed whole (wall
clock, numba compiled beforehand). Figures per run:

* ``bubble_steps_per_second``: accepted steps × N / wall seconds;
* ``evaluations_per_second``: force evaluations (two per accepted step, one more per
  rejected one) / wall seconds;

and per law and size their median ± standard error over the starts (1.2533 s/√n). No
target: the report gives the rate against N for each law. Units: τ = η R0/γ
(docs/dynamics.md), seconds of wall clock.
"""

from __future__ import annotations

import time

import numpy as np

from mwsim.bench.compression import stats
from mwsim.errors import InputError, MwsimError

#: the packing: gas fraction of the harmonic quench, polydispersity, and the gas fraction
#: it is compressed to before the run
GAS_FRACTION = 0.70
POLYDISPERSITY = 0.1
COMPRESSED = 0.72
#: the integration: mean-field drag (γτ), local error per step (R0), duration (τ)
DRAG = 1.0
TOLERANCE = 1e-6
DURATION = 2.0
#: the laws timed
LAWS = ("harmonic", "two-body", "morse-witten", "mw-extended")
#: the size of the warm-up runs (where the cell-list kernels compile too)
WARM_UP_N = 256


def dynamics_start(N: int, seed: int):
    """The packing of ``N`` bubbles for ``seed``, quenched at GAS_FRACTION and compressed
    affinely to COMPRESSED."""
    from mwsim.protocols.packing import rescaled
    from mwsim.scenes.builders import random_packing

    return rescaled(random_packing(int(N), GAS_FRACTION, POLYDISPERSITY, seed=int(seed)),
                    COMPRESSED)


def timed_integration(scene, model: str, duration: float) -> dict:
    """``mwsim.dynamics.integrate(scene, model, drag=DRAG, duration=duration,
    tolerance=TOLERANCE)`` timed: {"model", "seconds", "cpu_seconds" (process CPU time,
    every thread), "steps", "rejected_steps",
    "evaluations", "bubble_steps_per_second", "evaluations_per_second", "residual" (γR0,
    at the end)}."""
    from mwsim.dynamics import integrate

    t0, cpu0 = time.perf_counter(), time.process_time()
    res = integrate(scene, model, drag=DRAG, duration=float(duration), tolerance=TOLERANCE,
                    every=2 ** 62, warn=False)
    seconds, cpu = time.perf_counter() - t0, time.process_time() - cpu0
    n = scene.n_bubbles
    return {"model": res.final.model, "seconds": seconds, "cpu_seconds": cpu, "steps": int(res.steps),
            "rejected_steps": int(res.rejected_steps), "evaluations": int(res.evaluations),
            "bubble_steps_per_second": res.steps * n / seconds,
            "evaluations_per_second": res.evaluations / seconds,
            "residual": float(res.residual)}


def _check(sizes, seeds, duration, threads):
    sizes = tuple(int(n) for n in sizes)
    if not sizes or min(sizes) < 8:
        raise InputError(f"dynamics sizes must be integers ≥ 8, got {sizes!r}")
    if not seeds:
        raise InputError("dynamics needs at least one start (seed)")
    duration = float(duration)
    if not (np.isfinite(duration) and duration > 0):
        raise InputError(f"dynamics duration must be a number > 0 (τ), got {duration!r}")
    if not (isinstance(threads, (int, np.integer)) and threads >= 1):
        raise InputError(f"dynamics threads must be an integer ≥ 1, got {threads!r}")
    return sizes, tuple(int(s) for s in seeds), duration


def _one_run(scene, model: str, duration: float) -> dict:
    """:func:`timed_integration`, or {"model", "error"} where the integration fails (the
    other laws and starts still run)."""
    try:
        return timed_integration(scene, model, duration)
    except MwsimError as exc:
        return {"model": model, "error": f"{type(exc).__name__}: {' '.join(str(exc).split())}"}


def _summary(N, model, runs) -> dict:
    """The median ± se of one law's runs at one size."""
    return {"N": N, "model": model, "starts": len(runs),
            "bubble_steps_per_second": stats([r["bubble_steps_per_second"] for r in runs]),
            "evaluations_per_second": stats([r["evaluations_per_second"] for r in runs]),
            "steps": stats([r["steps"] for r in runs]),
            "seconds": stats([r["seconds"] for r in runs])}


def dynamics_section(sizes=(64, 256, 1000), seeds=(0, 1, 2), duration: float = DURATION,
                     threads: int = 1, progress=None) -> dict:
    """The section (module docstring): per size, start and law of LAWS one
    integration over ``duration`` τ on ``threads`` numba threads (at most numba's
    configured count), the laws taking turns on each start. Returns {"rows", "summary",
    "threads", "laws", "duration", "drag", "tolerance", "gas_fraction", "compressed",
    "polydispersity", "load_average"}; each row {"N", "seed", **timed_integration} (or
    {"N", "seed", "model", "error"}: a failed run, left out of the summary)."""
    import numba

    from mwsim.bench.measure import load_average

    sizes, seeds, duration = _check(sizes, seeds, duration, threads)
    T = min(int(threads), int(numba.config.NUMBA_NUM_THREADS))
    before = numba.get_num_threads()
    numba.set_num_threads(T)
    try:
        warm = dynamics_start(min(WARM_UP_N, max(sizes)), 0)
        for model in LAWS:
            _one_run(warm, model, duration / 20)
        rows, summary = [], []
        for N in sizes:
            for seed in seeds:
                scene = dynamics_start(N, seed)
                for model in LAWS:
                    rows.append({"N": N, "seed": seed, **_one_run(scene, model, duration)})
                    if progress:
                        progress(f"dynamics N={N} seed={seed} {model}")
            for model in LAWS:
                runs = [r for r in rows if r["N"] == N and r["model"] == model
                        and "error" not in r]
                if runs:
                    summary.append(_summary(N, model, runs))
    finally:
        numba.set_num_threads(before)
    return {"rows": rows, "summary": summary, "threads": T, "laws": list(LAWS),
            "duration": duration, "drag": DRAG, "tolerance": TOLERANCE,
            "gas_fraction": GAS_FRACTION, "compressed": COMPRESSED,
            "polydispersity": POLYDISPERSITY, "load_average": load_average()}


def _median(st, fmt=".3g"):
    """"median ± its standard error" (the median alone for one value)."""
    if st["median_se"] is None:
        return f"{st['median']:{fmt}}"
    return f"{st['median']:{fmt}} ± {st['median_se']:{fmt}}"


def markdown(sec: dict) -> str:
    """The section's text in the report: the rate per law against N, how it is measured,
    every run."""
    lines = ["| law | N | starts | bubble-steps / s: median ± se | evaluations / s | "
             "accepted steps | wall s |", "|" + "---|" * 7]
    for s in sorted(sec["summary"], key=lambda s: (sec["laws"].index(s["model"]), s["N"])):
        lines.append(f"| {s['model']} | {s['N']} | {s['starts']} | "
                     f"{_median(s['bubble_steps_per_second'])} | "
                     f"{_median(s['evaluations_per_second'])} | "
                     f"{_median(s['steps'], '.0f')} | {_median(s['seconds'])} |")
    lines.append(
        f"\nOverdamped dynamics through `mwsim.dynamics.integrate` (the code `mwsim run` "
        f"executes on a `[dynamics]` scenario): a polydisperse packing (p = "
        f"{sec['polydispersity']:g}, quenched by harmonic FIRE at φ = "
        f"{sec['gas_fraction']:g}) compressed affinely to φ = {sec['compressed']:g} and "
        f"integrated over {sec['duration']:g} τ with drag = {sec['drag']:g} γτ (no pair or "
        f"wall drag) and the error-controlled Heun–Euler step at tolerance "
        f"{sec['tolerance']:g} R0, no frames kept; {sec['threads']} numba thread(s), "
        f"compilation excluded. Bubble-steps per second: accepted steps × N / wall "
        f"seconds; evaluations per second: force evaluations (two per accepted step, one "
        f"more per rejected one) / wall seconds; medians over the starts ± 1.2533 s/√n. "
        f"No target.")
    lines += ["\nEvery run (CPU s: the process CPU time, below the wall time where the run "
              "waited for a core):\n", "| law | N | seed | wall s | CPU s | steps | rejected | "
              "evaluations | bubble-steps / s | residual at the end (γR0) |", "|" + "---|" * 10]
    for r in sec["rows"]:
        if "error" in r:
            lines.append(f"| {r['model']} | {r['N']} | {r['seed']} | failed: {r['error']} "
                         f"| | | | | | |")
            continue
        cpu = "—" if r.get("cpu_seconds") is None else f"{r['cpu_seconds']:.3g}"
        lines.append(f"| {r['model']} | {r['N']} | {r['seed']} | {r['seconds']:.3g} | "
                     f"{cpu} | {r['steps']} | {r['rejected_steps']} | {r['evaluations']} | "
                     f"{r['bubble_steps_per_second']:.3g} | {r['residual']:.2e} |")
    return "\n".join(lines)
