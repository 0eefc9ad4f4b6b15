r"""The Morse-Witten (MW) many-body contact law for one bubble, and many bubbles.

Units: lengths in units of the bubble radius R, forces in γR, energies in γR².
All equation labels refer to Ginot et al., "Juggling bubbles in square capillaries";
see docs/theory.md.

Interaction law (eq. ``interactionlaw``), for contacts i = 1..k of one bubble with
unit directions n_i and forces f_i ≥ 0::

    x_i = s(f_i) − Σ_{j≠i} G(θ_ij) f_j,
    s(f) = f/(24π) [5 + 6 ln(f/8π)] = (f/4π) ln(f/Λ),   Λ = 8π e^(−5/6),
    G(θ) = −1/(4π) [1/2 + (4/3) cos θ + cos θ ln sin²(θ/2)]           (eq. green)

It is the gradient x = ∇Φ(f) of the concave potential::

    φ(f) = f² [1 + 3 ln(f/8π)] / (24π)      (φ' = s)
    Φ(f) = Σ_i φ(f_i) − ½ Σ_{i≠j} G(θ_ij) f_i f_j

with Hessian ∇²Φ = diag(s'(f_i)) − G, negative definite while the model is valid.
Given targets x, the forces maximise Ψ(f) = Φ(f) − f·x over f ≥ 0; the maximum is the
deformation energy E(x) = Φ(f*) − f*·x with dE/dx_i = −f_i (Legendre transform).

Everything hot is a numba kernel (``cache=True``; docs/numba-cache.md says how its
on-disk cache is kept in step with the sources). The Cholesky factorisation of the
per-bubble blocks is :mod:`mwsim.models.linalg`'s, shared with the engine's inner solve.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
from numba import njit, prange, vectorize

from mwsim.errors import (ContactGeometryError, ConvergenceError, InputError, ModelValidityError,
                          ValidityWarning)
from mwsim.models.linalg import cholesky_in_place, cholesky_solve, next_shift

PI = math.pi
#: Λ = 8π e^(−5/6): s(f) = (f/4π) ln(f/Λ) (paper, Appendix A).
LAMBDA = 8.0 * PI * math.exp(-5.0 / 6.0)
#: Force at which s(f) turns (s'(f) = 0): f = Λ/e. A single contact cannot be
#: loaded past it; the MW law is only meant for f < 1.
F_TURN = LAMBDA / math.e
#: Smallest angle allowed between two contact directions of one bubble, degrees.
#: G(θ) diverges as θ → 0; at 15° |G| equals |s'(f)| at f ≈ 0.5, so two contacts
#: closer than this lose negative definiteness of ∇²Φ already inside the nominal
#: validity range f < 1. Closer pairs are an error (ContactGeometryError), never
#: silently clamped.
MIN_CONTACT_ANGLE_DEG = 15.0
#: Nominal upper bound of the law's validity: forces above it are reported.
F_VALID = 1.0

#: Force f (units γR of the bubble) past which a solve declares a runaway, no bounded
#: maximiser near the loading branch: 50 F_TURN, far beyond the turning point.
F_RUNAWAY = 50.0 * F_TURN

# status codes of the solves (one bubble here, all contacts in mwsim.engine.inner)
#: converged, and ∇²Φ is negative definite on the loaded contacts
OK = 0
#: the iteration budget ran out
MAXITER = 1
#: ∇²Φ is not negative definite on the loaded contacts at the solution: no solution
#: within the model
NOT_DEFINITE = 2
#: forces past F_RUNAWAY: no bounded maximiser, no solution within the model
RUNAWAY = 3


# ---------------------------------------------------------------------------
# scalar laws (ufuncs: work on scalars and arrays, callable from other kernels)
# ---------------------------------------------------------------------------

@vectorize(cache=True)
def s(f):
    """Self term s(f) = f/(24π) [5 + 6 ln(f/8π)] of eq. interactionlaw (f in γR, s in R);
    s(0) = 0."""
    if f <= 0.0:
        return 0.0
    return f / (4.0 * PI) * math.log(f / LAMBDA)


@vectorize(cache=True)
def s_prime(f):
    """ds/df = [ln(f/Λ) + 1]/(4π) (f in γR, s' in 1/γ); −∞ at f = 0 (contacts are
    infinitely soft at onset)."""
    if f <= 0.0:
        return -math.inf
    return (math.log(f / LAMBDA) + 1.0) / (4.0 * PI)


@vectorize(cache=True)
def phi(f):
    """φ(f) = f² [1 + 3 ln(f/8π)] / (24π), the antiderivative of s with φ(0) = 0 (f in γR,
    φ in γR²)."""
    if f <= 0.0:
        return 0.0
    return f * f * (1.0 + 3.0 * math.log(f / (8.0 * PI))) / (24.0 * PI)


@njit(cache=True)
def s_terms(f):
    """(s(f), s'(f), φ(f)) for f > 0 (γR; units R, 1/γ, γR²) with one logarithm: with
    L = ln(f/Λ),
    s = f L/(4π), s' = (L + 1)/(4π) and, since ln(f/8π) = L − 5/6 (Λ = 8π e^(−5/6)),
    φ = f² (3L − 3/2)/(24π). The inner solve needs all three at every entry of every
    evaluation; three calls cost three logarithms."""
    return s_terms_of_log(f, math.log(f / LAMBDA))


@njit(cache=True, inline="always")
def s_terms_of_log(f, L):
    """:func:`s_terms` from L = ln(f/Λ), computed by the caller (the inner solve takes the
    logarithms of all its entries in one vectorised pass)."""
    return f * L / (4.0 * PI), (L + 1.0) / (4.0 * PI), f * f * (3.0 * L - 1.5) / (24.0 * PI)


@vectorize(cache=True)
def green_cos(c):
    """G as a function of c = cos θ: −1/(4π)[1/2 + 4c/3 + c ln((1 − c)/2)] (eq. green;
    dimensionless, a displacement in R per force in γR).

    Uses sin²(θ/2) = (1 − cos θ)/2. Diverges (+∞) as c → 1.
    """
    if c >= 1.0:
        return math.inf
    if c < -1.0:
        c = -1.0
    return -(0.5 + 4.0 * c / 3.0 + c * math.log(0.5 * (1.0 - c))) / (4.0 * PI)


@njit(cache=True)
def green_dcos(c):
    """dG/d(cos θ) = −(1/4π)[4/3 + ln((1 − c)/2) − c/(1 − c)] (derivative of eq. green;
    c clipped below 1 − 1e-12, where it diverges)."""
    if c > 1.0 - 1e-12:
        c = 1.0 - 1e-12
    if c < -1.0:
        c = -1.0
    return -(4.0 / 3.0 + math.log(0.5 * (1.0 - c)) - c / (1.0 - c)) / (4.0 * math.pi)


def green(theta):
    """Green's function G(θ) of eq. green; θ in radians. G(π/2) = −1/8π, G(π) = 5/24π."""
    return green_cos(np.cos(theta))


@njit(cache=True)
def s_inverse(t):
    """Force f ∈ [0, Λ/e] (γR) on the loading branch with s(f) = t (t ≤ 0, in R).

    t ≥ 0 gives 0 (no load); t below the minimum s(Λ/e) = −Λ/(4πe) gives Λ/e
    (the turning point: no solution on the branch). Safeguarded Newton in ln f.
    """
    if t >= 0.0:
        return 0.0
    smin = -LAMBDA / (4.0 * PI * math.e)
    if t <= smin:
        return F_TURN
    # bracket in f: s is decreasing on (0, F_TURN)
    lo = 0.0
    hi = F_TURN
    # asymptotic start: f ≈ 4π t / ln(−4π t/Λ) for small |t| (two steps of the
    # fixed point f = 4π t / ln(f/Λ))
    f = 4.0 * PI * (-t)
    f = 4.0 * PI * t / math.log(f / LAMBDA) if f < LAMBDA else 0.5 * F_TURN
    if not (lo < f < hi):
        f = 0.5 * F_TURN
    for _ in range(200):
        val = s(f) - t
        if val > 0.0:
            lo = f
        else:
            hi = f
        d = s_prime(f)
        fn = f - val / d if d < 0.0 else 0.5 * (lo + hi)
        if not (lo < fn < hi):
            fn = 0.5 * (lo + hi)
        if abs(fn - f) <= 1e-16 * f:
            return fn
        f = fn
    return f


# ---------------------------------------------------------------------------
# one bubble: Green's matrix, Φ, ∇Φ, ∇²Φ
# ---------------------------------------------------------------------------

@njit(cache=True)
def green_matrix(normals):
    """k×k matrix G_ij = G(θ_ij) (eq. green, dimensionless) between unit contact
    directions ``normals`` (k, 3); zero diagonal."""
    k = normals.shape[0]
    Gm = np.zeros((k, k))
    for i in range(k):
        for j in range(i + 1, k):
            c = normals[i, 0] * normals[j, 0] + normals[i, 1] * normals[j, 1] + normals[i, 2] * normals[j, 2]
            g = green_cos(c)
            Gm[i, j] = g
            Gm[j, i] = g
    return Gm


@njit(cache=True)
def closest_pair(normals):
    """(i, j, angle) of the two most nearly parallel directions; angle in radians."""
    k = normals.shape[0]
    best = -2.0
    bi = -1
    bj = -1
    for i in range(k):
        for j in range(i + 1, k):
            c = normals[i, 0] * normals[j, 0] + normals[i, 1] * normals[j, 1] + normals[i, 2] * normals[j, 2]
            if c > best:
                best = c
                bi = i
                bj = j
    if bi < 0:
        return -1, -1, PI
    return bi, bj, math.acos(min(1.0, max(-1.0, best)))


@njit(cache=True)
def bubble_potential(f, Gm):
    """Φ(f) = Σ φ(f_i) − ½ Σ_{i≠j} G_ij f_i f_j for one bubble (f in γR, Φ in γR²)."""
    k = f.shape[0]
    tot = 0.0
    for i in range(k):
        tot += phi(f[i])
        for j in range(i + 1, k):
            tot -= Gm[i, j] * f[i] * f[j]
    return tot


@njit(cache=True)
def bubble_displacements(f, Gm):
    """x = ∇Φ(f): x_i = s(f_i) − Σ_{j≠i} G_ij f_j (eq. interactionlaw; f in γR, x in R)."""
    k = f.shape[0]
    x = np.empty(k)
    for i in range(k):
        acc = s(f[i])
        for j in range(k):
            if j != i:
                acc -= Gm[i, j] * f[j]
        x[i] = acc
    return x


@njit(cache=True)
def bubble_hessian(f, Gm):
    """∇²Φ = diag(s'(f_i)) − G (units 1/γ; entries for f_i = 0 have −∞ on the
    diagonal)."""
    k = f.shape[0]
    H = -Gm.copy()
    for i in range(k):
        H[i, i] = s_prime(f[i])
    return H


@njit(cache=True)
def _cholesky_neg(H, idx, n, L):
    """Cholesky of −H restricted to idx[:n], written to L[:n,:n]; False if not SPD
    (:func:`mwsim.models.linalg.cholesky_in_place` of the gathered block)."""
    for a in range(n):
        for b in range(a + 1):
            L[a, b] = -H[idx[a], idx[b]]
    return cholesky_in_place(L, n)


@njit(cache=True)
def is_negative_definite(f, Gm):
    """True when ∇²Φ restricted to loaded contacts (f_i > 0, γR) is negative definite
    (a Cholesky of −∇²Φ, :mod:`mwsim.models.linalg`)."""
    k = f.shape[0]
    idx = np.empty(k, dtype=np.int64)
    n = 0
    for i in range(k):
        if f[i] > 0.0:
            idx[n] = i
            n += 1
    L = np.zeros((max(n, 1), max(n, 1)))
    H = bubble_hessian(f, Gm)
    return _cholesky_neg(H, idx, n, L)


# ---------------------------------------------------------------------------
# one bubble: solve x → f (projected Newton on the concave Ψ = Φ − f·x)
# ---------------------------------------------------------------------------

@njit(cache=True)
def _objective(f, Gm, x):
    tot = bubble_potential(f, Gm)
    for i in range(f.shape[0]):
        tot -= f[i] * x[i]
    return tot


@njit(cache=True)
def projected_gradient_norm(f, g):
    """max_i |P(g)_i| under f ≥ 0: g_i where f_i > 0, max(g_i, 0) at the bound f_i = 0
    (in the units of g: a length for the MW solves)."""
    m = 0.0
    for i in range(f.shape[0]):
        gi = g[i] if f[i] > 0.0 else max(g[i], 0.0)
        if abs(gi) > m:
            m = abs(gi)
    return m


@njit(cache=True)
def solve_bubble_kernel(Gm, x, f, tol, maxiter):
    """Forces f ≥ 0 (γR) of one bubble with x_i = ∇Φ_i(f) (R) on loaded contacts.

    Maximises the concave Ψ(f) = Φ(f) − f·x under f ≥ 0 by projected Newton with an
    Armijo arc search; a contact at f = 0 whose gradient asks for load is started by
    an exact coordinate maximisation (1-D inverse of s). Converged when the projected
    gradient is below ``tol`` times the largest |x_i| (a relative tolerance, so tiny loads
    are resolved as accurately as large ones). ``f`` is the warm start, updated in place.

    Returns (status, iterations): status OK, MAXITER or NOT_DEFINITE (∇²Φ on the loaded
    contacts is not negative definite at the solution: outside the model's validity,
    or no solution exists).
    """
    k = f.shape[0]
    idx = np.empty(k, dtype=np.int64)
    L = np.zeros((k, k))
    g = np.empty(k)
    d = np.zeros(k)
    ft = np.empty(k)
    rhs = np.empty(k)
    sol = np.empty(k)
    xscale = 0.0
    for i in range(k):
        if not (f[i] > 0.0):
            f[i] = 0.0
        xscale = max(xscale, abs(x[i]))
    tol = tol * max(xscale, 1e-300)
    for it in range(maxiter):
        xf = bubble_displacements(f, Gm)
        for i in range(k):
            g[i] = xf[i] - x[i]
        # (re)start contacts that are unloaded but asked for load: exact 1-D maximisation
        started = False
        for i in range(k):
            if f[i] <= 0.0 and g[i] > 0.0:
                f[i] = s_inverse(x[i] - (xf[i] - s(f[i])))
                started = True
        if started:
            xf = bubble_displacements(f, Gm)
            for i in range(k):
                g[i] = xf[i] - x[i]
        pg = projected_gradient_norm(f, g)
        if pg < tol:
            if is_negative_definite(f, Gm):
                return OK, it
            return NOT_DEFINITE, it
        # free set: loaded contacts, or unloaded ones that want load
        n = 0
        for i in range(k):
            if f[i] > 0.0 or g[i] > 0.0:
                idx[n] = i
                n += 1
        H = bubble_hessian(f, Gm)
        # modified Newton: shift −H until positive definite (only far from a solution)
        shift = 0.0
        ok = _cholesky_neg(H, idx, n, L)
        while not ok:
            shift = next_shift(shift)
            for a in range(n):
                H[idx[a], idx[a]] -= shift
            ok = _cholesky_neg(H, idx, n, L)
            if shift > 1e12:
                return NOT_DEFINITE, it
        for a in range(n):
            rhs[a] = g[idx[a]]
        cholesky_solve(L, n, rhs, sol)       # d_F = (−H_FF)^{-1} g_F (ascent)
        for i in range(k):
            d[i] = 0.0
        for a in range(n):
            d[idx[a]] = sol[a]
        psi0 = _objective(f, Gm, x)
        t = 1.0
        accepted = False
        for _ls in range(60):
            for i in range(k):
                v = f[i] + t * d[i]
                ft[i] = v if v > 0.0 else 0.0
            psi = _objective(ft, Gm, x)
            gain = 0.0
            for i in range(k):
                gain += g[i] * (ft[i] - f[i])
            if psi >= psi0 + 1e-4 * gain or psi >= psi0 - 1e-15 * (1.0 + abs(psi0)) and t == 1.0:
                accepted = True
                break
            t *= 0.5
        if not accepted:
            # no ascent is possible in floating point: accept the best point if it is
            # stationary to round-off, otherwise report failure
            if pg < 1e3 * tol:
                if is_negative_definite(f, Gm):
                    return OK, it
                return NOT_DEFINITE, it
            return MAXITER, it
        for i in range(k):
            f[i] = ft[i]
        # runaway past the turning point: no bounded maximiser near the loading branch
        for i in range(k):
            if f[i] > F_RUNAWAY:
                return NOT_DEFINITE, it
    return MAXITER, maxiter


@njit(cache=True, parallel=True)
def solve_bubbles_kernel(offsets, normals, x, f, tol, maxiter, status, iters):
    """Per-bubble solve for many independent bubbles (CSR layout, parallel over bubbles).

    Contacts of bubble b are rows offsets[b]:offsets[b+1] of ``normals``/``x``/``f``
    (x in R, f in γR, in place); ``status``, ``iters`` (nb,) as :func:`solve_bubble_kernel`
    returns them.
    """
    nb = offsets.shape[0] - 1
    for b in prange(nb):
        lo = offsets[b]
        hi = offsets[b + 1]
        if hi == lo:
            status[b] = OK
            iters[b] = 0
            continue
        Gm = green_matrix(normals[lo:hi])
        fb = f[lo:hi].copy()
        st, itn = solve_bubble_kernel(Gm, x[lo:hi], fb, tol, maxiter)
        f[lo:hi] = fb
        status[b] = st
        iters[b] = itn


@njit(cache=True, parallel=True)
def potentials_kernel(offsets, normals, f, out_phi, out_x):
    """Φ_b (γR²) and x = ∇Φ_b (R) for many bubbles (CSR layout, f in γR)."""
    nb = offsets.shape[0] - 1
    for b in prange(nb):
        lo = offsets[b]
        hi = offsets[b + 1]
        if hi == lo:
            out_phi[b] = 0.0
            continue
        Gm = green_matrix(normals[lo:hi])
        fb = f[lo:hi]
        out_phi[b] = bubble_potential(fb, Gm)
        out_x[lo:hi] = bubble_displacements(fb, Gm)


@njit(cache=True)
def free_surface_kernel(normals, f, directions):
    """r(n)/R = 1 − Σ_j G(θ(n, n_j)) f_j (f in γR) for each row of ``directions``."""
    m = directions.shape[0]
    k = normals.shape[0]
    r = np.empty(m)
    for a in range(m):
        acc = 1.0
        for j in range(k):
            if f[j] != 0.0:
                c = (directions[a, 0] * normals[j, 0] + directions[a, 1] * normals[j, 1]
                     + directions[a, 2] * normals[j, 2])
                acc -= green_cos(c) * f[j]
        r[a] = acc
    return r


# ---------------------------------------------------------------------------
# Python API
# ---------------------------------------------------------------------------

def _as_normals(normals) -> np.ndarray:
    n = np.atleast_2d(np.asarray(normals, dtype=np.float64))
    if n.ndim != 2 or n.shape[1] != 3:
        raise InputError(f"contact directions must have shape (k, 3), got {n.shape}")
    norms = np.linalg.norm(n, axis=1)
    if np.any(norms == 0.0) or not np.all(np.isfinite(norms)):
        raise InputError("contact directions must be finite and non-zero")
    return n / norms[:, None]


def check_contact_angles(normals, bubble: int | None = None,
                         min_angle_deg: float = MIN_CONTACT_ANGLE_DEG) -> None:
    """Raise ContactGeometryError when two contact directions are closer than
    ``min_angle_deg`` (degrees)."""
    n = _as_normals(normals)
    if n.shape[0] < 2:
        return
    i, j, ang = closest_pair(n)
    ang_deg = math.degrees(ang)
    if ang_deg < min_angle_deg:
        where = f"bubble {bubble}" if bubble is not None else "the bubble"
        raise ContactGeometryError(
            f"contacts {i} and {j} of {where} are {ang_deg:.3g}° apart; the Morse-Witten "
            f"Green's function diverges as θ → 0 and directions closer than "
            f"{min_angle_deg}° are not allowed (MIN_CONTACT_ANGLE_DEG)",
            bubble=bubble, contacts=(int(i), int(j)), angle_deg=ang_deg)


def potential(normals, f) -> float:
    """Φ(f) of one bubble (γR²; the potential whose gradient is x), f in γR."""
    n = _as_normals(normals)
    return float(bubble_potential(np.asarray(f, dtype=np.float64), green_matrix(n)))


def displacements(normals, f) -> np.ndarray:
    """x_i = s(f_i) − Σ_{j≠i} G(θ_ij) f_j, eq. interactionlaw (x in R, f in γR)."""
    n = _as_normals(normals)
    return bubble_displacements(np.asarray(f, dtype=np.float64), green_matrix(n))


def hessian(normals, f) -> np.ndarray:
    """∇²Φ = diag(s'(f)) − G of one bubble (units 1/γ), f in γR."""
    n = _as_normals(normals)
    return bubble_hessian(np.asarray(f, dtype=np.float64), green_matrix(n))


def deformation_energy(normals, x, f=None) -> float:
    """E(x) = Φ(f*) − f*·x (units γR²), the Legendre transform; dE/dx_i = −f_i."""
    n = _as_normals(normals)
    if f is None:
        f = solve_bubble(n, x).forces
    f = np.asarray(f, dtype=np.float64)
    return float(bubble_potential(f, green_matrix(n)) - f @ np.asarray(x, dtype=np.float64))


def free_surface(normals, f, directions) -> np.ndarray:
    """Free-surface radius r(n)/R = 1 − Σ_j G(θ(n, n_j)) f_j in each direction (f in γR,
    r/R dimensionless).

    Valid away from contacts only: within about √(f_j/2π) of contact j the true surface
    is the flat contact (see mwsim.views for drawing).
    """
    n = _as_normals(normals) if len(np.atleast_1d(f)) else np.zeros((0, 3))
    d = _as_normals(directions)
    return free_surface_kernel(n, np.asarray(f, dtype=np.float64), d)


class BubbleSolution:
    """Result of :func:`solve_bubble`.

    Attributes: ``forces`` (γR), ``x`` reached (R), ``released`` (bool mask of contacts
    at f = 0), ``energy`` E(x) (γR²), ``iterations``, ``max_force``.
    """

    def __init__(self, forces, x, energy, iterations):
        self.forces = forces
        self.x = x
        self.released = forces <= 0.0
        self.energy = energy
        self.iterations = iterations
        self.max_force = float(forces.max()) if forces.size else 0.0

    def __repr__(self):
        return (f"BubbleSolution(forces={np.array2string(self.forces, precision=6)}, "
                f"iterations={self.iterations})")


def _warn_if_above_validity(forces, where: str) -> None:
    if forces.size and forces.max() > F_VALID:
        warnings.warn(
            f"{where}: contact force f = {forces.max():.4g} exceeds the Morse-Witten "
            f"validity bound f < {F_VALID} ({int((forces > F_VALID).sum())} contact(s))",
            ValidityWarning, stacklevel=3)


def solve_bubble(normals, x, f0=None, *, tol: float = 1e-13, maxiter: int = 200,
                 bubble: int | None = None, warn: bool = True) -> BubbleSolution:
    """Contact forces f ≥ 0 of one bubble from contact directions and target displacements.

    Parameters
    ----------
    normals : (k, 3) array
        Directions from the centroid to each contact centre (normalised here).
    x : (k,) array
        Target dimensionless displacements: the contact plane of contact i lies at
        R(1 + x_i) from the centroid.
    f0 : (k,) array, optional
        Warm start.
    tol : float
        Tolerance on the projected gradient, relative to max |x_i| (default 1e-13).

    Notes
    -----
    A contact whose plane lies beyond the free surface (x cannot be reached with f ≥ 0)
    is released (f = 0). Raises ContactGeometryError for directions closer than
    MIN_CONTACT_ANGLE_DEG, ModelValidityError when ∇²Φ is not negative definite at the
    solution (no solution within the model), ConvergenceError when the iteration budget
    runs out; warns (ValidityWarning) when a force exceeds 1.
    """
    n = _as_normals(normals)
    x = np.ascontiguousarray(np.asarray(x, dtype=np.float64).ravel())
    if x.shape[0] != n.shape[0]:
        raise InputError(f"{n.shape[0]} contact directions but {x.shape[0]} displacements")
    if not np.all(np.isfinite(x)):
        raise InputError("contact displacements x must be finite")
    check_contact_angles(n, bubble)
    Gm = green_matrix(n)
    f = np.zeros(n.shape[0]) if f0 is None else np.array(f0, dtype=np.float64).ravel().copy()
    status, its = solve_bubble_kernel(Gm, x, f, tol, maxiter)
    where = f"bubble {bubble}" if bubble is not None else "bubble"
    if status == NOT_DEFINITE:
        loaded = tuple(int(i) for i in np.flatnonzero(f > 0))
        raise ModelValidityError(
            f"{where}: ∇²Φ is not negative definite on contacts {loaded} "
            f"(forces {np.array2string(f[f > 0], precision=4)}): the Morse-Witten law has "
            f"no solution for these displacements", bubble=bubble, contacts=loaded)
    if status == MAXITER:
        raise ConvergenceError(f"{where}: per-bubble solve did not converge in {maxiter} iterations")
    if warn:
        _warn_if_above_validity(f, where)
    energy = float(bubble_potential(f, Gm) - f @ x)
    return BubbleSolution(f, bubble_displacements(f, Gm), energy, int(its))


def solve_bubbles(offsets, normals, x, f0=None, *, tol: float = 1e-13, maxiter: int = 200,
                  warn: bool = True) -> np.ndarray:
    """Vectorised :func:`solve_bubble` over independent bubbles in CSR layout.

    ``offsets`` (nb+1,) int: contacts of bubble b are rows offsets[b]:offsets[b+1]
    of ``normals`` (m, 3) and ``x`` (m,) (in R). Returns the forces (m,) in γR. Errors name
    the bubble.
    """
    offsets = np.ascontiguousarray(offsets, dtype=np.int64)
    n = np.ascontiguousarray(_as_normals(normals))
    x = np.ascontiguousarray(x, dtype=np.float64)
    for b in range(offsets.shape[0] - 1):
        check_contact_angles(n[offsets[b]:offsets[b + 1]], bubble=b)
    f = np.zeros(x.shape[0]) if f0 is None else np.array(f0, dtype=np.float64)
    nb = offsets.shape[0] - 1
    status = np.zeros(nb, dtype=np.int64)
    iters = np.zeros(nb, dtype=np.int64)
    solve_bubbles_kernel(offsets, n, x, f, tol, maxiter, status, iters)
    bad = np.flatnonzero(status == NOT_DEFINITE)
    if bad.size:
        b = int(bad[0])
        lo, hi = offsets[b], offsets[b + 1]
        loaded = tuple(int(i) for i in np.flatnonzero(f[lo:hi] > 0))
        raise ModelValidityError(
            f"bubble {b}: ∇²Φ is not negative definite on its contacts {loaded}: the "
            f"Morse-Witten law has no solution there ({bad.size} bubble(s) affected)",
            bubble=b, contacts=loaded)
    bad = np.flatnonzero(status == MAXITER)
    if bad.size:
        raise ConvergenceError(f"bubble {int(bad[0])}: per-bubble solve did not converge "
                               f"({bad.size} bubble(s))")
    if warn:
        _warn_if_above_validity(f, f"{nb} bubbles")
    return f


def potentials(offsets, normals, f):
    """(Φ_b per bubble in γR², x per contact in R) for many bubbles in CSR layout, f in
    γR."""
    offsets = np.ascontiguousarray(offsets, dtype=np.int64)
    n = np.ascontiguousarray(_as_normals(normals))
    f = np.ascontiguousarray(f, dtype=np.float64)
    out_phi = np.zeros(offsets.shape[0] - 1)
    out_x = np.zeros(f.shape[0])
    potentials_kernel(offsets, n, f, out_phi, out_x)
    return out_phi, out_x
