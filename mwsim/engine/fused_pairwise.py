r"""The fused pairwise engine: neighbour list, pair forces and FIRE in numba, for pairwise laws.

Units: lengths in R0, forces in γR0, energies in γR0²; FIRE time in τ (mwsim.engine.fire).

Pairwise forces (the law is :func:`mwsim.models.pairwise.pair_law`): contact c between a and
b along the unit normal n_c (a → b) with magnitude F_c = −dU/dd ≥ 0 pushes a by −F_c n_c and
b by +F_c n_c; a wall contact (σ = R_a, the wall as a mirror bubble) pushes a by +F_c along
the wall normal. Body forces (N,3) are added.

API
---
``fire_relax_pairwise(positions, radii, box, law, walls=None, body_forces=None,
force_tol=1e-10, params=None, state=None, max_steps=100_000, skin=PAIRWISE_SKIN, threads=1,
observer=None, every=1000, method="auto")``: FIRE (the update of :mod:`mwsim.engine.fire`,
the same kernels as :func:`mwsim.engine.fire.fire_relax`) with neighbour list, pair forces
and update fused in one numba loop that returns to Python only to rebuild the neighbour list
(or to call the observer every ``every`` steps). ``info``: n_builds, build_steps, energy
(γR0²), threads, method.
``FusedFire(state, radii, box, law, ...)``: that loop advanced ``advance(steps)`` at a
time (relax's FIRE stage under a pairwise law); ``loaded_contacts()``: the loaded contacts
where it stopped, from its own list (a trajectory frame, no rebuild and no second
evaluation of the forces).
``FusedPairwiseForces(radii, box, law, walls=None, body_forces=None, skin=PAIRWISE_SKIN,
method="auto", chunks=None)``: the same list and pair kernel as a force function
``forces(positions) -> (F, U)`` (for L-BFGS: relax's ``prerelax`` stage and its L-BFGS
stage under a pairwise law); ``loaded_contacts(positions)`` likewise on its current list.
``pairwise_force_fn(radii, box, law, walls=None, body_forces=None, skin=PAIRWISE_SKIN,
method="auto")``: the obvious reference force function (find_contacts + PairwiseLaw), for
``fire_relax``.

Neighbour list: candidates within R_a + R_b + skin (PAIRWISE_SKIN, mwsim.geometry.neighbours),
rebuilt when a bubble has moved more than skin/2 since the last build. At each build the
bubbles are renumbered in cell order (partners close in memory); the kernels run on the
renumbered copies and results come back in the caller's order.

The pair kernel (:func:`_pair_forces`): the candidate pairs split into fixed chunks, each
summed into its own force buffer, the buffers then added bubble by bubble in chunk order.
The chunks depend only on the pair count and the chunk count, never on the numba thread
count, so the forces are deterministic. ``fire_relax_pairwise`` uses ``threads`` chunks (one
chunk: the serial loop); ``FusedPairwiseForces`` PAIR_CHUNKS chunks after a first one that
holds the body forces alone, so its forces are the same bit for bit on any thread count.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import get_num_threads, njit, prange, set_num_threads

from mwsim.engine.fire import (FireParams, FireResult, FireState, _check_run_args,
                               _fire_scalars, _fire_step)
from mwsim.errors import ConvergenceError, InputError
from mwsim.geometry import neighbours as nb
from mwsim.geometry.contacts import find_contacts
from mwsim.geometry.neighbours import PAIRWISE_SKIN
from mwsim.geometry.walls import as_walls, check_positions_radii
from mwsim.models.pairwise import PairwiseLaw, pair_law

__all__ = ["FusedFire", "FusedPairwiseForces", "LoadedContacts", "PAIR_CHUNKS",
           "PAIRWISE_SKIN", "fire_relax_pairwise", "pairwise_force_fn"]

#: status codes of the fused loop (:func:`_fire_pairwise_loop`)
_CONVERGED = 0        # max_i |F_i| < force_tol
_MAXSTEPS = 1         # the step budget of this call is used up (a pause or the end)
_REBUILD = 2          # a bubble moved more than skin/2: the list must be rebuilt
_NONFINITE = -1       # a force is not finite (Σ_i |F_i|² is not)

#: the record of an evaluation that records nothing (:func:`_fire_pairwise_loop`)
_NO_RECORD = np.empty((0, 2))

#: pair chunks of :class:`FusedPairwiseForces` (a fixed number, not the thread count, so the
#: forces are the same bit for bit on any number of threads)
PAIR_CHUNKS = 8

#: bubbles per block of the parallel sum of the chunks' force buffers (:func:`_pair_forces`)
REDUCE_BLOCK = 1024


# ---------------------------------------------------------------------------
# arguments
# ---------------------------------------------------------------------------
def _as_law(law) -> PairwiseLaw:
    """``law`` as a PairwiseLaw (a name is looked up); InputError otherwise."""
    if isinstance(law, PairwiseLaw):
        return law
    if isinstance(law, str):
        return PairwiseLaw(law)
    raise InputError(f"law must be a PairwiseLaw or one of 'two-body', 'harmonic', 'hertz'; "
                     f"got {law!r}")


def _body_array(body_forces, n):
    """Body forces (γR0) as a C-contiguous (n, 3) array: None → zeros, (3,) → every bubble."""
    if body_forces is None:
        return np.zeros((n, 3))
    body = np.asarray(body_forces, dtype=np.float64)
    if body.shape == (3,):
        body = np.broadcast_to(body, (n, 3))
    if body.shape != (n, 3) or not np.all(np.isfinite(body)):
        raise InputError(f"body_forces must be finite with shape ({n}, 3) or (3,), got "
                         f"shape {body.shape}")
    return np.ascontiguousarray(body)


# ---------------------------------------------------------------------------
# the reference force function
# ---------------------------------------------------------------------------
def pairwise_force_fn(radii, box, law, walls=None, body_forces=None, skin=PAIRWISE_SKIN,
                      method="auto"):
    """``force_fn(positions) -> (forces (N,3) γR0, energy γR0²)`` for
    :func:`mwsim.engine.fire.fire_relax`: the obvious path.

    find_contacts on a NeighbourList's candidates (``skin`` in R0), then
    PairwiseLaw.evaluate per contact (bubble pairs σ = R_a + R_b; walls σ = R_a), forces
    scattered with np.add.at. ``force_fn.neighbour_list`` is its NeighbourList.
    """
    law = _as_law(law)
    rad = np.asarray(radii, dtype=np.float64)
    walls = as_walls(walls)
    body = _body_array(body_forces, rad.shape[0])
    nl = nb.NeighbourList(box, cutoff=0.0, skin=skin, method=method)

    def force_fn(positions):
        nl.update(positions, rad)
        cs = find_contacts(positions, rad, box, walls, margin=0.0, pairs=nl.candidates)
        wall = cs.wall >= 0
        sigma = np.where(wall, rad[cs.a], rad[cs.a] + rad[np.maximum(cs.b, 0)])
        rbar = np.where(wall, rad[cs.a], 0.5 * sigma)
        Fc, Uc, _ = law.evaluate(cs.distance, sigma, rbar)
        F = body.copy()
        pair = ~wall
        np.add.at(F, cs.a[pair], -Fc[pair, None] * cs.normal[pair])
        np.add.at(F, cs.b[pair], Fc[pair, None] * cs.normal[pair])
        np.add.at(F, cs.a[wall], -Fc[wall, None] * cs.normal[wall])   # normal = −wall normal
        return F, float(Uc.sum())

    force_fn.neighbour_list = nl
    return force_fn


# ---------------------------------------------------------------------------
# the pair kernel
# ---------------------------------------------------------------------------
@njit(cache=True)
def _add_pair_forces(x, radii, pi, pj, svec, law, p0, p1, lo, hi, F, rec=None):
    """Add the forces of candidate pairs lo:hi to F (a on −, b on +); return their energy.

    ``rec`` (m, 2) or None: also record each candidate's force magnitude F_c (γR0; 0 where
    its bubbles do not overlap) and centre distance d (R0), the loaded contacts of a
    trajectory frame (:func:`_loaded_rows`). None compiles the loop without the stores."""
    U = 0.0
    for c in range(lo, hi):
        i = pi[c]
        j = pj[c]
        d0 = x[j, 0] + svec[c, 0] - x[i, 0]
        d1 = x[j, 1] + svec[c, 1] - x[i, 1]
        d2 = x[j, 2] + svec[c, 2] - x[i, 2]
        sig = radii[i] + radii[j]
        r2 = d0 * d0 + d1 * d1 + d2 * d2
        if r2 < sig * sig:
            d = math.sqrt(r2)
            fc, uc, _ = pair_law(law, p0, p1, d, sig, 0.5 * sig)
            U += uc
            g = fc / d
            F[i, 0] -= g * d0
            F[i, 1] -= g * d1
            F[i, 2] -= g * d2
            F[j, 0] += g * d0
            F[j, 1] += g * d1
            F[j, 2] += g * d2
            if rec is not None:
                rec[c, 0] = fc
                rec[c, 1] = d
        elif rec is not None:
            rec[c, 0] = 0.0
    return U


@njit(cache=True)
def _add_wall_forces(x, radii, law, p0, p1, wpts, wnrm, F):
    """Add the wall contacts' forces to F (σ = R_a, along each wall's normal); return their
    energy."""
    U = 0.0
    for w in range(wpts.shape[0]):
        for i in range(x.shape[0]):
            dist = ((x[i, 0] - wpts[w, 0]) * wnrm[w, 0] + (x[i, 1] - wpts[w, 1]) * wnrm[w, 1]
                    + (x[i, 2] - wpts[w, 2]) * wnrm[w, 2])
            if dist < radii[i]:
                fc, uc, _ = pair_law(law, p0, p1, dist, radii[i], radii[i])
                U += uc
                F[i, 0] += fc * wnrm[w, 0]
                F[i, 1] += fc * wnrm[w, 1]
                F[i, 2] += fc * wnrm[w, 2]
    return U


@njit(cache=True)
def _start_chunk(Ft, body, t):
    """Chunk t's buffer before its pairs: the body forces for t = 0, else zero."""
    if t == 0:
        for i in range(Ft.shape[0]):
            Ft[i, 0] = body[i, 0]
            Ft[i, 1] = body[i, 1]
            Ft[i, 2] = body[i, 2]
    else:
        for i in range(Ft.shape[0]):
            Ft[i, 0] = 0.0
            Ft[i, 1] = 0.0
            Ft[i, 2] = 0.0


@njit(parallel=True)  # not cached (docs/numba-cache.md)
def _pair_forces(x, radii, pi, pj, svec, law, p0, p1, wpts, wnrm, body, bounds, Fbuf, Ubuf,
                 rec=None):
    """Fbuf[0] ← body + pair forces + wall forces (γR0); returns the energy U (γR0²).

    Chunk t = 0 … T−1 (T = len(bounds) − 1) adds the candidate pairs bounds[t]:bounds[t+1]
    into its own buffer Fbuf[t], which starts from the body forces for t = 0 and from zero
    otherwise; then each bubble's buffers are added in chunk order into Fbuf[0] (in
    parallel over blocks of REDUCE_BLOCK bubbles), and the walls last. The chunks run in
    parallel (a parallel region for the chunks and one for their sum: FIRE calls this at
    every step, and each region costs a synchronisation of the threads); the sums depend
    on ``bounds`` only, not on the thread count. T = 1 is the serial loop (no parallel
    region).
    Ubuf (T,) receives the chunks' energies. ``rec``: see :func:`_add_pair_forces` (each
    candidate is recorded by its own chunk, so the record, like the forces, does not depend
    on the thread count).
    """
    n = x.shape[0]
    nchunk = bounds.shape[0] - 1
    if nchunk == 1:
        # bounds = (0, m); the literal start lets the compiler drop the negative-index
        # checks from the serial loop (the one-thread benchmark's speed)
        _start_chunk(Fbuf[0], body, 0)
        Ubuf[0] = _add_pair_forces(x, radii, pi, pj, svec, law, p0, p1, 0, pi.shape[0],
                                   Fbuf[0], rec)
    else:
        for t in prange(nchunk):
            _start_chunk(Fbuf[t], body, t)
            Ubuf[t] = _add_pair_forces(x, radii, pi, pj, svec, law, p0, p1, bounds[t],
                                       bounds[t + 1], Fbuf[t], rec)
        nblock = (n + REDUCE_BLOCK - 1) // REDUCE_BLOCK
        for blk in prange(nblock):
            for i in range(blk * REDUCE_BLOCK, min(n, (blk + 1) * REDUCE_BLOCK)):
                for k in range(3):
                    s = Fbuf[0, i, k]
                    for t in range(1, nchunk):
                        s += Fbuf[t, i, k]
                    Fbuf[0, i, k] = s
    U = 0.0
    for t in range(nchunk):
        U += Ubuf[t]
    U += _add_wall_forces(x, radii, law, p0, p1, wpts, wnrm, Fbuf[0])
    return U


@njit(cache=True)
def _pair_forces_entry(x, radii, pi, pj, svec, law, p0, p1, wpts, wnrm, body, bounds, Fbuf,
                       Ubuf, rec=None):
    """:func:`_pair_forces` for calls from Python: a cached kernel around the uncached
    parallel one, which is compiled into it (docs/numba-cache.md)."""
    return _pair_forces(x, radii, pi, pj, svec, law, p0, p1, wpts, wnrm, body, bounds, Fbuf,
                        Ubuf, rec)


@njit(cache=True)
def _loaded_rows(rec, x, radii, pi, pj, svec, shifts, perm, law, p0, p1, xc, rc, wpts, wnrm):
    """The loaded contacts (F_c > 0) of a configuration the pair kernel evaluated with a
    record ``rec`` (:func:`_add_pair_forces`: F_c and d of each candidate), in the general
    contact table's order and numbering (mwsim.geometry.contact_table: pairs in candidate
    order, then the walls by bubble and wall).

    x, radii: the slot copies the kernel ran on, (pi, pj, svec) its list in slots, shifts
    the candidates' periodic images, perm slot → bubble; xc, rc: positions and radii in
    the caller's numbering (the walls, found here). Returns a, b (−1: a wall), wall (−1: a
    pair), shift (int64), normal (unit, a → b, or minus the wall's normal), distance d and
    gap δ (R0), force F (γR0), x_a and x_b: d/σ − 1 on both sides of a pair (σ = R_a +
    R_b), d/R_a − 1 and 0 at a wall (the pairwise laws' contact displacement,
    mwsim.models.pairwise_law), each value computed as the general table computes it (the
    normal to round-off), the largest f = F/R over both sides (0 without contacts) and the
    virial Σ_c F_c d_c (γR0²).
    """
    m = pi.shape[0]
    n = xc.shape[0]
    nw = wpts.shape[0]
    k = 0
    for c in range(m):
        if rec[c, 0] > 0.0:
            k += 1
    Fw = np.zeros(n * nw)
    for i in range(n):
        for w in range(nw):
            dist = ((xc[i, 0] - wpts[w, 0]) * wnrm[w, 0] + (xc[i, 1] - wpts[w, 1]) * wnrm[w, 1]
                    + (xc[i, 2] - wpts[w, 2]) * wnrm[w, 2])
            if dist < rc[i]:
                Fw[i * nw + w] = pair_law(law, p0, p1, dist, rc[i], rc[i])[0]
                if Fw[i * nw + w] > 0.0:
                    k += 1
    a = np.empty(k, np.int64)
    b = np.empty(k, np.int64)
    wall = np.empty(k, np.int64)
    shift = np.zeros((k, 3), np.int64)
    normal = np.empty((k, 3))
    distance = np.empty(k)
    gap = np.empty(k)
    force = np.empty(k)
    xa = np.empty(k)
    xb = np.empty(k)
    fmax = 0.0
    virial = 0.0
    r = 0
    for c in range(m):
        if not rec[c, 0] > 0.0:
            continue
        i = pi[c]
        j = pj[c]
        fc = rec[c, 0]
        d = rec[c, 1]
        inv = 1.0 / d
        a[r] = perm[i]
        b[r] = perm[j]
        wall[r] = -1
        for q in range(3):
            shift[r, q] = shifts[c, q]
            normal[r, q] = (x[j, q] + svec[c, q] - x[i, q]) * inv
        distance[r] = d
        gap[r] = d - radii[i] - radii[j]
        force[r] = fc
        xa[r] = d / (radii[i] + radii[j]) - 1.0
        xb[r] = xa[r]
        fmax = max(fmax, fc / radii[i], fc / radii[j])
        virial += fc * d
        r += 1
    for i in range(n):
        for w in range(nw):
            if not Fw[i * nw + w] > 0.0:
                continue
            dist = ((xc[i, 0] - wpts[w, 0]) * wnrm[w, 0] + (xc[i, 1] - wpts[w, 1]) * wnrm[w, 1]
                    + (xc[i, 2] - wpts[w, 2]) * wnrm[w, 2])
            a[r] = i
            b[r] = -1
            wall[r] = w
            normal[r, 0] = -wnrm[w, 0]
            normal[r, 1] = -wnrm[w, 1]
            normal[r, 2] = -wnrm[w, 2]
            distance[r] = dist
            gap[r] = dist - rc[i]
            force[r] = Fw[i * nw + w]
            xa[r] = dist / rc[i] - 1.0
            xb[r] = 0.0
            fmax = max(fmax, force[r] / rc[i])
            virial += force[r] * dist
            r += 1
    return a, b, wall, shift, normal, distance, gap, force, xa, xb, fmax, virial


class LoadedContacts(NamedTuple):
    """The loaded contacts (F_c > 0) of one configuration on a fused list, in the general
    contact table's order and the caller's numbering (:func:`_loaded_rows`): a, b (−1:
    a wall), wall (−1: a pair), shift (m, 3) int64; normal (m, 3) unit a → b; distance d
    and gap δ (R0); force F (γR0); x_a, x_b (d/σ − 1; 0 on a wall's side); max_f, the
    largest f = F/R over both sides (γ; 0 without contacts); virial Σ_c F_c d_c (γR0²)."""

    a: np.ndarray
    b: np.ndarray
    wall: np.ndarray
    shift: np.ndarray
    normal: np.ndarray
    distance: np.ndarray
    gap: np.ndarray
    force: np.ndarray
    x_a: np.ndarray
    x_b: np.ndarray
    max_f: float
    virial: float


def _chunk_bounds(m, nchunk):
    """Bounds (nchunk + 1,) of nchunk fixed chunks of m pairs: chunk t is
    m t // nchunk : m (t + 1) // nchunk."""
    return np.arange(nchunk + 1, dtype=np.int64) * int(m) // nchunk


# ---------------------------------------------------------------------------
# the neighbour list in slot order
# ---------------------------------------------------------------------------
@njit(cache=True)
def _gather_rows(src, perm, dst):
    """dst[k] = src[perm[k]] for (N,3) arrays."""
    for k in range(perm.shape[0]):
        p = perm[k]
        dst[k, 0] = src[p, 0]
        dst[k, 1] = src[p, 1]
        dst[k, 2] = src[p, 2]


@njit(cache=True)
def _scatter_rows(src, perm, dst):
    """dst[perm[k]] = src[k] for (N,3) arrays."""
    for k in range(perm.shape[0]):
        p = perm[k]
        dst[p, 0] = src[k, 0]
        dst[p, 1] = src[k, 1]
        dst[p, 2] = src[k, 2]


@njit(cache=True)
def _relabel_pairs(pi, pj, inv, perm, qi, qj):
    """qi/qj = slot numbers of pi/pj (inv = inverse of perm, built here)."""
    for k in range(perm.shape[0]):
        inv[perm[k]] = k
    for c in range(pi.shape[0]):
        qi[c] = inv[pi[c]]
        qj[c] = inv[pj[c]]


class _PairBuilder:
    """Candidate pairs for the fused loop, rebuilt into reused buffers.

    With the cell list, bubbles are also renumbered in cell order (``perm``: slot → bubble) so
    that partners sit close in memory; the loop runs on the renumbered copies.
    """

    def __init__(self, box, radii, skin, method):
        if method not in nb.METHODS:
            raise InputError(f"neighbour list method {method!r} not allowed; allowed: "
                             f"{nb.METHODS}")
        self.box = box
        self.radii = radii
        self.skin = skin
        n = radii.shape[0]
        possible = nb.cells_possible(box, radii, skin)
        if method == "cells" and not possible:
            raise InputError("neighbour list method 'cells' needs every periodic box length ≥ "
                             f"3 × {nb.cell_range(radii, skin):g}; box is {box!r}")
        self.method_used = ("cells" if possible and (method == "cells" or (
            method == "auto" and n >= nb.BRUTE_BELOW)) else "brute")
        self.work = nb.CellWork()
        self.shifts = np.empty((0, 3), np.int64)    # periodic image of each pair's b
        self.svec = np.empty((0, 3))
        self.qi = np.empty(0, np.int64)
        self.qj = np.empty(0, np.int64)
        self.inv = np.empty(n, np.int64)
        self.perm = np.arange(n, dtype=np.int64)
        self.n_builds = 0
        self.build_steps = []

    def build(self, x, step=0):
        """(perm, pi, pj, svec) with pair indices in slots (views into reused buffers)."""
        if self.method_used == "cells":
            m = nb.cell_candidates_into(x, self.radii, self.box, self.skin, self.work)
            pi, pj, sh = self.work.pi[:m], self.work.pj[:m], self.work.sh[:m]
            self.perm[:] = self.work.order
        else:
            pi, pj, sh = nb.brute_candidates(x, self.radii, self.box, self.skin)
            m = pi.shape[0]
        if self.svec.shape[0] < m:
            cap = int(1.25 * m) + 16
            self.svec = np.empty((cap, 3))
            self.qi = np.empty(cap, np.int64)
            self.qj = np.empty(cap, np.int64)
        self.shifts = sh
        svec = self.svec[:m]
        if self.box.is_triclinic:
            np.matmul(sh, self.box.edges, out=svec)     # image s at s·edges (tilted box)
        else:
            np.multiply(sh, self.box.lengths, out=svec)
        qi, qj = self.qi[:m], self.qj[:m]
        _relabel_pairs(pi, pj, self.inv, self.perm, qi, qj)
        self.n_builds += 1
        self.build_steps.append(int(step))
        return self.perm, qi, qj, svec


# ---------------------------------------------------------------------------
# the force function
# ---------------------------------------------------------------------------
class FusedPairwiseForces:
    """``forces(positions (N,3) R0) -> (F (N,3) γR0, U γR0²)`` for a pairwise law on the fused
    path.

    The candidate pairs of :func:`fire_relax_pairwise` (cell list in cell order, rebuilt
    when a bubble has moved more than skin/2, ``skin`` in R0, since the last build) and its
    pair kernel :func:`_pair_forces`: a first chunk with the body forces alone, then the
    pairs in PAIR_CHUNKS fixed chunks, so the forces are the same bit for bit on any number of
    threads. The same forces as :func:`pairwise_force_fn` up to round-off without its contact
    table: the force function of a pairwise L-BFGS (relax's ``prerelax`` stage, and its
    L-BFGS stage under a pairwise law). ``chunks=1``: the serial loop instead (its own
    bits, a third cheaper on one thread).
    ``n_builds``: neighbour-list builds so far. Memory: the chunk buffers are
    (PAIR_CHUNKS + 1) × 24 = 216 B per bubble (the first also returns the forces), plus the
    renumbered copies (56 B) and the list. Raises ConvergenceError on non-finite forces.
    """

    def __init__(self, radii, box, law, walls=None, body_forces=None, skin=PAIRWISE_SKIN,
                 method="auto", chunks=None):
        law = _as_law(law)
        # None: PAIR_CHUNKS after the body forces' own chunk; 1: the serial loop
        self._chunks = PAIR_CHUNKS if chunks is None else int(chunks)
        if self._chunks < 1:
            raise InputError(f"chunks must be None or an integer ≥ 1, got {chunks!r}")
        self.radii = np.ascontiguousarray(radii, dtype=np.float64)
        n = self.radii.shape[0]
        walls = as_walls(walls)
        self._wpts = np.ascontiguousarray(walls.points, np.float64).reshape(-1, 3)
        self._wnrm = np.ascontiguousarray(walls.normals, np.float64).reshape(-1, 3)
        self._body = _body_array(body_forces, n)
        self._law = (law.law_id, *law.params)
        self._half_skin = 0.5 * float(skin)
        self._builder = _PairBuilder(box, self.radii, float(skin), method)
        self._ref = None
        self._list = None
        self._bounds = None
        self._xs = np.empty((n, 3))
        self._rs = np.empty(n)
        self._bs = np.empty((n, 3))
        nbuf = 1 if self._chunks == 1 else self._chunks + 1
        self._Fbuf = np.empty((nbuf, n, 3))
        self._Ubuf = np.empty(nbuf)

    @property
    def n_builds(self) -> int:
        """Neighbour-list builds so far."""
        return self._builder.n_builds

    @property
    def origin(self):
        """The positions (N, 3) R0 at which the list was last built (None before)."""
        return self._ref

    def start_at(self, origin) -> None:
        """Build the list at ``origin`` (the :attr:`origin` of a run being resumed): the
        next calls sum their pairs in the order that run did."""
        self._rebuild(np.ascontiguousarray(origin, dtype=np.float64))

    def _rebuild(self, x):
        """A new list at x, and the per-slot copies that depend on it."""
        self._ref = x.copy()
        self._list = self._builder.build(self._ref)
        perm, pi = self._list[0], self._list[1]
        self._rs[:] = self.radii[perm]
        _gather_rows(self._body, perm, self._bs)
        if self._chunks == 1:
            self._bounds = _chunk_bounds(pi.shape[0], 1)
        else:
            self._bounds = np.concatenate(([0], _chunk_bounds(pi.shape[0], self._chunks)))

    def loaded_contacts(self, positions) -> "LoadedContacts | None":
        """The loaded contacts at ``positions`` (N, 3) R0 on the current list (no rebuild,
        which would move the next rebuild and change the run), as the pair kernel would
        sum them; None where the list does not cover ``positions`` (none built yet, or a
        bubble farther than skin/2 from its origin)."""
        x = np.ascontiguousarray(positions, dtype=np.float64)
        if self._ref is None or nb._moved_more_than(x, self._ref, self._half_skin):
            return None
        perm, pi, pj, svec = self._list
        xs = np.empty_like(x)
        _gather_rows(x, perm, xs)
        law, p0, p1 = self._law
        rec = np.empty((pi.shape[0], 2))
        _pair_forces_entry(xs, self._rs, pi, pj, svec, law, p0, p1, self._wpts, self._wnrm,
                           self._bs, self._bounds, np.empty_like(self._Fbuf),
                           np.empty_like(self._Ubuf), rec)
        return LoadedContacts(*_loaded_rows(
            rec, xs, self._rs, pi, pj, svec, self._builder.shifts, perm, law, p0, p1, x,
            self.radii, self._wpts, self._wnrm))

    def __call__(self, positions):
        x = np.ascontiguousarray(positions, dtype=np.float64)
        if self._ref is None or nb._moved_more_than(x, self._ref, self._half_skin):
            self._rebuild(x)
        perm, pi, pj, svec = self._list
        _gather_rows(x, perm, self._xs)
        law, p0, p1 = self._law
        U = _pair_forces_entry(self._xs, self._rs, pi, pj, svec, law, p0, p1, self._wpts,
                               self._wnrm, self._bs, self._bounds, self._Fbuf, self._Ubuf)
        F = np.empty((x.shape[0], 3))
        _scatter_rows(self._Fbuf[0], perm, F)
        if not (math.isfinite(U) and np.isfinite(F).all()):
            raise ConvergenceError("non-finite forces in the fused pairwise path")
        return F, float(U)


# ---------------------------------------------------------------------------
# fused FIRE
# ---------------------------------------------------------------------------
@njit(cache=True)
def _fire_pairwise_loop(x, v, ref, half_skin, radii, pi, pj, svec, law, p0, p1, wpts, wnrm,
                        body, bounds, Fbuf, Ubuf, dt, alpha, npos, dt_max, max_step, n_min,
                        f_inc, f_dec, alpha_start, f_alpha, tol, max_steps, hist, ehist,
                        fresh, U, rec):
    """Fused FIRE: up to max_steps updates; stops at convergence or when the list needs a rebuild.

    Forces by :func:`_pair_forces` (chunks ``bounds``, result in Fbuf[0]); hist/ehist receive
    the residual (γR0) / energy (γR0²) of each force evaluation. ``fresh``: Fbuf[0] already
    holds the forces at x on this list, with energy ``U`` (a pause that ended with an
    evaluation): they are used as they are, not evaluated again. ``rec`` (m, 2), or (0, 2)
    for none: the evaluation after the last of the max_steps updates (where a pause ends)
    records its candidates' forces and distances there (:func:`_add_pair_forces`), from
    which a trajectory frame takes its contacts. Returns (status, steps taken, evaluations,
    dt, α, n₊, U of the last evaluation, whether the last evaluation was recorded); after
    _CONVERGED and _MAXSTEPS, Fbuf[0] holds the forces at the final x.
    """
    steps = 0
    evals = 0
    recorded = False
    F = Fbuf[0]
    while True:
        if not fresh:
            if steps == max_steps and rec.shape[0] > 0:
                U = _pair_forces(x, radii, pi, pj, svec, law, p0, p1, wpts, wnrm, body,
                                 bounds, Fbuf, Ubuf, rec)
                recorded = True
            else:
                U = _pair_forces(x, radii, pi, pj, svec, law, p0, p1, wpts, wnrm, body,
                                 bounds, Fbuf, Ubuf)
        P, vv, ff, fmax2 = _fire_scalars(F, v)
        res = math.sqrt(fmax2)
        if not fresh:
            hist[evals] = res
            ehist[evals] = U
            evals += 1
        fresh = False
        if not math.isfinite(ff):
            return _NONFINITE, steps, evals, dt, alpha, npos, U, recorded
        if res < tol:
            return _CONVERGED, steps, evals, dt, alpha, npos, U, recorded
        if steps >= max_steps:
            return _MAXSTEPS, steps, evals, dt, alpha, npos, U, recorded
        dt, alpha, npos, moved = _fire_step(x, v, F, P, vv, ff, dt, alpha, npos, dt_max,
                                            max_step, n_min, f_inc, f_dec, alpha_start, f_alpha,
                                            ref, half_skin)
        steps += 1
        if moved:
            return _REBUILD, steps, evals, dt, alpha, npos, U, recorded


def _check_skin_and_threads(skin, threads):
    """``skin`` (R0) as a float; InputError unless skin > 0 is finite and threads ≥ 1."""
    if not (isinstance(threads, (int, np.integer)) and threads >= 1):
        raise InputError(f"threads must be an integer ≥ 1, got {threads!r}")
    skin = float(skin)
    if not (math.isfinite(skin) and skin > 0):
        raise InputError(f"skin must be positive and finite, got {skin}")
    return skin


def _resumed_origin(state_origin, x, skin):
    """Where to build the first list: a resumed run's ``list_origin`` when it is this run's
    (shape of x, no bubble farther than skin/2 from it), else None (build at x)."""
    if state_origin is None:
        return None
    origin = np.asarray(state_origin, dtype=np.float64)
    if origin.shape != x.shape or np.max(np.einsum("ij,ij->i", x - origin, x - origin),
                                         initial=0.0) > (0.5 * skin) ** 2:
        return None
    return origin


class FusedFire:
    """Fused pairwise FIRE from a FireState, advanced a given number of steps at a time.

    The loop of :func:`fire_relax_pairwise` (the same kernels, list and rebuild rule; ``skin``
    R0, ``force_tol`` γR0) for a driver that stops every so many steps to look at the state:
    :meth:`advance` takes up to ``steps`` updates and returns with the forces evaluated at
    the positions it stops at, so ``residual`` (γR0) and ``energy`` (γR0²) are theirs; the
    next call goes on from those forces without evaluating them again. ``state`` (a
    FireState, ``list_origin`` included) is up to date after every call: a run resumed from
    a copy of it is bit-identical to one that went on. ``history`` / ``energies``: residual
    and energy of each evaluation.

    ``chunks``: 1 (the serial loop), or ≥ 2 fixed chunks of pairs on the numba threads
    (``fixed_body_chunk`` puts the body forces in a chunk of their own before them, as
    :class:`FusedPairwiseForces` does). The sums depend on the chunks only, never on the
    thread count.
    """

    def __init__(self, state, radii, box, law, walls=None, body_forces=None,
                 force_tol: float = 1e-10, params: FireParams | None = None,
                 skin: float = PAIRWISE_SKIN, chunks: int = 1, method: str = "auto",
                 fixed_body_chunk: bool = False, max_steps: int = 100_000):
        params = params or FireParams()
        law = _as_law(law)
        self.skin = _check_skin_and_threads(skin, chunks)
        st = state.copy()
        x, rad = check_positions_radii(st.positions, radii)
        st.positions = np.ascontiguousarray(x)
        st.velocities = np.ascontiguousarray(st.velocities, dtype=np.float64)
        self.state = st
        n = st.positions.shape[0]
        self._rad = rad
        walls = as_walls(walls)
        self._wpts = np.ascontiguousarray(walls.points)
        self._wnrm = np.ascontiguousarray(walls.normals)
        self._body = _body_array(body_forces, n)
        self._law = (law.law_id, *law.params)
        self._pars = params.as_tuple()
        self.force_tol = float(force_tol)
        self._chunks = int(chunks)
        self._body_chunk = bool(fixed_body_chunk) and self._chunks >= 2
        nbuf = self._chunks + self._body_chunk
        self._Fbuf = np.zeros((nbuf, n, 3))
        self._Ubuf = np.zeros(nbuf)
        self.builder = _PairBuilder(box, rad, self.skin, method)
        self._hist = np.empty(min(max_steps + 1, 4096))       # grown on demand
        self._ehist = np.empty_like(self._hist)
        self._evals = 0
        self._status = _REBUILD
        self._fresh = False
        self._U = 0.0
        # renumbered working copies (slot order of the current list)
        self._xs, self._vs, self._bs, self._refs = (np.empty((n, 3)) for _ in range(4))
        self._rs = np.empty(n)
        self._origin = _resumed_origin(st.list_origin, st.positions, self.skin)
        self._list = None
        self._rec = np.empty((0, 2))        # record of a frame's evaluation (grown on demand)
        self._rec_eval = -1                 # the evaluation it records (−1: none)

    @property
    def converged(self) -> bool:
        """max_i |F_i| < force_tol at the current positions."""
        return self._status == _CONVERGED

    @property
    def residual(self) -> float:
        """max_i |F_i| (γR0) at the current positions."""
        return float(self._hist[self._evals - 1])

    @property
    def energy(self) -> float:
        """The energy (γR0²) at the current positions."""
        return float(self._ehist[self._evals - 1])

    @property
    def evaluations(self) -> int:
        """Force evaluations so far (each at positions of its own)."""
        return self._evals

    @property
    def history(self) -> np.ndarray:
        """max_i |F_i| (γR0) at each force evaluation so far (a copy)."""
        return self._hist[:self._evals].copy()

    @property
    def energies(self) -> np.ndarray:
        """The energy (γR0²) at each force evaluation so far (a copy)."""
        return self._ehist[:self._evals].copy()

    def _rebuild(self):
        """A new list at the state's positions (or at a resumed run's saved origin)."""
        st = self.state
        base = np.ascontiguousarray(self._origin) if self._origin is not None \
            else st.positions.copy()
        self._origin = None
        perm, pi, pj, svec = self.builder.build(base, st.step)
        if self._body_chunk:
            self._bounds = np.concatenate(([0], _chunk_bounds(pi.shape[0], self._chunks)))
        else:
            self._bounds = _chunk_bounds(pi.shape[0], self._chunks)
        st.list_origin = base
        _gather_rows(st.positions, perm, self._xs)
        _gather_rows(st.velocities, perm, self._vs)
        _gather_rows(self._body, perm, self._bs)
        _gather_rows(base, perm, self._refs)
        self._rs[:] = self._rad[perm]
        self._list = (perm, pi, pj, svec)
        self._fresh = False

    def _room(self):
        """At least two free history entries."""
        if self._hist.shape[0] - self._evals < 2:
            grow = max(2, self._hist.shape[0])
            self._hist = np.concatenate([self._hist, np.empty(grow)])
            self._ehist = np.concatenate([self._ehist, np.empty(grow)])

    def _record(self, m: int) -> np.ndarray:
        """The record buffer (m, 2) of a list of m candidates."""
        if self._rec.shape[0] < m:
            self._rec = np.empty((int(1.25 * m) + 16, 2))
        return self._rec[:m]

    def advance(self, steps: int, record: bool = False) -> int:
        """Up to ``steps`` FIRE updates (fewer at convergence); returns those taken. The
        forces are evaluated at the positions it returns at (``residual``, ``energy``);
        ``record``: that evaluation also records its contacts, which
        :meth:`loaded_contacts` then reads without evaluating anything again (a trajectory
        frame at that step). Raises ConvergenceError on non-finite forces."""
        st = self.state
        taken = 0
        dt_max, max_step, n_min, f_inc, f_dec, alpha_start, f_alpha = self._pars
        law, p0, p1 = self._law
        while True:
            if self._status == _REBUILD:
                self._rebuild()
            self._room()
            budget = min(steps - taken, self._hist.shape[0] - self._evals - 1)
            perm, pi, pj, svec = self._list
            # only the evaluation where this call ends is recorded (budget = what is left)
            rec = (self._record(pi.shape[0]) if record and budget == steps - taken
                   else _NO_RECORD)
            status, k, e, dt, alpha, npos, U, recorded = _fire_pairwise_loop(
                self._xs, self._vs, self._refs, 0.5 * self.skin, self._rs, pi, pj, svec, law,
                p0, p1, self._wpts, self._wnrm, self._bs, self._bounds, self._Fbuf,
                self._Ubuf, float(st.dt), float(st.alpha), int(st.n_since_negative), dt_max,
                max_step, n_min, f_inc, f_dec, alpha_start, f_alpha, self.force_tol, budget,
                self._hist[self._evals:], self._ehist[self._evals:], self._fresh, self._U, rec)
            _scatter_rows(self._xs, perm, st.positions)
            _scatter_rows(self._vs, perm, st.velocities)
            taken += k
            st.step += k
            st.dt, st.alpha, st.n_since_negative = dt, alpha, npos
            self._evals += e
            if recorded:
                self._rec_eval = self._evals
            self._status, self._U = status, U
            self._fresh = status in (_CONVERGED, _MAXSTEPS)
            if status == _NONFINITE:
                raise ConvergenceError(f"FIRE step {st.step}: non-finite forces in the pairwise "
                                       f"fast path")
            if status == _CONVERGED or (status == _MAXSTEPS and taken >= steps):
                return taken

    def forces(self) -> np.ndarray:
        """The forces (N, 3) γR0 at the current positions (after :meth:`advance`)."""
        F = np.empty_like(self.state.positions)
        _scatter_rows(self._Fbuf[0], self._list[0], F)
        return F

    def loaded_contacts(self) -> LoadedContacts:
        """The loaded contacts at the current positions (after :meth:`advance`), on the
        list whose pairs the last evaluation summed (no rebuild; from that evaluation's
        record after ``advance(..., record=True)``): :class:`LoadedContacts`, what a
        trajectory frame stores."""
        perm, pi, pj, svec = self._list
        law, p0, p1 = self._law
        rec = self._record(pi.shape[0])
        if self._rec_eval != self._evals:
            # not recorded (a frame where the run converged): the pair kernel once more,
            # into buffers of its own, records it
            _pair_forces_entry(self._xs, self._rs, pi, pj, svec, law, p0, p1, self._wpts,
                               self._wnrm, self._bs, self._bounds, np.empty_like(self._Fbuf),
                               np.empty_like(self._Ubuf), rec)
            self._rec_eval = self._evals
        return LoadedContacts(*_loaded_rows(
            rec, self._xs, self._rs, pi, pj, svec, self.builder.shifts, perm, law, p0, p1,
            self.state.positions, self._rad, self._wpts, self._wnrm))


def fire_relax_pairwise(positions, radii, box, law, walls=None, body_forces=None,
                        force_tol: float = 1e-10, params: FireParams | None = None,
                        state: FireState | None = None, max_steps: int = 100_000,
                        skin: float = PAIRWISE_SKIN, threads: int = 1, observer=None,
                        every: int = 1000, method: str = "auto") -> FireResult:
    """FIRE for a pairwise law with neighbour list, forces and update fused in numba.

    positions : (N, 3), R0; the run starts from rest there unless ``state`` (a FireState,
        e.g. from an earlier result) is given, in which case ``positions`` is ignored.
    radii : (N,), R0.   box : Box.   law : PairwiseLaw or its name.
    walls : Walls or None.   body_forces : (N, 3) or (3,), γR0, or None.
    force_tol : convergence on max_i |F_i| (γR0).   params : FireParams.
    skin : Verlet skin (R0), default PAIRWISE_SKIN.
    threads : the pair kernel's chunk count: 1 = the serial loop, ≥ 2 = that many fixed
        chunks on as many numba threads (set for the call); deterministic for a given count.
    observer : ``observer(step, state, residual γR0)`` every ``every`` steps and at the end.
    method : neighbour list, "auto", "cells" or "brute".
    FireResult.info: {"n_builds", "build_steps", "energy" (γR0²), "threads", "method"}.
    """
    params = params or FireParams()
    _check_run_args(force_tol, max_steps, every)
    st = state if state is not None else FireState.start(positions, params)
    run = FusedFire(st, radii, box, law, walls, body_forces, force_tol, params, skin, threads,
                    method, max_steps=max_steps)
    old_threads = get_num_threads()
    if threads >= 2:
        set_num_threads(min(threads, old_threads) if old_threads else threads)
    try:
        steps = 0
        while True:
            budget = max_steps - steps
            if observer is not None:
                budget = min(budget, every - run.state.step % every)
            steps += run.advance(budget)
            finished = run.converged or steps >= max_steps
            if observer is not None and (finished or run.state.step % every == 0):
                observer(run.state.step, run.state, run.residual)
            if finished:
                break
    finally:
        if threads >= 2:
            set_num_threads(old_threads)
    # history: one entry per force evaluation at distinct positions
    return FireResult(state=run.state, converged=run.converged, residual=run.residual,
                      steps=steps, history=run.history, energies=run.energies,
                      info={"n_builds": run.builder.n_builds,
                            "build_steps": run.builder.build_steps, "energy": run.energy,
                            "threads": threads, "method": run.builder.method_used})
