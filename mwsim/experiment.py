r"""The paper's experiment, simulated: bubble trains in square capillaries (``mwsim experiment``).

Ginot et al. trap trains of about 20 equal bubbles in square capillaries
(W_C = 0.6–1.0 mm) of SDS solution (γ = 0.034 N/m), at confinements W_C/2R0 = 1.0, 0.93,
0.91 and 0.83, tilt β = 0–30° and Bo = 0.044–0.087, and plot the force on bubble n, from
the buoyancy of the bubbles below it (section "Force calculation"), against its length.
Their measured points are not available; this module simulates every train with the
engine (Morse-Witten, many-body, gravity included, with no knowledge of Appendix A) and
draws, over the theory:

* per-bubble f(n) = (4π/3) Bo (n − ½) sin β (the paper's force calculation) against the
  simulated L_B/2R0 — "simulated" in the figures;
* the Bo → 0 Morse-Witten curve (eq. XBF4) with its wall force (eq. XCf3), and the
  effective two-body curve (eq. masonlaw) — "theory";
* the Appendix A lines (gravity, for each train's Bo and β) — "theory, Appendix A";
* the same unit cell under the extended law past MW's small-deformation limit
  (docs/mw-extended.md, :mod:`mwsim.theory.capillary_extended`) — "mw-extended", beside
  MW's curves: where the two part, the experiment's larger forces tell them apart.

Each capillary width gives R0 = W_C/(2c) and Bo = Δρ g R0²/γ (Δρ = 998.2 kg/m³, water at
20 °C, gas density neglected as in the paper). The paper's two examples are kept exactly:
W_C = 0.775 mm at W_C/2R0 = 1.0 (Bo ≈ 0.044) and W_C = 1 mm at 0.91 (Bo ≈ 0.087). The top
bubbles of a long train at 30° would pass the point where the model has a solution, so each
train's length is chosen for its tilt: the largest n ≤ 20 whose top contact force
n (4π/3) Bo sin β stays below 90 % of the confinement's validity limit f_B*
(:func:`mwsim.theory.capillary.validity_limit`). Points past f = 1 are kept and marked.
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass

import numpy as np

GAMMA = 0.034            # N/m (pendant drop, paper section "Materials")
DELTA_RHO = 998.2        # kg/m³, water at 20 °C; air neglected
G = 9.80665              # m/s²
MAX_BUBBLES = 20
TILTS_DEG = (0.0, 5.0, 10.0, 15.0, 20.0, 25.0, 30.0)
#: (W_C/2R0, W_C in mm): the paper's confinements; 1.0 and 0.91 are its two examples
CAPILLARIES = ((1.0, 0.775), (0.93, 0.90), (0.91, 1.0), (0.83, 0.80))
SAFETY = 0.9
#: the extended law's curves (docs/mw-extended.md) are drawn up to this film force (γR0),
#: past MW's turning point at every confinement, where the law still has solutions
EXTENDED_F_MAX = 1.6


@dataclass
class TrainSpec:
    """One simulated train: W_C/2R0, the width W_C (mm), the tilt β (degrees), its bubbles."""

    confinement: float
    width_mm: float
    tilt_deg: float
    count: int

    @property
    def R0_mm(self) -> float:
        """Bubble radius R0 = W_C/(2c), mm."""
        return self.width_mm / (2.0 * self.confinement)

    @property
    def bond(self) -> float:
        """Bond number Bo = Δρ g R0²/γ (dimensionless)."""
        return DELTA_RHO * G * (self.R0_mm * 1e-3) ** 2 / GAMMA


@dataclass
class TrainResult:
    """One simulated train, per bubble n = 1 (bottom) .. count.

    ``L_B_over_2R0`` the simulated axial length (dimensionless); ``f_paper`` f(n) of the
    paper's force calculation, ``f_top_sim`` the simulated top-contact force and
    ``f_wall_sim`` the simulated mean wall force, all in γR0 (NaN when the relaxation
    raised, with ``error`` saying why); ``residual`` the relaxation's final force residual;
    ``wall_s`` the wall-clock time of the relaxation, s.
    """

    spec: TrainSpec
    converged: bool
    residual: float
    L_B_over_2R0: np.ndarray
    f_paper: np.ndarray           # f(n), the paper's force calculation
    f_top_sim: np.ndarray         # simulated top-contact force of each bubble
    f_wall_sim: np.ndarray        # simulated mean wall force of each bubble
    wall_s: float
    reason: str = ""
    error: str | None = None


def train_length(confinement: float, bond: float, tilt_deg: float) -> int:
    """Number of bubbles in a train: the most (≤ 20) whose top force stays below 0.9 f_B*."""
    from mwsim.theory.capillary import validity_limit

    unit = 4.0 * math.pi / 3.0 * bond * math.sin(math.radians(tilt_deg))
    if unit <= 0.0:
        return MAX_BUBBLES
    return int(max(1, min(MAX_BUBBLES, math.floor(SAFETY * validity_limit(confinement) / unit))))


def plan(tilts=TILTS_DEG, capillaries=CAPILLARIES) -> list[TrainSpec]:
    """Every train of the reproduction (confinements × tilts), as :class:`TrainSpec`."""
    specs = []
    for c, w in capillaries:
        for t in tilts:
            spec = TrainSpec(c, w, float(t), 0)
            spec.count = train_length(c, spec.bond, t)
            specs.append(spec)
    return specs


def simulate_train(spec: TrainSpec, force_tol: float = 1e-10) -> TrainResult:
    """Relax one train under Morse-Witten (Newton) and measure each bubble: a :class:`TrainResult`.

    ``force_tol`` is the relaxation's force tolerance, γR0.
    """
    from mwsim.engine.relax import relax
    from mwsim.errors import ModelValidityError
    from mwsim.scenes.builders import capillary_train
    from mwsim.theory.capillary import experiment_forces

    t0 = time.perf_counter()
    scene = capillary_train(spec.count, spec.confinement, tilt_deg=spec.tilt_deg, bond=spec.bond,
                            end_cap=True)
    n = np.arange(1, spec.count + 1)
    f_paper = np.asarray(experiment_forces(n, spec.tilt_deg, spec.bond).f, dtype=float).reshape(-1)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            res = relax(scene, "morse-witten", method="newton", force_tol=force_tol,
                        max_steps=50_000)
    except ModelValidityError as exc:
        nan = np.full(spec.count, np.nan)
        return TrainResult(spec, False, math.inf, nan, f_paper, nan, nan,
                           time.perf_counter() - t0, error=str(exc))
    top = np.zeros(spec.count)
    wall = np.zeros(spec.count)
    nwall = np.zeros(spec.count)
    t = res.contacts
    for c in range(len(t)):
        a, b = int(t.a[c]), int(t.b[c])
        if b < 0:
            if t.wall_name[c] == "cap":
                top[a] = t.f_a[c]
            else:
                wall[a] += t.f_a[c]
                nwall[a] += 1
        else:
            lo, hi = (a, b) if res.positions[a, 2] < res.positions[b, 2] else (b, a)
            top[lo] = t.force[c] / res.radii[lo]
    return TrainResult(spec, bool(res.converged), float(res.residual),
                       res.axial_length / 2.0, f_paper, top,
                       np.divide(wall, 4.0), time.perf_counter() - t0, res.reason)


def run_experiment(specs=None, progress: bool = False) -> list[TrainResult]:
    """Simulate every train of :func:`plan` (or ``specs``): one :class:`TrainResult` each."""
    specs = plan() if specs is None else specs
    out = []
    it = specs
    if progress:
        from tqdm import tqdm
        it = tqdm(specs, unit="train", leave=False)
    for spec in it:
        out.append(simulate_train(spec))
    return out


def results_json(results: list[TrainResult]) -> list[dict]:
    """Per-train JSON records (lengths in mm or 2R0, forces in γR0; missing values null, no NaN)."""
    def clean(a):
        return [None if not np.isfinite(v) else float(v) for v in np.asarray(a, float)]

    rows = []
    for r in results:
        s = r.spec
        rows.append({"confinement": s.confinement, "width_mm": s.width_mm, "R0_mm": s.R0_mm,
                     "bond": s.bond, "tilt_deg": s.tilt_deg, "count": s.count,
                     "converged": r.converged, "error": r.error, "wall_s": r.wall_s,
                     "bubbles": [{"n": i + 1, "f": float(r.f_paper[i]),
                                  "L_B_over_2R0": clean(r.L_B_over_2R0)[i],
                                  "f_top_simulated": clean(r.f_top_sim)[i],
                                  "f_wall_simulated": clean(r.f_wall_sim)[i],
                                  "above_validity": bool(r.f_paper[i] > 1.0)}
                                 for i in range(s.count)]})
    return rows


def figure_force_length(results: list[TrainResult], path: str) -> str:
    """Fig. 6 in spirit: f (γR0) against L_B/2R0 per confinement, written to *path*; returns it."""
    return _save(draw_force_length(results), path)


def figure_gravity(results: list[TrainResult], path: str) -> str:
    """Fig. 7 in spirit: the two examples per tilt, Bo → 0 and Appendix A lines; returns *path*."""
    return _save(draw_gravity(results), path)


def _save(fig, path: str) -> str:
    import matplotlib.pyplot as plt

    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def _pyplot():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def draw_force_length(results: list[TrainResult]):
    """The open matplotlib Figure of :func:`figure_force_length` (its lines hold the plotted
    data: theory curves and, per train, the simulated points (L_B/2R0, f(n)))."""
    plt = _pyplot()

    from mwsim.theory.capillary import (axial_length, two_body_prediction, validity_limit,
                                        wall_force)
    from mwsim.theory.capillary_extended import unit_cell as extended_unit_cell

    confs = sorted({r.spec.confinement for r in results}, reverse=True)
    ncol = 2 if len(confs) > 1 else 1
    nrow = math.ceil(len(confs) / ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(5.2 * ncol, 3.9 * nrow), squeeze=False)
    cmap = plt.get_cmap("viridis")
    for ax, c in zip(axes.flat, confs):
        fstar = validity_limit(c)
        fb = np.linspace(1e-4, 0.999 * fstar, 300)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            L = axial_length(fb, c)
            fC = wall_force(fb, c)
        ax.plot(L, fb, "r-", lw=1.6, label="MW theory f_B (eq. XBF4)")
        ax.plot(L, fC, "k-", lw=1.2, label="MW theory f_C (eq. XCf3)")
        ok = fb <= 2.5
        tb = two_body_prediction(fb[ok], c)
        ax.plot(np.asarray(tb.L_B_over_2R0), fb[ok], "r--", lw=1.2, label="two-body theory f_B")
        fx = np.linspace(1e-4, EXTENDED_F_MAX, 120)
        Lx, fCx = extended_unit_cell(fx, c)
        ax.plot(Lx, fx, "-", color="C0", lw=1.4, label="mw-extended f_B")
        ax.plot(Lx, fCx, "-", color="C9", lw=1.1, label="mw-extended f_C")
        for r in (r for r in results if r.spec.confinement == c):
            color = cmap(r.spec.tilt_deg / 30.0)
            valid = r.f_paper <= 1.0
            L_sim = r.L_B_over_2R0
            ax.plot(L_sim[valid], r.f_paper[valid], "o", ms=4, color=color)
            ax.plot(L_sim[~valid], r.f_paper[~valid], "o", ms=4, mfc="none", color=color)
            ax.plot(L_sim, r.f_wall_sim, "s", ms=2.5, color=color, alpha=0.6)
        ax.axhline(1.0, color="0.6", lw=0.8, ls=":")
        ax.set_title(f"W_C/2R0 = {c:g}", fontsize=10)
        ax.set_xlabel("L_B / 2R0")
        ax.set_ylabel("f = F/γR0")
        ax.set_ylim(0, min(2.0, 1.08 * max(fstar, float(np.nanmax(fC)))))
    for ax in list(axes.flat)[len(confs):]:
        ax.set_visible(False)
    from matplotlib.lines import Line2D
    handles, labels = axes[0][0].get_legend_handles_labels()
    handles += [Line2D([], [], marker="o", ls="", color="0.3", label="simulated f(n), f ≤ 1"),
                Line2D([], [], marker="o", ls="", mfc="none", color="0.3",
                       label="simulated f(n), f > 1 (past validity)"),
                Line2D([], [], marker="s", ms=3, ls="", color="0.3", label="simulated wall force")]
    fig.legend(handles=handles, loc="lower center", ncol=3, fontsize=8, frameon=False)
    fig.subplots_adjust(bottom=0.16, top=0.9, wspace=0.28, hspace=0.38, right=0.86)
    cax = fig.add_axes([0.89, 0.2, 0.018, 0.65])
    sm = plt.cm.ScalarMappable(cmap=cmap, norm=plt.Normalize(0, 30))
    fig.colorbar(sm, cax=cax, label="tilt β (deg)")
    fig.suptitle("Simulated bubble trains (Morse-Witten engine, gravity included): f(n) from the "
                 "paper's force calculation\nagainst the simulated L_B/2R0; lines: theory (Bo → 0)",
                 fontsize=10)
    return fig


def draw_gravity(results: list[TrainResult]):
    """The open matplotlib Figure of :func:`figure_gravity` (per example and tilt, the
    simulated points and the Appendix A line share one colour)."""
    plt = _pyplot()

    from mwsim.theory import appendix_a
    from mwsim.theory.capillary import axial_length, validity_limit

    examples = [(1.0, 0.775), (0.91, 1.0)]
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.2))
    cmap = plt.get_cmap("plasma")
    for ax, (c, w) in zip(axes, examples):
        rs = [r for r in results if r.spec.confinement == c and r.spec.width_mm == w]
        if not rs:
            ax.set_visible(False)
            continue
        Bo = rs[0].spec.bond
        fstar = validity_limit(c)
        fb = np.linspace(1e-4, min(0.999 * fstar, 1.6), 200)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            ax.plot(axial_length(fb, c), fb, "r-", lw=1.8, label="MW theory, Bo → 0")
        for r in rs:
            color = cmap(r.spec.tilt_deg / 35.0)
            ax.plot(r.L_B_over_2R0, r.f_paper, "o", ms=4, color=color,
                    label=f"simulated, β = {r.spec.tilt_deg:g}°")
            fm_min = appendix_a.minimum_mean_force(Bo, r.spec.tilt_deg)
            fm = np.linspace(max(fm_min, 1e-4) * 1.0001, min(0.95 * fstar, 1.6), 60)
            Ls = []
            for f in fm:
                try:
                    with warnings.catch_warnings():
                        warnings.simplefilter("ignore")
                        Ls.append(appendix_a.solve_mean(f, c, Bo, r.spec.tilt_deg).L_B_over_2R0)
                except Exception:          # past the model's solution: stop the line
                    Ls.append(np.nan)
            ax.plot(Ls, fm, "--", lw=1.0, color=color)
        ax.set_title(f"W_C = {w} mm, W_C/2R0 = {c:g}, Bo = {Bo:.3f}")
        ax.set_xlabel("L_B / 2R0")
        ax.set_ylabel("f = F/γR0")
        ax.legend(fontsize=7, title="dashed: theory, Appendix A", title_fontsize=7)
    fig.tight_layout()
    return fig
