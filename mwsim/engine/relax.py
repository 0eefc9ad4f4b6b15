r"""Relaxation of a scene under any model, and its results (issue 3 §4, §5, §7).

``relax(scene, model="morse-witten", method="fire", force_tol=1e-10)`` drives the
largest per-bubble force residual

    r_b = Σ_c (−F_c u_{b,c}) + F_buoy,b          (units γR0)

(u_{b,c}: unit vector from b's centre toward contact c; contact forces are radial and push
b away from its contacts, PHYSICS.md "An energy for the engine") below ``force_tol``.

Models, one engine (:class:`ForceField`):

* ``morse-witten``: at every configuration the inner problem
  (:mod:`mwsim.engine.inner`) gives all contact forces at once, warm-started from the
  previous configuration's forces (matched by contact identity (a, b, wall, shift)).
  Candidate contacts include open gaps that the free surfaces could close: below
  REACH_SAFETY · 0.0475 · (L_a + L_b) per pair (L_b = Σ_c F_c of bubble b at the previous
  evaluation; |G| ≤ 0.0475 where G < 0), never below MIN_MARGIN nor above the global
  margin 2 · 0.0475 · max_b L_b that sizes the neighbour list; both are checked after every
  solve and the solve repeated with wider ones when the forces found could close more gaps.
* ``two-body`` (Lacasse κ(z), α(z) with z = ``scene.z``, default 6; lattice builders
  set 6/8/12), ``harmonic`` (U = (k/2)(1 − d/σ)², k = ``scene.k`` = 1 γR0² by default) and
  ``hertz``: F_c = law(d_c) per contact through mwsim.models.pairwise.PairwiseLaw.evaluate
  (σ = R_a + R_b, walls σ = R_a with the wall as a mirror bubble). The "x on each side" of
  a pairwise contact is the overlap x = d/σ − 1 on both sides: the film sits at R_a(1+x)
  from a and R_b(1+x) from b (the overlap split in proportion to the radii).

Methods: ``"fire"`` (mwsim.engine.fire.fire_relax with a per-bubble step cap),
``"newton"`` (FIRE down to ``newton_start`` then Newton on the residual with the implicit
derivative of the inner solve, :mod:`mwsim.engine.newton`) and ``"lbfgs"`` (L-BFGS on the
radial residual with a per-bubble step cap, :mod:`mwsim.engine.lbfgs`; FIRE takes over if
it stalls). Non-convergence is a result
(``converged=False`` with ``reason``), never silent; a log line every ``log_every`` steps
goes to the ``mwsim.engine`` logger; ``observer(step, positions, residual)`` is called
every ``every`` steps.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field, replace

import numpy as np
from numba import njit, prange

from mwsim.engine.heap import retain_freed_memory
from mwsim.engine.inner import InnerProblem, solve_contact_forces
from mwsim.engine.precondition import (contact_stiffness, mw_contact_stiffness,
                                       preconditioner_for)
from mwsim.engine.state import Scene
from mwsim.engine.validity import ValidityReport, check_validity
from mwsim.errors import InputError, ModelValidityError, MwsimError
from mwsim.geometry import DEFAULT_CUTOFF, DEFAULT_SKIN, ContactSet, NeighbourList
from mwsim.geometry.order import spatial_order
from mwsim.models import canonical_model_name
from mwsim.models.pairwise import PairwiseLaw, pair_law

log = logging.getLogger("mwsim.engine")

_SRC32 = np.empty(0, np.int32)
_SRC64 = np.empty(0, np.int64)
_EMPTY = np.zeros(0)
#: |min G(θ)|: the largest outward bulge per unit force of the MW free surface.
BULGE_PER_FORCE = 0.0475
#: smallest candidate margin for open MW contacts (units R0).
MIN_MARGIN = 0.02
#: an open gap is a candidate while it is below this many times the largest bulge its two
#: surfaces reached at the last evaluation (checked after every solve, see _reach_covers).
REACH_SAFETY = 1.25
METHODS = ("fire", "newton", "lbfgs")
#: FIRE stages solve the MW inner problem to this fraction of the last residual ...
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


# ---------------------------------------------------------------------------
# per-step contact table (numba): candidates + walls → contacts and per-bubble CSR
# ---------------------------------------------------------------------------

#: fixed number of blocks of candidates over which the contact table is built in
#: parallel (:func:`_contacts_kernel`); each block fills its own rows, in candidate order
CONTACT_CHUNKS = 16


@njit(cache=True, parallel=True)
def _candidate_flags(pos, radii, pi, pj, shifts, lengths, margin, reach, keep, counts,
                     coincident):
    """First pass of :func:`_contacts_kernel`, in CONTACT_CHUNKS fixed blocks of candidates
    in parallel: keep[c] for every candidate that is a contact, how many each block keeps
    (``counts``) and each block's first candidate with coincident centres (−1: none)."""
    nc = pi.shape[0]
    for t in prange(CONTACT_CHUNKS):
        kept = 0
        first = -1
        for c in range(t * nc // CONTACT_CHUNKS, (t + 1) * nc // CONTACT_CHUNKS):
            i = pi[c]
            j = pj[c]
            d = _pair_vector(pos, i, j, shifts, lengths, c)[3]
            if d == 0.0:
                # coincident centres used to be skipped here: two bubbles at one point then
                # relaxed "converged" without any contact (a silent wrong answer)
                if first < 0:
                    first = c
                continue
            if d - radii[i] - radii[j] < _gap_threshold(margin, reach, i, j):
                keep[c] = True
                kept += 1
        counts[t] = kept
        coincident[t] = first


@njit(cache=True, parallel=True)
def _fill_pair_rows(pos, radii, pi, pj, shifts, lengths, keep, starts, a, b, wall, sh, nrm,
                    dist, gap, src):
    """Second pass of :func:`_contacts_kernel`: block t writes its kept candidates, in
    candidate order, from row starts[t] on (the rows of a serial pass, value for value)."""
    nc = pi.shape[0]
    for t in prange(CONTACT_CHUNKS):
        m = starts[t]
        for c in range(t * nc // CONTACT_CHUNKS, (t + 1) * nc // CONTACT_CHUNKS):
            if not keep[c]:
                continue
            i = pi[c]
            j = pj[c]
            d0, d1, d2, d = _pair_vector(pos, i, j, shifts, lengths, c)
            a[m] = i
            b[m] = j
            wall[m] = -1
            sh[m, 0] = shifts[c, 0]
            sh[m, 1] = shifts[c, 1]
            sh[m, 2] = shifts[c, 2]
            nrm[m, 0] = d0 / d
            nrm[m, 1] = d1 / d
            nrm[m, 2] = d2 / d
            dist[m] = d
            gap[m] = d - radii[i] - radii[j]
            src[m] = c
            m += 1


@njit(cache=True)
def _contacts_kernel(pos, radii, pi, pj, shifts, lengths, wpts, wnrm, margin, reach, src_like):
    """Contacts with gap < threshold among candidate pairs/images and walls.

    Threshold of a pair: min(margin, max(MIN_MARGIN, reach_a + reach_b)); of a wall contact
    min(margin, max(MIN_MARGIN, reach_a)); ``reach`` (N,) empty means ``margin`` for all
    (see :func:`_gap_threshold`).

    Same table as mwsim.geometry.find_contacts (pairs in candidate order, then walls
    by (a, wall)); returns (a, b, wall, shift, normal, distance, gap, coincident, source, cap):
    ``coincident`` is the first candidate index whose centres coincide (d = 0: no contact
    direction), −1 if none — the caller raises for it, as find_contacts does; ``source``
    the candidate index of each contact (walls: n_candidates + a · n_walls + wall), which
    identifies a contact among evaluations on the same neighbour list.

    The pairs are found and written in two parallel passes over fixed blocks of
    candidates (:func:`_candidate_flags`, then :func:`_fill_pair_rows` from each block's
    first row), so the table is the same, row for row and bit for bit, for any number of
    threads; the wall rows follow serially.

    Compact table (it lives through the inner solve, at the step's peak memory): a, b and
    wall are int32, the shifts keep the candidates' dtype (int8 from compact_candidates),
    ``source`` takes the dtype of ``src_like`` (int32 unless cap ≥ 2³¹).
    """
    nc = pi.shape[0]
    n = pos.shape[0]
    nw = wpts.shape[0]
    cap = nc + n * nw
    # first pass: which candidates are contacts (so the table is allocated at its size)
    keep = np.zeros(nc, np.bool_)
    counts = np.zeros(CONTACT_CHUNKS, np.int64)
    firsts = np.empty(CONTACT_CHUNKS, np.int64)
    _candidate_flags(pos, radii, pi, pj, shifts, lengths, margin, reach, keep, counts, firsts)
    starts = np.zeros(CONTACT_CHUNKS, np.int64)
    m = 0
    coincident = -1
    for t in range(CONTACT_CHUNKS):
        starts[t] = m
        m += counts[t]
        if coincident < 0 and firsts[t] >= 0:
            coincident = firsts[t]      # blocks in candidate order: the first overall
    m_pairs = m
    for i in range(n):
        for w in range(nw):
            if _wall_distance(pos, wpts, wnrm, i, w) - radii[i] < _gap_threshold(margin, reach,
                                                                                  i, -1):
                m += 1
    a = np.empty(m, np.int32)
    b = np.empty(m, np.int32)
    wall = np.empty(m, np.int32)
    sh = np.zeros((m, 3), shifts.dtype)
    nrm = np.empty((m, 3))
    dist = np.empty(m)
    gap = np.empty(m)
    src = np.empty(m, src_like.dtype)
    _fill_pair_rows(pos, radii, pi, pj, shifts, lengths, keep, starts, a, b, wall, sh, nrm,
                    dist, gap, src)
    m = m_pairs
    for i in range(n):
        for w in range(nw):
            d = _wall_distance(pos, wpts, wnrm, i, w)
            g = d - radii[i]
            if g < _gap_threshold(margin, reach, i, -1):
                a[m] = i
                b[m] = -1
                wall[m] = w
                nrm[m, 0] = -wnrm[w, 0]
                nrm[m, 1] = -wnrm[w, 1]
                nrm[m, 2] = -wnrm[w, 2]
                dist[m] = d
                gap[m] = g
                src[m] = nc + i * nw + w
                m += 1
    return a, b, wall, sh, nrm, dist, gap, coincident, src, cap


@njit(cache=True)
def _gap_threshold(margin, reach, i, j):
    """Largest gap kept as a candidate contact of i and j (j = −1: a wall)."""
    if reach.shape[0] == 0:
        return margin
    r = reach[i] + (reach[j] if j >= 0 else 0.0)
    return min(margin, max(MIN_MARGIN, r))


@njit(cache=True)
def _reach_covers(pos, radii, pi, pj, shifts, lengths, wpts, wnrm, margin, reach, bulge):
    """True when no candidate left out by (margin, reach) has a gap that the bulges
    ``bulge`` (N,) of its two surfaces could close (gap < bulge_a + bulge_b). A pair whose
    bulges sum to no more than its threshold is skipped without its distance (nearly all:
    the reach is REACH_SAFETY times the last bulges)."""
    for c in range(pi.shape[0]):
        i = pi[c]
        j = pj[c]
        close = bulge[i] + bulge[j]
        if close <= _gap_threshold(margin, reach, i, j):
            continue                    # whatever its gap, the two bulges cannot close it
        g = _pair_vector(pos, i, j, shifts, lengths, c)[3] - radii[i] - radii[j]
        if g >= _gap_threshold(margin, reach, i, j) and g < close:
            return False
    for i in range(pos.shape[0]):
        for w in range(wpts.shape[0]):
            g = _wall_distance(pos, wpts, wnrm, i, w) - radii[i]
            if g >= _gap_threshold(margin, reach, i, -1) and g < bulge[i]:
                return False
    return True


@njit(cache=True)
def _pair_vector(pos, i, j, shifts, lengths, c):
    """Vector from i to the image of j of candidate c, and its length."""
    d0 = pos[j, 0] + shifts[c, 0] * lengths[0] - pos[i, 0]
    d1 = pos[j, 1] + shifts[c, 1] * lengths[1] - pos[i, 1]
    d2 = pos[j, 2] + shifts[c, 2] * lengths[2] - pos[i, 2]
    return d0, d1, d2, math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)


@njit(cache=True)
def _wall_distance(pos, wpts, wnrm, i, w):
    return ((pos[i, 0] - wpts[w, 0]) * wnrm[w, 0] + (pos[i, 1] - wpts[w, 1]) * wnrm[w, 1]
            + (pos[i, 2] - wpts[w, 2]) * wnrm[w, 2])


@njit(cache=True, inline="always")
def _csr_fill(a, b, n, c_ent):
    """:func:`_csr_kernel`'s tables, and with a (m, 2) ``c_ent`` (else an empty one) each
    contact's entries, in bubble order as :func:`mwsim.engine.inner.contact_entries`
    lists them: the entry on the lower bubble first (a self-image contact: a's, filled
    first), −1 for the missing second entry of a wall contact."""
    m = a.shape[0]
    count = np.zeros(n + 1, np.int64)
    for c in range(m):
        count[a[c] + 1] += 1
        if b[c] >= 0:
            count[b[c] + 1] += 1
    for k in range(n):
        count[k + 1] += count[k]
    offsets = count.copy()
    fill = count[:n].copy()
    E = offsets[n]
    cidx = np.empty(E, np.int32)
    sign = np.empty(E, np.int8)          # +1: bubble a of the contact, −1: bubble b
    entries = c_ent.shape[0] == m
    for c in range(m):
        ea = fill[a[c]]
        fill[a[c]] += 1
        cidx[ea] = c
        sign[ea] = 1
        eb = -1
        if b[c] >= 0:
            eb = fill[b[c]]
            fill[b[c]] += 1
            cidx[eb] = c
            sign[eb] = -1
        if entries:
            if eb < 0 or ea < eb:
                c_ent[c, 0] = ea
                c_ent[c, 1] = eb
            else:
                c_ent[c, 0] = eb
                c_ent[c, 1] = ea
    return offsets, cidx, sign


@njit(cache=True)
def _csr_kernel(a, b, n):
    """Per-bubble entries as ContactSet.bubble_csr: (offsets, contact, sign); an entry's
    direction is sign · normal of its contact (no (E, 3) copy: Evaluation.entry_dir)."""
    return _csr_fill(a, b, n, np.empty((0, 2), np.int32))


@njit(cache=True)
def _csr_entries_kernel(a, b, n):
    """:func:`_csr_kernel` and, in the same pass, the inner solve's (c_ent, entry_bubble)
    (:func:`mwsim.engine.inner.contact_entries`, the same tables)."""
    c_ent = np.empty((a.shape[0], 2), np.int32)
    offsets, cidx, sign = _csr_fill(a, b, n, c_ent)
    entry_bubble = np.empty(cidx.shape[0], np.int32)
    for q in range(n):
        for e in range(offsets[q], offsets[q + 1]):
            entry_bubble[e] = q
    return offsets, cidx, sign, c_ent, entry_bubble


# ---------------------------------------------------------------------------
# one evaluation: contacts, forces, residual
# ---------------------------------------------------------------------------

@dataclass
class Evaluation:
    """Everything known at one configuration (all contacts found, including open ones)."""

    positions: np.ndarray
    contacts: object            # ContactSet
    forces: np.ndarray          # (m,) F_c ≥ 0, γR0
    offsets: np.ndarray         # CSR per bubble
    entry_contact: np.ndarray   # (E,) int32
    entry_sign: np.ndarray      # (E,) int8: +1 on a contact's bubble a, −1 on its b
    x_entries: np.ndarray       # (E,) x of each side, units of that bubble's R
    bubble_energy: np.ndarray   # (N,) γR0²
    energy: float
    net: np.ndarray             # (N, 3) residual forces
    residual: float
    stiffness: np.ndarray | None = None   # pairwise dF/dd per contact
    problem: InnerProblem | None = None   # MW

    @property
    def entry_dir(self) -> np.ndarray:
        """(E, 3) unit direction of each entry from its bubble toward the contact:
        sign · normal (built on demand; the evaluation keeps only the normals)."""
        return self.entry_sign[:, None] * self.contacts.normal[self.entry_contact]


@njit(cache=True)
def _keys_kernel(a, b, wall, shift, n_bubbles, n_walls):
    m = a.shape[0]
    out = np.empty(m, np.int64)
    for c in range(m):
        key = np.int64(a[c]) * (n_bubbles + 1) + (np.int64(b[c]) + 1)
        key = key * (n_walls + 1) + (np.int64(wall[c]) + 1)
        s0 = min(6, max(0, np.int64(shift[c, 0]) + 3))
        s1 = min(6, max(0, np.int64(shift[c, 1]) + 3))
        s2 = min(6, max(0, np.int64(shift[c, 2]) + 3))
        out[c] = key * 343 + s0 * 49 + s1 * 7 + s2
    return out


def key_stride(n_bubbles: int, n_walls: int) -> int:
    """Keys per bubble a in :func:`_keys_kernel`'s layout: a key's bubble a is key // this."""
    return (int(n_bubbles) + 1) * (int(n_walls) + 1) * 343


def _contact_keys(cs, n_bubbles: int, n_walls: int) -> np.ndarray:
    """One int64 per contact identity (a, b, wall, periodic shift of b)."""
    # the table's own dtypes (int32 / int8 from the engine, int64 elsewhere): no copies
    return _keys_kernel(np.ascontiguousarray(cs.a), np.ascontiguousarray(cs.b),
                        np.ascontiguousarray(cs.wall),
                        np.ascontiguousarray(cs.shift).reshape(-1, 3),
                        int(n_bubbles), int(n_walls))


@njit(cache=True)
def _match_index(prev, keys, stride, n_bubbles):
    """Row in the previous table ``prev`` of each key (the first such row), −1 for a new
    contact. A key's bubble a is key // ``stride`` (:func:`key_stride`): the previous rows
    are bucketed by a (a counting sort, rows in order within a bucket) and each key is
    looked up among its own bubble's few rows, O(m) in all (N = 16 384: 3.2 ms, against
    13.2 ms for an argsort and a binary search per key)."""
    out = np.full(keys.shape[0], -1, np.int64)
    start = np.zeros(n_bubbles + 1, np.int64)
    for j in range(prev.shape[0]):
        a = prev[j] // stride
        if 0 <= a < n_bubbles:
            start[a + 1] += 1
    for i in range(n_bubbles):
        start[i + 1] += start[i]
    fill = start[:-1].copy()
    rows = np.empty(prev.shape[0], np.int64)
    for j in range(prev.shape[0]):
        a = prev[j] // stride
        if 0 <= a < n_bubbles:
            rows[fill[a]] = j
            fill[a] += 1
    for c in range(keys.shape[0]):
        a = keys[c] // stride
        if not 0 <= a < n_bubbles:
            continue
        for t in range(start[a], start[a + 1]):
            if prev[rows[t]] == keys[c]:
                out[c] = rows[t]
                break
    return out


@njit(cache=True)
def _carry(values, index):
    """values[index] per contact, 0 where index is −1 (a new contact)."""
    out = np.zeros(index.shape[0])
    for c in range(index.shape[0]):
        if index[c] >= 0:
            out[c] = values[index[c]]
    return out


#: warm-start the MW solve from forces moved along each contact's stiffness
#: (:meth:`ForceField._predicted_forces`) rather than from the last forces as they are
PREDICT_WARM_START = True


@njit(cache=True, parallel=True)
def _shift_forces(k, gap, gap_prev, F):
    """In place: F ← max(0, F − k (δ − δ_prev)) per contact, k the contact's flat-film
    stiffness 1/(−s'(F/R_a) − s'(F/R_b)) (walls: a's side only;
    :func:`mwsim.engine.precondition.mw_contact_stiffness`, 0 where F = 0 or a == b)."""
    for c in prange(F.shape[0]):
        f = F[c] - k[c] * (gap[c] - gap_prev[c])
        F[c] = f if f > 0.0 else 0.0


@njit(cache=True)
def _bubble_loads(offsets, entry_contact, F):
    """L_b = Σ_{c of b} F_c: bubble b's free surface bulges out by at most |G_min| L_b."""
    nb = offsets.shape[0] - 1
    out = np.zeros(nb)
    for b in range(nb):
        tot = 0.0
        for e in range(offsets[b], offsets[b + 1]):
            tot += F[entry_contact[e]]
        out[b] = tot
    return out


@njit(cache=True)
def _net_kernel(body, a, b, normal, F):
    """r_b = F_buoy,b − Σ_c F_c u_{b,c}: −F n on a, +F n on b (b ≥ 0), and max_b |r_b|."""
    net = body.copy()
    for c in range(a.shape[0]):
        f = F[c]
        if f == 0.0:
            continue
        for q in range(3):
            v = f * normal[c, q]
            net[a[c], q] -= v
            if b[c] >= 0:
                net[b[c], q] += v
    res = 0.0
    for i in range(net.shape[0]):
        res = max(res, math.sqrt(net[i, 0] ** 2 + net[i, 1] ** 2 + net[i, 2] ** 2))
    return net, res


class ForceField:
    """Contact forces and per-bubble residuals of one scene under one model.

    ``neighbours``: "auto" | "cells" | "brute" (mwsim.geometry.NeighbourList);
    ``inner_tol``: projected-gradient tolerance of the MW inner solve (a length, default
    1e-13 · max R); ``adaptive_inner``: loosen it to FIRE_INNER_FRACTION = 1e-2 × the last
    residual (at most FIRE_INNER_TOL_MAX = 1e-5) while far from equilibrium (relax's FIRE
    stages). Keeps the last forces to warm-start the next evaluation, and each bubble's
    load Σ_c F_c, which bounds how far its free surface can bulge (the reach that decides
    which open gaps are candidates). Creating one keeps the heap that each evaluation
    frees for the next (:func:`mwsim.engine.heap.retain_freed_memory`, process-wide,
    ``MWSIM_RETAIN_HEAP=0`` turns it off).
    """

    def __init__(self, scene: Scene, model: str = "morse-witten", *, neighbours: str = "auto",
                 skin: float = DEFAULT_SKIN, inner_tol: float | None = None,
                 adaptive_inner: bool = False):
        retain_freed_memory()
        self.scene = scene
        self.model = canonical_model_name(model)
        self.mw = self.model == "morse-witten"
        self.law = None if self.mw else PairwiseLaw(self.model, z=scene.z, k=scene.k)
        self.neighbours = neighbours
        self.skin = float(skin)
        self.inner_tol = (1e-13 * float(scene.radii.max()) if scene.n_bubbles else 1e-13) \
            if inner_tol is None else float(inner_tol)
        self.adaptive_inner = bool(adaptive_inner)
        self._last_residual = math.inf
        self._next_tol = None            # one-shot inner tolerance (restarts)
        self.last_inner_tol = self.inner_tol
        self.body = scene.body_forces()
        self.margin = MIN_MARGIN if self.mw else 0.0
        cutoff = DEFAULT_CUTOFF if self.mw else 0.0
        self.nl = NeighbourList(scene.box, cutoff=cutoff, skin=self.skin, method=neighbours)
        self._prev_keys = np.empty(0, np.int64)
        self._prev_F = np.empty(0)
        self._prev_gap = None             # gaps of the last evaluation (force predictor)
        self._prev_k = None               # k_c of the last forces, when handed on (predictor)
        self._prev_source = None          # (neighbour-list build, candidate index, size)
        self._reach = None                # per-bubble reach of the free surface (MW)
        self._last_source = None
        self._nl_generation = 0           # counts neighbour-list objects (a new cutoff)
        self.n_evaluations = 0
        self.inner_iterations = 0
        self._wpts = np.ascontiguousarray(scene.walls.points, np.float64).reshape(-1, 3)
        self._wnrm = np.ascontiguousarray(scene.walls.normals, np.float64).reshape(-1, 3)

    def seed_warm_start(self, a, b, wall, shift, forces, *, margin=None, inner_tol=None):
        """Warm-start the next evaluation from known contact forces (a restart).

        ``a, b, wall, shift, forces``: contact identities and forces (γR0), e.g. a saved
        trajectory frame; ``margin``: the contact margin to continue with; ``inner_tol``:
        the inner tolerance of the evaluation that produced ``forces`` (used once, so
        that re-evaluating that configuration reproduces it).
        """
        cs = ContactSet(np.asarray(a, np.int64), np.asarray(b, np.int64),
                        np.asarray(wall, np.int64), np.asarray(shift, np.int64).reshape(-1, 3),
                        np.zeros((len(a), 3)), np.zeros(len(a)), np.zeros(len(a)))
        self._prev_keys = _contact_keys(cs, self.scene.n_bubbles, len(self.scene.walls))
        self._prev_F = np.asarray(forces, np.float64).copy()
        self._prev_gap = None             # forces only: restart from them as they are
        self._prev_k = None
        self._prev_source = None
        if self.mw:
            # the reach the evaluation that produced ``forces`` hands on (same sums, same order)
            offsets, cidx, _ = self._csr(cs, self.scene.n_bubbles)
            self._reach = REACH_SAFETY * BULGE_PER_FORCE * _bubble_loads(offsets, cidx,
                                                                         self._prev_F)
        if margin is not None and margin > 0:
            self.margin = float(margin)
        self._next_tol = None if inner_tol is None or not inner_tol > 0 else float(inner_tol)

    # -- helpers -------------------------------------------------------------
    def _find(self, positions, margin, reach=None):
        """ContactSet of gaps below the threshold (numba kernel over the neighbour-list
        candidates; ``reach`` per bubble, see _gap_threshold)."""
        sc = self.scene
        if margin > self.nl.cutoff:
            self.nl = NeighbourList(sc.box, cutoff=1.5 * margin, skin=self.skin,
                                    method=self.neighbours)
            self._nl_generation += 1
        self.nl.update(positions, sc.radii)
        pi, pj, sh = self.nl.candidates
        # the candidates' own dtypes (int32, int8: compact_candidates), no int64 copies
        cap = pi.shape[0] + positions.shape[0] * self._wpts.shape[0]
        out = _contacts_kernel(positions, sc.radii, np.ascontiguousarray(pi),
                               np.ascontiguousarray(pj), np.ascontiguousarray(sh),
                               np.ascontiguousarray(sc.box.lengths, np.float64),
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
                             np.ascontiguousarray(sc.box.lengths, np.float64), self._wpts,
                             self._wnrm, float(margin), reach, bulge)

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
        """Warm start of the MW solve: the last forces moved along each contact's own
        stiffness, F ≈ F_prev − k (δ − δ_prev), k = 1/(−s'(f_a) − s'(f_b))
        (:func:`mwsim.engine.precondition.mw_contact_stiffness`; the Green coupling between
        contacts left to Newton), clipped at 0; contacts new or unloaded last time start
        from their last force (0). The last table is matched once for both."""
        row = self._previous_index(keys)
        F = _carry(self._prev_F, row)
        k_prev, self._prev_k = self._prev_k, None
        if self._prev_gap is None or not PREDICT_WARM_START:
            return F
        gap = np.ascontiguousarray(cs.gap)
        gap_prev = _carry(self._prev_gap, row)
        # k handed on by the preconditioner (keep_stiffness) has the values computed here
        k = (_carry(k_prev, row) if k_prev is not None else
             mw_contact_stiffness(np.ascontiguousarray(cs.a), np.ascontiguousarray(cs.b),
                                  self.scene.radii, F))
        _shift_forces(k, gap, gap_prev, F)
        return F

    def keep_stiffness(self, k) -> None:
        """Hand on k_c of the last evaluation's forces (the L-BFGS preconditioner computes
        it from that evaluation): the next force prediction carries it to its own contact
        table instead of computing it again. k_c depends only on the contact's force and
        radii, so a carried value is the one the predictor would compute (the same bits);
        it is used once, and any new evaluation drops it."""
        k = np.asarray(k, dtype=np.float64)
        if self.mw and k.shape == self._prev_F.shape:
            self._prev_k = k

    def _net(self, positions, cs, F):
        """(residual forces (N, 3), max_b |r_b|)."""
        net, res = _net_kernel(np.ascontiguousarray(self.body, np.float64),
                               np.ascontiguousarray(cs.a),
                               np.ascontiguousarray(cs.b),
                               np.ascontiguousarray(cs.normal, np.float64),
                               np.ascontiguousarray(F, np.float64))
        return net, float(res)

    # -- evaluation ----------------------------------------------------------
    def evaluate(self, positions) -> Evaluation:
        """Contacts, forces and residuals at ``positions`` (N, 3).

        The first evaluation of an adaptive run is refined where its residual asks for a
        tighter inner tolerance than the one it was solved to (FIRST_REFINE_FACTOR): a
        start at equilibrium is then recognised as one, instead of showing a residual of
        the order of the loose tolerance FIRE_INNER_TOL_MAX."""
        first = (self.mw and self.adaptive_inner and math.isinf(self._last_residual)
                 and self._next_tol is None)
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

    def _evaluate_once(self, positions) -> Evaluation:
        pos = np.ascontiguousarray(positions, dtype=np.float64)
        self.n_evaluations += 1
        if self.mw:
            ev, keys = self._evaluate_mw(pos)
            # what the next MW solve warm-starts from (pairwise models need none)
            self._prev_keys = keys
            self._prev_F = ev.forces.copy()
            self._prev_gap = np.array(ev.contacts.gap, dtype=np.float64)
            self._prev_source = self._last_source
            self._prev_k = None
        else:
            ev = self._evaluate_pairwise(pos)
        self._last_residual = ev.residual
        return ev

    def _csr(self, cs, n):
        return _csr_kernel(np.ascontiguousarray(cs.a), np.ascontiguousarray(cs.b), n)

    def _evaluate_mw(self, pos) -> Evaluation:
        sc = self.scene
        n = pos.shape[0]
        margin = self.margin
        reach = self._reach
        for _attempt in range(8):
            cs = self._find(pos, margin, reach)
            offsets, cidx, sign, c_ent, entry_bubble = _csr_entries_kernel(
                np.ascontiguousarray(cs.a), np.ascontiguousarray(cs.b), n)
            problem = InnerProblem(sc.radii, offsets, cidx, None, cs.gap,
                                   contact_normal=cs.normal, entry_sign=sign, c_ent=c_ent,
                                   entry_bubble=entry_bubble)
            keys = _contact_keys(cs, n, len(sc.walls))
            # FIRE far from equilibrium needs forces only to a fraction of the residual
            # (the inner gradient is a length; forces follow with stiffness ~ 1)
            tol = self._adaptive_tol() if self.adaptive_inner else self.inner_tol
            if self._next_tol is not None:
                tol, self._next_tol = self._next_tol, None
            self.last_inner_tol = tol
            sol = solve_contact_forces(problem, self._predicted_forces(keys, cs), tol=tol)
            self.inner_iterations += sol.iterations
            bulge = BULGE_PER_FORCE * _bubble_loads(offsets, cidx, sol.forces)
            need = 2.0 * float(bulge.max()) if n else 0.0
            if need <= margin and (reach is None or self._reach_covers(pos, margin, reach,
                                                                       bulge)):
                break
            # the forces found could close a gap left out: widen and solve again
            margin = max(margin, 1.5 * need)
            reach = 1.5 * bulge
        self.margin = max(MIN_MARGIN, 1.25 * need)
        self._reach = REACH_SAFETY * bulge
        net, res = self._net(pos, cs, sol.forces)
        return Evaluation(pos, cs, sol.forces, offsets, cidx, sign, sol.x_entries,
                          sol.bubble_energy, sol.energy, net, res, None, problem), keys

    def _evaluate_pairwise(self, pos) -> Evaluation:
        sc = self.scene
        n = pos.shape[0]
        cs = self._find(pos, 0.0)
        offsets, cidx, sign = self._csr(cs, n)
        p0, p1 = self.law.params
        F, U, dF, xe, be = _pairwise_kernel(cs.a, cs.b, cs.distance, sc.radii, offsets, cidx,
                                            self.law.law_id, p0, p1)
        net, res = self._net(pos, cs, F)
        return Evaluation(pos, cs, F, offsets, cidx, sign, xe, be, float(U),
                          net, res, dF, None)


@njit(cache=True)
def _pairwise_kernel(a, b, distance, radii, offsets, cidx, law, p0, p1):
    """A pairwise law over a contact table in one pass: (F, U total, dF/dd, x per entry,
    energy per bubble). Contact c: σ = R_a + R_b and R̄ = σ/2 for a pair, σ = R̄ = R_a for
    a wall (b < 0); x = d/σ − 1 on both sides; each contact's energy is split between its
    bubbles in proportion to their radii (R_b/σ; all of it to the bubble at a wall)."""
    m = a.shape[0]
    F = np.empty(m)
    dF = np.empty(m)
    Uc = np.empty(m)
    x = np.empty(m)
    U = 0.0
    for c in range(m):
        ra = radii[a[c]]
        if b[c] >= 0:
            sigma = ra + radii[b[c]]
            rbar = 0.5 * sigma
        else:
            sigma = ra
            rbar = ra
        F[c], Uc[c], dF[c] = pair_law(law, p0, p1, distance[c], sigma, rbar)
        U += Uc[c]
        x[c] = distance[c] / sigma - 1.0
    nb = offsets.shape[0] - 1
    xe = np.empty(cidx.shape[0])
    be = np.zeros(nb)
    for q in range(nb):
        Rq = radii[q]
        for e in range(offsets[q], offsets[q + 1]):
            c = cidx[e]
            xe[e] = x[c]
            be[q] += Uc[c] if b[c] < 0 else Uc[c] * Rq / (radii[a[c]] + radii[b[c]])
    return F, U, dF, xe, be


# ---------------------------------------------------------------------------
# results
# ---------------------------------------------------------------------------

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
    for scenes with an axis (else None); info (timings, evaluations, inner iterations).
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
    names = [scene.walls.names[w] if w >= 0 else "" for w in wall]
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


def axial_lengths(scene: Scene, ev: Evaluation, mw: bool) -> np.ndarray | None:
    """L_B of each bubble along ``scene.axis`` (R0): between its two contact planes.

    Toward each end (±axis) the extent is h/|u·â| for the loaded contact whose direction u
    is closest to that end (|u·â| > cos 45°), h = R_b(1 + x) its plane's distance; where
    there is none, the free pole r(±â) = R_b[1 − Σ_j G f_j] (morse_witten.free_surface; for
    pairwise models the undeformed R_b).
    """
    if scene.axis is None:
        return None
    from mwsim.models.morse_witten import free_surface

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
            elif mw and np.any(loaded):
                total += R * float(free_surface(u[loaded], f[loaded], sgn * ax[None, :])[0])
            else:
                total += R
        out[b] = total
    return out


# ---------------------------------------------------------------------------
# relax
# ---------------------------------------------------------------------------

def _check_args(force_tol, max_steps, method, every, log_every):
    if not (isinstance(force_tol, (int, float)) and math.isfinite(force_tol) and force_tol > 0):
        raise InputError(f"force_tol must be positive and finite (γR0), got {force_tol!r}")
    if not (isinstance(max_steps, (int, np.integer)) and max_steps >= 0):
        raise InputError(f"max_steps must be an integer ≥ 0, got {max_steps!r}")
    if method not in METHODS:
        raise InputError(f"method {method!r} not allowed; allowed: {', '.join(METHODS)}")
    for name, v in (("every", every), ("log_every", log_every)):
        if not (isinstance(v, (int, np.integer)) and v >= 1):
            raise InputError(f"{name} must be an integer ≥ 1, got {v!r}")


def _residual_note(scene: Scene, ev: Evaluation, bubble_ids=None) -> str:
    """Suffix of a non-converged ``reason``: the bubble with the largest residual (named
    by ``bubble_ids[b]`` when given), and why when it touches nothing while a body force
    acts on it (it rises for ever: there is no equilibrium to converge to)."""
    if not scene.n_bubbles:
        return ""
    mag = np.sqrt((ev.net * ev.net).sum(axis=1))
    b = int(np.argmax(mag))
    name = b if bubble_ids is None else int(bubble_ids[b])
    note = f"; largest residual {mag[b]:.3g} γR0 at bubble {name}"
    cs = ev.contacts
    touching = (ev.forces > 0) & ((cs.a == b) | (cs.b == b))
    if not touching.any() and np.abs(ev.net[b] - scene.body_forces()[b]).max() == 0.0 \
            and mag[b] > 0:
        note += (", which touches nothing: no contact balances its buoyancy (no "
                 "equilibrium; close the scene, e.g. a cap above a capillary train)")
    return note


def _check_centres_inside_walls(scene: Scene, ev: Evaluation, model: str) -> None:
    """ModelValidityError naming the bubble whose relaxed centre lies on or behind a wall.

    A pairwise law with a finite force at zero centre–wall distance (harmonic: k/R_a) cannot
    hold a bubble pushed harder than that: its "equilibrium" lies behind the wall. Without
    this check the result's Scene rejected those positions with an InputError blaming the
    user's input (found with a vertical train at Bo = 0.5 under the harmonic law).
    """
    if not len(scene.walls) or not scene.n_bubbles:
        return
    dist = scene.walls.distances(ev.positions)
    b, w = np.unravel_index(np.argmin(dist), dist.shape)
    if dist[b, w] > 0:
        return
    F = ev.forces[(ev.contacts.a == b) & (ev.contacts.wall == w)]
    raise ModelValidityError(
        f"bubble {int(b)}: its centre was driven to the far side of wall "
        f"{scene.walls.names[w]!r} (signed distance {dist[b, w]:.4g} R0, wall force "
        f"{float(F.sum()):.4g} γR0): the {model} law cannot hold it inside the confined region",
        bubble=int(b), contacts=tuple(int(c) for c in np.flatnonzero(
            (ev.contacts.a == b) & (ev.contacts.wall == w) & (ev.forces > 0))))


#: FIRE restarts allowed after a step into a configuration without MW solution
MAX_RECOVERIES = 40


def default_fire_params(model: str):
    """FireParams used by relax: max_step 0.1 R0 pairwise, 0.02 R0 for morse-witten (a
    step larger than the MW range of x would jump outside the model's validity), and for
    morse-witten dt_max 1.0 instead of 0.5 (yardstick re-relaxation: 7605 instead of 8746
    FIRE steps at N = 1000, 2870 instead of 3164 at N = 300; 2.0 gains nothing more)."""
    from mwsim.engine.fire import FireParams
    if canonical_model_name(model) == "morse-witten":
        return FireParams(max_step=0.02, dt_max=1.0)
    return FireParams()


def default_lbfgs_params(model: str):
    """LbfgsParams used by relax: max_step 0.02 R0 for morse-witten (as FIRE's), 0.1 R0
    pairwise; memory 10 (N = 1000 yardstick: 1371 steps; memory 5: 2625, 20: 1345, each
    step dearer), a first step of 0.01 R0; for morse-witten the contact-stiffness
    preconditioner (mwsim.engine.precondition: MW yardstick at N = 1000, mean over eight
    starts 367 steps instead of 1413), not for pairwise laws (harmonic from random starts,
    N = 1000: fewer steps, 728/1910/1553 against 1775/2873/1769, but more time: their
    evaluation costs less than its CG)."""
    from mwsim.engine.lbfgs import LbfgsParams
    if canonical_model_name(model) == "morse-witten":
        return LbfgsParams(max_step=0.02, precondition=True)
    return LbfgsParams()


def relax(scene: Scene, model: str = "morse-witten", *, method: str = "fire",
          force_tol: float = 1e-10, max_steps: int = 100_000, fire=None, observer=None,
          every: int = 1, log_every: int = 500, neighbours: str = "auto",
          inner_tol: float | None = None, newton_start: float = 1e-3,
          max_newton: int = 60, warn: bool = True, force_field=None, fire_state=None,
          frame_observer=None, lbfgs=None, prerelax: str | None = None,
          reorder: bool | None = None) -> RelaxResult:
    """Relax ``scene`` under ``model`` until max_b |r_b| < ``force_tol`` (γR0, default 1e-10).

    Parameters
    ----------
    model : "morse-witten" (alias "mw"), "two-body", "harmonic" or "hertz".
    method : "fire" (default), "newton" or "lbfgs". "newton": FIRE to ``newton_start``
        (γR0, default 1e-3), then Newton; when Newton does not converge quadratically, FIRE
        resumes to a 100× tighter stage and Newton is tried again (at most ``max_newton``
        iterations in all). "lbfgs": L-BFGS on the radial residual
        (:mod:`mwsim.engine.lbfgs`) to ``force_tol``; if it stalls, FIRE goes on from where
        it stopped. For MW packings "lbfgs" is the fastest (docs/engine.md "Performance").
    max_steps : FIRE + L-BFGS step budget (default 100 000); ``max_newton`` Newton iterations.
    fire : mwsim.engine.fire.FireParams (default :func:`default_fire_params`).
    lbfgs : mwsim.engine.lbfgs.LbfgsParams (default :func:`default_lbfgs_params`).
    observer : callable(step, positions, residual), every ``every`` steps.
    neighbours : neighbour-list method, "auto" | "cells" | "brute".
    inner_tol : MW inner-solve tolerance (length; default 1e-13 · max R).
    warn : emit a ValidityWarning when contacts exceed f = 1.
    force_field : a :class:`ForceField` of this scene and model to use (e.g. one
        warm-started from a trajectory frame by ``seed_warm_start``); default a new one.
    fire_state : mwsim.engine.fire.FireState to continue from (a restart; its ``step``
        counts against ``max_steps``); default at rest at ``scene.positions``.
    frame_observer : callable(step, fire_state, evaluation, residual) every ``every``
        FIRE steps (what a trajectory frame and an exact restart need), and once at the
        end with ``fire_state`` None and the final evaluation.
    prerelax : None (default) or a pairwise model ("two-body", "harmonic", "hertz") relaxed
        first, by L-BFGS to max |r| < PRERELAX_TOL = 1e-3 γR0, from whose positions
        ``model`` then relaxes to ``force_tol`` as usual: a continuation through a cheaper
        model. Its use: scenes that start far outside MW validity (random positions, large
        overlaps) — relaxed directly, such a start meets loaded contacts closer than 15°
        (ContactGeometryError) or no inner solution; ``prerelax="two-body"`` relaxes it in
        one call (the yardstick packing at N = 300 from its random starts 0–2: 396, 893,
        539 two-body + 110, 137, 257 MW L-BFGS steps, 0.3–0.6 s). From the relaxed
        harmonic yardstick it also saves MW steps at large N: over eight starts 1003
        against 1429 MW steps at N = 4096 (MW / pairwise 6.1 against 8.3, the stage
        included), over three 2077 against 3721 at 16 384 (7.7 against 13.0); at 1000,
        308 against 335 (3.5 against 4.1; docs/engine.md "Performance"). The stage runs
        on :class:`mwsim.engine.fire.FusedPairwiseForces` (see :func:`_prerelax`). The
        final state is an equilibrium of ``model``,
        in general another local minimum than without the stage. ``info["prerelax"]``
        holds its model, steps, seconds and residual; the stage has its own budget of
        ``max_steps``. Not with ``fire_state`` (a restart continues the main stage).

    reorder : number the bubbles along a space-filling curve for the run
        (:func:`mwsim.geometry.order.spatial_order`; the result, the observer's positions,
        log lines and messages stay in the scene's own numbering): None (default) does so
        for scenes of at least SPATIAL_ORDER_MIN = 8192 bubbles relaxed without
        ``force_field``, ``fire_state`` or ``frame_observer`` (a run that writes
        trajectory frames, or continues from one, keeps the scene's numbering, so that its
        frames and restarts stay exact); True always (not with those three), False never.
        Only the rounding changes: the per-bubble gathers of every step stay in cache
        (N = 16 384: 0.87–0.91 of the time per step, docs/engine.md "Performance").
        Should the reordered run raise, relax runs again in the scene's numbering, whose
        error then names the scene's bubbles.

    Raises ModelValidityError / ContactGeometryError when the MW inner problem has no
    solution at some configuration (e.g. a crystal compressed past its turning point).
    Returns a :class:`RelaxResult`; ``converged`` False (with ``reason``) when the budget
    runs out.
    """
    if not isinstance(scene, Scene):
        raise InputError(f"scene must be a mwsim.Scene, got {type(scene).__name__}")
    _check_args(force_tol, max_steps, method, every, log_every)
    canonical_model_name(model)             # an unknown model fails here, not in a rerun
    kw = dict(method=method, force_tol=force_tol, max_steps=max_steps, fire=fire,
              every=every, log_every=log_every, neighbours=neighbours, inner_tol=inner_tol,
              newton_start=newton_start, max_newton=max_newton, force_field=force_field,
              fire_state=fire_state, frame_observer=frame_observer, lbfgs=lbfgs,
              prerelax=prerelax)
    if not _reorders(reorder, scene, force_field, fire_state, frame_observer):
        return _relax(scene, model, observer=observer, warn=warn, **kw)
    order = spatial_order(scene.positions, scene.box)
    back = np.empty_like(order)                 # scene bubble j is bubble back[j] of the run
    back[order] = np.arange(order.shape[0])
    inner_observer = None
    if observer is not None:
        def inner_observer(step, positions, residual):
            observer(step, positions[back], residual)
    try:
        res = _relax(scene.permuted(order), model, observer=inner_observer, warn=False,
                     bubble_ids=order, **kw)
    except MwsimError:
        log.info("relax: the reordered run raised; running again in the scene's numbering")
        return _relax(scene, model, observer=observer, warn=warn, **kw)
    return _in_scene_numbering(res, scene, order, back, warn)


#: relax's ``reorder=None`` numbers the bubbles along a space-filling curve from this many
#: bubbles on: N = 16 384 took 0.87 and 0.91 of the time per step in that order (same
#: configurations, alternating), N = 4096 1.02 (its per-bubble arrays fit the caches)
SPATIAL_ORDER_MIN = 8192


def _reorders(reorder, scene, force_field, fire_state, frame_observer) -> bool:
    """Whether relax runs in the space-filling-curve numbering (see ``reorder``)."""
    if reorder is None:
        return (scene.n_bubbles >= SPATIAL_ORDER_MIN and force_field is None
                and fire_state is None and frame_observer is None)
    if not isinstance(reorder, (bool, np.bool_)):
        raise InputError(f"reorder must be None, True or False, got {reorder!r}")
    if reorder and not (force_field is None and fire_state is None and frame_observer is None):
        raise InputError("reorder=True cannot be combined with force_field, fire_state or "
                         "frame_observer (they are in the scene's own numbering)")
    return bool(reorder)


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


def _table_validity(scene: Scene, table: ContactTable, model: str, warn: bool) -> ValidityReport:
    """The validity report of a result's contact table (f = F/R on both sides; a wall has
    one), with its ValidityWarning when ``warn``."""
    rb = np.where(table.b >= 0, scene.radii[np.maximum(table.b, 0)], np.nan)
    return check_validity(table.force, scene.radii[table.a], rb, warn=warn,
                          where=f"relax ({model})", model=model)


def _in_scene_numbering(res: RelaxResult, scene: Scene, order, back,
                        warn: bool) -> RelaxResult:
    """The result of a run on ``scene.permuted(order)`` in the scene's numbering (``back``:
    the inverse permutation), with its validity warning, which that run did not emit."""
    table = _table_in_scene_numbering(res.contacts, order)
    positions = res.positions[back]
    validity = _table_validity(scene, table, res.model, warn)
    return replace(res, positions=positions, radii=scene.radii.copy(), contacts=table,
                   bubble_energy=res.bubble_energy[back],
                   residual_forces=res.residual_forces[back], validity=validity,
                   axial_length=None if res.axial_length is None else res.axial_length[back],
                   scene=scene.with_positions(positions),
                   info={**res.info, "reordered": True})


def _relax(scene: Scene, model: str = "morse-witten", *, method: str = "fire",
           force_tol: float = 1e-10, max_steps: int = 100_000, fire=None, observer=None,
           every: int = 1, log_every: int = 500, neighbours: str = "auto",
           inner_tol: float | None = None, newton_start: float = 1e-3,
           max_newton: int = 60, warn: bool = True, force_field=None, fire_state=None,
           frame_observer=None, lbfgs=None, prerelax: str | None = None,
           bubble_ids=None) -> RelaxResult:
    """:func:`relax` in the scene's numbering as given; ``bubble_ids`` (N,): the number of
    each bubble in the messages (default its index)."""
    from mwsim.engine.fire import FireState, fire_relax

    model = canonical_model_name(model)
    params = fire or default_fire_params(model)
    if force_field is not None:
        if force_field.scene is not scene or force_field.model != model:
            raise InputError("force_field must belong to the same scene and model")
        ff = force_field
        ff.adaptive_inner = True
    else:
        ff = ForceField(scene, model, neighbours=neighbours, inner_tol=inner_tol,
                        adaptive_inner=True)
    t0 = time.perf_counter()
    start, pre_info = scene.positions, None
    if prerelax is not None:
        start, pre_info = _prerelax(scene, model, prerelax, max_steps, neighbours, fire_state)
    last = {}

    def force_fn(x):
        last.pop("ev", None)        # not kept alive while the next one is built (peak memory)
        ev = ff.evaluate(x)
        last["ev"] = ev
        return ev.net, ev.energy

    good = {}

    def fire_observer(step, state, residual):
        good["state"] = state.copy()            # the last configuration the model could solve
        good["history"].append(residual)
        if step % log_every == 0:
            log.info("fire step %d  energy %.12g  residual %.3e", step,
                     last["ev"].energy, residual)
        if step % every == 0:
            if observer is not None:
                observer(step, state.positions, residual)
            if frame_observer is not None:
                frame_observer(step, state, last["ev"], residual)

    state = FireState.start(start, params) if fire_state is None else fire_state.copy()
    history: list = []
    iterations = int(state.step)        # a restart continues the count (and the budget)
    fire_steps = int(state.step)
    n_newton = 0
    stage_tol = force_tol if method != "newton" else max(force_tol, newton_start)
    reason = ""
    converged = False
    recoveries = 0
    lbfgs_steps = lbfgs_recoveries = lbfgs_precon = 0
    if method == "lbfgs":
        lr = _lbfgs_stage(force_fn, state, lbfgs or default_lbfgs_params(model), params,
                          force_tol, max_steps, log_every, every, observer, frame_observer,
                          last, ff)
        history.extend(lr.history)
        lbfgs_steps = lr.steps          # one budget (max_steps) for L-BFGS and FIRE
        iterations += lr.steps
        lbfgs_recoveries = lr.recoveries
        lbfgs_precon = lr.precon_iterations
        positions = lr.positions
        state = FireState.start(lr.positions, params, int(state.step) + lr.steps)
        if lr.converged:
            converged = True
            reason = lr.reason
        elif fire_steps + lbfgs_steps >= max_steps:
            reason = lr.reason + f" (max_steps = {max_steps}, force_tol = {force_tol:g})"
        else:
            log.info("%s; FIRE goes on from there", lr.reason)
    skip_fire = converged or (method == "lbfgs" and fire_steps + lbfgs_steps >= max_steps)
    while not skip_fire:
        good["state"], good["history"] = None, []
        try:
            fr = fire_relax(force_fn, state, params, force_tol=stage_tol,
                            max_steps=max_steps - fire_steps - lbfgs_steps,
                            observer=fire_observer, every=1)
        except ModelValidityError:
            # FIRE's momentum can carry bubbles past the point where the MW inner problem
            # has a solution although the relaxed state has one (soft contacts at onset):
            # go back to the last solvable configuration, at rest, with a 4× smaller step.
            # A scene that truly has no solution keeps failing and raises after
            # MAX_RECOVERIES (or when dt has shrunk to nothing).
            g = good["state"]
            if g is None or recoveries >= MAX_RECOVERIES or g.dt < 1e-9:
                raise
            recoveries += 1
            history.extend(good["history"])
            fire_steps += g.step - state.step
            iterations += g.step - state.step
            log.info("fire: no MW solution after step %d; restarting it at rest with dt %.3g",
                     g.step, 0.25 * g.dt)
            state = FireState(g.positions.copy(), np.zeros_like(g.velocities), 0.25 * g.dt,
                              float(params.alpha_start), 0, g.step)
            continue
        state = fr.state
        history.extend(fr.history)
        fire_steps += fr.steps
        iterations += fr.steps
        positions = state.positions.copy()
        if not fr.converged:
            reason = (f"FIRE reached max_steps = {max_steps} with max |r| = {fr.residual:.3g} "
                      f"(force_tol = {force_tol:g})")
            break
        if fr.residual < force_tol:
            converged = True
            reason = (f"max |r| = {fr.residual:.3g} < force_tol = {force_tol:g} after "
                      + (f"{lbfgs_steps} L-BFGS steps and " if lbfgs_steps else "")
                      + f"{fire_steps} FIRE steps" + (f" and {n_newton} Newton iterations"
                                                      if n_newton else ""))
            break
        from mwsim.engine.newton import newton_relax
        nr = newton_relax(ff, positions, force_tol=force_tol,
                          max_iter=max(1, max_newton - n_newton), observer=observer)
        history.extend(nr.history[1:])
        n_newton += nr.iterations
        iterations += nr.iterations
        if nr.converged:
            positions = nr.positions
            converged = True
            reason = (f"max |r| = {nr.history[-1]:.3g} < force_tol = {force_tol:g} after "
                      f"{fire_steps} FIRE steps and {n_newton} Newton iterations")
            break
        log.info("newton: %s; back to FIRE", nr.reason)
        if min(nr.history) < fr.residual:
            state = FireState.start(nr.positions, params)
        stage_tol = max(force_tol, 1e-2 * stage_tol)
        if n_newton >= max_newton:
            stage_tol = force_tol
    ff.adaptive_inner = False
    last.clear()
    good.clear()
    ev = ff.evaluate(positions)
    if not converged:
        reason += _residual_note(scene, ev, bubble_ids)
    if frame_observer is not None:
        frame_observer(int(iterations), None, ev, float(ev.residual))
    wall_s = time.perf_counter() - t0
    if not converged:
        log.warning("relax did not converge: %s", reason)
    else:
        log.info("relax converged: %s", reason)
    _check_centres_inside_walls(scene, ev, model)
    table = contact_table(scene, ev)
    validity = _table_validity(scene, table, model, warn)
    return RelaxResult(
        positions=positions, radii=scene.radii.copy(), model=model, method=method,
        contacts=table, bubble_energy=ev.bubble_energy, energy=float(ev.energy),
        residual_forces=ev.net, residual=float(ev.residual),
        residual_history=np.asarray(history), converged=bool(converged), reason=reason,
        iterations=int(iterations), validity=validity, pressure=virial_pressure(scene, ev),
        axial_length=axial_lengths(scene, ev, ff.mw), scene=scene.with_positions(positions),
        info={"wall_s": wall_s, "evaluations": ff.n_evaluations,
              "inner_iterations": ff.inner_iterations, "fire_steps": fire_steps,
              "newton_iterations": n_newton, "fire_recoveries": recoveries,
              "lbfgs_steps": lbfgs_steps, "lbfgs_recoveries": lbfgs_recoveries,
              "lbfgs_precon_iterations": lbfgs_precon,
              **({"prerelax": pre_info} if pre_info is not None else {})})


#: residual (γR0) to which relax's ``prerelax`` stage takes its pairwise model: near a
#: minimum of it is enough, the model's own stage rearranges from a residual of ~5e-2
#: either way (yardstick, N = 4096, eight starts: as many MW steps after 1e-3 as after
#: 1e-6, the stage 2.3× shorter; docs/engine.md "Performance")
PRERELAX_TOL = 1e-3
PRERELAX_MODELS = ("two-body", "harmonic", "hertz")


def _prerelax(scene, model, prerelax, max_steps, neighbours, fire_state):
    """relax's continuation stage: ``scene`` relaxed under the pairwise ``prerelax`` by
    L-BFGS to PRERELAX_TOL; returns (its positions, info dict).

    The stage runs on the fused pairwise forces (:class:`mwsim.engine.fire.
    FusedPairwiseForces`: no contact table, ~2.3× cheaper per step than relax's pairwise
    path at N = 4096), with relax's pairwise L-BFGS parameters; should L-BFGS stall, the
    fused pairwise FIRE goes on from there, as relax does."""
    from mwsim.engine.fire import FusedPairwiseForces, fire_relax_pairwise
    from mwsim.engine.lbfgs import lbfgs_relax

    pre = canonical_model_name(prerelax) if isinstance(prerelax, str) else prerelax
    if pre not in PRERELAX_MODELS:
        raise InputError(f"prerelax must be None or one of {PRERELAX_MODELS}, got {prerelax!r}")
    if pre == model:
        raise InputError(f"prerelax {pre!r} is the model itself: nothing to continue from")
    if fire_state is not None:
        raise InputError("prerelax cannot be combined with fire_state (a restart continues "
                         "the main stage from its saved state)")
    t0 = time.perf_counter()
    law = PairwiseLaw(pre, z=scene.z, k=scene.k)
    body = scene.body_forces()
    forces = FusedPairwiseForces(scene.radii, scene.box, law, scene.walls, body,
                                 method=neighbours)
    lr = lbfgs_relax(forces, scene.positions, default_lbfgs_params(pre),
                     force_tol=PRERELAX_TOL, max_steps=max_steps)
    positions, steps, residual, converged = lr.positions, lr.steps, lr.residual, lr.converged
    if not converged and steps < max_steps:
        log.info("prerelax: %s; FIRE goes on from there", lr.reason)
        fr = fire_relax_pairwise(positions, scene.radii, scene.box, law, scene.walls, body,
                                 force_tol=PRERELAX_TOL, max_steps=max_steps - steps,
                                 method=neighbours)
        positions, steps = fr.state.positions, steps + fr.steps
        residual, converged = fr.residual, fr.converged
    info = {"model": pre, "steps": int(steps), "seconds": time.perf_counter() - t0,
            "residual": float(residual), "converged": bool(converged)}
    log.info("prerelax (%s): %d steps, max |r| = %.3g", pre, steps, residual)
    return positions, info


def _lbfgs_stage(force_fn, state, lparams, fparams, force_tol, max_steps, log_every, every,
                 observer, frame_observer, last, ff):
    """relax's L-BFGS stage from ``state.positions``; observers see a FireState at rest at
    the current positions (a trajectory restart from such a frame starts L-BFGS afresh
    there: its memory is not saved). With ``lparams.precondition`` the contact-stiffness
    preconditioner is built at every step from the last evaluation (``last["ev"]``)."""
    from mwsim.engine.fire import FireState
    from mwsim.engine.lbfgs import lbfgs_relax

    precondition = None
    if lparams.precondition:
        def precondition():
            ev = last["ev"]
            k = contact_stiffness(ev, ff.scene.radii, ff.mw)
            ff.keep_stiffness(k)            # the next evaluation's predictor needs it too
            return preconditioner_for(ev, ff.scene.radii, ff.mw, k=k)

    def lbfgs_observer(step, x, residual, energy):
        if step % log_every == 0:
            log.info("lbfgs step %d  energy %.12g  residual %.3e", step, energy, residual)
        if step % every == 0:
            if observer is not None:
                observer(step, x, residual)
            if frame_observer is not None:
                frame_observer(step, FireState.start(x, fparams, step), last["ev"], residual)

    return lbfgs_relax(force_fn, state.positions, lparams, force_tol=force_tol,
                       max_steps=max(0, max_steps - int(state.step)),
                       observer=lbfgs_observer, step0=int(state.step),
                       precondition=precondition)
