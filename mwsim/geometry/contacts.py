"""Contact geometry: which bubbles touch (each other, their periodic images, walls), and how.

API
---
``ContactSet`` (dataclass), m contacts, bubble–bubble and bubble–wall in one table:
    ``a`` (m,) int64 first bubble; ``b`` (m,) int64 second bubble or −1 (wall contact);
    ``wall`` (m,) int64 wall index or −1; ``shift`` (m,3) int64 periodic image of b (the partner
    sits at pos[b] + shift·box.edges; 0 for walls); ``normal`` (m,3) unit vector from a's
    centre toward the contact (toward b's image; for a wall −wall.normal); ``distance`` (m,)
    centre–centre distance (wall: centre–plane distance); ``gap`` (m,) δ = distance − R_a − R_b
    (wall: distance − R_a). Lengths in units of R0. ``len(cs)``, ``cs.is_wall``, ``cs.n_pairs``,
    ``cs.n_wall``, ``cs.subset(mask_or_index)``, ``cs.keys()`` (canonical tuples, for comparing
    contact sets).
    ``bubble_csr(n_bubbles) -> (offsets, contact_index, sign)``: bubble k's entries are
    offsets[k]:offsets[k+1]; a bubble–bubble contact appears in a's list with sign +1 (direction
    +normal) and in b's list with sign −1 (direction −normal); a wall contact once (+1). A
    self-image contact (a == b, shift ≠ 0) therefore appears twice in that bubble's list (+n, −n).
    Order: by bubble, then contact index, then +1 before −1.
``find_contacts(positions, radii, box, walls=None, margin=0.0, pairs=None) -> ContactSet``
    every bubble pair/image and bubble–wall with gap < margin (``margin`` an absolute length in
    units of R0 added to the contact criterion: 0 → overlapping spheres only; ENGINE passes the
    MW bulge range). A pair touching through several images gives several contacts; a bubble can
    touch its own image; each unordered (a, b, shift) once ((a, a, s) ≡ (a, a, −s)).
    ``pairs=None``: all pairs and images (brute force below BRUTE_BELOW = 128 bubbles or in
    small periodic boxes, else a one-off cell list: the same set); ``pairs=(pi, pj, shifts)``:
    only those candidates (e.g. ``NeighbourList.candidates``; they must cover gap < margin).
    Table order (deterministic): bubble–bubble contacts sorted by (a, b, shift), then wall
    contacts sorted by (a, wall). Canonical orientation: a < b, or a == b with the first non-zero
    shift component > 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mwsim.errors import InputError
from mwsim.geometry.neighbours import (BRUTE_BELOW, brute_candidates, cell_candidates,
                                       cells_possible)
from mwsim.geometry.walls import as_walls, check_positions_radii


@dataclass
class ContactSet:
    """Table of m contacts (see the module docstring for every field)."""

    a: np.ndarray
    b: np.ndarray
    wall: np.ndarray
    shift: np.ndarray
    normal: np.ndarray
    distance: np.ndarray
    gap: np.ndarray

    def __len__(self) -> int:
        return int(self.a.shape[0])

    @property
    def is_wall(self) -> np.ndarray:
        return self.wall >= 0

    @property
    def n_wall(self) -> int:
        return int(np.count_nonzero(self.wall >= 0))

    @property
    def n_pairs(self) -> int:
        return len(self) - self.n_wall

    @classmethod
    def empty(cls) -> "ContactSet":
        i = np.empty(0, np.int64)
        return cls(i, i.copy(), i.copy(), np.empty((0, 3), np.int64), np.empty((0, 3)),
                   np.empty(0), np.empty(0))

    def subset(self, index) -> "ContactSet":
        """The contacts selected by a boolean mask or an index array (order kept)."""
        return ContactSet(self.a[index], self.b[index], self.wall[index], self.shift[index],
                          self.normal[index], self.distance[index], self.gap[index])

    def keys(self) -> list[tuple]:
        """Canonical identity of each contact: (a, b, s0, s1, s2, wall)."""
        return [(int(a), int(b), int(s[0]), int(s[1]), int(s[2]), int(w))
                for a, b, s, w in zip(self.a, self.b, self.shift, self.wall)]

    def bubble_csr(self, n_bubbles):
        """Per-bubble contact lists: (offsets (n+1,), contact_index (E,), sign (E,)) int64.

        Bubble k's entries are ``offsets[k]:offsets[k+1]``; its direction toward entry e's
        contact is ``sign[e] * normal[contact_index[e]]``.
        """
        n_bubbles = int(n_bubbles)
        m = len(self)
        if m and (self.a.max() >= n_bubbles or self.b.max() >= n_bubbles):
            raise InputError(f"bubble_csr: n_bubbles = {n_bubbles} but contacts name bubble "
                             f"{int(max(self.a.max(), self.b.max()))}")
        pair = self.b >= 0
        idx = np.arange(m, dtype=np.int64)
        owner = np.concatenate([self.a, self.b[pair]])
        cidx = np.concatenate([idx, idx[pair]])
        sign = np.concatenate([np.ones(m, np.int64), -np.ones(int(pair.sum()), np.int64)])
        # by bubble, then contact, then +1 before −1
        order = np.lexsort((-sign, cidx, owner))
        owner, cidx, sign = owner[order], cidx[order], sign[order]
        offsets = np.zeros(n_bubbles + 1, np.int64)
        np.cumsum(np.bincount(owner, minlength=n_bubbles), out=offsets[1:])
        return offsets, cidx, sign


def canonical_pairs(pi, pj, shifts):
    """Orient each candidate as a < b, or a == b with the first non-zero shift > 0; drop s = 0 self pairs."""
    pi = np.asarray(pi, dtype=np.int64).ravel()
    pj = np.asarray(pj, dtype=np.int64).ravel()
    sh = np.asarray(shifts, dtype=np.int64).reshape(-1, 3)
    if not (pi.shape == pj.shape and sh.shape[0] == pi.shape[0]):
        raise InputError(f"pairs must be (pi (m,), pj (m,), shifts (m,3)); got shapes "
                         f"{pi.shape}, {pj.shape}, {sh.shape}")
    first = np.where(sh[:, 0] != 0, sh[:, 0], np.where(sh[:, 1] != 0, sh[:, 1], sh[:, 2]))
    flip = (pi > pj) | ((pi == pj) & (first < 0))
    a = np.where(flip, pj, pi)
    b = np.where(flip, pi, pj)
    s = np.where(flip[:, None], -sh, sh)
    keep = ~((a == b) & (first == 0))
    return a[keep], b[keep], s[keep]


def pair_geometry(positions, box, a, b, shift):
    """(dr, distance) for partner pos[b] + shift·edges seen from pos[a]: dr = partner − pos[a]."""
    dr = positions[b] + box.image_vectors(shift) - positions[a]
    dist = np.sqrt(np.einsum("ij,ij->i", dr, dr))
    return dr, dist


def _sorted_unique(a, b, s):
    order = np.lexsort((s[:, 2], s[:, 1], s[:, 0], b, a))
    a, b, s = a[order], b[order], s[order]
    if a.size > 1:
        same = ((a[1:] == a[:-1]) & (b[1:] == b[:-1]) & np.all(s[1:] == s[:-1], axis=1))
        keep = np.concatenate([[True], ~same])
        a, b, s = a[keep], b[keep], s[keep]
    return a, b, s


def find_contacts(positions, radii, box, walls=None, margin=0.0, pairs=None) -> ContactSet:
    """Contacts with gap δ < margin (units R0) between bubbles, their images and walls.

    See the module docstring for the table layout, orientation and order.
    """
    pos, rad = check_positions_radii(positions, radii)
    margin = float(margin)
    if not math.isfinite(margin):
        raise InputError(f"contact margin must be finite, got {margin}")
    walls = as_walls(walls)
    if pairs is None:
        if pos.shape[0] >= BRUTE_BELOW and cells_possible(box, rad, margin):
            pi, pj, sh = cell_candidates(pos, rad, box, margin)
        else:
            pi, pj, sh = brute_candidates(pos, rad, box, margin)
    else:
        if len(pairs) != 3:
            raise InputError("pairs must be a tuple (pi, pj, shifts)")
        pi, pj, sh = pairs
    a, b, s = canonical_pairs(pi, pj, sh)
    if a.size and (a.min() < 0 or b.max() >= pos.shape[0]):
        raise InputError(f"pairs name bubbles outside 0..{pos.shape[0] - 1}")
    a, b, s = _sorted_unique(a, b, s)
    return _table_of(pos, rad, box, walls, margin, a, b, s)


def _table_of(pos, rad, box, walls, margin, a, b, s) -> ContactSet:
    """The contacts among the canonical, sorted candidates (a, b, s) and the walls, by the
    engine's contact-table kernel (:func:`mwsim.geometry.contact_table._contacts_kernel`:
    one contact finder for both), in int64 with the walls after the pairs."""
    from mwsim.geometry.contact_table import _contacts_kernel

    wpts = np.ascontiguousarray(walls.points, np.float64).reshape(-1, 3)
    wnrm = np.ascontiguousarray(walls.normals, np.float64).reshape(-1, 3)
    out = _contacts_kernel(np.ascontiguousarray(pos, np.float64),
                           np.ascontiguousarray(rad, np.float64), a, b,
                           np.ascontiguousarray(s, np.int64),
                           np.ascontiguousarray(box.image_matrix, np.float64), wpts, wnrm,
                           margin, np.zeros(0), np.empty(0, np.int64))
    ca, cb, cw, csh, nrm, dist, gap, coincident = out[:8]
    if coincident >= 0:
        k = int(coincident)
        raise InputError(f"bubbles {int(a[k])} and {int(b[k])} (shift {s[k].tolist()}) have "
                         f"coincident centres; contact direction undefined")
    return ContactSet(ca.astype(np.int64), cb.astype(np.int64), cw.astype(np.int64),
                      csh.astype(np.int64), nrm, dist, gap)
