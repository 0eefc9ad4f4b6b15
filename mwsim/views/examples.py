"""Small, physically consistent trajectories to try the views on (and to test them).

Each writer solves the Morse-Witten law (:mod:`mwsim.models.morse_witten`) for its scene
and writes an H5MD file with :class:`mwsim.io.h5md.TrajectoryWriter` (R0 = 1, γ = 1):

* :func:`write_plates` — one bubble squeezed between two plates;
  both contacts carry f with x = (f/4π) ln(f/8π) (eq. interactionlaw for two opposite
  contacts, G(π) = 5/24π, eq. Gpi);
* :func:`write_capillary_cell` — the capillary unit cell: one bubble, 4 walls and its own
  image along the periodic axis z (6 contacts: x_C = W_C/2R0 − 1, x_B = L/2R0 − 1);
* :func:`write_capillary_train` — a vertical train in a square capillary, the mirror image
  of the paper's buoyant train (Appendix A, β = 90°): drops denser than the liquid rest on
  a floor. Counting n = 1 from the free top drop, drop n carries (n−1)(4π/3)Bo on its top
  contact and n(4π/3)Bo on its bottom one; its four wall forces solve
  x_C = s(f_C) − G(π) f_C − 2G(π/2) f_C − G(π/2)(f_bot + f_top) at fixed x_C; centres are
  stacked from the floor so that each film satisfies R x_top + R x_bot = δ (R = 1).
"""

from __future__ import annotations

import math

import numpy as np

from mwsim.errors import InputError
from mwsim.models import morse_witten as mw

_AXES6 = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float)


def _observables(forces, energy=0.0, residual=0.0, pressure=None):
    f = np.asarray(forces, float)
    return {"energy": energy, "residual": residual, "pressure": pressure,
            "max_force": float(f.max()) if f.size else 0.0}


def write_plates(path, gap: float = 1.8, radius: float = 1.0):
    """One bubble (radius R) centred between plates z = 0 and z = gap (one frame).

    Returns the solved forces f (γR) of the bottom and top contacts.
    """
    from mwsim.io.h5md import Frame, TrajectoryWriter

    walls = (["bottom", "top"], np.array([[0, 0, 0], [0, 0, gap]], float),
             np.array([[0, 0, 1.0], [0, 0, -1.0]]))
    x = gap / (2.0 * radius) - 1.0
    sol = mw.solve_bubble(np.array([[0, 0, -1.0], [0, 0, 1.0]]), [x, x])
    f = sol.forces
    contacts = {"a": [0, 0], "b": [-1, -1], "wall": [0, 1], "shift": np.zeros((2, 3)),
                "force": f * radius, "x_a": sol.x, "x_b": [0.0, 0.0],
                "gap": [radius * x, radius * x]}
    with TrajectoryWriter(path, [radius], [0, 0, 0], walls, parameters={"model": "mw"}) as w:
        w.append(Frame(step=0, positions=[[0, 0, gap / 2.0]], contacts=contacts,
                       observables=_observables(f, sol.energy)))
    return f


def write_capillary_cell(path, confinement: float = 0.91, length: float = 1.9):
    """Capillary unit cell: walls at ±W/2 (W = 2·confinement), periodic z of edge ``length``.

    Returns the six forces (γR0): 4 walls then the self contact (same force on both sides).
    """
    from mwsim.io.h5md import Frame, TrajectoryWriter

    W = 2.0 * confinement
    names = ["+x", "-x", "+y", "-y"]
    pts = np.array([[W / 2, 0, 0], [-W / 2, 0, 0], [0, W / 2, 0], [0, -W / 2, 0]])
    nrm = -np.sign(pts) * (pts != 0)
    xc, xb = confinement - 1.0, length / 2.0 - 1.0
    sol = mw.solve_bubble(_AXES6, [xc, xc, xc, xc, xb, xb])
    f = sol.forces
    contacts = {"a": [0, 0, 0, 0, 0], "b": [-1, -1, -1, -1, 0], "wall": [0, 1, 2, 3, -1],
                "shift": [[0, 0, 0]] * 4 + [[0, 0, 1]], "force": f[:5],
                "x_a": sol.x[:5], "x_b": [0, 0, 0, 0, sol.x[5]],
                "gap": [xc, xc, xc, xc, length - 2.0]}
    with TrajectoryWriter(path, [1.0], [0, 0, length], (names, pts, nrm),
                          parameters={"model": "mw"}) as w:
        w.append(Frame(step=0, positions=[[0, 0, length / 2]], contacts=contacts,
                       observables=_observables(f, sol.energy)))
    return f


def _wall_force(xc, f_bot, f_top):
    """f_C with four equal wall contacts at fixed x_C, axial forces given (1-D root)."""
    from scipy.optimize import brentq

    g_pi, g_half = float(mw.green(math.pi)), float(mw.green(math.pi / 2))

    def resid(fc):
        return float(mw.s(fc)) - g_pi * fc - 2 * g_half * fc - g_half * (f_bot + f_top) - xc

    if resid(1e-300) <= 0.0:  # the free surface does not reach the walls
        return 0.0
    return brentq(resid, 1e-300, mw.F_TURN, xtol=1e-15, rtol=1e-14)


def capillary_train_state(n_bubbles: int = 4, confinement: float = 0.91, bond: float = 0.03):
    """(positions (N,3) in R0, contact table (forces γR0), walls) of a sedimented train.

    See the module doc for the construction.
    """
    if not (isinstance(n_bubbles, (int, np.integer)) and n_bubbles >= 1):
        raise InputError(f"n_bubbles must be an integer ≥ 1, got {n_bubbles!r}")
    if not bond >= 0:
        raise InputError(f"bond must be ≥ 0, got {bond}")
    xc = confinement - 1.0
    unit = 4.0 * math.pi / 3.0 * bond
    rows = {k: [] for k in ("a", "b", "wall", "shift", "force", "x_a", "x_b", "gap")}

    def add(*vals):
        for key, v in zip(rows, vals):
            rows[key].append(v)

    pos, z, x_top_prev = [], 0.0, 0.0
    for i in range(n_bubbles):               # i = 0 rests on the floor
        f_bot, f_top = (n_bubbles - i) * unit, (n_bubbles - i - 1) * unit
        fc = _wall_force(xc, f_bot, f_top)
        f = np.array([fc, fc, fc, fc, f_top, f_bot])
        x = mw.displacements(_AXES6, f)
        z = 1.0 + x[5] if i == 0 else z + (1.0 + x_top_prev) + (1.0 + x[5])
        pos.append([0.0, 0.0, z])
        if fc > 0:
            for k in range(4):
                add(i, -1, k, [0, 0, 0], fc, x[k], 0.0, xc)
        if i == 0:
            add(i, -1, 4, [0, 0, 0], f_bot, x[5], 0.0, x[5])
        else:
            add(i - 1, i, -1, [0, 0, 0], f_bot, x_top_prev, x[5], x_top_prev + x[5])
        x_top_prev = x[4]
    W = 2.0 * confinement
    names = ["+x", "-x", "+y", "-y", "floor"]
    pts = np.array([[W / 2, 0, 0], [-W / 2, 0, 0], [0, W / 2, 0], [0, -W / 2, 0], [0, 0, 0]])
    nrm = np.array([[-1, 0, 0], [1, 0, 0], [0, -1, 0], [0, 1, 0], [0, 0, 1]], float)
    return np.array(pos), {k: np.asarray(v) for k, v in rows.items()}, (names, pts, nrm)


def write_capillary_train(path, n_bubbles: int = 4, confinement: float = 0.91,
                          bond: float = 0.03, frames: int = 1):
    """Sedimented train (see module doc); ``frames`` frames with Bo ramped up to ``bond``.

    The walls do not move, so every frame is consistent with the static H5MD walls.
    ``/parameters`` hold ``bond`` and ``gravity`` = (0, 0, −1): the drops sink.
    Returns the contact table of the last frame.
    """
    from mwsim.io.h5md import Frame, TrajectoryWriter

    _, contacts, walls = capillary_train_state(n_bubbles, confinement, bond)
    with TrajectoryWriter(path, np.ones(n_bubbles), [0, 0, 0], walls,
                          parameters={"model": "mw", "bond": bond,
                                      "gravity": np.array([0.0, 0.0, -1.0])}) as w:
        for i in range(frames):
            bo = bond * (i + 1) / frames
            pos, contacts, _ = capillary_train_state(n_bubbles, confinement, bo)
            w.append(Frame(step=i, positions=pos, contacts=contacts,
                           observables=_observables(contacts["force"], residual=10.0 ** (-2 - 3 * i))))
    return contacts
