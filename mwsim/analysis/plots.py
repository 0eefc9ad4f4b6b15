"""Figures of the analysis (matplotlib, imported here only, Agg backend).

* :func:`plot_profile`: the straightened capillary strip (when an image is known) over
  its centre-line grey profile, detected borders marked by red crosses, as in panel (c)
  of the paper's experimental set-up figure;
* :func:`plot_forces`: measured f(n) against L_B/2R0 with the Morse-Witten curve
  (eq. XBF4) and the effective two-body prediction (eq. masonlaw, z = 6).
"""

from __future__ import annotations

import math
import warnings

import numpy as np


def _plt():
    import matplotlib
    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    return plt


def _strip(meas, image):
    """The image resampled along the centre line: rows across, columns along (px)."""
    from scipy import ndimage
    prof = meas.profile
    half = 0.75 * meas.width_mm / meas.pixel_size
    s = prof.position
    t = math.radians(prof.axis_deg)
    ex = np.array([-math.sin(t), math.cos(t)])
    ey = np.array([-math.cos(t), -math.sin(t)])
    offs = np.arange(-half, half + 1)
    pts = (prof.centre_px[:, None, None] + ex[:, None, None] * s[None, None, :]
           + ey[:, None, None] * offs[None, :, None])
    return ndimage.map_coordinates(image, pts.reshape(2, -1), order=1,
                                   mode="nearest").reshape(offs.size, s.size), half


def plot_profile(meas, path, image=None) -> None:
    """Write the profile figure of the measurement *meas* to *path* (PNG); returns None.

    Positions in mm along the centre line from the train bottom; with *image* (the grey
    photograph) the straightened capillary strip is drawn above the profile.
    """
    plt = _plt()
    p = meas.pixel_size
    prof = meas.profile
    x = prof.position * p
    has_img = image is not None and prof.centre_px is not None
    fig, axes = plt.subplots(2 if has_img else 1, 1, sharex=True,
                             figsize=(max(6.0, min(16.0, x[-1] / 2.0 + 4.0)), 5.0 if has_img else 3.2),
                             gridspec_kw={"height_ratios": [1, 1.4]} if has_img else None)
    axes = np.atleast_1d(axes)
    if has_img:
        strip, half = _strip(meas, image)
        axes[0].imshow(strip, cmap="gray", aspect="auto",
                       extent=(x[0], x[-1], half * p, -half * p))
        for z in meas.detection.films:
            axes[0].axvline(z.border * p, color="red", lw=0.6, alpha=0.7)
        axes[0].set_ylabel("across (mm)")
        axes[0].set_title(f"{prof.source}: capillary view and centre-line profile")
    ax = axes[-1]
    ax.plot(x, prof.grey, color="k", lw=0.8)
    films = meas.detection.films
    ok = [z for z in films if not z.flags]
    flagged = [z for z in films if z.flags]
    for group, style, label in ((ok, dict(color="red", marker="x", ms=7, mew=1.5), "border (central spot)"),
                                (flagged, dict(color="orange", marker="x", ms=7, mew=1.5),
                                 "border (flagged)")):
        if group:
            xb = np.array([z.border for z in group])
            ax.plot(xb * p, np.interp(xb, prof.position, prof.grey), ls="none", label=label, **style)
    if meas.poles_px:
        xp = np.array(meas.poles_px)
        ax.plot(xp * p, np.interp(xp, prof.position, prof.grey), ls="none", marker="|", ms=14,
                color="tab:blue", label="free pole (train end)")
    for b in meas.bubbles:
        if b.kind != "interior" or b.flags:
            ax.axvspan(b.start_px * p, b.stop_px * p, color="orange", alpha=0.15)
            ax.text(0.5 * (b.start_px + b.stop_px) * p, ax.get_ylim()[1], b.kind.replace("_", " "),
                    ha="center", va="top", fontsize=7, color="darkorange")
        else:
            ax.text(0.5 * (b.start_px + b.stop_px) * p, ax.get_ylim()[0], f"{b.n}",
                    ha="center", va="bottom", fontsize=7, color="0.3")
    ax.set_xlabel("position along the centre line from the train bottom (mm)")
    ax.set_ylabel("grey value")
    ax.legend(loc="lower right", fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def plot_forces(analysis, path) -> None:
    """Write f(n) (γR0) against L_B/2R0 over the MW and two-body curves to *path*; returns None.

    The curves are those of the analysis' confinement W_C/2R0, the MW one drawn up to its
    stability limit (at most f = 1.5).
    """
    from mwsim.errors import ValidityWarning
    from mwsim.theory.capillary import axial_length, two_body_prediction, validity_limit
    plt = _plt()
    fig, ax = plt.subplots(figsize=(5.5, 4.2))
    c = analysis.confinement
    fmax = min(1.5, max(0.05, 0.999 * validity_limit(c)))
    fb = np.linspace(0.0, fmax, 300)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ValidityWarning)
        L_mw = np.asarray(axial_length(fb, c, warn=False))
        L_tb = np.asarray(two_body_prediction(fb, c).L_B_over_2R0)
    ax.plot(L_mw, fb, color="red", label="Morse-Witten (eq. XBF4)")
    ax.plot(L_tb, fb, color="k", ls="--", label="two-body (Lacasse, z = 6)")
    ax.axhline(1.0, color="0.7", lw=0.8, ls=":")
    pts = [(b.length_over_2R0("exact"), b.f, b.n) for b in analysis.bubbles
           if b.valid and b.f is not None]
    if pts:
        Ls, fs, ns = zip(*pts)
        sc = ax.scatter(Ls, fs, c=ns, cmap="viridis", s=22, zorder=3, label="measured f(n)")
        fig.colorbar(sc, ax=ax, label="bubble n")
        lo = min(min(Ls), float(np.min(L_mw))) - 0.01
        hi = max(max(Ls), float(np.max(L_mw))) + 0.01
        ax.set_xlim(lo, hi)
    ax.set_ylim(0.0, max(0.1, 1.1 * max([p[1] for p in pts] + [0.0])))
    ax.set_xlabel(r"$L_B/2R_0$")
    ax.set_ylabel(r"$f = F/\gamma R_0$")
    ax.set_title(f"W_C/2R0 = {c:.3f}, tilt {analysis.tilt_deg:g}°, Bo = {analysis.bond_exact:.3g}",
                 fontsize=9)
    ax.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)
