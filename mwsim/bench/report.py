"""``mwsim bench``: speed against error, scaling, the yardstick, model error, Surface Evolver.

:func:`run_bench` runs the selected sections and returns one JSON-ready dict;
:func:`write_report` writes ``benchmarks.md``, ``benchmarks.json`` and
``benchmarks/*.png`` into one folder (a quick report: ``benchmarks-quick.md``,
``benchmarks-quick.json``, ``benchmarks-quick/*.png``, beside the full one). The work is
split by responsibility:

* :mod:`mwsim.bench.peers`: the headline section (peers): ``mwsim run`` on scenario files
  against LAMMPS (:mod:`mwsim.bench.lammps`) on the same starts, and the speed targets;
* :mod:`mwsim.bench.measure`: the other timed sections (speed_error, scaling, yardstick,
  mw_target) and the timing helpers;
* :mod:`mwsim.bench.compression`: the full MW compression against the two-body law
  (compression) and its targets;
* :mod:`mwsim.bench.shear`: athermal quasi-static shear under MW against the harmonic law
  (shear) and its target, with the section's text;
* :mod:`mwsim.bench.dynamics`: bubble-steps per second of overdamped dynamics per law
  against N (dynamics), with the section's text;
* :mod:`mwsim.bench.accuracy`: the accuracy sections (model_error, evolver);
* :mod:`mwsim.bench.markdown`: the report's text and tables;
* :mod:`mwsim.bench.plots`: its figures;
* this module: the configurations (QUICK, FULL), the run of the sections, the files.

Units: lengths R0, forces γR0 (γ = 1), pressures γ/R0, times in seconds of wall clock,
memory in bytes. The section functions and constants are importable from here too.
"""

from __future__ import annotations

import json
import math
import time
import warnings
from pathlib import Path

import numpy as np

from mwsim.bench.accuracy import (  # noqa: F401  (re-exported)
    capillary_model_error,
    engine_model_error,
    evolver_section,
    model_error,
)
from mwsim.bench.markdown import (  # noqa: F401  (re-exported)
    MW_FULL_TEXT,
    MW_PRERELAX_TEXT,
    NOTES,
    _md_evolver,
    _md_mw_target,
    merged_note,
    render_markdown,
    section_text,
)
from mwsim.bench.measure import (  # noqa: F401  (re-exported)
    CONFINEMENT,
    DEFAULT_TOLS,
    MW_FULL,
    MW_TARGET_RATIO,
    MW_TILE_BASE,
    PERIOD,
    SECTIONS as MEASURE_SECTIONS,
    SPEED_METHODS,
    _check_tols,
    _mw_start,
    capillary_errors,
    growth_exponent,
    load_average,
    machine_info,
    mean_std,
    mw_target,
    scaling,
    scaling_mw,
    scaling_pairwise,
    speed_error,
    timed_repeats,
    yardstick,
)
from mwsim.bench import dynamics as _dynamics
from mwsim.bench import extended_cost as _extended_cost
from mwsim.bench import frames as _frames
from mwsim.bench import shear as _shear
from mwsim.bench.compression import compression
from mwsim.bench.lammps import lammps_available  # noqa: F401  (re-exported)
from mwsim.bench.peers import peers_section
from mwsim.bench.plots import FIGURES, plot_figures
from mwsim.errors import InputError, MwsimError
from mwsim.progress import Progress

#: the sections that carry their own text (title, markdown of the section's dict): the
#: report places them after those of mwsim.bench.markdown, before its notes
OWN_TEXT = {"shear": ("Athermal quasi-static shear under Morse-Witten (target)",
                      _shear.markdown),
            "dynamics": ("Overdamped dynamics: bubble-steps per second per law",
                         _dynamics.markdown),
            "frames": ("Trajectory frames on the user's path (target)", _frames.markdown),
            "extended_cost": ("The extended law's cost per step against Morse-Witten (target)",
                              _extended_cost.markdown)}
#: every section, in the order of the report
SECTIONS = MEASURE_SECTIONS + tuple(OWN_TEXT)

#: Scaling sizes and the other sizes of the quick and the full report. The full report
#: relaxes MW fully up to the yardstick's largest size (16 384) and leaves 10 000 out of
#: its MW grid. ``starts``: the starts (seeds 0 … starts − 1) of the peers and the
#: mw_target sections; ``peer_sizes``, ``peer_threads``: the sizes and thread counts of
#: the peers section (mwsim.bench.peers), whose targets are set at N = 16 384 over ≥ 8
#: starts on 1 and 2 threads; ``mw_target_sizes``: the sizes of the mw_target section;
#: ``compression_sizes``, ``compression_step``, ``compression_threads``: the sizes, the
#: gas-fraction step and the numba threads of the compression section
#: (mwsim.bench.compression, over the seeds of ``starts``; its targets are set at
#: N = 4096, step 0.0025, 2 threads, ≥ 4 starts); ``shear_sizes``, ``shear_strain``,
#: ``shear_starts``, ``shear_threads``: the sizes, the final strain (steps of 1e-3), the
#: starts (seeds 0 … S − 1) and the numba threads of the shear section
#: (mwsim.bench.shear; its target is set at N = 1000 to strain 1; the full report runs 3
#: starts, each a shear of tens of minutes on a 2-core machine, so that the section's
#: median has a spread without taking most of the report's hours); ``dynamics_sizes``,
#: ``dynamics_starts``, ``dynamics_duration`` (τ), ``dynamics_threads``: those of the
#: dynamics section (mwsim.bench.dynamics); ``frames_sizes``: the sizes of the frames
#: section (mwsim.bench.frames, over the seeds of ``starts``, one thread);
#: ``extended_cost_sizes``, ``extended_cost_starts``: the packing sizes and the starts of
#: the extended_cost section (mwsim.bench.extended_cost, the train and those packings, one
#: thread). The shear and dynamics sections default to one thread: on a machine
#: shared with other processes a second numba thread waits for a descheduled one in every
#: parallel region (docs/performance.md).
QUICK = dict(pair_sizes=(128, 512, 1024, 4096), mw_sizes=(64, 128, 512, 1024, 4096),
             pair_full_max=4096, mw_full_max=128, pair_steps=200, mw_steps=10,
             yardstick_sizes=(1000,), yardstick_threads=(1,), evolver_level=2,
             evolver_lengths=(1.9, 1.85, 1.8), packing_count=32, train_count=4,
             starts=2, peer_sizes=(1024,), peer_threads=(1,), mw_target_sizes=(1000,),
             compression_sizes=(64,), compression_step=0.01, compression_threads=2,
             shear_sizes=(64,), shear_strain=0.01, shear_starts=2, shear_threads=1,
             dynamics_sizes=(64, 128), dynamics_starts=2, dynamics_duration=0.5,
             dynamics_threads=1, frames_sizes=(1024,), extended_cost_sizes=(64,),
             extended_cost_starts=2)
FULL = dict(pair_sizes=(100, 316, 1000, 3162, 10_000, 31_623, 100_000),
            mw_sizes=(100, 316, 1000, 3162, 16_384, 131_072),
            pair_full_max=16_384, mw_full_max=16_384, pair_steps=100, mw_steps=10,
            yardstick_sizes=(1000, 4096, 16_384), yardstick_threads=(1, 2), evolver_level=3,
            evolver_lengths=(1.9, 1.85, 1.8, 1.75), packing_count=64, train_count=8,
            starts=8, peer_sizes=(16_384,), peer_threads=(1, 2),
            mw_target_sizes=(1000, 4096), compression_sizes=(4096,),
            compression_step=0.0025, compression_threads=2,
            shear_sizes=(1000,), shear_strain=1.0, shear_starts=3, shear_threads=1,
            dynamics_sizes=(64, 256, 1000), dynamics_starts=3, dynamics_duration=2.0,
            dynamics_threads=1, frames_sizes=(4096,), extended_cost_sizes=(256, 1000),
            extended_cost_starts=6)
#: the order the sections run in: the peers section first (subprocesses only, on a machine
#: no other section has warmed); the yardstick's one-thread relaxations are kept
#: (mwsim.bench.yardstick.relaxed_yardstick) and are the MW scaling rows' starts
RUN_ORDER = ("peers", "frames", "speed_error", "yardstick", "scaling", "mw_target",
             "compression", "shear", "dynamics", "extended_cost", "model_error", "evolver")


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
    if not (isinstance(cfg["starts"], (int, np.integer)) and cfg["starts"] >= 1):
        raise InputError(f"starts must be an integer ≥ 1, got {cfg['starts']!r}")
    for key in ("shear_starts", "shear_threads", "dynamics_starts", "dynamics_threads",
                "extended_cost_starts"):
        if not (isinstance(cfg[key], (int, np.integer)) and cfg[key] >= 1):
            raise InputError(f"{key} must be an integer ≥ 1, got {cfg[key]!r}")
    if not cfg["peer_threads"] or min(cfg["peer_threads"]) < 1:
        raise InputError(f"peer_threads must be integers ≥ 1, got {cfg['peer_threads']!r}")
    _check_tols(cfg["tols"])
    return cfg


def run_bench(quick: bool = True, progress: bool = True, **overrides) -> dict:
    """Run the sections of :func:`bench_config` (``quick`` or full, with ``overrides``) in
    RUN_ORDER; a JSON-ready dict with ``machine``, ``quick``, ``config``, one entry per
    section (mwsim.bench.measure, mwsim.bench.accuracy) and ``total_seconds`` (s, wall
    clock). A section that fails records its error instead of stopping the others
    (``{"error": message}``). ``progress``: a bar over the sections' tasks on stderr."""
    cfg = bench_config(quick, **overrides)
    secs = cfg["sections"]
    n_tasks = ((len(cfg["tols"]) * 2 * len(SPEED_METHODS) if "speed_error" in secs else 0)
               + (len(cfg["pair_sizes"]) + len(cfg["mw_sizes"]) if "scaling" in secs else 0)
               + ("yardstick" in secs) + ("model_error" in secs)
               + (len(cfg["mw_target_sizes"]) * cfg["starts"] if "mw_target" in secs else 0)
               + (len(cfg["peer_sizes"]) * cfg["starts"] * len(cfg["peer_threads"])
                  if "peers" in secs else 0)
               + (len(cfg["evolver_lengths"]) if "evolver" in secs else 0)
               + (len(cfg["compression_sizes"]) * cfg["starts"]
                  if "compression" in secs else 0)
               + (len(cfg["shear_sizes"]) * cfg["shear_starts"] if "shear" in secs else 0)
               + (len(_dynamics.LAWS) * len(cfg["dynamics_sizes"])
                  * cfg["dynamics_starts"] if "dynamics" in secs else 0)
               + (len(cfg["frames_sizes"]) * cfg["starts"] if "frames" in secs else 0)
               + (len(cfg["extended_cost_sizes"]) + 1 if "extended_cost" in secs else 0))
    bar = Progress(progress, n_tasks, unit="task", leave=True)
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
        "mw_target": lambda: mw_target(cfg["mw_target_sizes"], cfg["starts"],
                                       progress=bar.step),
        "peers": lambda: peers_section(cfg["peer_sizes"], tuple(range(cfg["starts"])),
                                       cfg["peer_threads"], progress=bar.step),
        "compression": lambda: compression(cfg["compression_sizes"],
                                           tuple(range(cfg["starts"])),
                                           cfg["compression_threads"],
                                           cfg["compression_step"], progress=bar.step),
        "shear": lambda: _shear.shear_section(cfg["shear_sizes"],
                                              tuple(range(cfg["shear_starts"])),
                                              cfg["shear_strain"], cfg["shear_threads"],
                                              progress=bar.step),
        "dynamics": lambda: _dynamics.dynamics_section(cfg["dynamics_sizes"],
                                                       tuple(range(cfg["dynamics_starts"])),
                                                       cfg["dynamics_duration"],
                                                       cfg["dynamics_threads"],
                                                       progress=bar.step),
        "extended_cost": lambda: _extended_cost.extended_cost_section(
            cfg["extended_cost_sizes"], tuple(range(cfg["extended_cost_starts"])),
            progress=bar.step),
        "frames": lambda: _frames.frames_section(cfg["frames_sizes"],
                                                 tuple(range(cfg["starts"])),
                                                 progress=bar.step),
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


def _own_section(name: str, sec: dict) -> str:
    """The markdown of an OWN_TEXT section: its title, its text (or why it was not
    measured) and its time and load."""
    title, fn = OWN_TEXT[name]
    if "error" in sec:
        return f"## {title}\n\nNot measured: {sec['error']}\n"
    text = f"## {title}\n\n{section_text(name, sec, fn)}\n"
    la = sec.get("load_average")
    if la:
        text += (f"\n_Section took {sec['section_seconds']:.1f} s; load average at its end "
                 f"{la[0]:.2f}._\n")
    return text + merged_note(sec)


def render_report(data: dict, figures: dict) -> str:
    """The report text: :func:`mwsim.bench.markdown.render_markdown` with the OWN_TEXT
    sections of ``data`` placed before its notes."""
    base = render_markdown(data, figures)
    own = "\n".join(_own_section(n, data[n]) for n in OWN_TEXT if n in data)
    if not own:
        return base
    head = base[:-len(NOTES)] if base.endswith(NOTES) else base
    return head + own + "\n" + (NOTES if base.endswith(NOTES) else "")


#: file stems of the two reports: a quick report never replaces the full one
FULL_STEM = "benchmarks"
QUICK_STEM = "benchmarks-quick"


def report_stem(data: dict) -> str:
    """``benchmarks`` for the full report, ``benchmarks-quick`` for a quick one (``data``
    from :func:`run_bench`), so that ``mwsim bench --quick -o docs`` leaves the committed
    full report (docs/benchmarks.md, .json, benchmarks/) as it is."""
    return QUICK_STEM if data.get("quick") else FULL_STEM


def merge_reports(base: dict, new: dict) -> dict:
    """``base`` (a report's data, as :func:`run_bench` returns it or ``benchmarks.json``
    holds it) with the sections measured in ``new`` put in place of its own: each of them
    carries ``merged``, the machine and configuration of the run that measured it, and
    the report's header (``machine``, ``config``, ``total_seconds``) stays ``base``'s.
    The other sections are kept as they are, and so is a section that failed in ``new``
    (its error is the run's to report, the stored figures stay). So a report is brought
    up to date section by section (``mwsim bench --sections … --merge``) without rerunning
    the hours of the whole. InputError when one is quick and the other full (their sizes
    differ) or ``new`` measured none of the sections."""
    if bool(base.get("quick")) != bool(new.get("quick")):
        raise InputError("--merge: a quick report and a full one measure different sizes; "
                         "merge a quick run into benchmarks-quick.json and a full run into "
                         "benchmarks.json")
    measured = [n for n in SECTIONS if n in new]
    if not measured:
        raise InputError("--merge: the new run measured none of the report's sections "
                         f"({', '.join(SECTIONS)})")
    out = dict(base)
    stamp = {"machine": new.get("machine"), "config": new.get("config")}
    for name in measured:
        if "error" not in new[name] or name not in base:
            out[name] = dict(new[name], merged=stamp)
    return _finite_json(out)


def read_report(path) -> dict:
    """The data of a report file (``benchmarks.json``); InputError naming the file when it
    is missing or is no report."""
    p = Path(path)
    try:
        data = json.loads(p.read_text())
    except FileNotFoundError:
        raise InputError(f"--merge: {p} does not exist: there is no report to merge into "
                         f"(run without --merge first, or give its folder with -o)") from None
    except (OSError, ValueError) as exc:
        raise InputError(f"--merge: {p} is not a benchmark report ({exc})") from None
    if not (isinstance(data, dict) and "machine" in data and "config" in data):
        raise InputError(f"--merge: {p} is not a benchmark report (no machine or config)")
    return data


def report_paths(out_dir, quick: bool) -> dict:
    """{"markdown", "json"}: where the report of a (``quick``) run lives under ``out_dir``."""
    stem = QUICK_STEM if quick else FULL_STEM
    return {"markdown": Path(out_dir) / f"{stem}.md", "json": Path(out_dir) / f"{stem}.json"}


def write_report(data: dict, out_dir="docs") -> dict:
    """Write ``<stem>.md``, ``<stem>.json`` and ``<stem>/*.png`` under ``out_dir``, the stem
    from :func:`report_stem` (benchmarks, or benchmarks-quick for a quick report);
    returns {"markdown", "json", "figures": {section: path}}."""
    stem = report_stem(data)
    out = Path(out_dir)
    fig_dir = out / stem
    fig_dir.mkdir(parents=True, exist_ok=True)
    figures = {name: f"{stem}/{fname}"
               for name, fname in plot_figures(data, fig_dir).items()}
    md = out / f"{stem}.md"
    md.write_text(render_report(data, figures))
    js = out / f"{stem}.json"
    js.write_text(json.dumps(data, indent=1, allow_nan=False))
    return {"markdown": str(md), "json": str(js),
            "figures": {k: str(out / v) for k, v in figures.items()}}
