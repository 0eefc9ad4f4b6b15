"""The timed sections of ``mwsim bench``: speed against error, scaling, the yardstick, MW target.

Each section function returns a JSON-ready dict (or list of rows) of measurements;
:mod:`mwsim.bench.report` runs them, :mod:`mwsim.bench.markdown` and
:mod:`mwsim.bench.plots` present them. Units: lengths R0, forces γR0 (γ = 1), times in
seconds of wall clock (``time.perf_counter``), memory in bytes (tracemalloc peak).

Every speed figure is the mean ± sample standard deviation of ``repeats`` runs, with numba
compilation excluded (each kernel is warmed up first); every section records the load
average when it ended, since the machine may be shared.

* :func:`speed_error`: the capillary unit cell (one bubble, periodic along z, touching its
  own image) and a short periodic train, started off-centre, relaxed under Morse-Witten at
  force_tol 1e-2 … 1e-12; error of f_B, f_C and L_B against the Bo → 0 closed form
  (eqs. XBF2/XCf3/XBF4, mwsim.theory.capillary) against wall time.
* :func:`scaling`: the yardstick packing (mwsim.bench.yardstick) under the pairwise
  (harmonic) FIRE and, from its relaxed state, under Morse-Witten: time per step over a
  fixed number of steps, total relaxation time where run to convergence, peak memory per
  bubble, and the growth exponent b of t ∝ N^b (least squares on log t against log N).
* :func:`yardstick`: :func:`mwsim.bench.yardstick.run_yardstick` rows (the fused kernel).
* :func:`mw_target`: the Morse-Witten benchmark of docs/performance.md ("The
  targets") at the yardstick sizes over several starts: the MW re-relaxation of each
  relaxed yardstick (MW_FULL) against the pairwise yardstick's time, on one thread (the
  target's convention, MW_TARGET_RATIO) and thread for thread.

The headline, ``mwsim run`` on scenario files against LAMMPS, is :mod:`mwsim.bench.peers`;
the full MW compression across gas fraction (section compression) is
:mod:`mwsim.bench.compression`.
The accuracy sections (model error, Surface Evolver) are in :mod:`mwsim.bench.accuracy`.
"""

from __future__ import annotations

import datetime as _dt
import math
import os
import platform
import time
import tracemalloc

import numpy as np

from mwsim.errors import InputError

#: every section of the report, in the order the report presents them
SECTIONS = ("peers", "speed_error", "scaling", "yardstick", "mw_target", "compression",
            "model_error", "evolver")
#: force_tol values of the speed-against-error section (γR0).
DEFAULT_TOLS = (1e-2, 1e-4, 1e-6, 1e-8, 1e-10, 1e-12)
#: The capillary scene of the speed/error and model-error sections: W_C/2R0 and the
#: period L_B (R0).
CONFINEMENT = 0.91
PERIOD = 1.9
#: outer methods of the speed-against-error section
SPEED_METHODS = ("fire", "newton", "lbfgs")
#: How the full MW relaxations (scaling rows, mw_target) run: the two-body continuation
#: first (the two-body law relaxed by L-BFGS to PRERELAX_TOL = 1e-3, timed with the rest),
#: then L-BFGS on the radial residual to 1e-10 (mwsim.engine.lbfgs, preconditioned by the
#: contact stiffness, mwsim.engine.precondition). docs/engine.md "Performance" compares the
#: methods.
MW_FULL = dict(method="lbfgs", prerelax="two-body")
#: MW sizes above this are tiles³ copies of the relaxed yardstick of this size (exactly as
#: relaxed: the same periodic packing), since relaxing 10⁵ bubbles pairwise first would take
#: longer than their fixed-step MW rows; other sizes start from their own relaxed yardstick.
MW_TILE_BASE = 16_384
#: The target of the MW re-relaxation of the yardstick (docs/performance.md): at most this
#: many times the one-thread pairwise FIRE time.
MW_TARGET_RATIO = 5.0


# --------------------------------------------------------------------------- helpers

def load_average() -> list[float]:
    """1-, 5- and 15-minute load averages (runnable processes; empty where the platform
    has none)."""
    return list(os.getloadavg()) if hasattr(os, "getloadavg") else []


def machine_info() -> dict:
    """CPU model, cores, Python/numpy/numba versions, UTC time (YYYY-mm-dd HH:MM:SS), load
    average and numba's thread count."""
    import numba

    from mwsim.bench.yardstick import cpu_model

    return {"cpu": cpu_model(), "cores": os.cpu_count(), "python": platform.python_version(),
            "numpy": np.__version__, "numba": numba.__version__,
            "utc": _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M:%S"),
            "load_average": load_average(), "numba_threads": numba.get_num_threads()}


def mean_std(values) -> tuple[float, float]:
    """Mean and sample standard deviation of ``values`` (their unit; sd 0 for a single
    value)."""
    v = np.asarray(values, dtype=float)
    return float(v.mean()), float(v.std(ddof=1)) if v.size > 1 else 0.0


def timed_repeats(fn, repeats: int):
    """Run ``fn()`` ``repeats`` times; (mean s, sample sd s, [s of each run], the last
    run's return value), wall clock."""
    secs, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        secs.append(time.perf_counter() - t0)
    m, s = mean_std(secs)
    return m, s, secs, out


def growth_exponent(N, t) -> dict | None:
    """Least-squares fit log t = a + b log N: {"exponent": b, "exponent_err": σ_b}
    (σ_b from the residuals; 0 with two points). None with fewer than two sizes."""
    N = np.asarray(N, dtype=float)
    t = np.asarray(t, dtype=float)
    ok = (N > 0) & (t > 0) & np.isfinite(t)
    if ok.sum() < 2:
        return None
    x, y = np.log(N[ok]), np.log(t[ok])
    A = np.vstack([x, np.ones_like(x)]).T
    coef, res, *_ = np.linalg.lstsq(A, y, rcond=None)
    n = x.size
    err = 0.0
    if n > 2:
        s2 = float(np.sum((y - A @ coef) ** 2)) / (n - 2)
        err = math.sqrt(s2 / float(np.sum((x - x.mean()) ** 2)))
    return {"exponent": float(coef[0]), "exponent_err": err}


def _check_tols(tols):
    """``tols`` as a tuple of floats, each in (0, 1) γR0; InputError otherwise."""
    try:
        tols = tuple(float(t) for t in tols)
    except (TypeError, ValueError):
        raise InputError(f"tols must be numbers, got {tols!r}") from None
    if not tols or any(not (math.isfinite(t) and 0 < t < 1) for t in tols):
        raise InputError(f"tols: every force_tol must lie in (0, 1) γR0, got {tols!r}")
    return tols


def _check_sizes(sizes, name):
    """``sizes`` as a tuple of ints, each ≥ 8 bubbles; InputError naming ``name`` otherwise."""
    try:
        sizes = tuple(int(s) for s in sizes)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be integers, got {sizes!r}") from None
    if not sizes or any(s < 8 for s in sizes):
        raise InputError(f"{name}: every N must be ≥ 8, got {sizes!r}")
    return sizes



# --------------------------------------------------------------------------- speed vs error

def _capillary_scene(count: int, confinement: float, period: float, seed: int = 1,
                     jitter: float = 0.01):
    """Periodic train of ``count`` bubbles, one per ``period``, centres moved by a uniform
    random jitter (R0) so that the relaxation has work to do."""
    from mwsim.scenes.builders import capillary_train

    sc = capillary_train(count, confinement, period=period, bond=0.0)
    rng = np.random.default_rng(seed)
    sc.positions[:] += rng.uniform(-jitter, jitter, sc.positions.shape)
    return sc


def capillary_errors(res, f_B: float, f_C: float, period: float) -> dict:
    """Largest errors of a relaxed periodic train against the closed form: neighbour force
    f_B, wall force f_C (γR0, R = R0) and L_B (R0; each bubble's engine length against the
    period, which the closed form's f_B reproduces, eq. XBF4)."""
    ct = res.contacts
    wall = ct.b < 0
    err_fB = float(np.max(np.abs(ct.force[~wall] - f_B), initial=0.0))
    err_fC = float(np.max(np.abs(ct.force[wall] - f_C), initial=0.0))
    L = np.asarray(res.axial_length, dtype=float)
    err_L = float(np.max(np.abs(L - period), initial=0.0))
    return {"err_f_B": err_fB, "err_f_C": err_fC, "err_L_B": err_L,
            "err_force": max(err_fB, err_fC)}


def speed_error(tols=DEFAULT_TOLS, repeats: int = 3, *, counts=(1, 4),
                methods=SPEED_METHODS, confinement: float = CONFINEMENT,
                period: float = PERIOD, progress=None) -> dict:
    """Wall time and error against the closed form for each (scene, method, force_tol),
    and the model's error beside the solver's: the largest estimated relative force error
    of a contact against Surface Evolver (``model_error``, mwsim.models.model_error).

    Scenes: ``count`` = 1 is the paper's unit cell (its L_B is the period itself, so its
    L_B error is zero by construction and the force errors are the test), larger counts a
    short periodic train whose bubbles have free lengths. Closed form: f_B from
    L_B/2R0 = period/2 (force_from_length, eq. XBF4), f_C = wall_force(f_B) (eq. XCf3).
    """
    from mwsim.engine.relax import relax
    from mwsim.theory.capillary import force_from_length, wall_force

    tols = _check_tols(tols)
    f_B = float(force_from_length(period / 2.0, confinement))
    f_C = float(wall_force(f_B, confinement))
    for m in methods:                       # compile every kernel first
        relax(_capillary_scene(2, confinement, period), "morse-witten", method=m,
              force_tol=1e-8, warn=False)
    rows = []
    for count in counts:
        for method in methods:
            for tol in tols:
                def run(count=count, method=method, tol=tol):
                    return relax(_capillary_scene(count, confinement, period),
                                 "morse-witten", method=method, force_tol=tol, warn=False)
                m, s, secs, res = timed_repeats(run, repeats)
                row = {"count": count, "method": method, "force_tol": tol,
                       "seconds": m, "seconds_std": s, "repeats": repeats,
                       "converged": bool(res.converged), "residual": float(res.residual),
                       "iterations": int(res.iterations)}
                row.update(capillary_errors(res, f_B, f_C, period))
                row["model_error"] = res.validity.model_error
                rows.append(row)
                if progress:
                    progress(f"speed/error N={count} {method} {tol:g}")
    return {"confinement": confinement, "period": period, "closed_form": {"f_B": f_B, "f_C": f_C},
            "rows": rows, "load_average": load_average()}


# --------------------------------------------------------------------------- scaling

def _pair_run(N: int, max_steps: int, force_tol: float = 1e-10):
    from mwsim.bench.yardstick import yardstick_packing
    from mwsim.engine.fused_pairwise import fire_relax_pairwise

    pos, rad, box = yardstick_packing(N, 0)
    return fire_relax_pairwise(pos, rad, box, "harmonic", force_tol=force_tol,
                               max_steps=max_steps)


def _peak_bytes(fn) -> float:
    tracemalloc.start()
    try:
        fn()
        return float(tracemalloc.get_traced_memory()[1])
    finally:
        tracemalloc.stop()


def scaling_pairwise(sizes, steps: int, full_max: int, repeats: int, progress=None) -> list:
    """Pairwise (harmonic FIRE on the yardstick): time per step over ``steps`` steps from
    the random start; full relaxation to 1e-10 for N ≤ ``full_max``; tracemalloc peak."""
    _pair_run(64, 50)
    rows = []
    for N in sizes:
        m, s, secs, res = timed_repeats(lambda N=N: _pair_run(N, steps, 1e-300), repeats)
        per = [t / max(res.steps, 1) for t in secs]
        pm, ps = mean_std(per)
        row = {"N": N, "steps": int(res.steps), "seconds_per_step": pm,
               "seconds_per_step_std": ps, "repeats": repeats,
               "bytes_per_bubble": _peak_bytes(lambda N=N: _pair_run(N, steps, 1e-300)) / N}
        if N <= full_max:
            fm, fs, _, fres = timed_repeats(lambda N=N: _pair_run(N, 1_000_000), repeats)
            row.update(full_seconds=fm, full_seconds_std=fs, full_repeats=repeats,
                       full_steps=int(fres.steps),
                       full_converged=bool(fres.converged), full_residual=float(fres.residual))
        rows.append(row)
        if progress:
            progress(f"scaling pairwise N={N}")
    return rows


def scaling_mw(sizes, steps: int, full_max: int, repeats: int, progress=None) -> list:
    """Morse-Witten re-relaxation of the relaxed yardstick (radii 0.5/0.7 as bubble radii):
    time per FIRE step over ``steps`` steps, the full relaxation to 1e-10 for
    N ≤ ``full_max`` (L-BFGS: MW_FULL), tracemalloc peak of the
    fixed-step run per bubble. Full relaxations from N = 1000 up run once (minutes each)."""
    from mwsim.engine.relax import relax

    relax(_mw_start(32)[0], "morse-witten", method="fire", max_steps=20, warn=False)
    rows = []
    for N in sizes:
        sc, start = _mw_start(N)

        def run(sc=sc):
            return relax(sc, "morse-witten", method="fire", max_steps=steps, force_tol=1e-300,
                         warn=False)

        m, s, secs, res = timed_repeats(run, repeats)
        per = [t / max(res.iterations, 1) for t in secs]
        pm, ps = mean_std(per)
        row = {"N": N, "steps": int(res.iterations), "seconds_per_step": pm,
               "seconds_per_step_std": ps, "repeats": repeats,
               "bytes_per_bubble": _peak_bytes(run) / N,
               "max_f": float(res.validity.worst), "start": start}
        if N <= full_max:
            def full(sc=sc):
                return relax(sc, "morse-witten", force_tol=1e-10, max_steps=200_000,
                             warn=False, **MW_FULL)

            n_full = repeats if N < 1000 else 1
            fm, fs, _, fres = timed_repeats(full, n_full)
            row.update(full_seconds=fm, full_seconds_std=fs, full_repeats=n_full,
                       full_steps=int(fres.iterations),
                       full_fire_steps=int(fres.info["fire_steps"]),
                       full_prerelax_steps=int(fres.info.get("prerelax", {}).get("steps", 0)),
                       full_lbfgs_steps=int(fres.info.get("lbfgs_steps", 0)),
                       full_newton_iterations=int(fres.info["newton_iterations"]),
                       full_converged=bool(fres.converged), full_residual=float(fres.residual))
        rows.append(row)
        if progress:
            progress(f"scaling MW N={N}")
    return rows


def _mw_start(N: int):
    """(Scene, how it was made) for a MW scaling row: the relaxed yardstick of size N, or for
    N = MW_TILE_BASE · t³ above MW_TILE_BASE, t³ copies of the relaxed MW_TILE_BASE packing."""
    from mwsim.bench.yardstick import relaxed_yardstick, tiled_yardstick
    from mwsim.engine.state import Scene

    t = round((N / MW_TILE_BASE) ** (1.0 / 3.0)) if N > MW_TILE_BASE else 1
    if t > 1 and MW_TILE_BASE * t ** 3 == N:
        pos, rad, box = tiled_yardstick(MW_TILE_BASE, t)
        return (Scene(pos, rad, box=box, r0=1.0),
                f"{t}³ copies of the relaxed yardstick N = {MW_TILE_BASE}")
    pw = relaxed_yardstick(N, 0)
    return Scene(pw.positions, pw.radii, box=pw.box, r0=1.0), "relaxed yardstick"


def scaling(pair_sizes, mw_sizes, *, pair_steps=200, mw_steps=10, pair_full_max=1024,
            mw_full_max=128, repeats=3, progress=None) -> dict:
    """Both models' scaling rows (:func:`scaling_pairwise`, :func:`scaling_mw`) with the
    growth exponents of time per step (s), full relaxation time (s) and memory (bytes per
    bubble) against N (see :func:`growth_exponent`)."""
    pair_sizes = _check_sizes(pair_sizes, "pair_sizes")
    mw_sizes = _check_sizes(mw_sizes, "mw_sizes")
    out = {}
    for name, rows in (("pairwise", scaling_pairwise(pair_sizes, pair_steps, pair_full_max,
                                                     repeats, progress)),
                       ("morse-witten", scaling_mw(mw_sizes, mw_steps, mw_full_max, repeats,
                                                   progress))):
        N = [r["N"] for r in rows]
        fit = {"seconds_per_step": growth_exponent(N, [r["seconds_per_step"] for r in rows]),
               "bytes_per_bubble": growth_exponent(N, [r["bytes_per_bubble"] for r in rows])}
        full = [r for r in rows if "full_seconds" in r]
        fit["full_seconds"] = growth_exponent([r["N"] for r in full],
                                              [r["full_seconds"] for r in full])
        out[name] = {"rows": rows, "growth": fit}
    out["load_average"] = load_average()
    return out


# --------------------------------------------------------------------------- yardstick

def yardstick(sizes=(1000,), threads=(1,), repeats: int = 3, progress=None) -> dict:
    """The yardstick rows (mwsim.bench.yardstick.run_yardstick): the fused pairwise FIRE on
    the yardstick packing (s, mean ± sd over ``repeats``; µs per particle-step). LAMMPS on
    the same starts, through the user's entry point, is the peers section
    (mwsim.bench.peers)."""
    from mwsim.bench.yardstick import run_yardstick

    sizes = _check_sizes(sizes, "yardstick sizes")
    out = {"rows": run_yardstick(sizes, threads, repeats)}
    if progress:
        progress("yardstick")
    out["load_average"] = load_average()
    return out


def _ratio_stats(mw, pair) -> dict:
    """Per-start ratios mw / pair: median, mean and its standard error, and the ratio of the
    total times Σ mw / Σ pair (the estimator of E[T_MW] / E[T_pair])."""
    q = np.asarray(mw, dtype=float) / np.asarray(pair, dtype=float)
    se = float(q.std(ddof=1) / np.sqrt(q.size)) if q.size > 1 else None
    return {"n": int(q.size), "median": float(np.median(q)), "mean": float(q.mean()),
            "se": se, "total_ratio": float(np.sum(mw) / np.sum(pair)),
            "under_target": int((q <= MW_TARGET_RATIO).sum())}


def mw_target(sizes=(1000,), starts: int = 8, progress=None) -> dict:
    """The MW benchmark of docs/performance.md at the yardstick sizes, over ``starts``
    starts (seeds 0 … starts − 1): each start's yardstick relaxed by the fused pairwise
    FIRE on one thread and on numba's T threads (s), then its one-thread relaxed packing
    relaxed again under Morse-Witten with ``mwsim.relax`` on T threads (MW_FULL, force_tol
    1e-10, the two-body stage in the time). Per size the ratio MW / pairwise in both
    conventions: against the one-thread pairwise time (the target's, MW_TARGET_RATIO) and
    thread for thread (both on T threads), each as median, mean ± standard error over the
    starts and Σ MW / Σ pairwise; the per-start data in ``rows``."""
    import numba

    from mwsim.bench.yardstick import relax_yardstick
    from mwsim.engine.relax import relax
    from mwsim.engine.state import Scene

    sizes = _check_sizes(sizes, "mw_target sizes")
    if not (isinstance(starts, (int, np.integer)) and starts >= 1):
        raise InputError(f"mw_target starts must be an integer ≥ 1, got {starts!r}")
    T = int(numba.get_num_threads())
    relax(_mw_start(32)[0], "morse-witten", max_steps=20, warn=False)      # compiled first
    for th in sorted({1, T}):
        relax_yardstick(256, seed=12345, threads=th)
    rows, summary = [], []
    for N in sizes:
        per = []
        for seed in range(int(starts)):
            pw = relax_yardstick(N, seed, 1)
            pw_T = relax_yardstick(N, seed, T) if T > 1 else pw
            sc = Scene(pw.positions, pw.radii, box=pw.box, r0=1.0)
            t0 = time.perf_counter()
            res = relax(sc, "morse-witten", force_tol=1e-10, max_steps=200_000, warn=False,
                        **MW_FULL)
            mw_s = time.perf_counter() - t0
            row = {"N": N, "seed": seed, "threads": T,
                   "pairwise_steps": int(pw.result.steps), "pairwise_seconds": float(pw.seconds),
                   "pairwise_steps_threads": int(pw_T.result.steps),
                   "pairwise_seconds_threads": float(pw_T.seconds),
                   "mw_seconds": mw_s,
                   "mw_prerelax_steps": int(res.info.get("prerelax", {}).get("steps", 0)),
                   "mw_steps": int(res.info["lbfgs_steps"] + res.info["fire_steps"]),
                   "mw_converged": bool(res.converged), "mw_residual": float(res.residual)}
            row["ratio"] = row["mw_seconds"] / row["pairwise_seconds"]
            row["ratio_thread_for_thread"] = row["mw_seconds"] / row["pairwise_seconds_threads"]
            per.append(row)
            if progress:
                progress(f"mw_target N={N} seed={seed}")
        rows += per
        mw = [r["mw_seconds"] for r in per]
        one = _ratio_stats(mw, [r["pairwise_seconds"] for r in per])
        tft = _ratio_stats(mw, [r["pairwise_seconds_threads"] for r in per])
        summary.append({"N": N, "starts": len(per), "threads": T,
                        "converged": sum(r["mw_converged"] for r in per),
                        "mw_steps_mean": float(np.mean([r["mw_steps"] for r in per])),
                        "convention": one, "thread_for_thread": tft,
                        "met": bool(all(r["mw_converged"] for r in per)
                                    and one["median"] <= MW_TARGET_RATIO)})
    return {"rows": rows, "summary": summary, "target": MW_TARGET_RATIO, "threads": T,
            "load_average": load_average()}
