"""The extended_cost section of ``mwsim bench``: the extended law's cost per step against MW.

The scenes are those of the shipped scenarios: the train of scenarios/capillary_train.toml
(12 bubbles in a square capillary tilted by 10°, W_C/2R0 = 0.91, Bo = 0.06, closed above;
Newton) and the packing of scenarios/random_packing.toml (polydispersity 0.1, gas fraction
0.72, generated and compressed by its harmonic stage; L-BFGS) at N bubbles and seed s. Each
start's scene is built once (:func:`mwsim.scenes.scenario.build_scene`, as ``mwsim run``
does) and relaxed under ``morse-witten`` and under ``mw-extended`` by ``mwsim.relax`` with
the scenario's method and force tolerance, the two laws in alternating order from one start
to the next (a drift of the machine's load favours neither); numba is compiled beforehand.
Figures per run: wall seconds, outer steps (``RelaxResult.iterations``) and the cost per
step: the wall seconds less those of the same call with ``max_steps = 0`` (the set-up: the
force field, one evaluation, the result and its validity report), per step; per start the
ratio of
the extended law's cost per step to Morse-Witten's; per scene its median ± standard error
(1.2533 s/√n) over the starts. The train has no seed: its starts are repeats of one run.
The target: at most EXTENDED_COST_TARGET on every scene.
"""

from __future__ import annotations

import time

from mwsim.bench.compression import stats
from mwsim.errors import InputError

#: the largest ratio of the extended law's cost per step to Morse-Witten's the target allows
EXTENDED_COST_TARGET = 1.5
#: the two laws compared
LAWS = ("morse-witten", "mw-extended")

#: the scenes, as the shipped scenario files give them (the packing's count and seed are
#: set per run)
TRAIN_TOML = """\
[scene]
kind = "capillary_train"
[bubbles]
count = 12
radius = 1.0
[capillary]
confinement = 0.91
tilt_deg = 10.0
end_cap = true
[gravity]
bond = 0.06
[model]
name = "morse-witten"
[solver]
method = "newton"
force_tol = 1e-10
"""
PACKING_TOML = """\
[scene]
kind = "periodic"
[bubbles]
count = {count}
radius = 1.0
polydispersity = 0.1
[packing]
gas_fraction = 0.72
seed = {seed}
[model]
name = "morse-witten"
[solver]
method = "lbfgs"
force_tol = 1e-10
"""


def scenario_of(scene: str, N: int, seed: int):
    """The validated scenario of ``scene`` ("train" or "packing", at N bubbles and seed)."""
    from mwsim.scenes.schema import loads

    text = TRAIN_TOML if scene == "train" else PACKING_TOML.format(count=int(N), seed=int(seed))
    return loads(text, source=f"<bench {scene}>")


def timed_relax(scene, model: str, solver: dict) -> dict:
    """``mwsim.relax(scene, model, method=…, force_tol=…)`` with the scenario's solver,
    timed, and the same call with ``max_steps = 0`` (the set-up: the force field, one
    evaluation, the result and its validity report): {"model", "method", "seconds",
    "setup_seconds", "steps", "per_step_ms" (the run less its set-up, per step),
    "converged"}."""
    from mwsim.engine.relax import relax

    t0 = time.perf_counter()
    relax(scene, model, method=solver["method"], max_steps=0, warn=False)
    setup = time.perf_counter() - t0
    t0 = time.perf_counter()
    r = relax(scene, model, method=solver["method"], force_tol=solver["force_tol"],
              warn=False)
    seconds = time.perf_counter() - t0
    steps = max(int(r.iterations), 1)
    return {"model": model, "method": r.method, "seconds": seconds, "setup_seconds": setup,
            "steps": int(r.iterations), "per_step_ms": 1e3 * max(seconds - setup, 0.0) / steps,
            "converged": bool(r.converged)}


def one_start(scene_name: str, N: int, seed: int) -> dict:
    """Both laws on one start (the order by the seed's parity): the row of that start."""
    from mwsim.scenes.scenario import build_scene

    sc = scenario_of(scene_name, N, seed)
    scene = build_scene(sc)
    order = LAWS if seed % 2 == 0 else LAWS[::-1]
    runs = {m: timed_relax(scene, m, sc.config["solver"]) for m in order}
    mw, ext = runs["morse-witten"], runs["mw-extended"]
    return {"scene": scene_name, "N": int(scene.n_bubbles), "seed": int(seed),
            "method": ext["method"], "mw": mw, "extended": ext,
            "ratio": ext["per_step_ms"] / mw["per_step_ms"]}


def _warm_up():
    """Compile both laws' kernels: each scene kind relaxed in full, small (not timed)."""
    from mwsim.scenes.scenario import build_scene

    for name, N in (("train", 12), ("packing", 64)):
        sc = scenario_of(name, N, 12345)
        scene = build_scene(sc)
        for m in LAWS:
            timed_relax(scene, m, sc.config["solver"])


def extended_cost_section(packing_sizes=(256, 1000), seeds=(0, 1, 2), threads: int = 1,
                          progress=None) -> dict:
    """The section's dict: ``rows`` (the train, then a packing per size, each over
    ``seeds``: :func:`one_start`, on ``threads`` numba threads), ``summary`` (per scene:
    the cost per step of each law and their ratio, :func:`mwsim.bench.compression.stats`;
    the converged runs), ``target`` and ``met`` (every scene's median ratio within it),
    the set-up."""
    import numba

    sizes = tuple(int(n) for n in packing_sizes)
    seeds = tuple(int(s) for s in seeds)
    if not seeds or (sizes and min(sizes) < 8) or int(threads) < 1:
        raise InputError(f"extended_cost section: one seed or more, packing sizes ≥ 8 and "
                         f"threads ≥ 1, got {sizes}, {seeds}, {threads}")
    t0 = time.perf_counter()
    T = min(int(threads), int(numba.config.NUMBA_NUM_THREADS))
    before = numba.get_num_threads()
    numba.set_num_threads(T)
    rows = []
    try:
        _warm_up()
        for name, N in (("train", 12),) + tuple(("packing", n) for n in sizes):
            for seed in seeds:
                rows.append(one_start(name, N, seed))
            if progress is not None:
                progress(f"extended_cost {name} N={N}")
    finally:
        numba.set_num_threads(before)
    summary = []
    for name, N in (("train", 12),) + tuple(("packing", n) for n in sizes):
        rs = [r for r in rows if r["scene"] == name and r["N"] == N]
        summary.append({"scene": name, "N": N, "method": rs[0]["method"], "starts": len(rs),
                        "mw_per_step_ms": stats([r["mw"]["per_step_ms"] for r in rs]),
                        "extended_per_step_ms": stats([r["extended"]["per_step_ms"]
                                                       for r in rs]),
                        "ratio": stats([r["ratio"] for r in rs]),
                        "converged": sum(r["mw"]["converged"] and r["extended"]["converged"]
                                         for r in rs)})
    met = all(s["ratio"]["median"] <= EXTENDED_COST_TARGET for s in summary)
    return {"packing_sizes": list(sizes), "seeds": list(seeds), "threads": T,
            "laws": list(LAWS),
            "rows": rows, "summary": summary, "target": EXTENDED_COST_TARGET,
            "met": bool(met), "seconds": time.perf_counter() - t0}


def markdown(sec: dict) -> str:
    """The section's text in the report: the ratio per scene, how it is measured, every
    start."""
    def med(st, fmt=".3g"):
        se = "" if st["median_se"] is None else f" ± {st['median_se']:{fmt}}"
        return f"{st['median']:{fmt}}{se}"

    lines = ["| scene | N | method | starts | MW ms / step | mw-extended ms / step | "
             f"ratio: median ± se | converged | ≤ {sec['target']:g}× |", "|" + "---|" * 9]
    for s in sec["summary"]:
        ok = "yes" if s["ratio"]["median"] <= sec["target"] else "no"
        lines.append(f"| {s['scene']} | {s['N']} | {s['method']} | {s['starts']} | "
                     f"{med(s['mw_per_step_ms'])} | {med(s['extended_per_step_ms'])} | "
                     f"{med(s['ratio'])} | {s['converged']}/{s['starts']} | {ok} |")
    lines.append(
        "\nThe scenes of the shipped scenarios (scenarios/capillary_train.toml: 12 bubbles, "
        "W_C/2R0 = 0.91, tilt 10°, Bo = 0.06, Newton; scenarios/random_packing.toml at N "
        "bubbles and seed s: φ = 0.72, polydispersity 0.1, L-BFGS), each built once and "
        "relaxed under `morse-witten` and `mw-extended` by `mwsim.relax` (the code `mwsim "
        "run` executes) with the scenario's method to max |F| < 1e-10 γR0, the two laws in "
        "alternating order; "
        f"{sec['threads']} numba thread(s), compilation excluded. Cost per step: the wall "
        "seconds less those of the same call with `max_steps = 0` (set-up: the force field, "
        "one evaluation, the result and its validity report), over the outer steps; "
        "ratio: mw-extended's over Morse-Witten's on the same start; medians over the starts "
        "± 1.2533 s/√n. The train has no seed: its starts repeat one run.")
    lines += ["\nEvery start (s: the run; set-up: the same call with `max_steps = 0`):\n",
              "| scene | N | seed | MW steps | MW s | MW set-up s | mw-extended steps | "
              "mw-extended s | mw-extended set-up s | ratio |", "|" + "---|" * 10]
    for r in sec["rows"]:
        mw, ext = r["mw"], r["extended"]
        lines.append(f"| {r['scene']} | {r['N']} | {r['seed']} | {mw['steps']} | "
                     f"{mw['seconds']:.3g} | {mw['setup_seconds']:.3g} | {ext['steps']} | "
                     f"{ext['seconds']:.3g} | {ext['setup_seconds']:.3g} | {r['ratio']:.3g} |")
    return "\n".join(lines)
