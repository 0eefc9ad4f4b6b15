r"""One scene under one law: contacts, forces and per-bubble residuals at a configuration.

:class:`ForceField` is what every relaxation method calls: ``evaluate(positions)`` finds
the contacts (:mod:`mwsim.geometry.contact_table` over the neighbour list), hands them to
the law (:class:`mwsim.models.law.ContactLaw`, ``solve``) and returns an
:class:`Evaluation` with the residual

    r_b = Σ_c (−F_c u_{b,c}) + F_buoy,b          (units γR0)

(u_{b,c}: unit vector from b's centre toward contact c; contact forces are radial and push
b away from its contacts; docs/theory.md "An energy for the engine").

What the force field does for every law, asking the law only what it declares:

* **Candidate contacts.** Open gaps below the law's ``contact_margin`` are candidates, and
  for a law whose free surfaces bulge (``ContactLaw.bulge``) each pair's threshold is
  REACH_SAFETY × the bulges its two surfaces reached at the previous evaluation, never
  below MIN_MARGIN nor above the global margin 2 max_b bulge_b that sizes the neighbour
  list; both are checked after every solve and the solve is repeated with wider ones when
  the forces found could close more gaps.
* **Warm starts** (laws with ``warm_start``): the previous forces, matched by contact
  identity (a, b, wall, shift), moved along each contact's own stiffness
  (``ContactLaw.warm_stiffness``).
* **Inner tolerance.** Iterative laws solve to ``inner_tol`` (a length, default
  1e-13 · max R) or, with ``adaptive_inner`` (relax's FIRE and L-BFGS stages), to
  FIRE_INNER_FRACTION × the last residual, at most FIRE_INNER_TOL_MAX, refining the first
  evaluation when its residual asks for a tighter one.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from mwsim.engine.state import Scene
from mwsim.errors import InputError
from mwsim.geometry import DEFAULT_SKIN, ContactSet, NeighbourList
from mwsim.geometry.contact_table import (MIN_MARGIN, _carry, _contact_keys, _contacts_kernel,
                                          _csr_entries_kernel, _match_index, _net_kernel,
                                          _reach_covers, _shift_forces, key_stride,
                                          remap_contacts)
from mwsim.models import get_law
from mwsim.models.law import ContactGraph, ContactLaw

_SRC32 = np.empty(0, np.int32)
_SRC64 = np.empty(0, np.int64)
_EMPTY = np.zeros(0)
#: an open gap is a candidate while it is below this many times the largest bulge its two
#: surfaces reached at the last evaluation (checked after every solve, see _reach_covers).
REACH_SAFETY = 1.25
#: FIRE stages solve an iterative law to this fraction of the last residual ...
FIRE_INNER_FRACTION = 1e-2
#: ... but never looser than this (a length, R0).
FIRE_INNER_TOL_MAX = 1e-5
#: the first evaluation of an adaptive run has no residual to scale its tolerance by, so
#: it solves to FIRE_INNER_TOL_MAX; where its residual then asks for a tolerance tighter
#: by more than this factor (a start at or near equilibrium, e.g. a converged frame),
#: that configuration is solved again at the tighter tolerance, at most
#: FIRST_REFINEMENTS times, instead of relaxing on forces ~1e-5 off
FIRST_REFINE_FACTOR = 0.1
FIRST_REFINEMENTS = 4
#: warm-start an iterative law from forces moved along each contact's stiffness
#: (:meth:`ForceField._predicted_forces`) rather than from the last forces as they are
PREDICT_WARM_START = True
#: how many times one evaluation may widen its candidate set and solve again
MAX_WIDENINGS = 8


@dataclass
class Evaluation:
    """Everything known at one configuration (all contacts found, including open ones).

    positions (N, 3) R0; contacts (ContactSet); forces (m,) F_c ≥ 0 γR0; offsets (N+1,),
    entry_contact (E,), entry_sign (E,: +1 on a contact's bubble a, −1 on its b): the
    per-bubble lists; x_entries (E,) x of each side (units of that bubble's R);
    bubble_energy (N,) and energy (γR0²); net (N, 3) residual forces and residual
    max_b |r_b| (γR0); stiffness (m,) dF/dd for laws that give it (γ); state: the law's
    own data for linearising this solution (Newton); law: the ContactLaw that produced
    it; radii (N,) R0.
    """

    positions: np.ndarray
    contacts: Any
    forces: np.ndarray
    offsets: np.ndarray
    entry_contact: np.ndarray
    entry_sign: np.ndarray
    x_entries: np.ndarray
    bubble_energy: np.ndarray
    energy: float
    net: np.ndarray
    residual: float
    stiffness: np.ndarray | None = None
    state: Any = None
    law: ContactLaw | None = None
    radii: np.ndarray | None = None

    @property
    def entry_dir(self) -> np.ndarray:
        """(E, 3) unit direction of each entry from its bubble toward the contact:
        sign · normal (built on demand; the evaluation keeps only the normals)."""
        return self.entry_sign[:, None] * self.contacts.normal[self.entry_contact]

    @property
    def problem(self):
        """The law's linearisation data (``state``; the inner problem for Morse-Witten)."""
        return self.state


@dataclass
class ForceFieldState:
    """What a :class:`ForceField`'s next evaluation depends on besides the positions.

    :meth:`ForceField.restart_state` gives it as it was before the last evaluation, and
    :meth:`ForceField.restore` puts it back: evaluating those positions again then gives
    the same contacts, in the same order, the same warm start and inner tolerance, hence
    the same forces bit for bit (an exact restart). Fields: ``margin`` contact-candidate
    margin (R0); ``reach`` (N,) per-bubble candidate reach (R0) or None; ``last_residual``
    max_b |r_b| of the evaluation before (γR0; inf: none yet, the first-evaluation
    refinement applies); ``next_tol`` one-shot inner tolerance (R0) or None; ``keys``,
    ``forces`` (γR0), ``gaps`` (R0, or None: no force prediction) of the previous contact
    table (the warm start, matched by contact identity); ``source_index`` (m,),
    ``source_size`` and ``source_list`` (generation, builds): which neighbour-list
    candidate each previous contact came from (None: match by identity); ``list_cutoff``
    (R0), ``list_origin`` (N, 3) R0 or None, ``list_builds`` and ``list_generation``: the
    neighbour list (:attr:`mwsim.geometry.NeighbourList.origin`).
    """

    margin: float
    reach: np.ndarray | None
    last_residual: float
    next_tol: float | None
    keys: np.ndarray
    forces: np.ndarray
    gaps: np.ndarray | None
    source_index: np.ndarray | None
    source_size: int
    source_list: tuple
    list_cutoff: float
    list_origin: np.ndarray | None
    list_builds: int
    list_generation: int

    #: ``as_record`` names: arrays (flattened) and scalars of a trajectory frame's restart
    RECORD_ARRAYS = ("ff_keys", "ff_forces", "ff_gaps", "ff_source", "ff_reach", "nl_origin")
    RECORD_SCALARS = ("ff_flags", "ff_margin", "ff_last_residual", "ff_next_tol", "ff_source_size",
                      "ff_source_generation", "ff_source_builds", "nl_cutoff", "nl_builds",
                      "nl_generation")

    def as_record(self) -> dict:
        """Flat arrays and scalars (``RECORD_ARRAYS``, ``RECORD_SCALARS``) for a trajectory
        frame's restart group; ``ff_flags`` says which optional arrays are present."""
        flags = ((self.gaps is not None) | (self.reach is not None) << 1
                 | (self.source_index is not None) << 2 | (self.list_origin is not None) << 3)
        return {"ff_keys": np.asarray(self.keys, np.int64),
                "ff_forces": np.asarray(self.forces, np.float64),
                "ff_gaps": _flat(self.gaps, np.float64), "ff_source": _flat(self.source_index,
                                                                              np.int64),
                "ff_reach": _flat(self.reach, np.float64),
                "nl_origin": _flat(self.list_origin, np.float64),
                "ff_flags": int(flags), "ff_margin": float(self.margin),
                "ff_last_residual": float(self.last_residual),
                "ff_next_tol": math.nan if self.next_tol is None else float(self.next_tol),
                "ff_source_size": int(self.source_size),
                "ff_source_generation": int(self.source_list[0]),
                "ff_source_builds": int(self.source_list[1]),
                "nl_cutoff": float(self.list_cutoff), "nl_builds": int(self.list_builds),
                "nl_generation": int(self.list_generation)}

    @classmethod
    def from_record(cls, record: dict) -> "ForceFieldState | None":
        """The state :meth:`as_record` wrote; None when ``record`` lacks it (a file written
        without the force field's state)."""
        if record.get("ff_flags") is None or record.get("ff_keys") is None:
            return None
        flags = int(record["ff_flags"])

        def opt(name, bit, dtype):
            return np.asarray(record[name], dtype) if flags >> bit & 1 else None

        origin = opt("nl_origin", 3, np.float64)
        next_tol = float(record["ff_next_tol"])
        return cls(float(record["ff_margin"]), opt("ff_reach", 1, np.float64),
                   float(record["ff_last_residual"]),
                   None if math.isnan(next_tol) else next_tol,
                   np.asarray(record["ff_keys"], np.int64),
                   np.asarray(record["ff_forces"], np.float64), opt("ff_gaps", 0, np.float64),
                   opt("ff_source", 2, np.int64), int(record["ff_source_size"]),
                   (int(record["ff_source_generation"]), int(record["ff_source_builds"])),
                   float(record["nl_cutoff"]),
                   None if origin is None else origin.reshape(-1, 3),
                   int(record["nl_builds"]), int(record["nl_generation"]))


def basis_change(old, new) -> np.ndarray:
    """(3,3) int M with new edges = M · (old edges, deformed a little): the integer
    matrix nearest to new frame · old frame⁻¹ (frames: the edge matrices with unit rows
    on the open axes, :attr:`mwsim.geometry.box.Box.h`). A tilt re-wrap b → b − n a gives
    M = I − n e_b e_aᵀ. InputError when an entry is not within 1/4 of an integer: the box
    changed by too much at once to tell a deformation from a change of basis."""
    T = (old.h_inv @ new.h).T
    M = np.rint(T)
    if float(np.max(np.abs(T - M))) > 0.25:
        raise InputError(f"set_box: {new!r} is no small deformation of {old!r} in any "
                         f"lattice basis; change the box in smaller steps")
    return M.astype(np.int64)


def remapped_keys(keys, M, n_bubbles: int, n_walls: int) -> np.ndarray:
    """Contact keys (:func:`mwsim.geometry.contact_table._contact_keys`) with the image
    shifts written in the basis new edges = M · old edges: decoded into (a, b, wall,
    shift), remapped by :func:`mwsim.geometry.contact_table.remap_contacts`, encoded
    again; the same contacts, named as a table built in the new basis names them."""
    k = np.asarray(keys, np.int64)
    shift = np.stack([(k // 49) % 7, (k // 7) % 7, k % 7], axis=1) - 3
    rest = k // 343
    wall = rest % (n_walls + 1) - 1
    rest = rest // (n_walls + 1)
    b = rest % (n_bubbles + 1) - 1
    a = rest // (n_bubbles + 1)
    m = k.shape[0]
    cs = remap_contacts(ContactSet(a, b, wall, shift, np.zeros((m, 3)), np.zeros(m),
                                   np.zeros(m)), M)
    return _contact_keys(cs, n_bubbles, n_walls)


def _flat(a, dtype):
    return np.zeros(0, dtype) if a is None else np.asarray(a, dtype).ravel()


class ForceField:
    """Contact forces and per-bubble residuals of one scene under one law.

    ``model``: a law name (``mwsim.models.LAWS``, aliases allowed) or a ContactLaw object;
    ``neighbours``: "auto" | "cells" | "brute" (mwsim.geometry.NeighbourList); ``skin``:
    the neighbour list's Verlet skin (R0); ``inner_tol``: tolerance of an iterative law's
    solve (a length, default 1e-13 · max R); ``adaptive_inner``: loosen it to
    FIRE_INNER_FRACTION × the last residual (at most FIRE_INNER_TOL_MAX) while far from
    equilibrium (relax's FIRE and L-BFGS stages). Keeps the last forces to warm-start the
    next evaluation, and each bubble's bulge, which decides which open gaps are candidates.
    """

    def __init__(self, scene: Scene, model="morse-witten", *, neighbours: str = "auto",
                 skin: float = DEFAULT_SKIN, inner_tol: float | None = None,
                 adaptive_inner: bool = False):
        self.scene = scene
        self.law = get_law(model).for_scene(scene)
        self.model = self.law.name
        self.neighbours = neighbours
        self.skin = float(skin)
        self.inner_tol = (1e-13 * float(scene.radii.max()) if scene.n_bubbles else 1e-13) \
            if inner_tol is None else float(inner_tol)
        self.adaptive_inner = bool(adaptive_inner)
        self._last_residual = math.inf
        self._next_tol = None            # one-shot inner tolerance (restarts)
        self.last_inner_tol = self.inner_tol
        self.body = scene.body_forces()
        self.margin = float(self.law.contact_margin)
        self._nl = NeighbourList(scene.box, cutoff=float(self.law.neighbour_cutoff),
                                 skin=self.skin, method=neighbours)
        self._follow = None               # (origin, skin) of a list to build on first use
        self._prev_keys = np.empty(0, np.int64)
        self._prev_F = np.empty(0)
        self._prev_gap = None             # gaps of the last evaluation (force predictor)
        self._prev_k = None               # k_c of the last forces, when handed on (predictor)
        self._prev_source = None          # (neighbour-list build, candidate index, size)
        self._reach = None                # per-bubble reach of the free surface
        self._last_source = None
        self._nl_generation = 0           # counts neighbour-list objects (a new cutoff)
        self._state_before = None         # restart_state(): before the last evaluation
        self.n_evaluations = 0
        self.inner_iterations = 0
        self._wpts = np.ascontiguousarray(scene.walls.points, np.float64).reshape(-1, 3)
        self._wnrm = np.ascontiguousarray(scene.walls.normals, np.float64).reshape(-1, 3)

    @property
    def nl(self) -> NeighbourList:
        """The neighbour list of the next evaluation; the one :meth:`follow_list` named is
        built here, on first use."""
        if self._follow is not None:
            origin, skin = self._follow
            self._follow = None
            old = self._nl
            self._nl = NeighbourList(self.scene.box, cutoff=old.cutoff, skin=skin,
                                     method=self.neighbours)
            self._nl.rebuild_at(origin, self.scene.radii, old.n_builds)
        return self._nl

    @nl.setter
    def nl(self, value: NeighbourList) -> None:
        self._follow = None
        self._nl = value

    def _list_origin(self):
        """Origin (N, 3) R0 of the next evaluation's list (None: none built yet), without
        building a list :meth:`follow_list` named."""
        return self._follow[0] if self._follow is not None else self._nl.origin

    def seed_warm_start(self, a, b, wall, shift, forces, *, margin=None, inner_tol=None):
        """Warm-start the next evaluation from known contact forces (a restart).

        ``a, b, wall, shift, forces``: contact identities and forces (γR0), e.g. a saved
        trajectory frame; ``margin``: the contact margin to continue with (R0);
        ``inner_tol``: the inner tolerance of the evaluation that produced ``forces`` (used
        once, so that re-evaluating that configuration reproduces it).
        """
        cs = ContactSet(np.asarray(a, np.int64), np.asarray(b, np.int64),
                        np.asarray(wall, np.int64), np.asarray(shift, np.int64).reshape(-1, 3),
                        np.zeros((len(a), 3)), np.zeros(len(a)), np.zeros(len(a)))
        self._prev_keys = _contact_keys(cs, self.scene.n_bubbles, len(self.scene.walls))
        self._prev_F = np.asarray(forces, np.float64).copy()
        self._prev_gap = None             # forces only: restart from them as they are
        self._prev_k = None
        self._prev_source = None
        offsets, cidx = _csr_entries_kernel(np.ascontiguousarray(cs.a),
                                            np.ascontiguousarray(cs.b),
                                            self.scene.n_bubbles)[:2]
        bulge = self.law.bulge(offsets, cidx, self._prev_F)
        # the reach the evaluation that produced ``forces`` hands on (same sums, same order)
        self._reach = None if bulge is None else REACH_SAFETY * bulge
        if margin is not None and margin > 0:
            self.margin = float(margin)
        self._next_tol = None if inner_tol is None or not inner_tol > 0 else float(inner_tol)

    def set_box(self, box) -> None:
        """Evaluate from now on in ``box``: the scene's box deformed (a sheared box at a
        later time, docs/dynamics.md "Shear flow") and/or re-wrapped into a new lattice
        basis (:meth:`mwsim.geometry.box.Box.rewrapped`). The change of basis M (new
        edges = M · old edges up to the deformation) is the integer matrix nearest to
        new frame · old frame⁻¹; the warm-start contacts get their image shifts in the new
        basis (:func:`mwsim.geometry.contact_table.remap_contacts`), so a warm start
        survives a tilt flip. The neighbour list is rebuilt at the next evaluation (the
        images of a deformed box have moved). InputError when the box changes by a
        quarter of a cell or more at once (no basis change can be read from it)."""
        old = self.scene.box
        if box == old:
            return
        if not np.array_equal(box.periodic, old.periodic):
            raise InputError(f"set_box: {box!r} has other periodic axes than {old!r}")
        M = basis_change(old, box)
        self.scene = dataclasses.replace(self.scene, box=box)
        if not np.array_equal(M, np.eye(3, dtype=np.int64)) and self._prev_keys.size:
            self._prev_keys = remapped_keys(self._prev_keys, M, self.scene.n_bubbles,
                                            len(self.scene.walls))
        self._prev_source = None
        self.nl.set_box(box)

    # -- exact restarts ------------------------------------------------------
    def _state(self) -> ForceFieldState:
        """The current state (references to the arrays, which evaluations replace rather
        than change: holding it costs no copy)."""
        src = self._prev_source
        return ForceFieldState(
            float(self.margin), self._reach, float(self._last_residual), self._next_tol,
            self._prev_keys, self._prev_F, self._prev_gap,
            None if src is None else np.asarray(src[1]), 0 if src is None else int(src[2]),
            (0, 0) if src is None else tuple(int(v) for v in src[0]), float(self._nl.cutoff),
            self._list_origin(), int(self._nl.n_builds), int(self._nl_generation))

    def restart_state(self) -> ForceFieldState:
        """The state before the last evaluation (the current one before any, and after
        :meth:`follow_list`: the state the next evaluation starts from): restored by
        :meth:`restore`, evaluating the last positions again reproduces that evaluation bit
        for bit. What a trajectory frame stores with the positions it was evaluated at
        (here, or on the fused pairwise kernels' list that :meth:`follow_list` named)."""
        return self._state_before if self._state_before is not None else self._state()

    def restore(self, state: ForceFieldState) -> None:
        """Put back a :meth:`restart_state` (of a force field of the same scene and law):
        warm start, margins, inner tolerance and the neighbour list (rebuilt at its saved
        origin, so that its candidates come in the saved order and its next rebuild comes
        at the same step)."""
        sc = self.scene
        self.margin = float(state.margin)
        self._reach = None if state.reach is None else np.array(state.reach, np.float64)
        self._last_residual = float(state.last_residual)
        self._next_tol = state.next_tol
        self._prev_keys = np.array(state.keys, np.int64)
        self._prev_F = np.array(state.forces, np.float64)
        self._prev_gap = None if state.gaps is None else np.array(state.gaps, np.float64)
        self._prev_k = None
        self._prev_source = (None if state.source_index is None else
                             (tuple(state.source_list), np.array(state.source_index),
                              int(state.source_size)))
        self.nl = NeighbourList(sc.box, cutoff=float(state.list_cutoff), skin=self.skin,
                                method=self.neighbours)
        if state.list_origin is not None:
            self.nl.rebuild_at(np.asarray(state.list_origin, np.float64).reshape(-1, 3),
                               sc.radii, state.list_builds)
        self._nl_generation = int(state.list_generation)
        self._state_before = None

    def follow_list(self, origin, skin: float) -> None:
        """Take the next evaluations' candidates from a neighbour list built at ``origin``
        (N, 3) R0 with Verlet skin ``skin`` (R0): the list of relax's fused pairwise
        stages, whose origin a trajectory frame then stores as this force field's
        (:attr:`ForceFieldState.list_origin`), so that a run resumed from the frame builds
        its fused list where the uninterrupted run had it. The list is built at the next
        evaluation that needs it (a frame written from the fused kernels' own state builds
        none); nothing is rebuilt when the list already is that one; the build count carries
        on. :meth:`restart_state` gives from here on the state the next evaluation starts
        from (the configuration of a fused frame was evaluated on that list, not here)."""
        self._state_before = None
        skin = float(skin)
        here, here_skin = (self._follow if self._follow is not None
                           else (self._nl.origin, self._nl.skin))
        if (here is not None and here_skin == skin and here.shape == np.shape(origin)
                and np.array_equal(here, origin)):
            return
        self._follow = (np.array(origin, dtype=np.float64), skin)

    # -- contacts ------------------------------------------------------------
    def _find(self, positions, margin, reach=None):
        """ContactSet of gaps below the threshold (numba kernel over the neighbour-list
        candidates; ``reach`` per bubble, see geometry.contact_table._gap_threshold)."""
        sc = self.scene
        if margin > self._nl.cutoff:
            self.nl = NeighbourList(sc.box, cutoff=1.5 * margin, skin=self.skin,
                                    method=self.neighbours)
            self._nl_generation += 1
        self.nl.update(positions, sc.radii)
        pi, pj, sh = self.nl.candidates
        # the candidates' own dtypes (int32, int8: compact_candidates), no int64 copies
        cap = pi.shape[0] + positions.shape[0] * self._wpts.shape[0]
        out = _contacts_kernel(positions, sc.radii, np.ascontiguousarray(pi),
                               np.ascontiguousarray(pj), np.ascontiguousarray(sh),
                               np.ascontiguousarray(sc.box.image_matrix, np.float64),
                               self._wpts, self._wnrm, float(margin),
                               _EMPTY if reach is None else reach,
                               _SRC32 if cap < 2**31 - 1 else _SRC64)
        k = out[7]
        if k >= 0:
            raise InputError(f"bubbles {int(pi[k])} and {int(pj[k])} (shift "
                             f"{np.asarray(sh[k]).tolist()}) have coincident centres; contact "
                             f"direction undefined")
        self._last_source = ((self._nl_generation, self.nl.n_builds), out[8], out[9])
        return ContactSet(*out[:7])

    def _reach_covers(self, pos, margin, reach, bulge):
        sc = self.scene
        pi, pj, sh = self.nl.candidates
        return _reach_covers(pos, sc.radii, np.ascontiguousarray(pi),
                             np.ascontiguousarray(pj), np.ascontiguousarray(sh),
                             np.ascontiguousarray(sc.box.image_matrix, np.float64), self._wpts,
                             self._wnrm, float(margin), reach, bulge)

    def _graph(self, cs) -> ContactGraph:
        offsets, cidx, sign, c_ent, entry_bubble = _csr_entries_kernel(
            np.ascontiguousarray(cs.a), np.ascontiguousarray(cs.b), self.scene.n_bubbles)
        return ContactGraph(cs, self.scene.radii, offsets, cidx, sign, c_ent, entry_bubble)

    # -- warm starts ---------------------------------------------------------
    def _previous_index(self, keys):
        """Row of each contact ``keys`` in the last evaluation's table (−1: new contact)."""
        prev = self._prev_keys
        if prev.shape == keys.shape and np.array_equal(prev, keys):
            return np.arange(keys.shape[0])     # same contact table as the last evaluation
        ps, cur = self._prev_source, self._last_source
        if ps is not None and cur is not None and ps[0] == cur[0] and ps[2] == cur[2]:
            # same neighbour list: contacts are identified by their candidate index
            row = np.full(cur[2], -1, np.int64)
            row[ps[1]] = np.arange(prev.shape[0])
            return row[cur[1]]
        nb = self.scene.n_bubbles
        return _match_index(prev, keys, key_stride(nb, len(self.scene.walls)), nb)

    def _warm_start(self, keys):
        """Forces of the last evaluation on the contacts ``keys`` (0 for new contacts)."""
        return _carry(self._prev_F, self._previous_index(keys))

    def _predicted_forces(self, keys, cs):
        """Warm start of an iterative solve: the last forces moved along each contact's own
        stiffness, F ≈ F_prev − k (δ − δ_prev) (``ContactLaw.warm_stiffness``; the coupling
        between contacts left to the solve), clipped at 0; contacts new or unloaded last
        time start from their last force (0). The last table is matched once for both."""
        row = self._previous_index(keys)
        F = _carry(self._prev_F, row)
        k_prev, self._prev_k = self._prev_k, None
        if self._prev_gap is None or not PREDICT_WARM_START:
            return F
        gap = np.ascontiguousarray(cs.gap)
        gap_prev = _carry(self._prev_gap, row)
        # k handed on by the preconditioner (keep_stiffness) has the values computed here
        k = (_carry(k_prev, row) if k_prev is not None else
             self.law.warm_stiffness(cs.a, cs.b, self.scene.radii, F))
        if k is None:
            return F
        _shift_forces(k, gap, gap_prev, F)
        return F

    def keep_stiffness(self, k) -> None:
        """Hand on k_c of the last evaluation's forces (the L-BFGS preconditioner computes
        it from that evaluation): the next force prediction carries it to its own contact
        table instead of computing it again. k_c depends only on the contact's force and
        radii, so a carried value is the one the predictor would compute (the same bits);
        it is used once, and any new evaluation drops it."""
        k = np.asarray(k, dtype=np.float64)
        if self.law.warm_start and k.shape == self._prev_F.shape:
            self._prev_k = k

    def _net(self, cs, F):
        """(residual forces (N, 3), max_b |r_b|)."""
        net, res = _net_kernel(np.ascontiguousarray(self.body, np.float64),
                               np.ascontiguousarray(cs.a),
                               np.ascontiguousarray(cs.b),
                               np.ascontiguousarray(cs.normal, np.float64),
                               np.ascontiguousarray(F, np.float64))
        return net, float(res)

    # -- evaluation ----------------------------------------------------------
    def evaluate(self, positions) -> Evaluation:
        """Contacts, forces and residuals at ``positions`` (N, 3), R0.

        The first evaluation of an adaptive run is refined where its residual asks for a
        tighter inner tolerance than the one it was solved to (FIRST_REFINE_FACTOR): a
        start at equilibrium is then recognised as one, instead of showing a residual of
        the order of the loose tolerance FIRE_INNER_TOL_MAX."""
        self._state_before = self._state()
        first = (self.law.warm_start and self.adaptive_inner
                 and math.isinf(self._last_residual) and self._next_tol is None)
        ev = self._evaluate_once(positions)
        for _ in range(FIRST_REFINEMENTS if first else 0):
            if not self._adaptive_tol() < FIRST_REFINE_FACTOR * self.last_inner_tol:
                break
            ev = self._evaluate_once(positions)
        return ev

    def _adaptive_tol(self) -> float:
        """The inner tolerance the last residual asks for (the scaled one, or inner_tol)."""
        return min(FIRE_INNER_TOL_MAX, max(self.inner_tol,
                                           FIRE_INNER_FRACTION * self._last_residual))

    def _solve_tol(self) -> float:
        """The tolerance of this evaluation's solve (one-shot restart value, adaptive or
        fixed), recorded as ``last_inner_tol``."""
        tol = self._adaptive_tol() if self.adaptive_inner else self.inner_tol
        if self._next_tol is not None:
            tol, self._next_tol = self._next_tol, None
        self.last_inner_tol = tol
        return tol

    def _evaluate_once(self, positions) -> Evaluation:
        pos = np.ascontiguousarray(positions, dtype=np.float64)
        self.n_evaluations += 1
        law = self.law
        margin = self.margin
        reach = self._reach
        n = pos.shape[0]
        for _attempt in range(MAX_WIDENINGS):
            cs = self._find(pos, margin, reach)
            graph = self._graph(cs)
            keys = _contact_keys(cs, n, len(self.scene.walls)) if law.warm_start else None
            tol = self._solve_tol() if law.warm_start else self.inner_tol
            sol = law.solve(graph, lambda: self._predicted_forces(keys, cs), tol)
            self.inner_iterations += sol.iterations
            if sol.bulge is None:
                break
            need = 2.0 * float(sol.bulge.max()) if n else 0.0
            if need <= margin and (reach is None or self._reach_covers(pos, margin, reach,
                                                                       sol.bulge)):
                break
            # the forces found could close a gap left out: widen and solve again
            margin = max(margin, 1.5 * need)
            reach = 1.5 * sol.bulge
            if _attempt + 1 < MAX_WIDENINGS:
                cs = graph = keys = sol = None     # not held through the next solve (peak memory)
        if sol.bulge is not None:
            self.margin = max(MIN_MARGIN, 1.25 * need)
            self._reach = REACH_SAFETY * sol.bulge
        net, res = self._net(cs, sol.forces)
        ev = Evaluation(pos, cs, sol.forces, graph.offsets, graph.entry_contact,
                        graph.entry_sign, sol.x_entries, sol.bubble_energy, sol.energy, net,
                        res, sol.stiffness, sol.state, law, self.scene.radii)
        if law.warm_start:
            # what the next solve warm-starts from
            self._prev_keys = keys
            self._prev_F = ev.forces.copy()
            self._prev_gap = np.array(ev.contacts.gap, dtype=np.float64)
            self._prev_source = self._last_source
            self._prev_k = None
        self._last_residual = ev.residual
        return ev
