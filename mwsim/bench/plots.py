"""The figures of the ``mwsim bench`` report (matplotlib, Agg backend, PNG at 90 dpi).

:func:`plot_figures` draws one figure per section in FIGURES from the measured data (the
dicts of :mod:`mwsim.bench.measure` and :mod:`mwsim.bench.accuracy`); a section that is
missing, failed or was skipped gets none. Axes: wall time in s, errors in γR0 (forces) and
R0 (lengths), sizes N in bubbles, memory in bytes per bubble, gas fractions φ.
"""

from __future__ import annotations

from pathlib import Path

#: the figure of each section that has one, as a file name under the figure folder
FIGURES = {"speed_error": "speed_error.png", "scaling": "scaling.png",
           "compression": "compression.png", "model_error": "model_error.png",
           "evolver": "evolver.png"}


def plot_figures(data: dict, fig_dir) -> dict:
    """Draw every section's figure of ``data`` into the folder ``fig_dir`` (which must
    exist); returns {section: file name} of the figures written. A section whose stored
    data lack a key its figure reads (written by an older mwsim, kept by a merge) gets no
    figure; its text says so (mwsim.bench.markdown.stale_note)."""
    written = {}
    for name, fname in FIGURES.items():
        sec = data.get(name)
        if not sec or "error" in sec or sec.get("skipped"):
            continue
        try:
            _PLOTTERS[name](sec, Path(fig_dir) / fname)
        except KeyError:
            continue
        written[name] = fname
    return written


def _plot_speed_error(sec, path):
    """Force error (γR0) and L_B error (R0) against wall time (s), log-log, per scene and
    method."""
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
    """Time per step (s), full relaxation time (s) and traced bytes per bubble against N,
    log-log, both models."""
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
    """Unit-cell closed forms against f_B (γR0): L_B/2R0 and f_C (γR0), MW and two-body."""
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
    """Relative difference of the MW force from Evolver's per plane group against L_B (R0)."""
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


def per_state_medians(rows, law: str, key: str):
    """(gas fractions, medians over the seeds of ``key``) of each state index of the
    ``law`` runs in ``rows`` (compression rows: law "mw" or "two_body"), as far as any seed
    reached."""
    import numpy as np

    runs = [r[law]["per_state"] for r in rows if r.get(law)]
    if not runs:
        return [], []
    phi, med = [], []
    for k in range(max(len(run) for run in runs)):
        at = [run[k] for run in runs if len(run) > k]
        phi.append(float(np.median([s["gas_fraction"] for s in at])))
        med.append(float(np.median([s[key] for s in at])))
    return phi, med


def _plot_compression(sec, path):
    """Seconds and iterations per state against φ, the median over the seeds at each
    state, for each size under Morse-Witten (solid) and the two-body law (dashed)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for N in sorted({r["N"] for r in sec["rows"]}):
        rows = [r for r in sec["rows"] if r["N"] == N]
        colour = None
        for law, style, name in (("mw", "-", "Morse-Witten"), ("two_body", "--", "two-body")):
            for ax, key in zip(axes, ("seconds", "iterations")):
                phi, med = per_state_medians(rows, law, key)
                if phi:
                    ln = ax.plot(phi, med, style, marker=".", color=colour,
                                 label=f"N = {N}, {name}")
                    colour = ln[0].get_color()
    axes[0].set_ylabel("wall seconds per state (median over seeds)")
    axes[1].set_ylabel("iterations per state (median over seeds)")
    for ax in axes:
        ax.set_xlabel("gas fraction φ")
        ax.set_yscale("log")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend(fontsize=8)
    seeds = max((s["seeds"] for s in sec["summary"]), default=0)
    fig.suptitle(f"Quasi-static compression from φ = {sec['start']:g} in steps of "
                 f"{sec['step']:g} ({seeds} seed(s), {sec['threads']} numba thread(s))")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


_PLOTTERS = {"speed_error": _plot_speed_error, "scaling": _plot_scaling,
             "compression": _plot_compression, "model_error": _plot_model_error,
             "evolver": _plot_evolver}
