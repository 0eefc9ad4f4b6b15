"""Neighbour candidates: a numba cell list with a skin, and brute force for small N.

API
---
``NeighbourList(box, cutoff=DEFAULT_CUTOFF, skin=DEFAULT_SKIN, method="auto")``
    ``update(positions, radii) -> bool`` rebuilds only when some bubble moved more than
    skin/2 since the last build (raw displacement, so re-wrapping positions also triggers a
    rebuild), or N or the radii changed; returns True if it rebuilt.
    ``candidates`` → ``(pi, pj, shifts)``: int32 (m,), int32 (m,), int8 (m,3) (int64 where a
    value would not fit: :func:`compact_candidates`); every
    pair/image with |pos[pj] + shifts·edges − pos[pi]| < R_i + R_j + cutoff + skin at build time,
    each unordered (i, j, shift) once (pi < pj, or pi == pj with the shift's first non-zero
    component > 0: a bubble and its own periodic image). Pass it to
    ``find_contacts(..., pairs=nl.candidates)``.
    ``method_used`` ("cells" or "brute"), ``n_builds``.
``bulge_cutoff(radii, force_sums)`` a cutoff that covers the MW bulge (see Ranges below).
``brute_candidates(positions, radii, box, extra)`` the same set by direct enumeration of
    all pairs and all images (O(N²)); ``cell_candidates(...)`` by the cell list.

Ranges (units R0). ``cutoff`` is a length added to R_i + R_j: it must cover how far the
Morse-Witten free surfaces can bulge out under the other contacts' forces, since such a
contact closes before the spheres of radius R overlap. The bulge of bubble b towards n is
−R_b Σ_j G(θ_j) f_j (docs/green-function.md; paper eq. green), and G(θ) ≥ G_MIN = −0.0468
(its minimum, at θ ≈ 75°; G(π/2) = −1/8π = −0.0398), so the bulge is at most
|G_MIN| R_b Σ_j f_j and a gap δ_ab can only close if δ_ab < |G_MIN| (R_a Σf_a + R_b Σf_b).
``bulge_cutoff(radii, force_sums)`` returns that bound, 2 |G_MIN| max_b R_b Σ_j f_{b,j} (the
dimensionless forces f = F/γR_b). The default DEFAULT_CUTOFF = 0.25 R0 covers every bubble
with R_b Σ_j f_j ≤ 2.67 R0 (e.g. six contacts each at f ≤ 0.44); past that, the force field passes bulge_cutoff from the
current forces. Pairwise laws need cutoff = 0.

Cell list: cells of edge ≥ r_c = 2 max R + cutoff + skin along every axis; periodic axes
need at least 3 cells (L ≥ 3 r_c), else (and for N < BRUTE_BELOW with method="auto") the
brute-force path is used, which also handles a pair touching through several images and a
bubble touching its own image. With L ≥ 3 r_c > 2 r_c no pair can be within range through
two images, so the cell list's single image per pair is complete.

Tilted (triclinic) boxes (docs/box.md): the cell list bins the fractional coordinates, with
n_k = floor(h_k / r_c) cells across each periodic axis, h_k the distance between the two
faces of the cell across axis k (Box.heights): centres closer than r_c differ by less than
one cell in every fractional coordinate, so the 27-cell stencil stays exact at any tilt
without widening the cutoff, and "L ≥ 3 r_c" reads h_k ≥ 3 r_c (every non-zero lattice
vector is at least min h_k long). Brute force bounds each shift by |u_k + s_k| ≤ reach/h_k.
``set_box(box, M)`` remaps the candidates' shifts at a tilt re-wrap (the same images).
"""

from __future__ import annotations

import math

import numpy as np
from numba import get_num_threads, njit, prange

from mwsim.errors import InputError

#: Default extra range beyond R_i + R_j covering the MW free-surface bulge (units R0).
DEFAULT_CUTOFF = 0.25
#: min_θ G(θ) of the MW Green function (paper eq. green), reached at θ ≈ 75.16°.
G_MIN = -0.046806261751
#: Verlet skins (units R0). The list holds the candidates within R_i + R_j + cutoff + skin
#: and is rebuilt once a bubble has moved more than skin/2: a wider skin means fewer builds
#: and more candidates to examine at every force evaluation. Each skin also fixes when the
#: list is rebuilt, hence the order of the force sums: changing one changes that path's
#: relaxations bit for bit (the benchmark's step counts included).
#:
#: DEFAULT_SKIN: :class:`NeighbourList`'s default, the skin of relax's contact-table path
#: (mwsim.engine.relax, Morse-Witten and pairwise models alike). Every candidate goes
#: through the contact search at every evaluation, and a list build is cheap beside an
#: evaluation (for Morse-Witten, beside the inner solve; its range also adds
#: DEFAULT_CUTOFF), so the skin stays narrow.
DEFAULT_SKIN = 0.2
#: PAIRWISE_SKIN: the skin of the fused pairwise path (mwsim.engine.fused_pairwise:
#: fire_relax_pairwise, FusedPairwiseForces, pairwise_force_fn), whose list range is
#: R_i + R_j + skin (cutoff 0). There a candidate costs one distance test per step while a
#: list build costs about as much as nine steps of pair forces (docs/performance.md, "Where
#: the time goes"), so a wider skin that builds less often pays.
PAIRWISE_SKIN = 0.3
#: method="auto" uses brute force below this many bubbles.
BRUTE_BELOW = 128
METHODS = ("auto", "cells", "brute")


# ---------------------------------------------------------------------------
# numba kernels (all candidate kernels live here so their caches stay consistent)
# ---------------------------------------------------------------------------
@njit(cache=True)
def _image_range(dr, L, reach):
    """Integer s with |dr + s L| < reach possible: [ceil((−reach−dr)/L), floor((reach−dr)/L)]."""
    lo = math.ceil((-reach - dr) / L)
    hi = math.floor((reach - dr) / L)
    return lo, hi


@njit(cache=True)
def _brute_kernel(pos, radii, lengths, periodic, extra, fill, pi, pj, sh):
    """Enumerate all pairs/images within R_i + R_j + extra. fill=False: count only."""
    n = pos.shape[0]
    rmax = 0.0
    for i in range(n):
        if radii[i] > rmax:
            rmax = radii[i]
    m = 0
    lo = np.zeros(3, np.int64)
    hi = np.zeros(3, np.int64)
    for i in range(n):
        for j in range(i, n):
            reach = radii[i] + radii[j] + extra
            reach2 = reach * reach
            d0 = pos[j, 0] - pos[i, 0]
            d1 = pos[j, 1] - pos[i, 1]
            d2 = pos[j, 2] - pos[i, 2]
            dd = (d0, d1, d2)
            for k in range(3):
                if periodic[k]:
                    lo[k], hi[k] = _image_range(dd[k], lengths[k], reach)
                else:
                    lo[k] = 0
                    hi[k] = 0
            for s0 in range(lo[0], hi[0] + 1):
                x0 = d0 + s0 * lengths[0]
                for s1 in range(lo[1], hi[1] + 1):
                    x1 = d1 + s1 * lengths[1]
                    for s2 in range(lo[2], hi[2] + 1):
                        if i == j:
                            # own image: skip s = 0 and keep one of ±s (first non-zero > 0)
                            if s0 < 0 or (s0 == 0 and (s1 < 0 or (s1 == 0 and s2 <= 0))):
                                continue
                        x2 = d2 + s2 * lengths[2]
                        r2 = x0 * x0 + x1 * x1 + x2 * x2
                        if r2 < reach2:
                            if fill:
                                pi[m] = i
                                pj[m] = j
                                sh[m, 0] = s0
                                sh[m, 1] = s1
                                sh[m, 2] = s2
                            m += 1
    return m


@njit(cache=True)
def _bin_into_cells(pos, n, origin, csize, ncell, total, head, cell_of, order, fillp):
    """Counting sort of ``n`` points into ``total`` cells of size ``csize`` from ``origin``
    (cartesian or fractional coordinates alike): ``cell_of[i]`` the cell of point i,
    ``order[head[c]:head[c + 1]]`` the points of cell c (``fillp`` is scratch)."""
    for c in range(total + 1):
        head[c] = 0
    for i in range(n):
        c = 0
        for k in range(3):
            b = int((pos[i, k] - origin[k]) / csize[k])
            if b < 0:
                b = 0
            if b >= ncell[k]:
                b = ncell[k] - 1
            c = c * ncell[k] + b
        cell_of[i] = c
        head[c + 1] += 1
    for c in range(total):
        head[c + 1] += head[c]
    for c in range(total):
        fillp[c] = head[c]
    for i in range(n):
        c = cell_of[i]
        order[fillp[c]] = i
        fillp[c] += 1


@njit(cache=True)
def _cell_kernel(pos, radii, lengths, periodic, extra, rc_cell, max_cells,
                 cell_of, order, head, fillp, img, wpos, pi, pj, sh, nchunk=1):
    """Cell-list candidates (pi < pj) within R_i + R_j + extra.

    Fills pi/pj/sh and returns the number found, or a number above their capacity when
    they could not hold the pairs (callers retry with buffers that large;
    :func:`_cell_pairs_in_chunks`). ``cell_of``/``order`` (N,), ``head``
    (max_cells + 1,), ``fillp`` (max_cells,), ``img`` (N,3) int64 and ``wpos`` (N,3) are work
    arrays (passed in so that no allocation hides from tracemalloc). ``nchunk``: blocks of
    cells searched in parallel (:func:`_cell_pairs_in_chunks`; the same list for any).
    """
    n = pos.shape[0]
    ncell = np.ones(3, np.int64)
    origin = np.zeros(3)
    csize = np.ones(3)
    for k in range(3):
        if periodic[k]:
            L = lengths[k]
            for i in range(n):
                q = math.floor(pos[i, k] / L)
                w = pos[i, k] - q * L
                if w >= L:
                    w -= L
                    q += 1
                if w < 0.0:
                    w = 0.0
                img[i, k] = q
                wpos[i, k] = w
            ncell[k] = max(1, int(math.floor(L / rc_cell)))
            csize[k] = L / ncell[k]
        else:
            lo = pos[0, k]
            hi = pos[0, k]
            for i in range(n):
                wpos[i, k] = pos[i, k]
                img[i, k] = 0
                if pos[i, k] < lo:
                    lo = pos[i, k]
                if pos[i, k] > hi:
                    hi = pos[i, k]
            origin[k] = lo
            ext = hi - lo
            ncell[k] = max(1, int(math.floor(ext / rc_cell)))
            csize[k] = max(ext / ncell[k], rc_cell)
    # keep the number of cells bounded (sparse open scenes): coarsen open axes first
    while ncell[0] * ncell[1] * ncell[2] > max_cells:
        kbig = 0
        for k in range(3):
            if ncell[k] > ncell[kbig]:
                kbig = k
        ncell[kbig] = max(1, ncell[kbig] // 2)
        if periodic[kbig]:
            if ncell[kbig] < 3:
                ncell[kbig] = 3
            csize[kbig] = lengths[kbig] / ncell[kbig]
        else:
            csize[kbig] = csize[kbig] * 2.0
        if ncell[0] * ncell[1] * ncell[2] <= 27:
            break
    total = ncell[0] * ncell[1] * ncell[2]
    # bin the bubbles (counting sort)
    _bin_into_cells(wpos, n, origin, csize, ncell, total, head, cell_of, order, fillp)
    return _cell_pairs_in_chunks(wpos, radii, lengths, periodic, extra, ncell, total, head,
                                 order, img, pi, pj, sh, nchunk)


@njit(cache=True)
def _cell_pairs(c_lo, c_hi, wpos, radii, lengths, periodic, extra, ncell, head, order, img,
                out, out_end, pi, pj, sh):
    """The candidates whose first bubble sits in cells c_lo:c_hi (in cell order), written
    to pi/pj/sh from index ``out`` up to ``out_end``; returns how many there are (more than
    out_end − out: the rest were not written)."""
    m = 0
    cc = np.zeros(3, np.int64)
    nb = np.zeros(3, np.int64)
    cs = np.zeros(3, np.int64)
    for c in range(c_lo, c_hi):
        rem = c
        for k in range(2, -1, -1):
            cc[k] = rem % ncell[k]
            rem //= ncell[k]
        # half stencil: the cell itself (j after i) and the 13 neighbours with a positive
        # lexicographic offset; every unordered cell pair is visited once
        for o in range(13, 27):
            o0 = o // 9 - 1
            o1 = (o // 3) % 3 - 1
            o2 = o % 3 - 1
            ok = True
            offs = (o0, o1, o2)
            for k in range(3):
                q = cc[k] + offs[k]
                cs[k] = 0
                if q < 0 or q >= ncell[k]:
                    if periodic[k]:
                        if q < 0:
                            q += ncell[k]
                            cs[k] = -1
                        else:
                            q -= ncell[k]
                            cs[k] = 1
                    else:
                        ok = False
                nb[k] = q
            if not ok:
                continue
            c2 = (nb[0] * ncell[1] + nb[1]) * ncell[2] + nb[2]
            same = o == 13
            for a in range(head[c], head[c + 1]):
                i = order[a]
                xi0 = wpos[i, 0] - cs[0] * lengths[0]
                xi1 = wpos[i, 1] - cs[1] * lengths[1]
                xi2 = wpos[i, 2] - cs[2] * lengths[2]
                ri = radii[i] + extra
                b0 = a + 1 if same else head[c2]
                for b in range(b0, head[c2 + 1]):
                    j = order[b]
                    x0 = wpos[j, 0] - xi0
                    x1 = wpos[j, 1] - xi1
                    x2 = wpos[j, 2] - xi2
                    reach = ri + radii[j]
                    if x0 * x0 + x1 * x1 + x2 * x2 < reach * reach:
                        if out + m < out_end:
                            # pos[j] + s L − pos[i] = wpos[j] + cs L − wpos[i]; orient i < j
                            if i < j:
                                pi[out + m] = i
                                pj[out + m] = j
                                for k in range(3):
                                    sh[out + m, k] = cs[k] - img[j, k] + img[i, k]
                            else:
                                pi[out + m] = j
                                pj[out + m] = i
                                for k in range(3):
                                    sh[out + m, k] = img[j, k] - img[i, k] - cs[k]
                        m += 1
    return m


#: fixed blocks of cells of the cell list's pair search (:func:`_cell_pairs_in_chunks`),
#: searched in parallel; the candidates come out in cell order whatever the block count
CELL_CHUNKS = 16


@njit(parallel=True)  # not cached (docs/numba-cache.md)
def _cell_pairs_parallel(wpos, radii, lengths, periodic, extra, ncell, head, order, img,
                         cb, seg, counts, pi, pj, sh):
    """Block t searches cells cb[t]:cb[t+1] into the output segment seg[t]:seg[t+1]."""
    for t in prange(cb.shape[0] - 1):
        counts[t] = _cell_pairs(cb[t], cb[t + 1], wpos, radii, lengths, periodic, extra,
                                ncell, head, order, img, seg[t], seg[t + 1], pi, pj, sh)


@njit(cache=True)
def _cell_pairs_in_chunks(wpos, radii, lengths, periodic, extra, ncell, total, head, order,
                          img, pi, pj, sh, nchunk):
    """Every candidate pair of the binned bubbles, in cell order, into pi/pj/sh; returns
    their number m, or a number above the capacity when they did not fit.

    The cells are cut into ``nchunk`` blocks of about equally many bubbles (CELL_CHUNKS on
    two or more numba threads, one on one: :func:`cell_candidates_into`), searched in
    parallel, each into an equal share of the output; the blocks' results are then moved
    together in block order, so the list is the one a single pass over the cells writes.
    A block that finds more than its share makes the call return the capacity at which
    every block's share would hold its pairs (the caller grows the buffers and calls
    again)."""
    n = order.shape[0]
    cap = pi.shape[0]
    T = nchunk
    cb = np.empty(T + 1, np.int64)
    seg = np.empty(T + 1, np.int64)
    c = 0
    for t in range(T + 1):
        target = (n * t) // T
        while c < total and head[c] < target:
            c += 1
        cb[t] = c
        seg[t] = (cap * t) // T
    cb[T] = total
    counts = np.zeros(T, np.int64)
    _cell_pairs_parallel(wpos, radii, lengths, periodic, extra, ncell, head, order, img, cb,
                         seg, counts, pi, pj, sh)
    need = 0
    for t in range(T):
        if counts[t] > seg[t + 1] - seg[t]:
            need = max(need, counts[t] * T + T)
    if need > 0:
        return max(need, cap + 1)
    m = counts[0]
    for t in range(1, T):
        for k in range(counts[t]):          # m ≤ seg[t]: a forward copy is safe
            pi[m + k] = pi[seg[t] + k]
            pj[m + k] = pj[seg[t] + k]
            sh[m + k, 0] = sh[seg[t] + k, 0]
            sh[m + k, 1] = sh[seg[t] + k, 1]
            sh[m + k, 2] = sh[seg[t] + k, 2]
        m += counts[t]
    return m


# -- triclinic boxes (a tilt factor ≠ 0): the same sets, in fractional coordinates --------
@njit(cache=True)
def _brute_kernel_tri(pos, radii, edges, finv, periodic, extra, fill, pi, pj, sh):
    """:func:`_brute_kernel` in a tilted box: the image s of j sits at d + s·edges, and
    |d + s·edges| < reach needs |u_k(d) + s_k| ≤ reach / height_k (u = d·finv, the
    fractional coordinates; 1/height_k = |column k of finv|)."""
    n = pos.shape[0]
    ginv = np.zeros(3)
    for k in range(3):
        ginv[k] = math.sqrt(finv[0, k] ** 2 + finv[1, k] ** 2 + finv[2, k] ** 2)
    m = 0
    lo = np.zeros(3, np.int64)
    hi = np.zeros(3, np.int64)
    for i in range(n):
        for j in range(i, n):
            reach = radii[i] + radii[j] + extra
            reach2 = reach * reach
            d0 = pos[j, 0] - pos[i, 0]
            d1 = pos[j, 1] - pos[i, 1]
            d2 = pos[j, 2] - pos[i, 2]
            for k in range(3):
                if periodic[k]:
                    u = d0 * finv[0, k] + d1 * finv[1, k] + d2 * finv[2, k]
                    lo[k] = math.ceil(-reach * ginv[k] - u)
                    hi[k] = math.floor(reach * ginv[k] - u)
                else:
                    lo[k] = 0
                    hi[k] = 0
            for s0 in range(lo[0], hi[0] + 1):
                for s1 in range(lo[1], hi[1] + 1):
                    for s2 in range(lo[2], hi[2] + 1):
                        if i == j:
                            if s0 < 0 or (s0 == 0 and (s1 < 0 or (s1 == 0 and s2 <= 0))):
                                continue
                        x0 = d0 + s0 * edges[0, 0] + s1 * edges[1, 0] + s2 * edges[2, 0]
                        x1 = d1 + s1 * edges[1, 1] + s2 * edges[2, 1]
                        x2 = d2 + s2 * edges[2, 2]
                        if x0 * x0 + x1 * x1 + x2 * x2 < reach2:
                            if fill:
                                pi[m] = i
                                pj[m] = j
                                sh[m, 0] = s0
                                sh[m, 1] = s1
                                sh[m, 2] = s2
                            m += 1
    return m


@njit(cache=True)
def _cell_kernel_tri(pos, radii, edges, finv, periodic, extra, rc_cell, max_cells,
                     cell_of, order, head, fillp, img, wpos, pi, pj, sh):
    """:func:`_cell_kernel` in a tilted box. The cells are the parallelepipeds of a grid
    in fractional coordinates, n_k = floor(height_k / r_c) along each periodic axis: two
    centres closer than r_c differ by less than r_c / height_k ≤ 1/n_k in u_k, so they
    sit in the same or adjacent cells (open axes: binned in x, y or z as there)."""
    n = pos.shape[0]
    cap = pi.shape[0]
    ncell = np.ones(3, np.int64)
    origin = np.zeros(3)
    csize = np.ones(3)
    q = np.zeros((n, 3))                      # the binned coordinate: u (periodic) or x
    for k in range(3):
        if periodic[k]:
            g = math.sqrt(finv[0, k] ** 2 + finv[1, k] ** 2 + finv[2, k] ** 2)
            for i in range(n):
                u = pos[i, 0] * finv[0, k] + pos[i, 1] * finv[1, k] + pos[i, 2] * finv[2, k]
                f = math.floor(u)
                w = u - f
                if w >= 1.0:
                    w -= 1.0
                    f += 1
                if w < 0.0:
                    w = 0.0
                img[i, k] = f
                q[i, k] = w
            ncell[k] = max(1, int(math.floor(1.0 / (g * rc_cell))))
            csize[k] = 1.0 / ncell[k]
        else:
            lo = pos[0, k]
            hi = pos[0, k]
            for i in range(n):
                q[i, k] = pos[i, k]
                img[i, k] = 0
                if pos[i, k] < lo:
                    lo = pos[i, k]
                if pos[i, k] > hi:
                    hi = pos[i, k]
            origin[k] = lo
            ext = hi - lo
            ncell[k] = max(1, int(math.floor(ext / rc_cell)))
            csize[k] = max(ext / ncell[k], rc_cell)
    for i in range(n):
        for k in range(3):
            wpos[i, k] = (pos[i, k] - img[i, 0] * edges[0, k] - img[i, 1] * edges[1, k]
                          - img[i, 2] * edges[2, k])
    while ncell[0] * ncell[1] * ncell[2] > max_cells:
        kbig = 0
        for k in range(3):
            if ncell[k] > ncell[kbig]:
                kbig = k
        ncell[kbig] = max(1, ncell[kbig] // 2)
        if periodic[kbig]:
            if ncell[kbig] < 3:
                ncell[kbig] = 3
            csize[kbig] = 1.0 / ncell[kbig]
        else:
            csize[kbig] = csize[kbig] * 2.0
        if ncell[0] * ncell[1] * ncell[2] <= 27:
            break
    total = ncell[0] * ncell[1] * ncell[2]
    _bin_into_cells(q, n, origin, csize, ncell, total, head, cell_of, order, fillp)
    m = 0
    cc = np.zeros(3, np.int64)
    nb = np.zeros(3, np.int64)
    cs = np.zeros(3, np.int64)
    for c in range(total):
        rem = c
        for k in range(2, -1, -1):
            cc[k] = rem % ncell[k]
            rem //= ncell[k]
        for o in range(13, 27):
            offs = (o // 9 - 1, (o // 3) % 3 - 1, o % 3 - 1)
            ok = True
            for k in range(3):
                b = cc[k] + offs[k]
                cs[k] = 0
                if b < 0 or b >= ncell[k]:
                    if periodic[k]:
                        if b < 0:
                            b += ncell[k]
                            cs[k] = -1
                        else:
                            b -= ncell[k]
                            cs[k] = 1
                    else:
                        ok = False
                nb[k] = b
            if not ok:
                continue
            c2 = (nb[0] * ncell[1] + nb[1]) * ncell[2] + nb[2]
            same = o == 13
            # the image cs of the neighbour cell: wpos[j] + cs·edges
            e0 = cs[0] * edges[0, 0] + cs[1] * edges[1, 0] + cs[2] * edges[2, 0]
            e1 = cs[1] * edges[1, 1] + cs[2] * edges[2, 1]
            e2 = cs[2] * edges[2, 2]
            for a in range(head[c], head[c + 1]):
                i = order[a]
                xi0 = wpos[i, 0] - e0
                xi1 = wpos[i, 1] - e1
                xi2 = wpos[i, 2] - e2
                ri = radii[i] + extra
                b0 = a + 1 if same else head[c2]
                for b in range(b0, head[c2 + 1]):
                    j = order[b]
                    x0 = wpos[j, 0] - xi0
                    x1 = wpos[j, 1] - xi1
                    x2 = wpos[j, 2] - xi2
                    reach = ri + radii[j]
                    if x0 * x0 + x1 * x1 + x2 * x2 < reach * reach:
                        if m < cap:
                            if i < j:
                                pi[m] = i
                                pj[m] = j
                                for k in range(3):
                                    sh[m, k] = cs[k] - img[j, k] + img[i, k]
                            else:
                                pi[m] = j
                                pj[m] = i
                                for k in range(3):
                                    sh[m, k] = img[j, k] - img[i, k] - cs[k]
                        m += 1
    return m


# ---------------------------------------------------------------------------
# Python API
# ---------------------------------------------------------------------------
@njit(cache=True)
def _moved_more_than(pos, ref, limit):
    """True when some row of pos is farther than ``limit`` from the same row of ref."""
    lim2 = limit * limit
    for i in range(pos.shape[0]):
        d0 = pos[i, 0] - ref[i, 0]
        d1 = pos[i, 1] - ref[i, 1]
        d2 = pos[i, 2] - ref[i, 2]
        if d0 * d0 + d1 * d1 + d2 * d2 > lim2:
            return True
    return False


def _box_arrays(box):
    return (np.ascontiguousarray(box.lengths, dtype=np.float64),
            np.ascontiguousarray(box.periodic, dtype=np.bool_))


def _tilted_arrays(box):
    """(edges, finv): the edge matrix (rows a, b, c) and the inverse of the invertible
    frame (unit rows on the open axes), u = r · finv."""
    return (np.ascontiguousarray(box.edges, dtype=np.float64),
            np.ascontiguousarray(box.h_inv.T, dtype=np.float64))


def brute_candidates(positions, radii, box, extra):
    """All pairs/images with centre distance < R_i + R_j + extra (O(N²), any box)."""
    pos = np.ascontiguousarray(positions, dtype=np.float64)
    rad = np.ascontiguousarray(radii, dtype=np.float64)
    lengths, periodic = _box_arrays(box)
    dummy_i = np.empty(0, np.int64)
    dummy_s = np.empty((0, 3), np.int64)
    if box.is_triclinic:
        edges, finv = _tilted_arrays(box)
        m = _brute_kernel_tri(pos, rad, edges, finv, periodic, float(extra), False, dummy_i,
                              dummy_i, dummy_s)
    else:
        m = _brute_kernel(pos, rad, lengths, periodic, float(extra), False, dummy_i, dummy_i,
                          dummy_s)
    pi = np.empty(m, np.int64)
    pj = np.empty(m, np.int64)
    sh = np.empty((m, 3), np.int64)
    if box.is_triclinic:
        _brute_kernel_tri(pos, rad, edges, finv, periodic, float(extra), True, pi, pj, sh)
    else:
        _brute_kernel(pos, rad, lengths, periodic, float(extra), True, pi, pj, sh)
    return pi, pj, sh


def cell_range(radii, extra) -> float:
    """Cell edge r_c = 2 max R + extra: no candidate pair is farther apart than this."""
    return 2.0 * float(np.max(radii)) + float(extra) if len(radii) else float(extra)


def cells_possible(box, radii, extra) -> bool:
    """True when every periodic axis holds at least 3 cells of edge r_c."""
    rc = cell_range(radii, extra)
    widths = box.heights if box.is_triclinic else box.lengths
    return all(widths[k] >= 3.0 * rc for k in range(3) if box.periodic[k])


class CellWork:
    """Reusable work and output buffers of the cell list (avoids re-allocation per build)."""

    def __init__(self):
        self.n = -1
        self.cap = 0

    def ensure(self, n, cap):
        if n != self.n:
            self.n = n
            self.max_cells = max(27, 2 * n)
            self.cell_of = np.empty(n, np.int64)
            self.order = np.empty(n, np.int64)
            self.head = np.empty(self.max_cells + 1, np.int64)
            self.fillp = np.empty(self.max_cells, np.int64)
            self.img = np.empty((n, 3), np.int64)
            self.wpos = np.empty((n, 3))
        if cap > self.cap:
            self.cap = cap
            self.pi = np.empty(cap, np.int64)
            self.pj = np.empty(cap, np.int64)
            self.sh = np.empty((cap, 3), np.int64)

    def release_output(self):
        """Drop the candidate buffers (40 B per slot, ~320 B per bubble) once their contents
        have been copied out; the next build allocates them again (np.empty, no zeroing).
        A NeighbourList rebuilds every few tens of steps, and keeping them would add their
        size to the peak of every step in between (the MW inner solve's)."""
        self.cap = 0
        self.pi = self.pj = self.sh = None

    def release(self):
        """Drop every buffer, the per-bubble work arrays too (96 B per bubble: cell of each
        bubble, the cell order, heads, fill pointers, images and wrapped positions), once a
        build is done: a NeighbourList builds every few tens of steps, and the next build
        allocates them again (np.empty: every entry is written before it is read)."""
        self.release_output()
        self.n = -1
        self.cell_of = self.order = self.head = self.fillp = self.img = self.wpos = None


def cell_candidates_into(pos, rad, box, extra, work: CellWork):
    """Cell-list candidates written into ``work``'s buffers; returns m (views work.pi[:m] ...)."""
    n = pos.shape[0]
    lengths, periodic = _box_arrays(box)
    rc = cell_range(rad, extra)
    work.ensure(n, max(work.cap, 8 * n + 64))
    nchunk = CELL_CHUNKS if get_num_threads() > 1 else 1    # one thread: a single pass
    while True:
        if box.is_triclinic:
            edges, finv = _tilted_arrays(box)
            m = _cell_kernel_tri(pos, rad, edges, finv, periodic, float(extra), rc,
                                 work.max_cells, work.cell_of, work.order, work.head,
                                 work.fillp, work.img, work.wpos, work.pi, work.pj, work.sh)
        else:
            m = _cell_kernel(pos, rad, lengths, periodic, float(extra), rc, work.max_cells,
                             work.cell_of, work.order, work.head, work.fillp, work.img,
                             work.wpos, work.pi, work.pj, work.sh, nchunk)
        if m <= work.cap:
            return m
        work.ensure(n, int(1.25 * m) + 16)


def cell_candidates(positions, radii, box, extra, work: CellWork | None = None,
                    compact: bool = False):
    """Cell-list candidates (requires :func:`cells_possible`); same set as brute force.
    ``compact``: copied out of the work buffers straight into :func:`compact_candidates`'s
    dtypes (int64 otherwise)."""
    pos = np.ascontiguousarray(positions, dtype=np.float64)
    rad = np.ascontiguousarray(radii, dtype=np.float64)
    n = pos.shape[0]
    if n == 0:
        return np.empty(0, np.int64), np.empty(0, np.int64), np.empty((0, 3), np.int64)
    if not cells_possible(box, rad, extra):
        raise InputError("cell list needs every periodic box height ≥ 3 (2 max R + cutoff + skin); "
                         "use method='brute' (or 'auto') for this box")
    work = work or CellWork()
    m = cell_candidates_into(pos, rad, box, extra, work)
    if compact:
        return compact_candidates(work.pi[:m], work.pj[:m], work.sh[:m])
    return work.pi[:m].copy(), work.pj[:m].copy(), work.sh[:m].copy()


def bulge_cutoff(radii, force_sums) -> float:
    """Safe MW candidate cutoff 2 |G_MIN| max_b R_b Σ_j f_{b,j} (units R0; see module docstring).

    ``force_sums`` (N,): Σ_j f_{b,j} of each bubble's dimensionless contact forces f = F/(γR_b).
    """
    rad = np.asarray(radii, dtype=np.float64)
    fs = np.asarray(force_sums, dtype=np.float64)
    if fs.shape != rad.shape or not np.all(np.isfinite(fs)) or np.any(fs < 0):
        raise InputError(f"force_sums must be finite, ≥ 0 and of shape {rad.shape}, got shape "
                         f"{fs.shape}")
    if rad.size == 0:
        return 0.0
    return float(2.0 * abs(G_MIN) * np.max(rad * fs))


def remap_candidate_shifts(pi, pj, shifts, M):
    """Candidates (pi, pj, shifts) with their shifts in the basis new edges = M · old
    edges (a tilt re-wrap, :meth:`mwsim.geometry.box.Box.rewrapped`): the same images,
    s' = s · M⁻¹; a bubble's pair with its own image keeps the first non-zero component of
    its shift > 0 (−s' names the same pair). Returns int64 arrays."""
    from mwsim.geometry.box import remap_shifts
    sh = remap_shifts(np.asarray(shifts, np.int64).reshape(-1, 3), M)
    flip = (np.asarray(pi) == np.asarray(pj)) & (_first_nonzero(sh) < 0)
    sh[flip] *= -1
    return np.asarray(pi, np.int64), np.asarray(pj, np.int64), sh


def _first_nonzero(sh):
    """The first non-zero component of each row (0 for a zero row)."""
    nz = sh != 0
    first = np.argmax(nz, axis=1)
    return np.where(nz.any(axis=1), sh[np.arange(sh.shape[0]), first], 0)


def compact_candidates(pi, pj, shifts):
    """The candidate list in the smallest exact dtypes: int32 bubble indices and int8 image
    shifts (int64 kept where a value does not fit). It stays allocated through every step
    between list builds: 13 instead of 40 bytes per candidate, ~190 B per bubble less at a
    MW relaxation's peak; the numba kernels that read it compile for either dtype. Always
    new arrays (never views of the inputs, which may be reused work buffers)."""
    pi = np.asarray(pi)
    pj = np.asarray(pj)
    sh = np.asarray(shifts).reshape(-1, 3)
    n_max = max(int(pi.max()) if pi.size else 0, int(pj.max()) if pj.size else 0)
    index = np.int32 if n_max < 2**31 - 1 else np.int64
    shift = np.int8 if sh.size == 0 or int(np.abs(sh).max()) <= 127 else np.int64
    return pi.astype(index), pj.astype(index), sh.astype(shift)


class NeighbourList:
    """Verlet candidate list with a skin, built by a numba cell list or brute force.

    Parameters (lengths in units of R0)
    -----------------------------------
    box : Box
    cutoff : float, default DEFAULT_CUTOFF = 0.25
        Extra range beyond R_i + R_j that contacts can close over (MW bulge; 0 for pairwise).
    skin : float, default DEFAULT_SKIN = 0.2
        Verlet skin; the list is rebuilt when a bubble has moved more than skin/2.
    method : "auto" (brute force below BRUTE_BELOW bubbles or in small periodic boxes),
        "cells" (error if the box is too small for it) or "brute".
    """

    def __init__(self, box, cutoff=DEFAULT_CUTOFF, skin=DEFAULT_SKIN, method="auto"):
        if method not in METHODS:
            raise InputError(f"neighbour list method {method!r} not allowed; allowed: {METHODS}")
        for name, value in (("cutoff", cutoff), ("skin", skin)):
            value = float(value)
            if not (math.isfinite(value) and value >= 0):
                raise InputError(f"neighbour list {name} must be finite and ≥ 0, got {value}")
        self.box = box
        self.cutoff = float(cutoff)
        self.skin = float(skin)
        self.method = method
        self.method_used = None
        self.n_builds = 0
        self._ref_positions = None
        self._ref_radii = None
        self._work = CellWork()
        self.candidates = (np.empty(0, np.int32), np.empty(0, np.int32),
                           np.empty((0, 3), np.int8))

    @property
    def extra(self) -> float:
        """Range beyond R_i + R_j kept in the list: cutoff + skin."""
        return self.cutoff + self.skin

    def needs_rebuild(self, positions, radii) -> bool:
        """True when N or radii changed, or some bubble moved more than skin/2 since the build."""
        if self._ref_positions is None or positions.shape != self._ref_positions.shape:
            return True
        if not np.array_equal(radii, self._ref_radii):
            return True
        if positions.shape[0] == 0:
            return False
        return bool(_moved_more_than(np.ascontiguousarray(positions, dtype=np.float64),
                                     self._ref_positions, 0.5 * self.skin))

    def _choose_method(self, n, radii) -> str:
        if self.method == "brute":
            return "brute"
        possible = cells_possible(self.box, radii, self.extra)
        if self.method == "cells":
            if not possible:
                raise InputError(
                    "neighbour list method 'cells' needs every periodic box length ≥ "
                    f"3 × {cell_range(radii, self.extra):g}; box is {self.box!r}")
            return "cells"
        return "cells" if (possible and n >= BRUTE_BELOW) else "brute"

    def build(self, positions, radii) -> None:
        """Rebuild unconditionally."""
        from mwsim.geometry.walls import check_positions_radii
        pos, rad = check_positions_radii(positions, radii)
        pos = np.array(pos, dtype=np.float64)
        rad = np.array(rad, dtype=np.float64)
        method = self._choose_method(pos.shape[0], rad)
        if method == "cells":
            self.candidates = cell_candidates(pos, rad, self.box, self.extra, self._work,
                                              compact=True)
            self._work.release()
        else:
            self.candidates = compact_candidates(*brute_candidates(pos, rad, self.box,
                                                                   self.extra))
        self.method_used = method
        self._ref_positions = pos
        self._ref_radii = rad
        self.n_builds += 1

    @property
    def origin(self):
        """The positions (N, 3) R0 of the last build, None before the first: with the
        radii, ``cutoff``, ``skin`` and ``method`` they decide the candidates, their order
        and when the next rebuild comes (a bubble more than skin/2 away from them)."""
        return self._ref_positions

    def rebuild_at(self, origin, radii, n_builds: int) -> None:
        """Build at ``origin`` (the :attr:`origin` of a saved list) and take its build
        count: the candidates, their order and the rebuild schedule are then those of the
        saved list (an exact restart; the build itself is deterministic)."""
        self.build(origin, radii)
        self.n_builds = int(n_builds)

    def set_box(self, box, M=None) -> None:
        """Take a new box. ``M`` (from :meth:`Box.rewrapped`, new edges = M · old edges):
        the same lattice in a re-wrapped basis, so the candidates stay, their shifts mapped
        (:func:`remap_candidate_shifts`); without it the next :meth:`update` rebuilds
        (the images of a deformed box have moved)."""
        self.box = box
        if M is None:
            self._ref_positions = None
            return
        pi, pj, sh = self.candidates
        self.candidates = compact_candidates(*remap_candidate_shifts(pi, pj, sh, M))

    def update(self, positions, radii) -> bool:
        """Rebuild if needed (see :meth:`needs_rebuild`); True if it rebuilt."""
        pos = np.asarray(positions, dtype=np.float64)
        rad = np.asarray(radii, dtype=np.float64)
        if pos.ndim != 2 or pos.shape[1] != 3:
            raise InputError(f"positions must have shape (N, 3), got {pos.shape}")
        if self.needs_rebuild(pos, rad):
            self.build(pos, rad)
            return True
        return False
