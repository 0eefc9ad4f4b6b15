r"""What a relaxation returns: the result, its table of loaded contacts, and derived
quantities (virial pressure, axial lengths), in the scene's own bubble numbering.

Units: lengths R0, forces γR0, energies γR0², pressures γ/R0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from mwsim.engine.forcefield import Evaluation
from mwsim.engine.state import Scene
from mwsim.engine.validity import ValidityReport
from mwsim.models.model_error import with_model_error

@dataclass
class ContactTable:
    """Loaded contacts of a result (F > 0), bubble pairs and bubble–wall in one table.

    a, b (−1 for a wall), wall (index, −1 for a pair), wall_name ("" for a pair), shift
    (periodic image of b), normal (unit, a → contact), distance (centre–centre or
    centre–plane, R0), gap δ (R0), force F (γR0), f_a = F/R_a and f_b = F/R_b (0 for a
    wall), x_a, x_b: the dimensionless displacement of each side (contact plane at
    R(1 + x) from that centre; x_b = 0 for a wall).
    """

    a: np.ndarray
    b: np.ndarray
    wall: np.ndarray
    wall_name: list
    shift: np.ndarray
    normal: np.ndarray
    distance: np.ndarray
    gap: np.ndarray
    force: np.ndarray
    f_a: np.ndarray
    f_b: np.ndarray
    x_a: np.ndarray
    x_b: np.ndarray

    def __len__(self) -> int:
        return int(self.a.shape[0])

    @property
    def is_wall(self) -> np.ndarray:
        return self.wall >= 0

    def of_bubble(self, bubble: int) -> np.ndarray:
        """Indices of the contacts that involve ``bubble``."""
        return np.flatnonzero((self.a == bubble) | (self.b == bubble))


@dataclass
class RelaxResult:
    """Outcome of :func:`relax` (units: R0, γR0, γR0²).

    positions (N,3); radii (N,); model; method; contacts (ContactTable, loaded only);
    bubble_energy (N,) and energy U; residual_forces (N,3); residual (max |r_b|);
    residual_history (one value per force evaluation); converged (bool) and reason;
    iterations (L-BFGS + FIRE steps + Newton iterations); validity (ValidityReport); pressure
    (virial Σ_c F_c d_c / 3V for fully periodic scenes, else None); axial_length (N,) L_B
    for scenes with an axis (else None); info (timings, evaluations, inner iterations);
    law (the ContactLaw with its parameters).
    """

    positions: np.ndarray
    radii: np.ndarray
    model: str
    method: str
    contacts: ContactTable
    bubble_energy: np.ndarray
    energy: float
    residual_forces: np.ndarray
    residual: float
    residual_history: np.ndarray
    converged: bool
    reason: str
    iterations: int
    validity: ValidityReport
    pressure: float | None
    axial_length: np.ndarray | None
    scene: Scene | None = None
    info: dict = field(default_factory=dict)
    law: object = None

    def __repr__(self) -> str:
        return (f"RelaxResult(model={self.model!r}, N={self.positions.shape[0]}, "
                f"converged={self.converged}, residual={self.residual:.3g}, "
                f"iterations={self.iterations}, contacts={len(self.contacts)}, "
                f"energy={self.energy:.6g})")


def contact_table(scene: Scene, ev: Evaluation) -> ContactTable:
    """The loaded contacts of an evaluation as a ContactTable."""
    cs = ev.contacts
    m = len(cs)
    xa = np.zeros(m)
    xb = np.zeros(m)
    plus = ev.entry_sign > 0
    xa[ev.entry_contact[plus]] = ev.x_entries[plus]
    xb[ev.entry_contact[~plus]] = ev.x_entries[~plus]
    keep = ev.forces > 0
    # the result's table in int64 whatever the engine's compact dtypes (int32, int8)
    a = cs.a[keep].astype(np.int64)
    b = cs.b[keep].astype(np.int64)
    wall = cs.wall[keep].astype(np.int64)
    # each contact's wall name ("" for a bubble pair: index −1 is the "" appended last)
    names = np.array([*scene.walls.names, ""], dtype=object)[wall].tolist()
    F = ev.forces[keep]
    ra = scene.radii[a]
    rb = np.where(b >= 0, scene.radii[np.maximum(b, 0)], np.inf)
    return ContactTable(a, b, wall, names, cs.shift[keep].astype(np.int64), cs.normal[keep],
                        cs.distance[keep], cs.gap[keep], F, F / ra,
                        np.where(np.isfinite(rb), F / rb, 0.0), xa[keep], xb[keep])


def virial_pressure(scene: Scene, ev: Evaluation) -> float | None:
    """Π = Σ_c F_c d_c / (3V) (γ/R0) for a fully periodic scene, else None."""
    V = scene.box.volume
    if V is None:
        return None
    cs = ev.contacts
    return float(np.sum(ev.forces * cs.distance) / (3.0 * V))


def axial_lengths(scene: Scene, ev: Evaluation) -> np.ndarray | None:
    """L_B of each bubble along ``scene.axis`` (R0): between its two contact planes.

    Toward each end (±axis) the extent is h/|u·â| for the loaded contact whose direction u
    is closest to that end (|u·â| > cos 45°), h = R_b(1 + x) its plane's distance; where
    there is none, the free pole of the law, R_b · ``ContactLaw.free_pole`` (Morse-Witten:
    r(±â) = R_b[1 − Σ_j G f_j]; pairwise laws: the undeformed R_b).
    """
    if scene.axis is None:
        return None

    n = scene.n_bubbles
    ax = np.zeros(3)
    ax[scene.axis] = 1.0
    out = np.zeros(n)
    F_e = ev.forces[ev.entry_contact]
    dirs = ev.entry_dir
    for b in range(n):
        lo, hi = ev.offsets[b], ev.offsets[b + 1]
        R = scene.radii[b]
        u = dirs[lo:hi]
        f = F_e[lo:hi] / R
        loaded = f > 0
        total = 0.0
        for sgn in (1.0, -1.0):
            proj = sgn * (u @ ax)
            cand = loaded & (proj > math.cos(math.radians(45.0)))
            if np.any(cand):
                i = np.flatnonzero(cand)[np.argmax(proj[cand])]
                total += R * (1.0 + ev.x_entries[lo + i]) / proj[i]
            elif np.any(loaded):
                total += R * ev.law.free_pole(u[loaded], f[loaded], sgn * ax)
            else:
                total += R
        out[b] = total
    return out


def _table_in_scene_numbering(t: ContactTable, order) -> ContactTable:
    """A contact table of the renumbered scene (bubble i = scene bubble order[i]) in the
    scene's numbering: a pair keeps a < b (swapped rows reverse the normal and the shift
    and exchange the sides' f and x); rows sorted by a, then wall (pairs first), b, shift."""
    pair = t.b >= 0
    a = order[t.a]
    b = np.where(pair, order[np.maximum(t.b, 0)], t.b)
    flip = pair & (a > b)
    fl = flip[:, None]
    a, b = np.where(flip, b, a), np.where(flip, a, b)
    shift = np.where(fl, -t.shift, t.shift)
    rows = np.lexsort((shift[:, 2], shift[:, 1], shift[:, 0], b, t.wall, a))
    return ContactTable(a[rows], b[rows], t.wall[rows], [t.wall_name[r] for r in rows],
                        shift[rows], np.where(fl, -t.normal, t.normal)[rows],
                        t.distance[rows], t.gap[rows], t.force[rows],
                        np.where(flip, t.f_b, t.f_a)[rows], np.where(flip, t.f_a, t.f_b)[rows],
                        np.where(flip, t.x_b, t.x_a)[rows], np.where(flip, t.x_a, t.x_b)[rows])


def table_validity(scene: Scene, table: ContactTable, law, warn: bool) -> ValidityReport:
    """The validity report of a result's contact table under ``law`` (f = F/R on both
    sides; a wall has one), with its ValidityWarning when ``warn``."""
    rb = np.where(table.b >= 0, scene.radii[np.maximum(table.b, 0)], np.nan)
    where = f"relax ({law.name})"
    report = law.validity(table.force, scene.radii[table.a], rb, warn=warn, where=where)
    report = law.definiteness(report, table, warn=warn, where=where)
    return with_model_error(report, table, law, scene.n_bubbles, warn=warn, where=where)


def in_scene_numbering(res: RelaxResult, scene: Scene, order, back, law,
                       warn: bool) -> RelaxResult:
    """The result of a run on ``scene.permuted(order)`` in the scene's numbering (``back``:
    the inverse permutation), with its validity warning, which that run did not emit."""
    table = _table_in_scene_numbering(res.contacts, order)
    positions = res.positions[back]
    validity = table_validity(scene, table, law, warn)
    return replace(res, positions=positions, radii=scene.radii.copy(), contacts=table,
                   bubble_energy=res.bubble_energy[back],
                   residual_forces=res.residual_forces[back], validity=validity,
                   axial_length=None if res.axial_length is None else res.axial_length[back],
                   scene=scene.with_positions(positions),
                   info={**res.info, "reordered": True})
