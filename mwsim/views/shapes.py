r"""Morse-Witten deformed-bubble meshes (numpy only; no pyvista needed).

Shape of one bubble (radius R, centroid c, loaded contacts j with unit directions n_j,
forces f_j in γR and contact planes at h_j = 1 + x_j along n_j)::

    free surface   r(n)/R = 1 − Σ_j G(θ(n, n_j)) f_j          (eqs. interactionlaw, green)
    contact j      the plane n·n_j = h_j, i.e. r(n)/R = h_j / cos θ_j
    x_j            = s(f_j) − Σ_{k≠j} G(θ_jk) f_k               (eq. interactionlaw)

``x_j`` is computed here from the forces with the MW law, so plane and free surface are
consistent whatever model produced the forces (for an MW trajectory this is the stored
x_a / x_b).

Where the contact disk ends (the rim)
-------------------------------------
Along a meridian leaving n_j at azimuth ψ, let g(θ) = [r(θ)/R] cos θ − h_j be the height
of the free surface above the contact plane. As θ → 0, G diverges and g → −∞ (the formula
dips inward: not drawn); far from n_j, g < 0 again. For one contact at small θ,
g ≈ (f/4π)[1 + ln u − u] with u = 2πθ²/f, whose maximum is exactly 0 at θ = √(f/2π):
the free surface touches the plane tangentially there (contact radius a = R√(f/2π),
i.e. F = (2γ/R)·πa²). Higher orders make max g slightly positive (the free surface
crosses the plane twice, e.g. g_max ≈ 7e-4 at f = 0.1 between plates) or, on bubbles whose
forces do not balance, slightly negative somewhere (it never quite reaches the plane).
The rim is therefore found numerically on ``azimuths`` meridians per contact
(:func:`rim_angles`; golden section for the maximum of g, bisection for its outer root):

* g_max ≥ 0: the rim is the outer crossing g = 0 (bisection); the plane is drawn inside it;
* g_max < 0: the rim is the argmax of g (golden section), a step of |g_max| R between the
  disk edge and the free surface remains; it is returned as ``rim_mismatch`` (it is of
  order f², beyond the accuracy of the linear theory).

Everything is vectorised numpy over the contacts of all bubbles (no numba: a cold compile
of the equivalent kernels takes far longer than drawing a scene).

Mesh: an icosphere of ``level`` subdivisions mapped radially; vertices within ``snap``
(fraction of the mesh edge angle) of a rim are moved onto it, so each contact outline
is a ring of vertices; a vertex inside a rim lies on that plane exactly; any other vertex
lies on the free surface, clipped to every contact plane (no vertex beyond a plane).
The mesh encloses 4πR³/3 within 1 % for forces up to f ≈ 0.5 (tests: docs/views.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mwsim.errors import InputError
from mwsim.models.morse_witten import green_cos, s as s_law

#: Meridians per contact on which the rim is located, by icosphere level (finer meshes
#: need a finer rim); ``azimuths=None`` picks from this table.
AZIMUTHS = {0: 12, 1: 12, 2: 16, 3: 24}
AZIMUTHS_FINE = 48
#: Samples of g(θ) per meridian before refinement (coarse levels ≤ 3, fine levels).
_SAMPLES_COARSE, _SAMPLES_FINE = 32, 64
#: Search range for the rim, in units of θ_c = √(f/2π).
_THETA_LO, _THETA_HI = 0.02, 3.0
_GOLD = 0.5 * (math.sqrt(5.0) - 1.0)
#: Golden-section / bisection steps refining the rim (0.618^40 ≈ 4e-9 of a sample step).
_REFINE = {0: 16, 1: 16, 2: 20, 3: 28}
_REFINE_FINE = 40


# ---------------------------------------------------------------------------
# icosphere
# ---------------------------------------------------------------------------

def icosphere(level: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """Unit icosphere: (vertices (V,3), triangles (F,3) int64, outward orientation).

    V = 10·4^level + 2 (level 2: 162, 3: 642, 4: 2562, 5: 10242).
    """
    if not (isinstance(level, (int, np.integer)) and 0 <= level <= 7):
        raise InputError(f"icosphere level must be an integer in 0..7, got {level!r}")
    t = (1.0 + math.sqrt(5.0)) / 2.0
    v = np.array([[-1, t, 0], [1, t, 0], [-1, -t, 0], [1, -t, 0],
                  [0, -1, t], [0, 1, t], [0, -1, -t], [0, 1, -t],
                  [t, 0, -1], [t, 0, 1], [-t, 0, -1], [-t, 0, 1]], dtype=np.float64)
    f = np.array([[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11],
                  [1, 5, 9], [5, 11, 4], [11, 10, 2], [10, 7, 6], [7, 1, 8],
                  [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8], [3, 8, 9],
                  [4, 9, 5], [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1]], dtype=np.int64)
    v /= np.linalg.norm(v, axis=1)[:, None]
    for _ in range(int(level)):
        edges = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
        uniq, inv = np.unique(edges, axis=0, return_inverse=True)
        inv = inv.ravel()
        mid = v[uniq[:, 0]] + v[uniq[:, 1]]
        mid /= np.linalg.norm(mid, axis=1)[:, None]
        m = f.shape[0]
        a = inv[:m] + v.shape[0]
        b = inv[m:2 * m] + v.shape[0]
        c = inv[2 * m:] + v.shape[0]
        v = np.vstack([v, mid])
        f = np.vstack([np.column_stack([f[:, 0], a, c]), np.column_stack([f[:, 1], b, a]),
                       np.column_stack([f[:, 2], c, b]), np.column_stack([a, b, c])])
    return v, f


def _edge_angle(level: int) -> float:
    """Typical angle (rad) between neighbouring icosphere vertices at ``level``."""
    return 1.1071487177940904 / 2 ** level  # icosahedron edge angle, halved per level


# ---------------------------------------------------------------------------
# vectorised pieces (numpy over all contact entries of a scene, in chunks)
# ---------------------------------------------------------------------------
# Contacts of bubble b are padded to kmax columns: N (nb, kmax, 3) directions, F (nb, kmax)
# forces (0 in padding), H (nb, kmax) plane distances 1 + x.

def _free_r(d, N, F):
    """r(n)/R = 1 − Σ_j G(n·n_j) f_j for directions d (nb, ..., 3) of each bubble's contacts."""
    shape = d.shape[:-1]
    nb = d.shape[0]
    dd = d.reshape(nb, -1, 3)
    c = np.einsum("bvi,bki->bvk", dd, N)
    with np.errstate(divide="ignore", invalid="ignore"):   # G(1) = ∞, masked below
        term = np.where(F[:, None, :] > 0.0, green_cos(np.minimum(c, 1.0)) * F[:, None, :], 0.0)
    return (1.0 - term.sum(axis=-1)).reshape(shape)


def _basis(n):
    """Unit vectors e1, e2 (…,3) orthogonal to unit n (…,3)."""
    a = np.where(np.abs(n[..., :1]) < 0.9, np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0]))
    e1 = np.cross(n, a)
    e1 /= np.linalg.norm(e1, axis=-1, keepdims=True)
    return e1, np.cross(n, e1)


def _meridian(n, e1, e2, theta, psi):
    """Direction at angle θ from n and azimuth ψ (broadcast over leading axes)."""
    ct, st = np.cos(theta)[..., None], np.sin(theta)[..., None]
    return ct * n + st * (np.cos(psi)[..., None] * e1 + np.sin(psi)[..., None] * e2)


def _rim_tables(N, F, H, n_az, samples=_SAMPLES_FINE, refine=40):
    """Rim angle (nb, kmax, n_az), max height g (same) and search bound (nb, kmax).

    g(θ) = r(θ) cos θ − h_j along each meridian (module docstring): rim = outer crossing
    g = 0 where max g ≥ 0, else the argmax. Unloaded (padding) contacts get bound 0.
    """
    nb, kmax = F.shape
    psi = 2.0 * math.pi * np.arange(n_az) / n_az
    e1, e2 = _basis(np.where(np.linalg.norm(N, axis=-1, keepdims=True) > 0, N, [0, 0, 1.0]))
    loaded = F > 0.0
    tc = np.sqrt(np.where(loaded, F, 0.0) / (2.0 * math.pi))
    lo = _THETA_LO * tc
    hi = np.minimum(_THETA_HI * tc, 0.45 * math.pi)
    # along meridian (j, ψ): d·n_k = cos θ A_jk + sin θ B_jk(ψ), so g needs no 3-vectors
    A = np.einsum("bji,bki->bjk", N, N)[:, :, None, :]                       # (b, j, 1, k)
    B = (np.cos(psi)[None, None, :, None] * np.einsum("bji,bki->bjk", e1, N)[:, :, None, :]
         + np.sin(psi)[None, None, :, None] * np.einsum("bji,bki->bjk", e2, N)[:, :, None, :])
    A, B = A[:, :, :, None, :], B[:, :, :, None, :]                          # (b, j, a, 1, k)
    Fk = F[:, None, None, None, :]
    Hj = H[:, :, None, None]

    def g(th):
        ct, st = np.cos(th), np.sin(th)
        c = np.minimum(ct[..., None] * A + st[..., None] * B, 1.0)
        with np.errstate(divide="ignore", invalid="ignore"):   # G(1) = ∞, masked below
            term = np.where(Fk > 0.0, green_cos(c) * Fk, 0.0)
        return (1.0 - term.sum(axis=-1)) * ct - Hj

    t = np.linspace(0.0, 1.0, samples)
    th = lo[:, :, None, None] + (hi - lo)[:, :, None, None] * np.broadcast_to(t, (nb, kmax, n_az, samples))
    gs = g(th)
    ib = np.argmax(gs, axis=-1)
    dt = ((hi - lo) / (samples - 1))[:, :, None]
    x0 = lo[:, :, None] + np.maximum(ib - 1, 0) * dt
    x3 = lo[:, :, None] + np.minimum(ib + 1, samples - 1) * dt
    x1 = x3 - _GOLD * (x3 - x0)
    x2 = x0 + _GOLD * (x3 - x0)
    g1 = g(x1[..., None])[..., 0]
    g2 = g(x2[..., None])[..., 0]
    for _ in range(refine):
        left = g1 > g2
        x3 = np.where(left, x2, x3)
        x0 = np.where(left, x0, x1)
        nx1 = np.where(left, x3 - _GOLD * (x3 - x0), x2)
        nx2 = np.where(left, x1, x0 + _GOLD * (x3 - x0))
        ng = g(np.where(left, nx1, nx2)[..., None])[..., 0]
        g1, g2 = np.where(left, ng, g2), np.where(left, g1, ng)
        x1, x2 = nx1, nx2
    tmax = 0.5 * (x1 + x2)
    gmax = g(tmax[..., None])[..., 0]
    # outer crossing: first sample beyond tmax with g < 0, then bisection
    beyond = (th > tmax[..., None]) & (gs < 0.0)
    has = beyond.any(axis=-1)
    first = np.argmax(beyond, axis=-1)
    t_out = np.take_along_axis(th, first[..., None], axis=-1)[..., 0]
    t_in = np.maximum(tmax, t_out - dt)
    crossing = (gmax >= 0.0) & has
    for _ in range(refine):
        tm = 0.5 * (t_in + t_out)
        up = g(tm[..., None])[..., 0] >= 0.0
        t_in = np.where(up, tm, t_in)
        t_out = np.where(up, t_out, tm)
    rim = np.where(gmax < 0.0, tmax, np.where(crossing, t_in, hi[:, :, None]))
    rim = np.where(loaded[:, :, None], rim, 0.0)
    gmax = np.where(loaded[:, :, None], gmax, 0.0)
    return rim, gmax, np.where(loaded, hi, 0.0), e1, e2


def _rim_at(rim, psi):
    """Periodic linear interpolation of rim (…, n_az) at azimuths ψ (same leading shape)."""
    n_az = rim.shape[-1]
    u = np.mod(psi, 2.0 * math.pi) / (2.0 * math.pi) * n_az
    i0 = np.floor(u).astype(np.int64) % n_az
    w = u - np.floor(u)
    r0 = np.take_along_axis(rim, i0[..., None], axis=-1)[..., 0]
    r1 = np.take_along_axis(rim, ((i0 + 1) % n_az)[..., None], axis=-1)[..., 0]
    return (1.0 - w) * r0 + w * r1


def _angles(d, N, e1, e2):
    """θ (angle to each contact) and ψ (azimuth about it) of directions d (nb, V, 3)."""
    c = np.clip(np.einsum("bvi,bki->bvk", d, N), -1.0, 1.0)
    p1 = np.einsum("bvi,bki->bvk", d, e1)
    p2 = np.einsum("bvi,bki->bvk", d, e2)
    return np.arccos(c), np.arctan2(p2, p1), c


def _surface(dirs, N, F, H, rim, bound, e1, e2, snap_angle):
    """Directions (nb, V, 3) after snapping, radii r/R (nb, V), plane label (nb, V)."""
    nb, kmax = F.shape
    d = np.broadcast_to(dirs, (nb, *dirs.shape)).copy()
    if kmax == 0:
        return d, np.ones(d.shape[:2]), np.full(d.shape[:2], -1, dtype=np.int64)
    rimk = rim[:, None, :, :]                                     # (nb, 1, kmax, n_az)
    th, psi, _ = _angles(d, N, e1, e2)
    te = _rim_at(np.broadcast_to(rimk, (*th.shape, rim.shape[-1])), psi)
    gap = np.abs(th - te)
    near = (bound[:, None, :] > 0) & (gap < snap_angle) & (th > 0)
    gap = np.where(near, gap, np.inf)
    j = np.argmin(gap, axis=-1)
    snap = np.isfinite(np.take_along_axis(gap, j[..., None], axis=-1)[..., 0])
    te_j = np.take_along_axis(te, j[..., None], axis=-1)[..., 0]
    psi_j = np.take_along_axis(psi, j[..., None], axis=-1)[..., 0]
    nj = np.take_along_axis(N, j[..., None].repeat(3, -1), axis=1) if kmax else N
    e1j = np.take_along_axis(e1, j[..., None].repeat(3, -1), axis=1)
    e2j = np.take_along_axis(e2, j[..., None].repeat(3, -1), axis=1)
    moved = _meridian(nj, e1j, e2j, te_j, psi_j)
    d = np.where(snap[..., None], moved, d)
    # inside a rim: the closest plane; elsewhere the free surface; never beyond a plane
    th, psi, c = _angles(d, N, e1, e2)
    te = _rim_at(np.broadcast_to(rimk, (*th.shape, rim.shape[-1])), psi)
    inside = (bound[:, None, :] > 0) & (th <= te * (1.0 + 1e-12))
    with np.errstate(divide="ignore"):
        plane = np.where((bound[:, None, :] > 0) & (c > 0), H[:, None, :] / np.where(c > 0, c, 1.0), np.inf)
    r_in = np.where(inside, plane, np.inf).min(axis=-1)
    on = inside.any(axis=-1)
    r = np.where(on, r_in, 0.0)
    free = ~on
    if free.any():
        r_free = _free_r(d, N, F)
        r = np.where(free, r_free, r)
    jp = np.argmin(plane, axis=-1)
    pmin = np.take_along_axis(plane, jp[..., None], axis=-1)[..., 0]
    label = np.where(on, np.argmin(np.where(inside, plane, np.inf), axis=-1), -1)
    clip = pmin < r
    r = np.where(clip, pmin, r)
    label = np.where(clip, jp, label)
    return d, np.maximum(r, 1e-3), label.astype(np.int64)


def _pad(offsets, normals, forces):
    """CSR contacts → padded N (nb, kmax, 3), F (nb, kmax), column index of each entry."""
    nb = offsets.shape[0] - 1
    counts = np.diff(offsets)
    kmax = int(counts.max()) if nb else 0
    row = np.repeat(np.arange(nb), counts)
    col = np.arange(offsets[-1]) - np.repeat(offsets[:-1], counts)
    N = np.zeros((nb, kmax, 3))
    F = np.zeros((nb, kmax))
    N[row, col] = normals
    F[row, col] = forces
    return N, F, row, col


def _displacements(N, F):
    """x_j = s(f_j) − Σ_{k≠j} G(θ_jk) f_k per padded contact (eq. interactionlaw)."""
    kmax = F.shape[1]
    c = np.einsum("bji,bki->bjk", N, N)
    off = ~np.eye(kmax, dtype=bool)[None]
    with np.errstate(divide="ignore", invalid="ignore"):   # G(1) = ∞, masked below
        G = np.where(off & (F[:, None, :] > 0), green_cos(np.minimum(c, 1.0)), 0.0)
    return s_law(F) - np.einsum("bjk,bk->bj", G, F)


def _shapes_chunk(dirs, N, F, n_az, samples, refine, snap_angle):
    H = 1.0 + _displacements(N, F)
    rim, gmax, bound, e1, e2 = _rim_tables(N, F, H, n_az, samples, refine)
    d, r, label = _surface(dirs, N, F, H, rim, bound, e1, e2, snap_angle)
    return d, r, label, H - 1.0, np.minimum(gmax.min(axis=-1, initial=0.0), 0.0)


# ---------------------------------------------------------------------------
# Python API
# ---------------------------------------------------------------------------

def rim_angles(normals, forces, azimuths: int = AZIMUTHS_FINE) -> tuple[np.ndarray, np.ndarray]:
    """Rim of each contact disk of one bubble: (θ_rim (k, azimuths) rad, g_max (k, azimuths)).

    θ_rim[j, a] is where contact j's plane ends along the meridian at azimuth 2πa/azimuths
    (see the module docstring; ≈ √(f_j/2π) for small forces); g_max the largest height of
    the free surface above the plane on that meridian (units R; ≥ 0: it crosses the plane,
    < 0: it falls short by |g_max|). Unloaded contacts give 0.
    """
    n, f = _check_contacts(normals, forces)
    N, F = n[None], f[None]
    H = 1.0 + _displacements(N, F)
    rim, gmax, _, _, _ = _rim_tables(N, F, H, int(azimuths))
    return rim[0], gmax[0]


@dataclass
class BubbleShape:
    """Mesh of one deformed bubble.

    ``points`` (V,3) in scene length units, ``faces`` (F,3) triangles, ``label`` (V,):
    contact index whose plane the vertex lies on, or −1 (free surface); ``x`` (k,) the
    contact displacements used (units R); ``rim_mismatch`` (k,) the most negative height
    of the free surface above each plane at its rim (0 where it crosses; units R).
    """

    points: np.ndarray
    faces: np.ndarray
    label: np.ndarray
    center: np.ndarray
    radius: float
    normals: np.ndarray
    forces: np.ndarray
    x: np.ndarray
    rim_mismatch: np.ndarray

    def contact_faces(self, j: int) -> np.ndarray:
        """Indices of faces whose three vertices lie on contact plane j."""
        lab = self.label[self.faces]
        return np.flatnonzero(np.all(lab == j, axis=1))

    @property
    def volume(self) -> float:
        """Enclosed volume of the mesh, scene length unit cubed (≈ 4πR³/3)."""
        return mesh_volume(self.points, self.faces)


def mesh_volume(points, faces) -> float:
    """Enclosed volume (length unit³) of a closed, outward-oriented triangle mesh.

    By the divergence theorem: Σ over the faces of a·(b × c)/6.
    """
    p = np.asarray(points, dtype=np.float64)
    t = np.asarray(faces)
    a, b, c = p[t[:, 0]], p[t[:, 1]], p[t[:, 2]]
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


def mesh_centroid(points, faces) -> np.ndarray:
    """(3,) volume centroid of a closed triangle mesh, in the unit of its points."""
    p = np.asarray(points, dtype=np.float64)
    t = np.asarray(faces)
    a, b, c = p[t[:, 0]], p[t[:, 1]], p[t[:, 2]]
    v = np.einsum("ij,ij->i", a, np.cross(b, c)) / 6.0
    return (v[:, None] * (a + b + c) / 4.0).sum(axis=0) / v.sum()


def _check_contacts(normals, forces):
    n = np.asarray(normals, dtype=np.float64).reshape(-1, 3)
    f = np.asarray(forces, dtype=np.float64).ravel()
    if n.shape[0] != f.shape[0]:
        raise InputError(f"normals: {n.shape[0]} contact directions but forces has {f.shape[0]} "
                         f"values; one force per direction is required")
    if not (np.all(np.isfinite(n)) and np.all(np.isfinite(f))):
        raise InputError("normals and forces must be finite")
    if np.any(f < 0):
        raise InputError(f"forces must be ≥ 0 (γR), got min {f.min():.3g}")
    norm = np.linalg.norm(n, axis=1)
    if np.any(norm == 0):
        raise InputError("normals: a contact direction is the zero vector")
    return np.ascontiguousarray(n / norm[:, None]), np.ascontiguousarray(f)


def bubble_shape(normals, forces, radius: float = 1.0, center=(0.0, 0.0, 0.0), *,
                 level: int = 4, azimuths: int | None = None, snap: float = 0.35) -> BubbleShape:
    """Morse-Witten shape of one bubble as a closed triangle mesh: a :class:`BubbleShape`.

    Parameters
    ----------
    normals : (k, 3) directions from the centroid to the contacts (normalised here).
    forces : (k,) contact forces f in units of γR of this bubble (0: released contact).
    radius : volume-equivalent radius R (scene length unit); center: centroid.
    level : icosphere subdivisions (default 4: 2562 vertices).
    azimuths : meridians per contact on which the rim is found (default by level:
        12 up to level 1, 16 at 2, 24 at 3, 48 from 4).
    snap : vertices within ``snap`` × mesh edge angle of a rim are moved onto it (0: off).
    """
    n, f = _check_contacts(normals, forces)
    if not (radius > 0 and math.isfinite(radius)):
        raise InputError(f"radius must be positive and finite, got {radius}")
    sh = scene_shapes([center], [radius], [0, n.shape[0]], n, f, level=level,
                      azimuths=azimuths, snap=snap)
    return BubbleShape(sh.points, sh.faces, sh.label, np.asarray(center, dtype=np.float64),
                       float(radius), n, f, sh.x, sh.rim_mismatch)


@dataclass
class SceneShapes:
    """Deformed meshes of many bubbles merged into one vertex/face array.

    ``points`` (N·V, 3), ``faces`` (N·F, 3), ``bubble`` (N·V,) owner of each vertex,
    ``label`` (N·V,) global contact-entry index whose plane the vertex lies on (or −1),
    ``x`` (m,) per contact entry (units of the owner's R), ``rim_mismatch`` (m,).
    """

    points: np.ndarray
    faces: np.ndarray
    bubble: np.ndarray
    label: np.ndarray
    x: np.ndarray
    rim_mismatch: np.ndarray
    verts_per_bubble: int


#: Elements of the largest temporary (bubbles × k × azimuths × samples × k) per chunk:
#: bounds memory to a few tens of MB while keeping numpy's per-call overhead small.
_CHUNK_WORK = 3_000_000


def scene_shapes(centers, radii, offsets, normals, forces, *, level: int = 3,
                 azimuths: int | None = None, snap: float = 0.35) -> SceneShapes:
    """:func:`bubble_shape` for every bubble (vectorised over bubbles), merged.

    Returns a :class:`SceneShapes` (points in the scene length unit).

    Contacts of bubble b are rows offsets[b]:offsets[b+1] of ``normals`` (directions from
    b's centroid) and ``forces`` (f in units of γR_b).
    """
    centers = np.asarray(centers, dtype=np.float64).reshape(-1, 3)
    radii = np.asarray(radii, dtype=np.float64).ravel()
    offsets = np.ascontiguousarray(offsets, dtype=np.int64)
    nb = centers.shape[0]
    if radii.shape[0] != nb or offsets.shape[0] != nb + 1:
        raise InputError(f"centers ({nb}), radii ({radii.shape[0]}) and offsets "
                         f"({offsets.shape[0]} = bubbles + 1 expected) disagree")
    if azimuths is None:
        azimuths = AZIMUTHS.get(level, AZIMUTHS_FINE) if isinstance(level, int) else AZIMUTHS_FINE
    if not (isinstance(azimuths, (int, np.integer)) and azimuths >= 4):
        raise InputError(f"azimuths must be an integer ≥ 4, got {azimuths!r}")
    if not 0.0 <= snap < 0.5:
        raise InputError(f"snap must be in [0, 0.5) (fraction of a mesh edge), got {snap}")
    m = int(offsets[-1])
    n, f = _check_contacts(normals, forces) if m else (np.zeros((0, 3)), np.zeros(0))
    dirs, faces = icosphere(level)
    V = dirs.shape[0]
    N, F, row, col = _pad(offsets, n, f)
    kmax = F.shape[1]
    out_d = np.empty((nb, V, 3))
    out_r = np.ones((nb, V))
    lab = np.full((nb, V), -1, dtype=np.int64)
    X = np.zeros((nb, kmax))
    M = np.zeros((nb, kmax))
    samples = _SAMPLES_COARSE if level <= 3 else _SAMPLES_FINE
    per = max(1, kmax) * (V + int(azimuths) * samples) * max(1, kmax)
    step = max(1, _CHUNK_WORK // per)
    snap_angle = snap * _edge_angle(level)
    for lo in range(0, nb, step):
        sl = slice(lo, min(nb, lo + step))
        d, r, lb, x, mm = _shapes_chunk(dirs, N[sl], F[sl], int(azimuths), samples,
                                        _REFINE.get(level, _REFINE_FINE), snap_angle)
        out_d[sl], out_r[sl], lab[sl], X[sl], M[sl] = d, r, lb, x, mm
    pts = centers[:, None, :] + radii[:, None, None] * out_r[:, :, None] * out_d
    glob = np.where(lab >= 0, lab + offsets[:-1, None], -1)
    all_faces = (faces[None, :, :] + (np.arange(nb) * V)[:, None, None]).reshape(-1, 3)
    return SceneShapes(pts.reshape(-1, 3), all_faces, np.repeat(np.arange(nb), V),
                       glob.ravel(), X[row, col], M[row, col], V)
