"""The text of the ``mwsim bench`` report (docs/benchmarks.md): markdown tables and notes.

:func:`render_markdown` turns the measured data (the JSON-ready dict of
:func:`mwsim.bench.report.run_bench`) into the report: a machine line, one section per
measured part (a table, its description, its figure and the section's time and load), and
the notes on how to read them. Units as measured: lengths R0, forces γR0, pressures γ/R0,
times s (wall clock), memory bytes.
"""

from __future__ import annotations

from mwsim.bench.measure import MW_FULL, MW_TARGET_RATIO, SECTIONS

#: the full MW relaxation's method (MW_FULL["method"]) in words
MW_FULL_TEXT = {"lbfgs": "L-BFGS on the radial residual (mwsim.engine.lbfgs), preconditioned "
                         "by the contact stiffness (mwsim.engine.precondition), to 1e-10",
                "newton": "FIRE to max |r| = 1e-5, then Newton",
                "fire": "FIRE to 1e-10"}
#: its first stage (MW_FULL["prerelax"]) in words
MW_PRERELAX_TEXT = {"two-body": "after a two-body stage (the two-body law relaxed by "
                                "L-BFGS to max |r| < 1e-3, in the time)"}


def _pm(m, s, fmt=".3g"):
    """"m ± s" in ``fmt`` ("—" when there is no value)."""
    return "—" if m is None else f"{m:{fmt}} ± {s:{fmt}}"


def _g(v, fmt=".2e"):
    """``v`` in ``fmt`` ("—" when there is no value)."""
    return "—" if v is None else f"{v:{fmt}}"


def _md_speed(sec):
    lines = ["| scene | method | force_tol | wall s (mean ± sd) | iterations | residual | "
             "err f_B | err f_C | err L_B | model error | converged |", "|" + "---|" * 11]
    for r in sec["rows"]:
        scene = "unit cell" if r["count"] == 1 else f"train of {r['count']}"
        model = r.get("model_error")
        lines.append(f"| {scene} | {r['method']} | {r['force_tol']:.0e} | "
                     f"{_pm(r['seconds'], r['seconds_std'])} | {r['iterations']} | "
                     f"{_g(r['residual'])} | {_g(r['err_f_B'])} | {_g(r['err_f_C'])} | "
                     f"{_g(r['err_L_B'])} | "
                     f"{'—' if model is None else f'{100 * model:.1f} %'} | "
                     f"{r['converged']} |")
    cf = sec["closed_form"]
    return (f"Scene: W_C/2R0 = {sec['confinement']}, period L_B = {sec['period']} R0, Bo = 0; "
            f"centres moved by up to 0.01 R0 (seed 1) before relaxing. Closed form (eqs. "
            f"XBF4, XCf3): f_B = {cf['f_B']:.10f}, f_C = {cf['f_C']:.10f} γR0. Errors are the "
            f"largest over contacts (forces, γR0) and bubbles (L_B, R0). In the unit cell "
            f"L_B is the period itself (the bubble touches its own image), so its L_B error "
            f"is 0 by construction. The model error is the largest estimated relative "
            f"force error of a contact of the relaxed scene against Surface Evolver "
            f"(docs/model-error.md): the solver's errors above fall with force_tol, the "
            f"model's does not.\n\n" + "\n".join(lines))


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

    return (format_table(sec["rows"]) + "\n\nThe fused pairwise FIRE "
            "(`mwsim.engine.fused_pairwise.fire_relax_pairwise`) called directly, numba "
            "compilation excluded. LAMMPS on the same starts, through `mwsim run` and with "
            "process start included, is the first section of this report.")


def _stat(st, fmt=".3g", se=True):
    """"median" or "mean ± se" of a _stats dict ("—" when empty)."""
    if not st or st.get("n", 0) == 0:
        return "—"
    if not se:
        return f"{st['median']:{fmt}}"
    err = "—" if st["se"] is None else f"{st['se']:{fmt}}"
    return f"{st['mean']:{fmt}} ± {err}"


def _md_peers(sec):
    """The headline: mwsim run on scenario files against LAMMPS (mwsim.bench.peers)."""
    starts = len(sec["seeds"])
    parts = [
        "The yardstick start (radii 0.5 / 0.7 half and half, uniform random positions, "
        "periodic cube at φ = 0.70) in the units of a scenario file (R0 = the mean radius), "
        f"N = {', '.join(str(n) for n in sec['sizes'])}, {starts} start(s) (seeds "
        f"{', '.join(str(x) for x in sec['seeds'])}), relaxed to max_i |F_i| < 1e-10 γR0 by "
        "`mwsim run FILE --json` on a custom scenario file (a fresh interpreter, numba's cache "
        "warm) and by LAMMPS's `lmp` on the same scene (`pair_style harmonic/cut` with "
        "K = k/(2σ²), r_c = σ, k = 1; `min_style fire` with mwsim's FIRE parameters, "
        "`min_modify norm max`, `minimize 0.0 1e-10`), taking turns start by start, thread "
        "for thread: LAMMPS serial against one numba thread, LAMMPS on T OpenMP threads "
        "(`-sf omp`) against T numba threads. Methods: harmonic FIRE, harmonic L-BFGS, "
        "Morse-Witten (the two-body stage, then L-BFGS). **Time to solution**: the whole "
        "process, start included, seconds. **Per step**: the relaxation's own time / "
        "(steps · N) (LAMMPS's loop time; mwsim's `wall_s`), µs.\n"]
    if sec.get("lammps_skipped"):
        parts.append(f"LAMMPS: skipped: {sec['lammps_skipped']}.\n")
    else:
        lam = sec["lammps"]
        parts.append(f"LAMMPS: {lam['version']}, OPENMP package "
                     f"{'present' if lam['openmp'] else 'absent'}"
                     + (f"; threaded runs skipped: {sec['lammps_threads_skipped']}"
                        if sec.get("lammps_threads_skipped") else "") + ".\n")
    parts.append("**The speed targets** (docs/performance.md, \"The targets\"), judged from "
                 "this section's numbers:\n")
    lines = ["| target | value | limit | status |", "|---|---|---|---|"]
    for t in sec["targets"]:
        val = "—" if t["value"] is None else f"{t['value']:.3g}"
        lines.append(f"| {t['what']} | {val} | {t['limit']:g} | **{t['status']}** |")
    parts.append("\n".join(lines) + "\n")
    lines = ["| N | threads | code | starts (converged) | time to solution s, median | "
             "mean ± se | µs / particle-step, median | steps, median | time to solution / "
             "LAMMPS, median | mean ± se | per step / LAMMPS, median |", "|" + "---|" * 11]
    for e in sec["summary"].values():
        lines.append(f"| {e['N']} | {e['threads']} | {e['code']} | {e['seconds']['n']} "
                     f"({e['converged']}) | {_stat(e['seconds'], se=False)} | "
                     f"{_stat(e['seconds'])} | {_stat(e['us_per_particle_step'], se=False)} | "
                     f"{_stat(e['steps'], '.0f', se=False)} | "
                     f"{_stat(e.get('ratio_seconds'), '.3g', se=False)} | "
                     f"{_stat(e.get('ratio_seconds'))} | "
                     f"{_stat(e.get('ratio_per_step'), '.3g', se=False)} |")
    parts.append("\n".join(lines) + "\n")
    if sec["energy_checks"]:
        lines = ["| N | seed | LAMMPS energy of mwsim's relaxed packing (`run 0`) | "
                 "Σ (k/2)(1 − d/σ)² of it | relative difference |", "|---|---|---|---|---|"]
        lines += [f"| {c['N']} | {c['seed']} | {c['lammps']:.12g} | {c['reference']:.12g} | "
                  f"{c['rel_diff']:.1e} |" for c in sec["energy_checks"]]
        parts.append("The law's conversion, checked: the energy LAMMPS computes for the "
                     "packing mwsim's harmonic FIRE relaxed, against the sum over contacts "
                     "computed from its positions (γR0²):\n\n" + "\n".join(lines) + "\n")
    if sec["memory"]:
        lines = ["| N | traced bytes / bubble | ru_maxrss growth bytes / bubble | converged | "
                 "steps |", "|---|---|---|---|---|"]
        lines += [f"| {m['N']} | {m['traced_bytes_per_bubble']:.0f} | "
                  f"{m['rss_growth_bytes_per_bubble']:.0f} | {m['converged']} | {m['steps']} |"
                  for m in sec["memory"]]
        parts.append("Memory of the Morse-Witten relaxation timed above (two-body stage, "
                     "preconditioned L-BFGS; `mwsim.bench.peers.memory_peak`: a subprocess, "
                     "after a warm-up run, seed 0):\n\n" + "\n".join(lines) + "\n")
    lines = ["| N | seed | threads | code | time to solution s | steps | µs / particle-step "
             "| final max \\|F_i\\| | harmonic energy γR0² | converged |", "|" + "---|" * 10]
    for r in sec["rows"]:
        lines.append(f"| {r['N']} | {r['seed']} | {r['threads']} | {r['code']} | "
                     f"{r['seconds']:.3g} | {r['steps']} | {r['us_per_particle_step']:.3g} | "
                     f"{_g(r.get('fmax'), '.1e')} | {_g(r.get('energy'), '.6f')} | "
                     f"{r['converged']} |")
    parts.append("Every run (the JSON holds the same rows). The two codes' FIRE paths from "
                 "one start end in nearby local minima, not the same one, so their final "
                 "energies agree only roughly:\n\n" + "\n".join(lines))
    return "\n".join(parts)


def _md_mw_target(sec):
    T = sec["threads"]
    lines = ["| N | starts (converged) | MW steps, mean | MW / pairwise (one thread): median "
             "| mean ± se | Σ MW / Σ pairwise | starts ≤ target | thread for thread "
             f"({T} and {T}): median | mean ± se | Σ MW / Σ pairwise | median ≤ "
             f"{sec['target']:g} (one thread) |", "|" + "---|" * 11]
    for s in sec["summary"]:
        one, tft = s["convention"], s["thread_for_thread"]
        lines.append(f"| {s['N']} | {s['starts']} ({s['converged']}) | {s['mw_steps_mean']:.0f} "
                     f"| {one['median']:.2f} | {_stat(one, '.2f')} | {one['total_ratio']:.2f} | "
                     f"{one['under_target']} of {one['n']} | {tft['median']:.2f} | "
                     f"{_stat(tft, '.2f')} | {tft['total_ratio']:.2f} | "
                     f"{'yes' if s['met'] else 'no'} |")
    lines.append(
        f"\nThe Morse-Witten benchmark of docs/performance.md (\"The targets\", "
        f"\"Reading the ratio MW / pairwise\"): each start's yardstick relaxed by the fused "
        f"pairwise FIRE, then relaxed again under Morse-Witten with `mwsim.relax` "
        f"({_mw_full_text()}; radii as bubble radii, {T} numba thread(s)). The target, at most "
        f"{sec['target']:g}× the pairwise FIRE time on one thread, is judged on the median over "
        "the starts; thread for thread divides by the pairwise FIRE on the same threads. Every "
        "start:\n")
    lines += ["| N | seed | pairwise s (1 thread) | pairwise steps | pairwise s "
              f"({T} threads) | MW s | MW steps | MW / pairwise | thread for thread | "
              "converged (residual) |", "|" + "---|" * 10]
    for r in sec["rows"]:
        steps = (f"{r['mw_prerelax_steps']} two-body + {r['mw_steps']} MW"
                 if r["mw_prerelax_steps"] else str(r["mw_steps"]))
        lines.append(f"| {r['N']} | {r['seed']} | {r['pairwise_seconds']:.3g} | "
                     f"{r['pairwise_steps']} | {r['pairwise_seconds_threads']:.3g} | "
                     f"{r['mw_seconds']:.3g} | {steps} | {r['ratio']:.2f} | "
                     f"{r['ratio_thread_for_thread']:.2f} | "
                     f"{r['mw_converged']} ({_g(r['mw_residual'], '.1e')}) |")
    return "\n".join(lines)


def _median(st, fmt=".3g"):
    """"median ± its standard error" of a :func:`mwsim.bench.compression.stats` ("—" for
    none; the median alone for one value)."""
    if st is None:
        return "—"
    if st["median_se"] is None:
        return f"{st['median']:{fmt}}"
    return _pm(st["median"], st["median_se"], fmt)


def _md_compression(sec):
    t = sec["targets"]
    lines = ["| N | seeds | threads | MW s: median ± se | states | s per state | MW stops at "
             "φ | two-body s: median ± se | MW / two-body: median ± se | "
             f"MW ≤ {t['mw_seconds']:g} s | ratio ≤ {t['ratio']:g} |", "|" + "---|" * 11]
    for s in sec["summary"]:
        j = s["targets"]
        verdict = ({True: "yes", False: "no"} if j["judged"] else {None: "not judged"})
        lines.append(
            f"| {s['N']} | {s['seeds']} | {s['threads']} | "
            f"{_median(s['mw_seconds'])} | "
            f"{s['mw_states']['median']:.0f} | {s['mw_seconds_per_state']['median']:.3g} | "
            f"{s['mw_stop_gas_fraction']['min']:.4f}–{s['mw_stop_gas_fraction']['max']:.4f} | "
            f"{_median(s['two_body_seconds'])} | {_median(s['ratio'], '.2f')} | "
            f"{verdict[j['mw_seconds_met']]} | "
            f"{verdict[j['ratio_met']]} |")
    why = [f"N = {s['N']}: {s['targets']['why']}" for s in sec["summary"]
           if not s["targets"]["judged"]]
    lines.append(
        f"\nA full Morse-Witten compression through `mwsim.protocols.compress` (the code "
        f"`mwsim run` executes on a `[protocol] kind = \"compress\"` scenario): a "
        f"polydisperse packing (p = {sec['polydispersity']:g}, a random start quenched by "
        f"harmonic FIRE at φ = {sec['start']:g}) compressed in steps of {sec['step']:g} until "
        f"the law has no solution, then the same start under the two-body law over the same "
        f"gas fractions; {sec['threads']} numba thread(s), compilation excluded, the last, "
        f"failed MW attempt in the time. The targets: at N = {t['N']} on {t['threads']} "
        f"threads over ≥ {t['min_seeds']} seeds, the median MW compression within "
        f"{t['mw_seconds']:g} s and the median per-seed ratio MW / two-body within "
        f"{t['ratio']:g}; medians ± 1.2533 s/√n." + (" Not judged: " + "; ".join(why) + "."
                                                     if why else ""))
    lines += ["\nEvery run:\n", "| N | seed | MW s | states | iterations | stopped (φ) | "
              "two-body s | two-body iterations | MW / two-body |", "|" + "---|" * 9]
    for r in sec["rows"]:
        mw, two = r["mw"], r["two_body"] or {}
        lines.append(f"| {r['N']} | {r['seed']} | {mw['seconds']:.3g} | {mw['states']} | "
                     f"{mw['iterations']} | {mw['stopped']['reason']} "
                     f"({mw['stopped']['gas_fraction']:.4f}) | "
                     f"{_g(two.get('seconds'), '.3g')} | {two.get('iterations', '—')} | "
                     f"{_g(r['ratio'], '.2f')} |")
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


_MARKDOWN = {"peers": ("Against LAMMPS, through `mwsim run`: the speed targets", _md_peers),
             "speed_error": ("Speed against error: the capillary scene", _md_speed),
             "scaling": ("Scaling with N", _md_scaling),
             "yardstick": ("The pairwise yardstick (and LAMMPS)", _md_yardstick),
             "mw_target": ("Morse-Witten against the pairwise yardstick (target ≤ "
                           f"{MW_TARGET_RATIO:g}×)", _md_mw_target),
             "compression": ("A full Morse-Witten compression against the two-body law "
                             "(targets)", _md_compression),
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
* **Memory**: in the first section, the tracemalloc peak (and the ru_maxrss growth) of the
  Morse-Witten relaxation the section times, in a subprocess of its own, divided by N; in
  the scaling tables, the tracemalloc peak of one fixed-step run divided by N (tracemalloc
  sees every numpy array the kernels use; it slows numpy, so it is never a timed run).
* **Growth exponent**: least squares of log t on log N over the rows shown, ± the standard
  error of the slope (0 with two points: no error estimate).
* **Model error**: the harmonic law uses the engine's default stiffness k = 1 γR0² (not fitted
  to Morse-Witten), so its error mostly measures that choice; the two-body law uses Lacasse's
  κ(z), α(z) with z = 6 (the paper's value for trains) in the train and the packing alike. In
  the periodic capillary cell L_B is fixed by the period for every model, so the length error
  of the two-body law is the closed-form one (first table).
* **Surface Evolver**: a low refinement level (octant mesh); its own mesh error is a few %
  (docs/evolver.md measures it), so only differences larger than that are resolved.
* Not covered: LAMMPS when the ``[peers]`` extra is not installed (the first section says
  "skipped" and why); timings with two threads outside the first section, the yardstick
  table and the thread-for-thread MW ratio.
"""


def merged_note(sec: dict) -> str:
    """The line under a section measured by another run and merged into the report
    (:func:`mwsim.bench.report.merge_reports`): that run's machine and time (the threads
    a section ran on are in its own text); "" for a section of the report's own run."""
    m = (sec.get("merged") or {}).get("machine")
    if not m:
        return ""
    return (f"\n_Measured by a separate run merged into this report: {m.get('cpu', '?')}, "
            f"{m.get('cores', '?')} cores, Python {m.get('python', '?')}, numba "
            f"{m.get('numba', '?')}, run at {m.get('utc', '?')} UTC._\n")


def stale_note(name: str, exc: KeyError) -> str:
    """The text of a section whose stored data lack a key the current report needs (data
    written by an older mwsim, kept by a merge): what is missing and how to remeasure it."""
    return (f"Not rendered: the stored data of this section were written by an older "
            f"mwsim and lack {exc}; measure it again with `mwsim bench --sections {name} "
            f"--merge`.")


def section_text(name: str, sec: dict, fn) -> str:
    """``fn(sec)``, the markdown of section ``name``, or :func:`stale_note` where the
    stored data lack a key it reads."""
    try:
        return fn(sec)
    except KeyError as exc:
        return stale_note(name, exc)


def render_markdown(data: dict, figures: dict) -> str:
    """The report text; ``figures`` maps section → relative PNG path."""
    m = data["machine"]
    load = ", ".join(f"{v:.2f}" for v in m["load_average"])
    load_end = ", ".join(f"{v:.2f}" for v in m.get("load_average_end") or [])
    parts = [
        "# Benchmarks (`mwsim bench" + (" --quick" if data["quick"] else "") + "`)\n",
        "Generated by `mwsim bench`; do not edit by hand (machine-readable data: "
        + ("`benchmarks-quick.json`" if data["quick"] else "`benchmarks.json`") + ").\n",
        f"Machine: {m['cpu']}, {m['cores']} cores, Python {m['python']}, numpy {m['numpy']}, "
        f"numba {m['numba']}; run at {m['utc']} UTC; load average (1, 5, 15 min) {load} at the "
        f"start, {load_end} at the end; total {data['total_seconds']:.0f} s. Timings: wall "
        f"clock, mean ± sample sd over {data['config']['repeats']} repeats, numba compilation "
        f"excluded (the first section: whole processes, start included, thread for "
        f"thread); elsewhere pairwise on one thread unless stated, the Morse-Witten inner "
        f"solve on numba's {m.get('numba_threads', '?')} threads. The machine may be "
        f"shared, so a figure is no better than the load allows: each section gives the "
        f"load average at its end.\n",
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
        parts.append(section_text(name, sec, fn) + "\n")
        if name in figures:
            parts.append(f"![{title}]({figures[name]})\n")
        la = sec.get("load_average")
        if la:
            parts.append(f"_Section took {sec['section_seconds']:.1f} s; load average at its "
                         f"end {la[0]:.2f}._\n")
        note = merged_note(sec)
        if note:
            parts.append(note.strip() + "\n")
    parts.append(NOTES)
    return "\n".join(parts)

