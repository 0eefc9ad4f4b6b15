"""``mwsim bench``: speed against error, scaling, the yardstick, model error, Surface Evolver.

Every section returns a JSON-ready dict; :func:`run_bench` runs them all and
:func:`write_report` writes ``benchmarks.md``, ``benchmarks.json`` and
``benchmarks/*.png`` into one folder. Units: lengths R0, forces γR0 (γ = 1), times in
seconds of wall clock (``time.perf_counter``), memory in bytes (tracemalloc peak).

Every speed figure is the mean ± sample standard deviation of ``repeats`` (≥ 3 by
default) runs, with numba compilation excluded (each kernel is warmed up first); every
section records the load average when it ended, since this machine is shared.

Sections (issue 6 §1)
---------------------
* ``speed_error``: the capillary unit cell (one bubble, periodic along z, touching its own
  image) and a short periodic train, started off-centre, relaxed under Morse-Witten at
  force_tol 1e-2 … 1e-12; error of f_B, f_C and L_B against the Bo → 0 closed form
  (eqs. XBF2/XCf3/XBF4, mwsim.theory.capillary) vs wall time.
* ``scaling``: the yardstick packing (mwsim.bench.yardstick) under the pairwise (harmonic)
  FIRE and, from its relaxed state, under Morse-Witten: time per step over a fixed number
  of steps, total relaxation time where run to convergence, peak memory per bubble, and
  the growth exponent b of t ∝ N^b (least squares on log t vs log N).
* ``yardstick``: :func:`mwsim.bench.yardstick.run_yardstick` rows, and LAMMPS's time on the
  same packing when the ``lammps`` module imports (else a note).
* ``mw_target``: issue 3's second benchmark at the yardstick sizes: the Morse-Witten
  re-relaxation of each relaxed yardstick (MW_FULL) against the pairwise yardstick's
  one-thread time, and the ratio against its target MW_TARGET_RATIO (one start per size).
* ``model_error``: two-body and harmonic against Morse-Witten on capillary unit cells
  (closed forms and engine) and on a small random packing (forces, lengths, pressure).
* ``evolver``: Morse-Witten against Surface Evolver's virtual-work forces for the unit
  cell at a few lengths L_B (skipped with a note when Evolver is absent).
"""

from __future__ import annotations

import datetime as _dt
import json
import math
import os
import platform
import sys
import time
import tracemalloc
import warnings
from pathlib import Path

import numpy as np

from mwsim.errors import InputError, MwsimError

#: force_tol values of the speed-against-error section (γR0).
DEFAULT_TOLS = (1e-2, 1e-4, 1e-6, 1e-8, 1e-10, 1e-12)
#: The capillary scene of the speed/error and Evolver sections: W_C/2R0 and L_B (R0).
CONFINEMENT = 0.91
PERIOD = 1.9
#: Scaling sizes: quick / full, pairwise and Morse-Witten.
QUICK = dict(pair_sizes=(128, 512, 1024, 4096), mw_sizes=(64, 128, 512, 1024, 4096),
             pair_full_max=4096, mw_full_max=128, pair_steps=200, mw_steps=10,
             yardstick_sizes=(1000,), yardstick_threads=(1,), evolver_level=2,
             evolver_lengths=(1.9, 1.85, 1.8), packing_count=32, train_count=4)
FULL = dict(pair_sizes=(100, 316, 1000, 3162, 10_000, 31_623, 100_000),
            mw_sizes=(100, 316, 1000, 3162, 16_384, 131_072),
            pair_full_max=16_384, mw_full_max=16_384, pair_steps=100, mw_steps=10,
            yardstick_sizes=(1000, 4096, 16_384), yardstick_threads=(1, 2), evolver_level=3,
            evolver_lengths=(1.9, 1.85, 1.8, 1.75), packing_count=64, train_count=8)
#: How the MW scaling rows relax fully: L-BFGS on the radial residual to 1e-10
#: (mwsim.engine.lbfgs, preconditioned by mwsim.engine.precondition, relax's default for
#: MW; N = 1000: 358 steps, 373 since its CG runs in parallel, 1371 without the
#: preconditioner, 4.1× faster than FIRE to 1e-5 then Newton).
#: The full report relaxes fully up to N = 16 384, the yardstick's largest size (352 s of a
#: 736 s report in a fast hour of 2026-12-15, 558 s of 1177 s in a slow one, 614 s of 1354 s
#: in a slower one the same night; 168 s of 513 s once L-BFGS was preconditioned, 171 s of
#: 612 s in the fifth session's report); its MW grid
#: skips 10 000 (a full relaxation there took 333 s of the 1204 s report before) to stay
#: inside 30 minutes on a slow day too.
#: Since 2026-12-21 (seventh session) the full relaxations run the two-body continuation
#: first (``prerelax="two-body"``: the two-body law relaxed by L-BFGS to PRERELAX_TOL =
#: 1e-3, then MW L-BFGS; both stages timed): over 64 starts at N = 1000 it took 383 ± 210
#: MW steps against 491 ± 229 (each start's MW / pairwise time: geometric mean 0.83 of the
#: plain L-BFGS one, ± 0.06), at 4096 920 ± 353 against 1179 ± 583 (32 starts), at 16 384
#: 1953 ± 762 against 2488 ± 717 (8 starts). docs/engine.md "Performance".
MW_FULL = dict(method="lbfgs", prerelax="two-body")
#: MW sizes above this are tiles³ copies of the relaxed yardstick of this size (exactly as
#: relaxed: the same periodic packing), since relaxing 10⁵ bubbles pairwise first would take
#: longer than their fixed-step MW rows; other sizes start from their own relaxed yardstick.
MW_TILE_BASE = 16_384
MW_FULL_TEXT = {"lbfgs": "L-BFGS on the radial residual (mwsim.engine.lbfgs), preconditioned "
                         "by the contact stiffness (mwsim.engine.precondition), to 1e-10",
                "newton": "FIRE to max |r| = 1e-5, then Newton",
                "fire": "FIRE to 1e-10"}
MW_PRERELAX_TEXT = {"two-body": "after a two-body stage (the two-body law relaxed by "
                                "L-BFGS to max |r| < 1e-3, in the time)"}
#: outer methods of the speed-against-error section
SPEED_METHODS = ("fire", "newton", "lbfgs")
SECTIONS = ("speed_error", "scaling", "yardstick", "mw_target", "model_error", "evolver")
#: the order the sections run in: the yardstick's one-thread relaxations are kept
#: (mwsim.bench.yardstick.relaxed_yardstick) and are the MW scaling rows' starts;
#: mw_target uses both sections' times where they ran
RUN_ORDER = ("speed_error", "yardstick", "scaling", "mw_target", "model_error", "evolver")
#: issue 3's target for the MW re-relaxation of the yardstick: at most this × the pairwise time
MW_TARGET_RATIO = 5.0
FIGURES = {"speed_error": "speed_error.png", "scaling": "scaling.png",
           "model_error": "model_error.png", "evolver": "evolver.png"}


# --------------------------------------------------------------------------- helpers

def load_average() -> list[float]:
    """1-, 5- and 15-minute load averages (empty where the platform has none)."""
    return list(os.getloadavg()) if hasattr(os, "getloadavg") else []


def machine_info() -> dict:
    """CPU model, cores, Python/numpy/numba versions, UTC time and load average."""
    import numba

    from mwsim.bench.yardstick import cpu_model

    return {"cpu": cpu_model(), "cores": os.cpu_count(), "python": platform.python_version(),
            "numpy": np.__version__, "numba": numba.__version__,
            "utc": _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M:%S"),
            "load_average": load_average(), "numba_threads": numba.get_num_threads()}


def mean_std(values) -> tuple[float, float]:
    """Mean and sample standard deviation (0 for a single value)."""
    v = np.asarray(values, dtype=float)
    return float(v.mean()), float(v.std(ddof=1)) if v.size > 1 else 0.0


def timed_repeats(fn, repeats: int):
    """Run ``fn()`` ``repeats`` times; (mean s, std s, [s...], last return value)."""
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
    try:
        tols = tuple(float(t) for t in tols)
    except (TypeError, ValueError):
        raise InputError(f"tols must be numbers, got {tols!r}") from None
    if not tols or any(not (math.isfinite(t) and 0 < t < 1) for t in tols):
        raise InputError(f"tols: every force_tol must lie in (0, 1) γR0, got {tols!r}")
    return tols


def _check_sizes(sizes, name):
    try:
        sizes = tuple(int(s) for s in sizes)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be integers, got {sizes!r}") from None
    if not sizes or any(s < 8 for s in sizes):
        raise InputError(f"{name}: every N must be ≥ 8, got {sizes!r}")
    return sizes


class _Progress:
    """tqdm bar on stderr over named tasks (silent when disabled)."""

    def __init__(self, total: int, enabled: bool):
        self.bar = None
        if enabled:
            from tqdm import tqdm
            self.bar = tqdm(total=total, file=sys.stderr, unit="task", leave=True)

    def step(self, label: str):
        if self.bar is not None:
            self.bar.set_description(label[:40])
            self.bar.update(1)

    def close(self):
        if self.bar is not None:
            self.bar.close()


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
    """Wall time and error against the closed form for each (scene, method, force_tol).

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
                rows.append(row)
                if progress:
                    progress(f"speed/error N={count} {method} {tol:g}")
    return {"confinement": confinement, "period": period, "closed_form": {"f_B": f_B, "f_C": f_C},
            "rows": rows, "load_average": load_average()}


# --------------------------------------------------------------------------- scaling

def _pair_run(N: int, max_steps: int, force_tol: float = 1e-10):
    from mwsim.bench.yardstick import yardstick_packing
    from mwsim.engine.fire import fire_relax_pairwise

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

    relax(_mw_start(32)[0], "morse-witten", max_steps=20, warn=False)
    rows = []
    for N in sizes:
        sc, start = _mw_start(N)

        def run(sc=sc):
            return relax(sc, "morse-witten", max_steps=steps, force_tol=1e-300, warn=False)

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
    """Both models' scaling rows with growth exponents of time per step, full time and
    memory (see :func:`growth_exponent`)."""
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

def lammps_available() -> tuple[bool, str]:
    """(True, "") when the ``lammps`` Python module imports, else (False, why)."""
    try:
        import lammps  # noqa: F401
    except Exception as exc:   # ImportError, or OSError for a missing MPI library
        return False, f"lammps not importable ({type(exc).__name__}: {exc})"
    return True, ""


def lammps_yardstick(N: int, seed: int = 0, force_tol: float = 1e-10) -> dict:
    """Relax the same yardstick start in LAMMPS: pair_style harmonic/cut (E = k(r_c − r)²,
    so k = 1/(2σ²), r_c = σ per type pair), min_style fire, min_modify norm max (stop on the
    largest per-particle force). Returns seconds (wall, LAMMPS's minimize only) and steps."""
    from lammps import lammps

    from mwsim.bench.yardstick import LARGE, SMALL, yardstick_packing

    pos, rad, box = yardstick_packing(N, seed)
    L = float(box.lengths[0])
    N = int(N)
    lmp = lammps(cmdargs=["-log", "none", "-screen", "none", "-nocite"])
    try:
        for cmd in ("units lj", "atom_style atomic", "boundary p p p",
                    f"region box block 0 {L!r} 0 {L!r} 0 {L!r}", "create_box 2 box",
                    "mass * 1.0", "pair_style harmonic/cut"):
            lmp.command(cmd)
        radii = {1: SMALL, 2: LARGE}
        for i in (1, 2):
            for j in (i, 2):
                sigma = radii[i] + radii[j]
                lmp.command(f"pair_coeff {i} {j} {1.0 / (2.0 * sigma**2)!r} {sigma!r}")
        types = [1 if r == SMALL else 2 for r in rad]
        lmp.create_atoms(N, list(range(1, N + 1)), types,
                         [float(v) for v in np.asarray(pos, dtype=float).ravel()])
        lmp.command("neighbor 0.3 bin")
        lmp.command("neigh_modify every 1 delay 0 check yes")
        # FIRE parameters as mwsim's defaults (FireParams): dt 0.1 growing to 0.5
        # (tmax = 5), n_min 5, α_start 0.1, f_inc 1.1, f_dec 0.5, f_α 0.99, max step 0.1
        lmp.command("timestep 0.1")
        lmp.command("min_style fire")
        lmp.command("min_modify norm max dmax 0.1 tmax 5.0 delaystep 5 alpha0 0.1 "
                    "dtgrow 1.1 dtshrink 0.5 alphashrink 0.99")
        t0 = time.perf_counter()
        lmp.command(f"minimize 0.0 {force_tol!r} 10000000 10000000")
        seconds = time.perf_counter() - t0
        steps = int(lmp.get_thermo("step"))
        lmp.command("variable fm equal fmax")
        fmax = float(lmp.extract_variable("fm"))
        energy = float(lmp.get_thermo("pe")) * N      # thermo pe is per atom in units lj
    finally:
        lmp.close()
    return {"N": N, "seconds": seconds, "steps": steps, "fmax": fmax, "energy": energy}


def yardstick(sizes=(1000,), threads=(1,), repeats: int = 3, progress=None) -> dict:
    """The yardstick rows (mwsim.bench.yardstick.run_yardstick) and LAMMPS's time on the
    same packings in the same run when LAMMPS is importable."""
    from mwsim.bench.yardstick import run_yardstick

    sizes = _check_sizes(sizes, "yardstick sizes")
    rows = run_yardstick(sizes, threads, repeats)
    ok, why = lammps_available()
    out = {"rows": rows, "lammps": None, "lammps_note": why}
    if ok:
        lam = []
        for N in sizes:
            runs = [lammps_yardstick(N) for _ in range(repeats)]
            m, s = mean_std([r["seconds"] for r in runs])
            us, us_s = mean_std([r["seconds"] / (r["steps"] * N) * 1e6 for r in runs])
            lam.append({"N": N, "seconds": m, "seconds_std": s, "steps": runs[-1]["steps"],
                        "us_per_particle_step": us, "us_std": us_s, "repeats": repeats,
                        "fmax": runs[-1]["fmax"], "energy": runs[-1]["energy"]})
        out["lammps"] = lam
    if progress:
        progress("yardstick")
    out["load_average"] = load_average()
    return out


def mw_target(sizes=(1000,), yardstick_sec=None, scaling_sec=None, progress=None) -> dict:
    """Issue 3's second benchmark at the yardstick sizes: the relaxed yardstick
    (``relaxed_yardstick(N, 0)``, one thread) relaxed again under Morse-Witten (MW_FULL,
    force_tol 1e-10, the two-body stage in the time), against the pairwise time, with
    MW / pairwise and its target MW_TARGET_RATIO.

    The pairwise time is the yardstick section's one-thread mean where it ran at that size
    (``yardstick_sec``), else that relaxation's own time; the MW time is the scaling
    section's full relaxation where it relaxed that size from the same start
    (``scaling_sec``), else one run here. One start per size: the MW path (which
    rearrangements, which minimum) changes from start to start, so this is one sample of
    the ratio; :mod:`mwsim.bench.engine_mw` takes many (docs/engine.md, "Performance")."""
    from mwsim.bench.yardstick import relaxed_yardstick
    from mwsim.engine.relax import relax
    from mwsim.engine.state import Scene

    sizes = _check_sizes(sizes, "mw_target sizes")
    pair = {}
    if yardstick_sec and "rows" in yardstick_sec:
        pair = {r["N"]: r for r in yardstick_sec["rows"] if r["threads"] == 1}
    full = {}
    if scaling_sec and "morse-witten" in scaling_sec:
        full = {r["N"]: r for r in scaling_sec["morse-witten"]["rows"]
                if "full_seconds" in r and r.get("start") == "relaxed yardstick"}
    relax(_mw_start(32)[0], "morse-witten", max_steps=20, warn=False)      # compiled first
    rows = []
    for N in sizes:
        pw = relaxed_yardstick(N, 0)
        row = {"N": N, "pairwise_steps": int(pw.result.steps)}
        if N in pair:
            row.update(pairwise_seconds=pair[N]["seconds"], pairwise_repeats=pair[N]["repeats"])
        else:
            row.update(pairwise_seconds=float(pw.seconds), pairwise_repeats=1)
        if N in full:
            f = full[N]
            row.update(mw_seconds=f["full_seconds"], mw_prerelax_steps=f["full_prerelax_steps"],
                       mw_steps=f["full_lbfgs_steps"] + f["full_fire_steps"],
                       mw_converged=f["full_converged"], mw_residual=f["full_residual"],
                       mw_source="scaling")
        else:
            sc = Scene(pw.positions, pw.radii, box=pw.box, r0=1.0)
            t0 = time.perf_counter()
            res = relax(sc, "morse-witten", force_tol=1e-10, max_steps=200_000, warn=False,
                        **MW_FULL)
            row.update(mw_seconds=time.perf_counter() - t0,
                       mw_prerelax_steps=int(res.info.get("prerelax", {}).get("steps", 0)),
                       mw_steps=int(res.info["lbfgs_steps"] + res.info["fire_steps"]),
                       mw_converged=bool(res.converged), mw_residual=float(res.residual),
                       mw_source="here")
        row["ratio"] = row["mw_seconds"] / row["pairwise_seconds"]
        row["met"] = bool(row["mw_converged"] and row["ratio"] <= MW_TARGET_RATIO)
        rows.append(row)
        if progress:
            progress(f"mw_target N={N}")
    return {"rows": rows, "target": MW_TARGET_RATIO, "load_average": load_average()}


# --------------------------------------------------------------------------- model error

def capillary_model_error(confinements=(0.83, 0.91, 0.97), points: int = 12) -> dict:
    """Closed forms: two-body (Lacasse, z = 6) against Morse-Witten on the unit cell, for f_B
    from 0.05 to 0.98 of the MW validity limit min(f_B*, 1): the largest error of L_B/2R0
    and the largest relative error of f_C (eqs. XBF4, XCf3 against eq. masonlaw)."""
    from mwsim.theory.capillary import (
        axial_length,
        two_body_prediction,
        validity_limit,
        wall_force,
    )

    curves = []
    for c in confinements:
        top = min(validity_limit(c), 1.0) * 0.98
        fb = np.linspace(0.05, top, points)
        L_mw = np.asarray(axial_length(fb, c, warn=False), dtype=float)
        fC_mw = np.asarray(wall_force(fb, c), dtype=float)
        tb = two_body_prediction(fb, c)
        L_tb = np.broadcast_to(np.asarray(tb.L_B_over_2R0, dtype=float), fb.shape)
        fC_tb = np.broadcast_to(np.asarray(tb.f_C, dtype=float), fb.shape)
        curves.append({"confinement": c, "f_B": fb.tolist(), "L_B_mw": L_mw.tolist(),
                       "L_B_two_body": L_tb.tolist(), "f_C_mw": fC_mw.tolist(),
                       "f_C_two_body": fC_tb.tolist(),
                       "max_f_C_mw": float(np.max(fC_mw)),
                       "max_err_L_B": float(np.max(np.abs(L_tb - L_mw))),
                       "max_rel_err_f_C": float(np.max(np.abs(fC_tb - fC_mw) / fC_mw))})
    return {"curves": curves}


def _contact_map(res) -> dict:
    t = res.contacts
    return {(int(t.a[c]), int(t.b[c]), int(t.wall[c]), tuple(int(s) for s in t.shift[c])):
            float(t.force[c]) for c in range(len(t))}


def _force_errors(ref: dict, other: dict) -> dict:
    keys = sorted(set(ref) | set(other))
    fr = np.array([ref.get(k, 0.0) for k in keys])
    fo = np.array([other.get(k, 0.0) for k in keys])
    scale = float(np.mean(fr[fr > 0])) if np.any(fr > 0) else 1.0
    d = np.abs(fo - fr)
    return {"contacts_ref": len(ref), "contacts": len(other),
            "contacts_only_one": len(set(ref) ^ set(other)),
            "max_abs_force_err": float(d.max(initial=0.0)),
            "mean_abs_force_err": float(d.mean()) if d.size else 0.0,
            "mean_force_ref": scale,
            "rel_mean_force_err": float(d.mean() / scale) if d.size else 0.0}


def engine_model_error(models=("two-body", "harmonic"), *, confinement: float = CONFINEMENT,
                       period: float = PERIOD, train_count: int = 4,
                       packing_count: int = 32, seed: int = 0) -> dict:
    """Each pairwise model against Morse-Witten in the engine: the periodic capillary train
    (wall and neighbour forces, L_B) and a random packing at φ = 0.72 (contact forces matched
    by identity, virial pressure, positions)."""
    from mwsim.engine.relax import relax
    from mwsim.scenes.builders import random_packing

    scenes = {"capillary_train": _capillary_scene(train_count, confinement, period),
              "packing": random_packing(packing_count, 0.72, 0.1, seed=seed)}
    out = {}
    for name, sc in scenes.items():
        ref = relax(sc, "morse-witten", method="newton", force_tol=1e-10, warn=False)
        rm = _contact_map(ref)
        entry = {"N": int(sc.positions.shape[0]), "reference_converged": bool(ref.converged),
                 "models": {}}
        for m in models:
            r = relax(sc, m, method="newton", force_tol=1e-10, warn=False)
            e = _force_errors(rm, _contact_map(r))
            e["converged"] = bool(r.converged)
            d = r.positions - ref.positions
            if sc.box.any_periodic:
                d = sc.box.minimum_image(d)
            e["max_displacement"] = float(np.max(np.linalg.norm(d, axis=1)))
            if ref.pressure is not None and r.pressure is not None:
                e["pressure_ref"] = float(ref.pressure)
                e["pressure"] = float(r.pressure)
                e["rel_pressure_err"] = float(abs(r.pressure - ref.pressure) / abs(ref.pressure))
            if ref.axial_length is not None and r.axial_length is not None:
                e["max_err_L_B"] = float(np.max(np.abs(np.asarray(r.axial_length)
                                                       - np.asarray(ref.axial_length))))
            ref_wall = ref.contacts.force[ref.contacts.b < 0]
            wall = r.contacts.force[r.contacts.b < 0]
            if ref_wall.size and wall.size:
                e["mean_wall_force_ref"] = float(ref_wall.mean())
                e["mean_wall_force"] = float(wall.mean())
            entry["models"][m] = e
        out[name] = entry
    return out


def model_error(*, train_count=4, packing_count=32, progress=None) -> dict:
    out = {"capillary_closed_form": capillary_model_error(),
           "engine": engine_model_error(train_count=train_count, packing_count=packing_count)}
    if progress:
        progress("model error")
    out["load_average"] = load_average()
    return out


# --------------------------------------------------------------------------- evolver

def evolver_section(lengths=(1.9, 1.8), level: int = 1, confinement: float = 0.95,
                    progress=None) -> dict:
    """Unit cell at W_C/2R0 = ``confinement`` and each L_B in ``lengths`` (R0): Surface
    Evolver's virtual-work forces at refinement ``level`` against Morse-Witten's
    (solve_bubble on the cell's planes). Skipped (with the reason) without Evolver."""
    from mwsim.evolver.datafile import cell_from_scenario
    from mwsim.evolver.run import EvolverNotFound, find_evolver, run_cell

    try:
        exe = find_evolver()
    except EvolverNotFound as exc:
        return {"skipped": True, "note": f"Surface Evolver not found: {exc}", "rows": []}
    rows = []
    for L in lengths:
        cell = cell_from_scenario({"scene": {"kind": "capillary_train", "name": f"L_B={L}"},
                                   "bubbles": {"count": 1, "radius": 1.0},
                                   "capillary": {"confinement": confinement, "period": L}})
        res = run_cell(cell, levels=level, evolver=exe, timeout=600)
        fin = res.final
        per_group = {}
        for p in fin.planes:
            g = per_group.setdefault(p.group, {"force_vw": [], "force_mw": p.force_mw,
                                               "force_pA": []})
            g["force_vw"].append(p.force_vw)
            g["force_pA"].append(p.force_pA)
        groups = {}
        for g, v in per_group.items():
            fvw = float(np.mean(v["force_vw"]))
            fmw = v["force_mw"]
            groups[g] = {"force_vw": fvw, "force_pA": float(np.mean(v["force_pA"])),
                         "force_mw": fmw,
                         "rel_err_mw": None if fmw is None or fvw == 0 else (fmw - fvw) / fvw}
        rows.append({"L_B": L, "confinement": confinement, "level": level,
                     "facets_full": fin.facets_full, "seconds": fin.wall_time,
                     "groups": groups, "mw_note": res.mw_note})
        if progress:
            progress(f"evolver L_B={L}")
    return {"skipped": False, "evolver": exe, "rows": rows, "load_average": load_average()}


# --------------------------------------------------------------------------- driver

def bench_config(quick: bool = True, **overrides) -> dict:
    """The quick or full configuration with ``overrides`` (same keys as QUICK/FULL plus
    ``tols``, ``repeats``, ``sections``); InputError for an unknown key."""
    cfg = dict(QUICK if quick else FULL)
    cfg.update(tols=DEFAULT_TOLS, repeats=3, sections=SECTIONS)
    for k, v in overrides.items():
        if k not in cfg:
            raise InputError(f"bench option {k!r} is unknown; allowed: {', '.join(sorted(cfg))}")
        if v is not None:
            cfg[k] = v
    bad = [s for s in cfg["sections"] if s not in SECTIONS]
    if bad:
        raise InputError(f"sections {bad} unknown; allowed: {', '.join(SECTIONS)}")
    if int(cfg["repeats"]) < 1:
        raise InputError(f"repeats must be ≥ 1, got {cfg['repeats']}")
    _check_tols(cfg["tols"])
    return cfg


def run_bench(quick: bool = True, progress: bool = True, **overrides) -> dict:
    """Run the selected sections (see module doc); a JSON-ready dict with ``machine``,
    ``config`` and one entry per section. A section that fails records its error instead
    of stopping the others (``{"error": message}``)."""
    cfg = bench_config(quick, **overrides)
    secs = cfg["sections"]
    n_tasks = ((len(cfg["tols"]) * 2 * len(SPEED_METHODS) if "speed_error" in secs else 0)
               + (len(cfg["pair_sizes"]) + len(cfg["mw_sizes"]) if "scaling" in secs else 0)
               + ("yardstick" in secs) + ("model_error" in secs)
               + (len(cfg["yardstick_sizes"]) if "mw_target" in secs else 0)
               + (len(cfg["evolver_lengths"]) if "evolver" in secs else 0))
    bar = _Progress(n_tasks, progress)
    rep = int(cfg["repeats"])
    t_start = time.perf_counter()
    data = {"machine": machine_info(), "quick": bool(quick),
            "config": {k: list(v) if isinstance(v, tuple) else v for k, v in cfg.items()}}
    jobs = {
        "speed_error": lambda: speed_error(cfg["tols"], rep, counts=(1, cfg["train_count"]),
                                           progress=bar.step),
        "scaling": lambda: scaling(cfg["pair_sizes"], cfg["mw_sizes"],
                                   pair_steps=cfg["pair_steps"], mw_steps=cfg["mw_steps"],
                                   pair_full_max=cfg["pair_full_max"],
                                   mw_full_max=cfg["mw_full_max"], repeats=rep,
                                   progress=bar.step),
        "yardstick": lambda: yardstick(cfg["yardstick_sizes"], cfg["yardstick_threads"], rep,
                                       progress=bar.step),
        "mw_target": lambda: mw_target(cfg["yardstick_sizes"], data.get("yardstick"),
                                       data.get("scaling"), progress=bar.step),
        "model_error": lambda: model_error(train_count=cfg["train_count"],
                                           packing_count=cfg["packing_count"],
                                           progress=bar.step),
        "evolver": lambda: evolver_section(cfg["evolver_lengths"], cfg["evolver_level"],
                                           progress=bar.step),
    }
    try:
        for name in RUN_ORDER:
            if name not in secs:
                continue
            t0 = time.perf_counter()
            try:
                with warnings.catch_warnings(), _quiet_engine_log():
                    warnings.simplefilter("ignore")
                    data[name] = jobs[name]()
            except (MwsimError, RuntimeError, ValueError) as exc:
                data[name] = {"error": f"{type(exc).__name__}: {exc}"}
            data[name]["section_seconds"] = time.perf_counter() - t0
    finally:
        bar.close()
    data["total_seconds"] = time.perf_counter() - t_start
    data["machine"]["load_average_end"] = load_average()
    return _finite_json(data)


class _quiet_engine_log:
    """Silence the engine's per-relaxation log (fixed-step runs end unconverged on purpose)."""

    def __enter__(self):
        import logging
        self.logger = logging.getLogger("mwsim.engine")
        self.level = self.logger.level
        self.logger.setLevel(logging.ERROR)

    def __exit__(self, *exc):
        self.logger.setLevel(self.level)
        return False


def _finite_json(obj):
    """Replace NaN/inf by None so that the JSON is strict (no NaN in outputs)."""
    if isinstance(obj, dict):
        return {str(k): _finite_json(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite_json(v) for v in obj]
    if isinstance(obj, (np.floating, float)):
        v = float(obj)
        return v if math.isfinite(v) else None
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj


# --------------------------------------------------------------------------- figures

def _plot_speed_error(sec, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import NullFormatter

    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for key, ax, label in (("err_force", axes[0], "max force error (γR0)"),
                           ("err_L_B", axes[1], "max L_B error (R0)")):
        series = {}
        for r in sec["rows"]:
            series.setdefault((r["count"], r["method"]), []).append(r)
        for (count, method), rs in series.items():
            if key == "err_L_B" and count == 1:
                continue
            t = [r["seconds"] for r in rs]
            e = [max(r[key], 1e-17) for r in rs]
            ax.errorbar(t, e, xerr=[r["seconds_std"] for r in rs], marker="o",
                        label=f"{'unit cell' if count == 1 else f'train of {count}'}, {method}")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.xaxis.set_minor_formatter(NullFormatter())
        ax.set_xlabel("wall time (s, mean ± sd)")
        ax.set_ylabel(label)
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend(fontsize=8)
    axes[1].set_title("unit cell: L_B fixed by the period (error 0, not drawn)", fontsize=8)
    fig.suptitle(f"Morse-Witten capillary W_C/2R0 = {sec['confinement']}, "
                 f"L_B = {sec['period']} R0: error vs time (force_tol 1e-2 … 1e-12)")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _plot_scaling(sec, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import NullFormatter

    fig, axes = plt.subplots(1, 3, figsize=(13, 4))
    for model in ("pairwise", "morse-witten"):
        rows = sec[model]["rows"]
        N = [r["N"] for r in rows]
        g = sec[model]["growth"]["seconds_per_step"]
        lab = model + (f" (∝ N^{g['exponent']:.2f})" if g else "")
        axes[0].errorbar(N, [r["seconds_per_step"] for r in rows],
                         yerr=[r["seconds_per_step_std"] for r in rows], marker="o", label=lab)
        full = [r for r in rows if "full_seconds" in r]
        if full:
            axes[1].errorbar([r["N"] for r in full], [r["full_seconds"] for r in full],
                             yerr=[r["full_seconds_std"] for r in full], marker="o",
                             label=model)
        axes[2].plot(N, [r["bytes_per_bubble"] for r in rows], marker="o", label=model)
    for ax, ylab in zip(axes, ("s per step", "full relaxation s (to 1e-10)",
                               "peak traced bytes / bubble")):
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.xaxis.set_minor_formatter(NullFormatter())
        ax.yaxis.set_minor_formatter(NullFormatter())
        ax.set_xlabel("N")
        ax.set_ylabel(ylab)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    import numba

    fig.suptitle("Scaling on the yardstick packing (pairwise: one thread; Morse-Witten: "
                 f"{numba.get_num_threads()} numba threads)")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _plot_model_error(sec, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for cv in sec["capillary_closed_form"]["curves"]:
        ln = axes[0].plot(cv["f_B"], cv["L_B_mw"], label=f"MW c={cv['confinement']}")
        axes[0].plot(cv["f_B"], cv["L_B_two_body"], "--", color=ln[0].get_color(),
                     label=f"two-body c={cv['confinement']}")
        axes[1].plot(cv["f_B"], cv["f_C_mw"], color=ln[0].get_color())
        axes[1].plot(cv["f_B"], cv["f_C_two_body"], "--", color=ln[0].get_color())
    axes[0].set_ylabel("L_B / 2R0")
    axes[1].set_ylabel("f_C (γR0)")
    for ax in axes:
        ax.set_xlabel("f_B (γR0)")
        ax.grid(True, alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.suptitle("Unit cell closed forms: Morse-Witten (solid) vs two-body (dashed)")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _plot_evolver(sec, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    groups = sorted({g for r in sec["rows"] for g in r["groups"]})
    for g in groups:
        pts = [(r["L_B"], r["groups"][g]["rel_err_mw"]) for r in sec["rows"]
               if g in r["groups"] and r["groups"][g]["rel_err_mw"] is not None]
        if pts:
            ax.plot(*zip(*pts), marker="o", label=g)
    ax.axhline(0.0, color="k", lw=0.5)
    ax.set_xlabel("L_B (R0)")
    ax.set_ylabel("(F_MW − F_Evolver) / F_Evolver")
    lev = sec["rows"][0]["level"] if sec["rows"] else "?"
    ax.set_title(f"MW vs Surface Evolver (virtual work), unit cell, level {lev}", fontsize=9)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


_PLOTTERS = {"speed_error": _plot_speed_error, "scaling": _plot_scaling,
             "model_error": _plot_model_error, "evolver": _plot_evolver}


# --------------------------------------------------------------------------- markdown

def _pm(m, s, fmt=".3g"):
    return "—" if m is None else f"{m:{fmt}} ± {s:{fmt}}"


def _g(v, fmt=".2e"):
    return "—" if v is None else f"{v:{fmt}}"


def _md_speed(sec):
    lines = ["| scene | method | force_tol | wall s (mean ± sd) | iterations | residual | "
             "err f_B | err f_C | err L_B | converged |", "|" + "---|" * 10]
    for r in sec["rows"]:
        scene = "unit cell" if r["count"] == 1 else f"train of {r['count']}"
        lines.append(f"| {scene} | {r['method']} | {r['force_tol']:.0e} | "
                     f"{_pm(r['seconds'], r['seconds_std'])} | {r['iterations']} | "
                     f"{_g(r['residual'])} | {_g(r['err_f_B'])} | {_g(r['err_f_C'])} | "
                     f"{_g(r['err_L_B'])} | {r['converged']} |")
    cf = sec["closed_form"]
    return (f"Scene: W_C/2R0 = {sec['confinement']}, period L_B = {sec['period']} R0, Bo = 0; "
            f"centres moved by up to 0.01 R0 (seed 1) before relaxing. Closed form (eqs. "
            f"XBF4, XCf3): f_B = {cf['f_B']:.10f}, f_C = {cf['f_C']:.10f} γR0. Errors are the "
            f"largest over contacts (forces, γR0) and bubbles (L_B, R0). In the unit cell "
            f"L_B is the period itself (the bubble touches its own image), so its L_B error "
            f"is 0 by construction.\n\n" + "\n".join(lines))


def _growth_text(g):
    if not g:
        return "—"
    return f"{g['exponent']:.2f} ± {g['exponent_err']:.2f}"


def _mw_full_text() -> str:
    """How the full MW relaxations run (MW_FULL), in words."""
    text = MW_FULL_TEXT[MW_FULL["method"]]
    if MW_FULL.get("prerelax"):
        text += f", {MW_PRERELAX_TEXT[MW_FULL['prerelax']]}"
    return text


def _md_scaling(sec):
    out = []
    for model in ("pairwise", "morse-witten"):
        rows = sec[model]["rows"]
        lines = [f"**{model}**\n", "| N | steps timed | ms / step (mean ± sd) | µs / bubble-step | "
                 "full relaxation s (mean ± sd) | full steps | converged (residual) | "
                 "traced bytes / bubble |", "|" + "---|" * 8]
        for r in rows:
            full = ("—", "—", "not run")
            if "full_seconds" in r:
                steps = str(r["full_steps"])
                parts = [f"{r[k]} {name}" for k, name in (
                    ("full_prerelax_steps", "two-body"),
                    ("full_lbfgs_steps", "L-BFGS"), ("full_fire_steps", "FIRE"),
                    ("full_newton_iterations", "Newton")) if r.get(k)]
                if parts:
                    steps = " + ".join(parts)
                once = r.get("full_repeats", 0) == 1
                full = (f"{r['full_seconds']:.3g} (one run)" if once
                        else _pm(r["full_seconds"], r["full_seconds_std"]), steps,
                        f"{r['full_converged']} ({_g(r['full_residual'], '.1e')})")
            lines.append(f"| {r['N']} | {r['steps']} | "
                         f"{_pm(r['seconds_per_step'] * 1e3, r['seconds_per_step_std'] * 1e3)} | "
                         f"{r['seconds_per_step'] / r['N'] * 1e6:.3f} | {full[0]} | {full[1]} | "
                         f"{full[2]} | {r['bytes_per_bubble']:.0f} |")
        if model == "morse-witten":
            lines.append(f"\nFull MW relaxations: method {MW_FULL['method']!r} "
                         f"({_mw_full_text()}). Time per step is a FIRE step with its inner "
                         "solve.")
            tiled = [f"N = {r['N']}: {r['start']}" for r in rows
                     if r.get("start", "relaxed yardstick") != "relaxed yardstick"]
            lines.append("Each row starts from the pairwise-relaxed yardstick of its size"
                         + (f" except {'; '.join(tiled)} (an exactly relaxed periodic packing "
                            f"of that size, see MW_TILE_BASE)." if tiled else "."))
        g = sec[model]["growth"]
        lines.append(f"\nGrowth exponents b (t ∝ N^b, least squares on log–log, ± its standard "
                     f"error): time per step {_growth_text(g['seconds_per_step'])}, full "
                     f"relaxation {_growth_text(g['full_seconds'])}, bytes per bubble "
                     f"{_growth_text(g['bytes_per_bubble'])}.\n")
        out.append("\n".join(lines))
    return "\n".join(out)


def _md_yardstick(sec):
    from mwsim.bench.yardstick import format_table

    text = format_table(sec["rows"])
    if sec["lammps"]:
        ours = {r["N"]: r for r in sec["rows"] if r["threads"] == 1}
        text += ("\n\nLAMMPS in the same run (same start; pair_style harmonic/cut with "
                 "k = 1/(2σ²), r_c = σ per type pair; min_style fire with mwsim's FIRE "
                 "parameters: timestep 0.1, tmax 5, delaystep 5, alpha0 0.1, dmax 0.1; "
                 "min_modify norm max; minimize 0 1e-10; one MPI rank; time of `minimize` "
                 "only):\n\n| N | LAMMPS s (mean ± sd) | steps | µs / particle-step | "
                 "final max \\|F\\| | energy | mwsim energy | mwsim s (1 thread) |\n"
                 "|---|---|---|---|---|---|---|---|\n")
        text += "\n".join(
            f"| {r['N']} | {_pm(r['seconds'], r['seconds_std'])} | {r['steps']} | "
            f"{_pm(r['us_per_particle_step'], r['us_std'])} | {r['fmax']:.1e} | "
            f"{r['energy']:.6f} | "
            f"{_g(ours.get(r['N'], {}).get('energy'), '.6f')} | "
            f"{_pm(ours[r['N']]['seconds'], ours[r['N']]['seconds_std']) if r['N'] in ours else '—'} |"
            for r in sec["lammps"])
        text += ("\n\nBoth stop at max |F_i| < 1e-10 in different local minima of the same "
                 "energy landscape (FIRE paths from a random start diverge), so the energies "
                 "agree only roughly.")
    else:
        text += f"\n\nLAMMPS: skipped — {sec['lammps_note']}."
    return text


def _md_mw_target(sec):
    lines = ["| N | pairwise FIRE s (one thread) | pairwise steps | MW s | MW steps | "
             f"MW / pairwise | ≤ {sec['target']:g} | converged (residual) |", "|" + "---|" * 8]
    for r in sec["rows"]:
        pair = (f"{r['pairwise_seconds']:.3g}" + (f" (mean of {r['pairwise_repeats']}, the "
                                                   "yardstick table)"
                                                   if r["pairwise_repeats"] > 1 else " (one run)"))
        steps = (f"{r['mw_prerelax_steps']} two-body + {r['mw_steps']} MW"
                 if r["mw_prerelax_steps"] else str(r["mw_steps"]))
        src = " (the scaling row)" if r["mw_source"] == "scaling" else " (one run)"
        lines.append(f"| {r['N']} | {pair} | {r['pairwise_steps']} | {r['mw_seconds']:.3g}{src} "
                     f"| {steps} | {r['ratio']:.2f} | {'yes' if r['met'] else 'no'} | "
                     f"{r['mw_converged']} ({_g(r['mw_residual'], '.1e')}) |")
    lines.append(
        f"\nIssue 3's second benchmark: the relaxed yardstick (seed 0) relaxed again under "
        f"Morse-Witten ({_mw_full_text()}; radii as bubble radii, numba's threads), target "
        f"at most {sec['target']:g}× the pairwise FIRE time on one thread. One start per size is one sample: the MW path "
        "(which rearrangements, which local minimum) and its steps change from start to "
        "start. Means over many starts, with their standard errors and the ratio of total "
        "times: `python -m mwsim.bench.engine_mw --seeds …`, docs/engine.md \"Performance\".")
    return "\n".join(lines)


def _md_model(sec):
    cf = sec["capillary_closed_form"]["curves"]
    lines = ["Closed forms on the unit cell, f_B from 0.05 to 0.98·min(f_B*, 1):\n",
             "| W_C/2R0 | max \\|ΔL_B/2R0\\| two-body | max relative error of f_C two-body | "
             "largest MW f_C |", "|---|---|---|---|"]
    for c in cf:
        lines.append(f"| {c['confinement']} | {c['max_err_L_B']:.3e} | {c['max_rel_err_f_C']:.3f} "
                     f"| {c['max_f_C_mw']:.3f} |")
    if any(c["max_f_C_mw"] > 1.0 for c in cf):
        lines.append("\nWhere the largest MW f_C exceeds 1 the points are past the model's nominal "
                     "validity (f < 1; eq. XCf3 still has a negative definite solution up to f_B*), "
                     "so the errors there compare two extrapolations.")
    lines.append("\nEngine, each model against Morse-Witten (Newton to 1e-10):\n")
    lines.append("| scene | N | model | contacts MW / model (differing) | max \\|ΔF\\| γR0 | "
                 "mean \\|ΔF\\| / mean F_MW | max \\|Δr\\| R0 | max \\|ΔL_B\\| R0 | "
                 "pressure MW → model (rel. err.) |")
    lines.append("|" + "---|" * 9)
    for scene, ent in sec["engine"].items():
        for m, e in ent["models"].items():
            pr = "—"
            if "pressure" in e:
                pr = f"{e['pressure_ref']:.4f} → {e['pressure']:.4f} ({e['rel_pressure_err']:.2%})"
            lines.append(f"| {scene} | {ent['N']} | {m} | {e['contacts_ref']} / {e['contacts']} "
                         f"({e['contacts_only_one']}) | {e['max_abs_force_err']:.3e} | "
                         f"{e['rel_mean_force_err']:.2%} | {e['max_displacement']:.3e} | "
                         f"{_g(e.get('max_err_L_B'), '.3e')} | {pr} |")
    return "\n".join(lines)


def _md_evolver(sec):
    if sec.get("skipped"):
        return f"Skipped: {sec['note']}."
    lines = ["| L_B (R0) | level | facets (whole bubble) | Evolver s (one run, not repeated) | group | F_vw | p·A | F_MW | "
             "(F_MW − F_vw)/F_vw |", "|" + "---|" * 9]
    for r in sec["rows"]:
        for g, v in r["groups"].items():
            rel = "—" if v["rel_err_mw"] is None else f"{v['rel_err_mw']:+.2%}"
            lines.append(f"| {r['L_B']} | {r['level']} | {r['facets_full']} | {r['seconds']:.1f} | "
                         f"{g} | {v['force_vw']:.4f} | {v['force_pA']:.4f} | "
                         f"{_g(v['force_mw'], '.4f')} | {rel} |")
    return ("Unit cell W_C/2R0 = 0.95 (octant mesh), forces per plane in γR0; the mesh error of "
            "F_vw at low levels is a few % (docs/evolver.md), so differences below that are not "
            "resolved here.\n\n" + "\n".join(lines))


_MARKDOWN = {"speed_error": ("Speed against error: the capillary scene", _md_speed),
             "scaling": ("Scaling with N", _md_scaling),
             "yardstick": ("The pairwise yardstick (and LAMMPS)", _md_yardstick),
             "mw_target": ("Morse-Witten against the pairwise yardstick (target ≤ "
                           f"{MW_TARGET_RATIO:g}×)", _md_mw_target),
             "model_error": ("Model error: two-body and harmonic against Morse-Witten", _md_model),
             "evolver": ("Morse-Witten against Surface Evolver", _md_evolver)}


NOTES = """## How to read these figures

* **Scaling, time per step**: a fixed number of steps (``steps timed``) from the start each
  model really starts from: the pairwise FIRE from the random yardstick start, Morse-Witten
  from the relaxed pairwise packing (its first steps solve the inner problem from zero and
  take more projected-Newton iterations than later ones, so these ms/step are above the
  per-step cost late in a relaxation: full relaxation seconds / full steps in the same row
  is the average over a whole one, with the L-BFGS method). Full relaxations (force_tol
  1e-10) only up to the sizes shown; above that the time to converge is not measured, not
  extrapolated.
* **Memory**: tracemalloc peak of one fixed-step run divided by N (tracemalloc sees every
  numpy array the kernels use; it slows numpy, so it is a separate run from the timings).
* **Growth exponent**: least squares of log t on log N over the rows shown, ± the standard
  error of the slope (0 with two points: no error estimate).
* **Model error**: the harmonic law uses the engine's default stiffness k = 1 γR0² (not fitted
  to Morse-Witten), so its error mostly measures that choice; the two-body law uses Lacasse's
  κ(z), α(z) with z = 6 (the paper's value for trains) in the train and the packing alike. In
  the periodic capillary cell L_B is fixed by the period for every model, so the length error
  of the two-body law is the closed-form one (first table).
* **Surface Evolver**: a low refinement level (octant mesh); its own mesh error is a few %
  (docs/evolver.md measures it), so only differences larger than that are resolved.
* Not covered: LAMMPS whenever the ``lammps`` module is absent (noted in its section); timings
  with two threads outside the yardstick table.
"""


def render_markdown(data: dict, figures: dict) -> str:
    """The report text; ``figures`` maps section → relative PNG path."""
    m = data["machine"]
    load = ", ".join(f"{v:.2f}" for v in m["load_average"])
    load_end = ", ".join(f"{v:.2f}" for v in m.get("load_average_end") or [])
    parts = [
        "# Benchmarks (`mwsim bench" + (" --quick" if data["quick"] else "") + "`)\n",
        "Generated by `mwsim bench`; do not edit by hand (machine-readable data: "
        "`benchmarks.json`).\n",
        f"Machine: {m['cpu']}, {m['cores']} cores, Python {m['python']}, numpy {m['numpy']}, "
        f"numba {m['numba']}; run at {m['utc']} UTC; load average (1, 5, 15 min) {load} at the "
        f"start, {load_end} at the end; total {data['total_seconds']:.0f} s. Timings: wall "
        f"clock, mean ± sample sd over {data['config']['repeats']} repeats, numba compilation "
        f"excluded; pairwise on one thread unless stated, the Morse-Witten inner solve on "
        f"numba's {m.get('numba_threads', '?')} threads. The machine is shared, so a figure "
        f"is no better "
        f"than the load allows (see docs/performance.md: ±30 % between runs).\n",
    ]
    for name in SECTIONS:
        if name not in data:
            continue
        title, fn = _MARKDOWN[name]
        sec = data[name]
        parts.append(f"## {title}\n")
        if "error" in sec:
            parts.append(f"Not measured: {sec['error']}\n")
            continue
        parts.append(fn(sec) + "\n")
        if name in figures:
            parts.append(f"![{title}]({figures[name]})\n")
        la = sec.get("load_average")
        if la:
            parts.append(f"_Section took {sec['section_seconds']:.1f} s; load average at its "
                         f"end {la[0]:.2f}._\n")
    parts.append(NOTES)
    return "\n".join(parts)


def write_report(data: dict, out_dir="docs") -> dict:
    """Write benchmarks.md, benchmarks.json and benchmarks/*.png under ``out_dir``;
    returns {"markdown", "json", "figures": {section: path}}."""
    out = Path(out_dir)
    fig_dir = out / "benchmarks"
    fig_dir.mkdir(parents=True, exist_ok=True)
    figures = {}
    for name, fname in FIGURES.items():
        sec = data.get(name)
        if not sec or "error" in sec or sec.get("skipped"):
            continue
        _PLOTTERS[name](sec, fig_dir / fname)
        figures[name] = f"benchmarks/{fname}"
    md = out / "benchmarks.md"
    md.write_text(render_markdown(data, figures))
    js = out / "benchmarks.json"
    js.write_text(json.dumps(data, indent=1, allow_nan=False))
    return {"markdown": str(md), "json": str(js),
            "figures": {k: str(out / v) for k, v in figures.items()}}
