r"""The extended Morse-Witten law for one bubble: finite contact disks, the self-term to order
f³ (docs/mw-extended.md derives it).

Units: lengths in units of the bubble radius R, forces in γR, energies in γR².

Morse-Witten (eqs. interactionlaw, green) treats every contact as a point force outside
its local logarithmic term. A contact of force f presses a flat disk of angular radius
a = √(f/2π) (Laplace pressure 2γ/R times the disk area πa²R² carries F). The law here
keeps MW's structure, the gradient x = ∇Φ(f) of a concave potential per bubble, and adds
the terms of the next orders in f:

* **Coupling over finite disks.** The interaction energy of two uniformly loaded disks is
  the Green's function averaged over both. For disks small against the distance between
  them, the mean of a function over a disk of radius a is its centre value plus
  (a²/8) Δ_S of it, so G(θ_ij) becomes

      Ḡ_ij = G(θ_ij) + (f_i + f_j) D(θ_ij),      D(θ) = Δ_S G(θ) / (16π),

  and since (Δ_S + 2) G = (1 + 3 cos θ)/(4π) away from θ = 0 (the constraints of fixed
  volume and centroid remove the l = 0 and l = 1 modes of the point force),

      D(θ) = [−2 G(θ) + (1 + 3 cos θ)/(4π)] / (16π).

  No constant is fitted: D follows from G.
* **The self-term to order f³.** s(f) is MW's matched local term; its next orders are
  s₂(f) = −(f²/16π²) [3 ln(f/8π) + 27/4] and s₃(f) = (f³/64π³) [11 ln(f/8π) + 43/2].
  They are fixed by the exact solution of the symmetric case, a bubble between two plates
  (a constant-mean-curvature profile meeting each plate tangentially,
  :mod:`mwsim.models.mw_extended_plates`), whose expansion is

      x = (f/4π) ln(f/8π) − (f²/16π²) [3 ln(f/8π) + 4] + (f³/64π³) [11 ln(f/8π) + 43/2]
          + O(f⁴ ln² f),

  less the disk coupling of the two plates, −3 f² D(π) = 11 f²/(64π²). The coupling's
  own order f³ (the a⁴ term of the disk mean) is not included: at that order the plate
  fixes the sum of self-term and coupling, and it is given to the self-term.

The potential (Castigliano: x_i = ∂Φ/∂f_i also when the disks grow with the forces)::

    Φ(f) = Σ_i [φ(f_i) + φ₂(f_i) + φ₃(f_i)] − ½ Σ_{i≠j} f_i f_j [G_ij + (f_i + f_j) D_ij],
    φ₂(f) = −(f³/16π²) [ln(f/8π) + 23/12],      φ₃(f) = (f⁴/256π³) [11 ln(f/8π) + 75/4],
    x_i = s(f_i) + s₂(f_i) + s₃(f_i) − Σ_{j≠i} [G_ij f_j + D_ij (2 f_i f_j + f_j²)],
    ∇²Φ_ii = s'(f_i) + s₂'(f_i) + s₃'(f_i) − 2 Σ_{j≠i} D_ij f_j,
    ∇²Φ_ij = −G_ij − 2 D_ij (f_i + f_j),
    s₂'(f) = −(f/16π²) [6 ln(f/8π) + 33/2],     s₃'(f) = (f²/64π³) [33 ln(f/8π) + 151/2].

|x − x_MW| = O(f² |ln f|) as f → 0: the law reduces to MW for small forces.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, vectorize

from mwsim.errors import InputError
from mwsim.models.morse_witten import (LAMBDA, PI, _as_normals, check_contact_angles, green_cos,
                                       s_prime)

#: 16π², the denominator of the order-f² terms
SIXTEEN_PI2 = 16.0 * PI * PI
#: 64π³, the denominator of the order-f³ terms
SIXTYFOUR_PI3 = 64.0 * PI ** 3
#: 8π, the scale of the logarithm of the plate solution
EIGHT_PI = 8.0 * PI
#: Nominal upper bound of the extended law's validity (f = F/γR): up to it the plate
#: solution, which fixes the self-term, is matched to within 1.2 % in force
#: (docs/mw-extended.md)
F_VALID_EXT = 1.0


@vectorize(cache=True)
def disk_coupling_cos(c):
    """D = [−2 G + (1 + 3c)/(4π)]/(16π) as a function of c = cos θ: the change of the
    coupling per unit force of either disk, Δ_S G/(16π) (dimensionless per γR)."""
    return (-2.0 * green_cos(c) + (1.0 + 3.0 * c) / (4.0 * PI)) / (4.0 * PI * 4.0)


@vectorize(cache=True)
def s2(f):
    """Self-term of order f²: s₂(f) = −(f²/16π²) [3 ln(f/8π) + 27/4] (f in γR, s₂ in R)."""
    if f <= 0.0:
        return 0.0
    return -f * f * (3.0 * math.log(f / EIGHT_PI) + 6.75) / SIXTEEN_PI2


@vectorize(cache=True)
def s2_prime(f):
    """ds₂/df = −(f/16π²) [6 ln(f/8π) + 33/2] (1/γ); 0 at f = 0."""
    if f <= 0.0:
        return 0.0
    return -f * (6.0 * math.log(f / EIGHT_PI) + 16.5) / SIXTEEN_PI2


@vectorize(cache=True)
def phi2(f):
    """φ₂(f) = −(f³/16π²) [ln(f/8π) + 23/12], the antiderivative of s₂ (γR²)."""
    if f <= 0.0:
        return 0.0
    return -f * f * f * (math.log(f / EIGHT_PI) + 23.0 / 12.0) / SIXTEEN_PI2


@vectorize(cache=True)
def s3(f):
    """Self-term of order f³: s₃(f) = (f³/64π³) [11 ln(f/8π) + 43/2] (f in γR, s₃ in R)."""
    if f <= 0.0:
        return 0.0
    return f * f * f * (11.0 * math.log(f / EIGHT_PI) + 21.5) / SIXTYFOUR_PI3


@vectorize(cache=True)
def s3_prime(f):
    """ds₃/df = (f²/64π³) [33 ln(f/8π) + 151/2] (1/γ); 0 at f = 0."""
    if f <= 0.0:
        return 0.0
    return f * f * (33.0 * math.log(f / EIGHT_PI) + 75.5) / SIXTYFOUR_PI3


@vectorize(cache=True)
def phi3(f):
    """φ₃(f) = (f⁴/256π³) [11 ln(f/8π) + 75/4], the antiderivative of s₃ (γR²)."""
    if f <= 0.0:
        return 0.0
    return f ** 4 * (11.0 * math.log(f / EIGHT_PI) + 18.75) / (4.0 * SIXTYFOUR_PI3)


@njit(cache=True)
def self_terms(f):
    """(s + s₂ + s₃, its derivative, φ + φ₂ + φ₃) of the extended self-term at f > 0
    (units R, 1/γ, γR²): :func:`self_terms_of_log` with L = ln(f/Λ)."""
    return self_terms_of_log(f, math.log(f / LAMBDA))


@njit(cache=True, inline="always")
def self_terms_of_log(f, L):
    """(s + s₂ + s₃, its derivative, φ + φ₂ + φ₃) of the extended self-term at f > 0
    (units R, 1/γ, γR²), from L = ln(f/Λ) and ln(f/8π) = L − 5/6."""
    l8 = L - 5.0 / 6.0
    s0 = f * L / (4.0 * PI)
    ds0 = (L + 1.0) / (4.0 * PI)
    p0 = f * f * (3.0 * L - 1.5) / (24.0 * PI)
    s_2 = -f * f * (3.0 * l8 + 6.75) / SIXTEEN_PI2
    ds_2 = -f * (6.0 * l8 + 16.5) / SIXTEEN_PI2
    p_2 = -f * f * f * (l8 + 23.0 / 12.0) / SIXTEEN_PI2
    f3 = f * f * f / SIXTYFOUR_PI3
    s_3 = f3 * (11.0 * l8 + 21.5)
    ds_3 = f * f * (33.0 * l8 + 75.5) / SIXTYFOUR_PI3
    p_3 = f * f3 * (11.0 * l8 + 18.75) / 4.0
    return s0 + s_2 + s_3, ds0 + ds_2 + ds_3, p0 + p_2 + p_3


@njit(cache=True)
def coupling_matrices(normals):
    """(G, D) k×k between unit contact directions ``normals`` (k, 3): G_ij = G(θ_ij)
    (eq. green) and D_ij = D(θ_ij) (:func:`disk_coupling_cos`); zero diagonals."""
    k = normals.shape[0]
    Gm = np.zeros((k, k))
    Dm = np.zeros((k, k))
    for i in range(k):
        for j in range(i + 1, k):
            c = normals[i, 0] * normals[j, 0] + normals[i, 1] * normals[j, 1] + normals[i, 2] * normals[j, 2]
            g = green_cos(c)
            d = disk_coupling_cos(c)
            Gm[i, j] = g
            Gm[j, i] = g
            Dm[i, j] = d
            Dm[j, i] = d
    return Gm, Dm


@njit(cache=True)
def packed_terms(f, L, k, GD, s, x, xo, H, ho):
    """Φ(f) of one bubble with k contacts (γR², returned), x = ∇Φ (R, into x[xo:xo + k])
    and ∇²Φ (1/γ; −1e300 on the diagonal of an unloaded contact, where s' = −∞) packed: its
    upper triangle row by row from H[ho], entry (i, j ≥ i) at ho + i k − i(i − 1)/2 +
    j − i. The couplings of the pairs i < j are interleaved and packed row by row from
    GD[s]: G_ij, D_ij, G_i,j+1, … (:func:`pack_couplings`); L[i] = ln(f_i/Λ) where
    f_i > 0 (unread elsewhere). One pass over the pairs, each giving both rows."""
    tot = 0.0
    for i in range(k):
        if f[i] > 0.0:
            si, dsi, pi_ = self_terms_of_log(f[i], L[i])
        else:
            si, dsi, pi_ = 0.0, -1e300, 0.0
        tot += pi_
        x[xo + i] = si
        H[ho + i * k - (i * (i - 1)) // 2] = dsi
    pos = s
    for i in range(k):
        fi = f[i]
        xi = 0.0
        hii = 0.0
        row = ho + i * k - (i * (i - 1)) // 2
        for j in range(i + 1, k):
            fj = f[j]
            g = GD[pos]
            d = GD[pos + 1]
            pos += 2
            ff = fi * fj
            H[row + j - i] = -g - 2.0 * d * (fi + fj)
            xi += g * fj + d * (2.0 * ff + fj * fj)
            x[xo + j] -= g * fi + d * (2.0 * ff + fi * fi)
            hii += d * fj
            H[ho + j * k - (j * (j - 1)) // 2] -= 2.0 * d * fi
            tot -= ff * (g + (fi + fj) * d)
        x[xo + i] -= xi
        H[row] -= 2.0 * hii
    return tot


@njit(cache=True)
def pack_couplings(Gm, Dm):
    """G_ij and D_ij of the pairs i < j of k × k coupling matrices, interleaved and packed
    row by row (the layout of :func:`packed_terms`)."""
    k = Gm.shape[0]
    GD = np.empty(k * (k - 1))
    pos = 0
    for i in range(k):
        for j in range(i + 1, k):
            GD[pos] = Gm[i, j]
            GD[pos + 1] = Dm[i, j]
            pos += 2
    return GD


@njit(cache=True)
def bubble_terms(f, Gm, Dm, x, H):
    """Φ(f) of one bubble (γR², returned), x = ∇Φ (R, into ``x``) and ∇²Φ (1/γ, into
    ``H``, k × k): :func:`packed_terms` on the couplings Gm, Dm (k × k)."""
    k = f.shape[0]
    Hp = np.empty(k * (k + 1) // 2)
    L = np.zeros(k)
    for i in range(k):
        if f[i] > 0.0:
            L[i] = math.log(f[i] / LAMBDA)
    tot = packed_terms(f, L, k, pack_couplings(Gm, Dm), 0, x, 0, Hp, 0)
    pos = 0
    for i in range(k):
        for j in range(i, k):
            H[i, j] = Hp[pos]
            H[j, i] = Hp[pos]
            pos += 1
    return tot


# ---------------------------------------------------------------------------
# Python API for one bubble
# ---------------------------------------------------------------------------

def _normals(normals) -> np.ndarray:
    """(k, 3) unit contact directions, contiguous for the kernels (MW's checks)."""
    return np.ascontiguousarray(_as_normals(normals))


def _terms(normals, f):
    n = _normals(normals)
    check_contact_angles(n)
    f = np.ascontiguousarray(np.asarray(f, dtype=np.float64).ravel())
    if f.shape[0] != n.shape[0]:
        raise InputError(f"{n.shape[0]} contact directions but {f.shape[0]} forces")
    Gm, Dm = coupling_matrices(n)
    x = np.empty(f.shape[0])
    H = np.empty((f.shape[0], f.shape[0]))
    pot = bubble_terms(f, Gm, Dm, x, H)
    return pot, x, H


def potential(normals, f) -> float:
    """Φ(f) of one bubble (γR²), f in γR."""
    return float(_terms(normals, f)[0])


def displacements(normals, f) -> np.ndarray:
    """x = ∇Φ(f): the displacement of every contact plane (R), f in γR."""
    return _terms(normals, f)[1]


def hessian(normals, f) -> np.ndarray:
    """∇²Φ(f) of one bubble (1/γ), f in γR."""
    return _terms(normals, f)[2]


def is_negative_definite(normals, f) -> bool:
    """True when ∇²Φ on the loaded contacts (f_i > 0) is negative definite."""
    f = np.asarray(f, dtype=np.float64).ravel()
    H = hessian(normals, f)
    on = f > 0.0
    if not on.any():
        return True
    return bool(np.linalg.eigvalsh(H[np.ix_(on, on)]).max() < 0.0)


def free_surface(normals, f, directions) -> np.ndarray:
    """r(n)/R = 1 − Σ_j f_j [G(θ_j) + f_j D(θ_j)] in each direction: the MW free surface
    (docs/green-function.md) with each force spread over its contact disk. Valid away from
    the contacts only."""
    d = _normals(directions)
    f = np.asarray(f, dtype=np.float64).ravel()
    if f.size == 0:
        return np.ones(d.shape[0])
    n = _normals(normals)
    c = np.clip(d @ n.T, -1.0, 1.0)
    return 1.0 - ((green_cos(c) + f[None, :] * disk_coupling_cos(c)) * f[None, :]).sum(axis=1)


#: a bound on the outward bulge per unit force of the free surface: −[G(θ) + f D(θ)] is
#: largest at f = 0, |G_MIN| = 0.0468 (θ ≈ 75°), and decreases with f; the bound of
#: Morse-Witten (mwsim.models.mw_law.BULGE_PER_FORCE) covers it
BULGE_PER_FORCE = 0.0475


def solve_bubble(normals, x, f0=None, *, tol: float = 1e-12, maxiter: int = 100) -> np.ndarray:
    """Forces f ≥ 0 (γR) of one bubble whose contact planes sit at R(1 + x_i): the
    maximiser of Φ(f) − f·x (projected Newton with an Armijo search; a contact whose plane
    lies beyond the free surface is released). Raises ModelValidityError where ∇²Φ is not
    negative definite at the solution, ConvergenceError when the budget runs out."""
    from mwsim.errors import ConvergenceError, ModelValidityError

    n = _normals(normals)
    check_contact_angles(n)
    x = np.asarray(x, dtype=np.float64).ravel()
    k = n.shape[0]
    if x.shape[0] != k:
        raise InputError(f"{k} contact directions but {x.shape[0]} displacements")
    Gm, Dm = coupling_matrices(n)
    f = np.full(k, 1e-3) if f0 is None else np.maximum(np.asarray(f0, dtype=np.float64), 1e-12)
    xs = np.empty(k)
    H = np.empty((k, k))

    def psi(ft):
        return bubble_terms(np.ascontiguousarray(ft), Gm, Dm, xs, H) - ft @ x

    scale = tol * max(float(np.abs(x).max()), 1e-300)
    f_prev = f
    for _ in range(maxiter):
        val = psi(f)
        g = xs - x
        free = (f > 0.0) | (g > 0.0)
        pg = np.where(f > 0.0, g, np.maximum(g, 0.0))
        stalled = _ > 0 and np.array_equal(f, f_prev)
        if np.abs(pg).max() < scale or (stalled and np.abs(pg).max() < 1e3 * scale):
            on = f > 0.0
            if on.any() and np.linalg.eigvalsh(H[np.ix_(on, on)]).max() >= 0.0:
                raise ModelValidityError("∇²Φ is not negative definite at the solution: the "
                                         "extended Morse-Witten law has no solution here")
            return f
        Hf = H[np.ix_(free, free)].copy()
        np.fill_diagonal(Hf, np.maximum(np.diag(Hf), -1e12))
        lam = np.linalg.eigvalsh(Hf).max()
        if lam >= 0.0:
            Hf -= (lam + 1e-3) * np.eye(Hf.shape[0])
        d = np.zeros(k)
        d[free] = np.linalg.solve(-Hf, g[free])
        t = 1.0
        for _ls in range(60):
            ft = np.maximum(f + t * d, 0.0)
            val_t = psi(ft)
            if val_t >= val + 1e-4 * g @ (ft - f):
                break
            if t == 1.0 and val_t >= val - 1e-15 * (1.0 + abs(val)):
                # near the maximum Φ − f·x changes below its round-off: a full Newton
                # step that halves the projected gradient is taken as it is
                g_t = xs - x
                if np.abs(np.where(ft > 0.0, g_t, np.maximum(g_t, 0.0))).max() <= 0.5 * np.abs(pg).max():
                    break
            t *= 0.5
        f_prev = f
        f = ft
    raise ConvergenceError(f"extended Morse-Witten bubble solve did not converge in {maxiter} "
                           f"iterations")


# ---------------------------------------------------------------------------
# the edge of definiteness, for stacks of bubbles
# ---------------------------------------------------------------------------

#: the load searched for the loss of definiteness: the largest contact force (γR) of a
#: bubble scaled up to it. With equal forces ∇²Φ stays negative definite up to f ≈ 3.4
#: (plates), 4.2 (cube and bcc) and 4.9 (fcc), far past the law's range F_VALID_EXT.
EDGE_SEARCH_F = 20.0
#: the smallest load searched, the largest contact force (γR) of a bubble scaled down to
#: it: there the logarithm of the self-term dominates and ∇²Φ is negative definite
#: (contacts closer than MIN_CONTACT_ANGLE_DEG apart are refused before)
EDGE_SEARCH_F_MIN = 1e-3
#: points of the geometric scan for the first crossing on each side of the present load,
#: and the iterations of the regula falsi (Illinois) on λ_max(ln τ) that refine it
EDGE_SCAN_POINTS = 8
EDGE_REFINE_STEPS = 30
#: the refinement stops once the bracket on ln τ is this narrow
EDGE_LN_TOL = 1e-11


def hessian_stack(f, directions) -> np.ndarray:
    """∇²Φ (1/γ) of a stack of bubbles with k loaded contacts each: f (nb, k) > 0 (γR),
    directions (nb, k, 3) unit vectors. The same matrix as :func:`hessian`, in numpy:
    ∇²Φ_ii = (s + s₂ + s₃)'(f_i) − 2 Σ_{j≠i} D_ij f_j, ∇²Φ_ij = −G_ij − 2 D_ij (f_i + f_j)
    (docs/mw-extended.md, "The law")."""
    f = np.asarray(f, dtype=np.float64)
    Gm, Dm = _coupling_stack(directions)
    return _hessian_from(f, Gm, Dm)


def _coupling_stack(directions):
    """(G, D) (nb, k, k) of a stack of bubbles' unit directions, zero diagonals."""
    n = np.asarray(directions, dtype=np.float64)
    k = n.shape[1]
    off = ~np.eye(k, dtype=bool)
    c = np.where(off, np.clip(np.einsum("bid,bjd->bij", n, n), -1.0, 1.0), 0.0)
    return np.where(off, green_cos(c), 0.0), np.where(off, disk_coupling_cos(c), 0.0)


def _hessian_from(f, Gm, Dm):
    """∇²Φ of :func:`hessian_stack` from the forces and the stack's coupling matrices."""
    k = f.shape[1]
    H = -Gm - 2.0 * Dm * (f[:, :, None] + f[:, None, :])
    idx = np.arange(k)
    H[:, idx, idx] = (s_prime(f) + s2_prime(f) + s3_prime(f)
                      - 2.0 * np.einsum("bij,bj->bi", Dm, f))
    return H


def edge_factors(f, directions) -> np.ndarray:
    """τ* per bubble: the factor by which its forces f (nb, k) > 0 (γR), in their pattern,
    can be scaled before ∇²Φ stops being negative definite: the first loss of
    definiteness above the present load when ∇²Φ(f) is definite, the last one below it
    otherwise (a geometric scan of τ toward max f·τ = EDGE_SEARCH_F, or down toward
    EDGE_SEARCH_F_MIN, then a regula falsi on λ_max(ln τ)). τ* < 1: the bubble is past its
    edge; np.inf: definite up to EDGE_SEARCH_F (its edge lies beyond)."""
    f = np.asarray(f, dtype=np.float64)
    Gm, Dm = _coupling_stack(directions)

    def lam(rows, ln_tau):
        H = _hessian_from(f[rows] * np.exp(ln_tau)[:, None], Gm[rows], Dm[rows])
        return np.linalg.eigvalsh(H)[:, -1]

    nb = f.shape[0]
    fmax = f.max(axis=1)
    everyone = np.arange(nb)
    lam1 = lam(everyone, np.zeros(nb))
    up = lam1 < 0.0
    # scan away from τ = 1: upward for definite bubbles, downward for the others
    end = np.where(up, np.log(EDGE_SEARCH_F / fmax), np.log(EDGE_SEARCH_F_MIN / fmax))
    a, la = np.zeros(nb), lam1.copy()                 # the last point on the start's side
    b, lb = np.full(nb, np.nan), np.full(nb, np.nan)  # the first point past the crossing
    open_ = np.ones(nb, dtype=bool)
    for t in np.linspace(0.0, 1.0, EDGE_SCAN_POINTS + 1)[1:]:
        rows = np.flatnonzero(open_)
        if rows.size == 0:
            break
        x = t * end[rows]
        v = lam(rows, x)
        crossed = (v < 0.0) != up[rows]
        hit, miss = rows[crossed], rows[~crossed]
        b[hit], lb[hit] = x[crossed], v[crossed]
        open_[hit] = False
        a[miss], la[miss] = x[~crossed], v[~crossed]
    tau = np.full(nb, np.inf)
    tau[open_ & ~up] = EDGE_SEARCH_F_MIN / fmax[open_ & ~up]    # not definite down to it
    rows = np.flatnonzero(~open_)
    if rows.size:
        tau[rows] = np.exp(_refine_root(lambda r, x: lam(rows[r], x), a[rows], la[rows],
                                        b[rows], lb[rows]))
    return tau


def _refine_root(lam, a, la, b, lb):
    """The zero of λ between a and b (la, lb of opposite signs) per row, by the Illinois
    variant of the regula falsi (b the newest point; the end kept again has its value
    halved); returns the end of the final bracket on the definite side (λ < 0), so that
    the forces it gives have a solution."""
    a, la, b, lb = a.copy(), la.copy(), b.copy(), lb.copy()
    for _ in range(EDGE_REFINE_STEPS):
        todo = np.flatnonzero(np.abs(b - a) > EDGE_LN_TOL)
        if todo.size == 0:
            break
        A, B, LA, LB = a[todo], b[todo], la[todo], lb[todo]
        x = (A * LB - B * LA) / (LB - LA)
        inside = np.isfinite(x) & ((x - A) * (x - B) < 0.0)
        x = np.where(inside, x, 0.5 * (A + B))
        v = lam(todo, x)
        cross = (v < 0.0) != (LB < 0.0)                # the zero lies between b and x
        a[todo] = np.where(cross, B, A)
        la[todo] = np.where(cross, LB, 0.5 * LA)
        b[todo], lb[todo] = x, v
    return np.where(la < 0.0, a, b)


def definiteness_margins(f, directions) -> np.ndarray:
    """1 − 1/τ* per bubble (:func:`edge_factors`): 0 on the loss of definiteness of ∇²Φ,
    negative past it, the fraction of the load to spare before it otherwise (as MW's
    margin, mwsim.engine.validity); 1 − max f/EDGE_SEARCH_F, a lower bound, for a bubble
    definite over the whole search."""
    f = np.asarray(f, dtype=np.float64)
    tau = edge_factors(f, directions)
    tau = np.where(np.isfinite(tau), tau, EDGE_SEARCH_F / f.max(axis=1))
    return 1.0 - 1.0 / tau


def edge_forces(f, directions) -> np.ndarray:
    """The forces τ* f (γR) of one bubble (f (k,), directions (k, 3)) scaled to its loss of
    definiteness: the largest load of this pattern with a solution."""
    f = np.asarray(f, dtype=np.float64)
    tau = edge_factors(f[None], np.reshape(directions, (1, -1, 3)))[0]
    return f * tau
