r"""The engine's contact table: candidate pairs and walls → contacts, per-bubble lists, keys.

Every evaluation of a configuration builds its contact table here from the neighbour
list's candidates (:class:`mwsim.geometry.NeighbourList`) and the walls: the contacts with
a gap below a threshold (0 for laws whose contacts are the overlaps; for laws whose free
surfaces bulge, a margin and a per-bubble reach, :func:`_gap_threshold`), the per-bubble
CSR lists the laws solve on (:func:`_csr_entries_kernel`), one int64 key per contact
identity (a, b, wall, periodic shift; :func:`_contact_keys`) with which a warm start is
carried from one table to the next (:func:`_match_index`, :func:`_carry`), and the
per-bubble residual r_b = F_buoy,b − Σ_c F_c u_{b,c} (:func:`_net_kernel`).

Units: lengths R0, forces γR0. The table is built in fixed blocks in parallel and is the
same, row for row and bit for bit, for any number of threads.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange
from numba.extending import overload

#: the smallest candidate threshold of an open gap where a reach is given (units R0;
#: the Morse-Witten law's contact margin, mwsim.models.mw_law.MIN_MARGIN)
MIN_MARGIN = 0.02


#: fixed number of blocks of candidates over which the contact table is built in
#: parallel (:func:`_contacts_kernel`); each block fills its own rows, in candidate order
CONTACT_CHUNKS = 16


@njit(parallel=True)  # not cached (docs/numba-cache.md)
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
                # coincident centres have no contact direction: reported to the caller,
                # which raises (skipping them would relax "converged" without a contact)
                if first < 0:
                    first = c
                continue
            if d - radii[i] - radii[j] < _gap_threshold(margin, reach, i, j):
                keep[c] = True
                kept += 1
        counts[t] = kept
        coincident[t] = first


@njit(parallel=True)  # not cached (docs/numba-cache.md)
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


def _image_offset(shifts, c, lengths):
    """The image vector of candidate c: shifts[c] * lengths for the (3,) edge lengths of
    an orthorhombic box, shifts[c] · edges for the (3,3) edge matrix of a tilted one
    (Box.image_matrix); numba picks the form from the array's dimension."""
    L = np.asarray(lengths)
    s = np.asarray(shifts[c], dtype=np.float64)
    return tuple(s * L) if L.ndim == 1 else tuple(s @ L)


@overload(_image_offset)
def _image_offset_numba(shifts, c, lengths):
    if lengths.ndim == 1:
        def orthorhombic(shifts, c, lengths):
            return (shifts[c, 0] * lengths[0], shifts[c, 1] * lengths[1],
                    shifts[c, 2] * lengths[2])
        return orthorhombic

    def tilted(shifts, c, lengths):
        return (shifts[c, 0] * lengths[0, 0] + shifts[c, 1] * lengths[1, 0]
                + shifts[c, 2] * lengths[2, 0],
                shifts[c, 1] * lengths[1, 1] + shifts[c, 2] * lengths[2, 1],
                shifts[c, 2] * lengths[2, 2])
    return tilted


@njit(cache=True)
def _pair_vector(pos, i, j, shifts, lengths, c):
    """Vector from i to the image of j of candidate c, and its length; ``lengths`` is
    Box.image_matrix ((3,) lengths, or the (3,3) edge matrix of a tilted box)."""
    o0, o1, o2 = _image_offset(shifts, c, lengths)
    d0 = pos[j, 0] + o0 - pos[i, 0]
    d1 = pos[j, 1] + o1 - pos[i, 1]
    d2 = pos[j, 2] + o2 - pos[i, 2]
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


def remap_contacts(cs, M):
    """The ContactSet ``cs`` with its image shifts in the basis new edges = M · old edges
    of a tilt re-wrap (:meth:`mwsim.geometry.box.Box.rewrapped`): every contact the same
    (the image vectors, normals, distances and gaps are unchanged), its shift s' = s · M⁻¹;
    a contact of a bubble with its own image keeps the first non-zero shift component > 0
    (its normal reversed with it). The keys (:func:`_contact_keys`) of the remapped set are
    those the next table, built in the re-wrapped box, gives the same contacts, so a warm
    start matched by keys survives the re-wrap."""
    from mwsim.geometry.neighbours import remap_candidate_shifts
    sh = np.asarray(cs.shift)
    a, b = np.asarray(cs.a), np.asarray(cs.b)
    _, _, new = remap_candidate_shifts(a, np.where(b >= 0, b, -2), sh, M)
    new[np.asarray(cs.wall) >= 0] = 0
    flip = (a == b) & np.any(new != _plain_remap(sh, M), axis=1)
    normal = np.array(cs.normal, dtype=np.float64)
    normal[flip] *= -1.0
    return type(cs)(cs.a, cs.b, cs.wall, new.astype(sh.dtype), normal, cs.distance, cs.gap)


def _plain_remap(shifts, M):
    """s · M⁻¹ without the self-image orientation (see :func:`remap_contacts`)."""
    from mwsim.geometry.box import remap_shifts
    return remap_shifts(np.asarray(shifts, np.int64).reshape(-1, 3), M)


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
    looked up among its own bubble's few rows, O(m) in all (an argsort and a binary search
    per key would be O(m log m))."""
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

@njit(cache=True, parallel=True)
def _shift_forces(k, gap, gap_prev, F):
    """In place: F ← max(0, F − k (δ − δ_prev)) per contact, k the contact's flat-film
    stiffness 1/(−s'(F/R_a) − s'(F/R_b)) (walls: a's side only;
    :func:`mwsim.engine.precondition.mw_contact_stiffness`, 0 where F = 0 or a == b)."""
    for c in prange(F.shape[0]):
        f = F[c] - k[c] * (gap[c] - gap_prev[c])
        F[c] = f if f > 0.0 else 0.0


@njit(cache=True)
def bubble_loads(offsets, entry_contact, F):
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



@njit(cache=True)
def loaded_contact_rows(F, a, b, wall, shift, gap, entry_contact, entry_sign, x_entries,
                        radii):
    r"""The loaded contacts (F_c > 0, γR0) of one evaluation in one serial pass, in the
    order of its contact table: a, b, wall, shift (int64), F, gap δ (R0), x_a and x_b (the
    dimensionless displacement of each side, x_b = 0 for a wall: contact plane at R(1 + x)
    from that centre), and the largest f = F/R over both sides (0 without contacts).

    What a trajectory frame stores (mwsim.io.h5md), value for value the rows of
    :func:`mwsim.engine.results.contact_table`, without its per-row Python objects."""
    m = F.shape[0]
    xa = np.zeros(m)
    xb = np.zeros(m)
    for e in range(entry_contact.shape[0]):
        if entry_sign[e] > 0:
            xa[entry_contact[e]] = x_entries[e]
        else:
            xb[entry_contact[e]] = x_entries[e]
    k = 0
    for c in range(m):
        if F[c] > 0:
            k += 1
    oa = np.empty(k, np.int64)
    ob = np.empty(k, np.int64)
    ow = np.empty(k, np.int64)
    osh = np.empty((k, 3), np.int64)
    oF = np.empty(k)
    og = np.empty(k)
    oxa = np.empty(k)
    oxb = np.empty(k)
    fmax = 0.0
    r = 0
    for c in range(m):
        if not F[c] > 0:
            continue
        oa[r] = a[c]
        ob[r] = b[c]
        ow[r] = wall[c]
        for d in range(3):
            osh[r, d] = shift[c, d]
        oF[r] = F[c]
        og[r] = gap[c]
        oxa[r] = xa[c]
        oxb[r] = xb[c]
        fmax = max(fmax, F[c] / radii[a[c]])
        if b[c] >= 0:
            fmax = max(fmax, F[c] / radii[b[c]])
        r += 1
    return oa, ob, ow, osh, oF, og, oxa, oxb, fmax
