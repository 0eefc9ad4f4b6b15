"""Matplotlib figures a physicist expects from a run (Agg backend; import is lazy).

* :func:`force_length_figure` — capillary scenes: per-bubble force f_B against the axial
  length L_B/2R0 (eq. XB: x_B = L_B/2R0 − 1), with the Bo → 0 closed form
  L_B/2R0 = 1 + x_B(f_B) of :func:`mwsim.theory.capillary.axial_length` (eqs. XBF2, XCf3,
  XBF4) for each confinement W_C/2R0 given;
* :func:`residual_figure` — residual history (γR0, log scale) of a trajectory;
* :func:`force_distribution_figure` — P(f) of contact forces, normalised by the mean
  (histogram density, so ∫P = 1), linear and log axes;
* :func:`compare_figure` — two or more models side by side (``mwsim compare``);
* :func:`protocol_figure` — a protocol's trajectory: P(f/⟨f⟩) of chosen states, the
  osmotic pressure Π(φ) (γ/R0) and the coordination z(φ) with and without rattlers, from
  the file's /observables/states (:func:`mwsim.io.h5md.read_observables`).

Every function writes ``path`` (format from the suffix) when given, and returns the
matplotlib Figure. Figures use matplotlib's constrained layout, so titles, axis labels and
tick labels of neighbouring panels never overlap; log axes label their decades only.
"""

from __future__ import annotations

import os

import numpy as np

from mwsim.errors import InputError


def _plt():
    import matplotlib

    if matplotlib.get_backend().lower() not in ("agg", "pdf", "svg", "ps", "cairo") \
            and not os.environ.get("DISPLAY"):
        matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def _subplots(plt, nrows=1, ncols=1, **kw):
    """``plt.subplots`` with the constrained layout (no overlapping text)."""
    return plt.subplots(nrows, ncols, layout="constrained", **kw)


def _decades_only(axis) -> None:
    """Label a log axis at its decades only (the minor labels crowd each other)."""
    from matplotlib.ticker import NullFormatter

    axis.set_minor_formatter(NullFormatter())


def _finish(fig, path):
    if path is not None:
        fig.savefig(os.fspath(path), dpi=120, bbox_inches="tight")
    return fig


def _array(values, name: str) -> np.ndarray:
    a = np.asarray(values, dtype=np.float64).ravel()
    if a.size == 0:
        raise InputError(f"{name}: no values to plot")
    if not np.all(np.isfinite(a)):
        raise InputError(f"{name}: values must be finite ({int((~np.isfinite(a)).sum())} are not)")
    return a


def force_length_figure(lengths, forces, path=None, *, confinement=None, labels=None,
                        title: str | None = None):
    """f_B (γR0) against L_B/2R0 per bubble, with the MW closed form where ``confinement`` given.

    ``lengths``: axial lengths L_B/2R0 (units of 2R0; the engine measures them);
    ``forces``: matching bubble–bubble forces f_B. Either may be a list of arrays (one
    series per scene, named by ``labels``). ``confinement``: W_C/2R0 (number or list) for
    the theory curve f_B ↦ 1 + x_B(f_B).
    """
    plt = _plt()
    Ls = lengths if isinstance(lengths, (list, tuple)) and np.ndim(lengths[0]) else [lengths]
    Fs = forces if isinstance(forces, (list, tuple)) and np.ndim(forces[0]) else [forces]
    if len(Ls) != len(Fs):
        raise InputError(f"lengths has {len(Ls)} series but forces has {len(Fs)}")
    fig, ax = _subplots(plt, figsize=(5.5, 4.0))
    for i, (L, F) in enumerate(zip(Ls, Fs)):
        L, F = _array(L, "lengths"), _array(F, "forces")
        if L.shape != F.shape:
            raise InputError(f"lengths ({L.size}) and forces ({F.size}) must match per bubble")
        lab = labels[i] if labels else ("bubbles" if len(Ls) == 1 else f"series {i}")
        ax.plot(L, F, "o", ms=5, label=lab)
    if confinement is not None:
        from mwsim.theory.capillary import axial_length, validity_limit

        for c in np.atleast_1d(confinement):
            fmax = min(validity_limit(float(c)), 1.0)
            fb = np.linspace(1e-4, fmax, 200)
            ax.plot(axial_length(fb, float(c), warn=False), fb, "-", lw=1.2,
                    label=f"MW, Bo → 0, $W_C/2R_0$ = {float(c):g}")
    ax.set_xlabel("axial length $L_B/2R_0$")
    ax.set_ylabel("bubble–bubble force $f_B$ [$\\gamma R_0$]")
    ax.set_title(title or "force against length")
    ax.legend(fontsize=8)
    return _finish(fig, path)


def residual_history(traj) -> tuple[np.ndarray, np.ndarray]:
    """(steps, residuals) of an H5MD trajectory's /observables/residual (valid entries)."""
    from mwsim.io.h5md import _open_read, complete_frames
    from mwsim.views.scene import _read

    def read(path):
        with _open_read(path) as f:
            n = complete_frames(f)
            g = f["observables/residual"]
            ok = g["valid"][:n].astype(bool)
            return g["step"][:n][ok], g["value"][:n][ok]

    return _read(traj, read)


def residual_figure(steps, residuals=None, path=None, *, tol: float | None = None):
    """Residual (γR0) against step on a log axis; ``steps`` may be a trajectory path instead."""
    plt = _plt()
    if residuals is None:
        steps, residuals = residual_history(steps)
    s, r = _array(steps, "steps"), _array(residuals, "residuals")
    if s.shape != r.shape:
        raise InputError(f"steps ({s.size}) and residuals ({r.size}) must have the same length")
    fig, ax = _subplots(plt, figsize=(5.5, 3.8))
    pos = r > 0
    ax.semilogy(s[pos], r[pos], ".-", lw=1)
    _decades_only(ax.yaxis)
    if tol is not None:
        ax.axhline(tol, color="k", ls="--", lw=0.8, label=f"tolerance {tol:g}")
        ax.legend(fontsize=8)
    ax.set_xlabel("step")
    ax.set_ylabel("max residual force [$\\gamma R_0$]")
    ax.set_title("relaxation")
    return _finish(fig, path)


def force_distribution(forces, bins: int = 30) -> tuple[np.ndarray, np.ndarray]:
    """(bin centres of f/⟨f⟩, density P) over the loaded contacts (f > 0); ∫P d(f/⟨f⟩) = 1."""
    f = _array(forces, "forces")
    f = f[f > 0]
    if f.size == 0:
        raise InputError("forces: no loaded contact (all f = 0)")
    if not (isinstance(bins, (int, np.integer)) and bins >= 1):
        raise InputError(f"bins must be a positive integer, got {bins!r}")
    x = f / f.mean()
    dens, edges = np.histogram(x, bins=bins, density=True)
    return 0.5 * (edges[1:] + edges[:-1]), dens


def force_distribution_figure(forces, path=None, *, bins: int = 30, label: str | None = None):
    """P(f/⟨f⟩) of contact forces (dimensionless), linear and semi-log panels; the Figure."""
    plt = _plt()
    c, p = force_distribution(forces, bins)
    fig, axes = _subplots(plt, 1, 2, figsize=(8.5, 3.6))
    for ax, log in zip(axes, (False, True)):
        ax.step(c, p, where="mid", label=label)
        if log:
            ax.set_yscale("log")
            _decades_only(ax.yaxis)
        ax.set_xlabel("$f/\\langle f\\rangle$")
        ax.set_ylabel("$P(f/\\langle f\\rangle)$")
    axes[0].set_title(f"contact forces ({int(np.sum(np.asarray(forces) > 0))} loaded)")
    if label:
        axes[0].legend(fontsize=8)
    return _finish(fig, path)


def compare_figure(table: dict, path=None, *, reference: str | None = None,
                   x: str | None = None, title: str | None = None):
    """Compare models: ``table[model][quantity]`` → 1-D array (same length for every model).

    One row of panels per quantity (e.g. "force", "length"): left, the values against the
    index (bubble or contact id) for every model; right, each model against ``reference``
    (default: the first model) with the identity line. ``x``: a quantity to use as the
    abscissa of the left panels instead of the index (e.g. "length" for f against L).
    """
    plt = _plt()
    if not isinstance(table, dict) or len(table) < 2:
        raise InputError("table must map two or more model names to {quantity: array}")
    models = list(table)
    ref = reference or models[0]
    if ref not in table:
        raise InputError(f"reference {ref!r} is not a model of the table ({', '.join(models)})")
    quantities = [q for q in table[ref] if q != x]
    for m in models:
        missing = set(table[ref]) - set(table[m])
        if missing:
            raise InputError(f"model {m!r} lacks quantities {sorted(missing)}")
    if not quantities:
        raise InputError("table: no quantity to plot")
    fig, axes = _subplots(plt, len(quantities), 2, figsize=(9.0, 3.3 * len(quantities)),
                          squeeze=False)
    for row, q in zip(axes, quantities):
        r = _array(table[ref][q], f"{ref}.{q}")
        for m in models:
            v = _array(table[m][q], f"{m}.{q}")
            if v.shape != r.shape:
                raise InputError(f"{m}.{q} has {v.size} values, {ref}.{q} has {r.size}")
            absc = _array(table[m][x], f"{m}.{x}") if x else np.arange(v.size)
            row[0].plot(absc, v, "o-" if not x else "o", ms=4, lw=0.8, label=m)
            if m != ref:
                row[1].plot(r, v, "o", ms=4, label=m)
        lo, hi = float(r.min()), float(r.max())
        row[1].plot([lo, hi], [lo, hi], "k--", lw=0.8, label="identity")
        row[0].set_xlabel(x or "index")
        row[0].set_ylabel(q)
        row[1].set_xlabel(f"{q} ({ref})")
        row[1].set_ylabel(f"{q} (other models)")
        row[0].legend(fontsize=8)
        row[1].legend(fontsize=8)
    fig.suptitle(title or f"models compared ({', '.join(models)})")
    return _finish(fig, path)


def state_force_distribution(edges, counts) -> tuple[np.ndarray, np.ndarray]:
    """(bin centres of f/⟨f⟩, density P) of one state's stored force histogram:
    P = counts / (Σ counts · bin width), so that ∫P d(f/⟨f⟩) = 1."""
    edges = np.asarray(edges, dtype=float)
    counts = np.asarray(counts, dtype=float)
    total = counts.sum()
    if total == 0:
        raise InputError("force histogram: the state has no loaded contact")
    return 0.5 * (edges[1:] + edges[:-1]), counts / (total * np.diff(edges))


def protocol_figure(traj, path=None, *, states=None, title: str | None = None):
    """P(f/⟨f⟩) of the chosen states, Π(φ) and z(φ) of a protocol trajectory; the Figure.

    ``traj``: an H5MD file of ``mwsim run`` on a ``[protocol]`` scenario. ``states``: the
    state indices (``step`` of /observables/states) whose force distribution is drawn,
    default the first and the last. Panels: P(f/⟨f⟩) (one step line per state, labelled
    by its φ), the osmotic pressure Π (γ/R0) against the gas fraction φ, and the mean
    coordination z and its value without rattlers z_nonrattler against φ.
    """
    from mwsim.io.h5md import read_observables

    obs = read_observables(traj)
    if not obs or obs["step"].size == 0:
        raise InputError(f"{os.fspath(traj)}: no protocol state to plot "
                         f"(a file of mwsim run on a [protocol] scenario holds them)")
    steps = [int(s) for s in obs["step"]]
    chosen = sorted({steps[0], steps[-1]}) if states is None else [int(s) for s in states]
    missing = [s for s in chosen if s not in steps]
    if missing:
        raise InputError(f"states {missing}: not in the file (states {steps[0]}..{steps[-1]})")
    plt = _plt()
    fig, axes = _subplots(plt, 1, 3, figsize=(12.0, 3.6))
    hist = obs["force_histogram"]
    for s in chosen:
        row = steps.index(s)
        c, p = state_force_distribution(hist["edges"], hist["counts"][row])
        axes[0].step(c, p, where="mid", label=f"state {s}, φ = {obs['gas_fraction'][row]:.4f}")
    axes[0].set_xlabel("$f/\\langle f\\rangle$")
    axes[0].set_ylabel("$P(f/\\langle f\\rangle)$")
    axes[0].set_title("contact forces")
    axes[0].legend(fontsize=8)
    phi = obs["gas_fraction"]
    axes[1].plot(phi, obs["pressure"], "o-", ms=4, lw=1, label="Π")
    axes[1].set_xlabel("gas fraction φ")
    axes[1].set_ylabel("osmotic pressure Π [$\\gamma/R_0$]")
    axes[1].set_title("equation of state")
    axes[2].plot(phi, obs["z"], "o-", ms=4, lw=1, label="z")
    axes[2].plot(phi, obs["z_nonrattler"], "s--", ms=4, lw=1, label="z without rattlers")
    axes[2].set_xlabel("gas fraction φ")
    axes[2].set_ylabel("mean coordination z")
    axes[2].set_title("coordination")
    axes[2].legend(fontsize=8)
    if title:
        fig.suptitle(title)
    return _finish(fig, path)
