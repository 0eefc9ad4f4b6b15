r"""Equal-force lattice laws of the Morse-Witten model for sc, bcc and fcc bubble crystals.

In a crystal of equal bubbles (radius R) every contact carries the same force f (units γR)
by symmetry, and eq. interactionlaw reduces to one equation per lattice::

    x(f) = s(f) − f Σ_{j≠i} G(θ_ij),        s(f) = (f/4π) ln(f/Λ),  Λ = 8π e^(−5/6),

the sum running over the other z − 1 contact directions seen from contact i (the same for
every i by symmetry). Nearest neighbours sit at d = 2R(1 + x) (flat films halfway).

Lattice geometry (cubic cell of edge a, n bubbles per cell, nearest-neighbour distance d):
sc n = 1, z = 6, d = a; bcc n = 2, z = 8, d = a√3/2; fcc n = 4, z = 12, d = a/√2. Gas
fraction φ = n (4π/3) R³ / a³.

Osmotic pressure by the virial (docs/trajectories.md), Π = Σ_c F_c d_c / (3V) =
(n/a³) z F d / 6 in γ/R (F = γR f).

Turning point: dx/df = s'(f) − Σ_j G = 0 at f_t = Λ exp(4π ΣG − 1) (the uniform mode);
∇²Φ = s'(f) I − G loses negative definiteness when s'(f) reaches the smallest eigenvalue
μ_min of G: f_valid = Λ exp(4π μ_min − 1) ≤ f_t (the uniform mode has μ = ΣG). For fcc
f_t ≈ 0.5607 (docs/engine.md).
"""

from __future__ import annotations

import math

import numpy as np

from mwsim.errors import InputError, ModelValidityError

PI = math.pi
LAMBDA = 8.0 * PI * math.exp(-5.0 / 6.0)

#: lattice → (bubbles per cubic cell, coordination z, d/a, basis in units of a)
LATTICES = {
    "sc": (1, 6, 1.0, np.array([[0.0, 0.0, 0.0]])),
    "bcc": (2, 8, math.sqrt(3.0) / 2.0, np.array([[0.0, 0.0, 0.0], [0.5, 0.5, 0.5]])),
    "fcc": (4, 12, 1.0 / math.sqrt(2.0), np.array([[0.0, 0.0, 0.0], [0.5, 0.5, 0.0],
                                                   [0.5, 0.0, 0.5], [0.0, 0.5, 0.5]])),
}


def _check(lattice: str):
    if lattice not in LATTICES:
        raise InputError(f"lattice {lattice!r} not known; allowed: {', '.join(LATTICES)}")
    return LATTICES[lattice]


def coordination(lattice: str) -> int:
    """Number of nearest neighbours z (6, 8, 12) of ``lattice`` ("sc", "bcc", "fcc")."""
    return _check(lattice)[1]


def neighbour_directions(lattice: str) -> np.ndarray:
    """(z, 3) unit vectors toward the nearest neighbours."""
    _check(lattice)
    if lattice == "sc":
        v = np.vstack([np.eye(3), -np.eye(3)])
    elif lattice == "bcc":
        v = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], float)
    else:
        v = []
        for a in range(3):
            for b in range(a + 1, 3):
                for sa in (-1, 1):
                    for sb in (-1, 1):
                        e = np.zeros(3)
                        e[a], e[b] = sa, sb
                        v.append(e)
        v = np.array(v)
    return v / np.linalg.norm(v, axis=1)[:, None]


def green_matrix(lattice: str) -> np.ndarray:
    """(z, z) matrix of G(θ_ij) between the contact directions (zero diagonal, dimensionless)."""
    from mwsim.models.morse_witten import green_matrix as gm
    return gm(neighbour_directions(lattice))


def green_sum(lattice: str) -> float:
    """Σ_{j≠i} G(θ_ij), the same for every contact i."""
    return float(green_matrix(lattice)[0].sum())


def displacement(f, lattice: str):
    """x(f) = s(f) − f ΣG (eq. interactionlaw with equal forces); units of R."""
    f = np.asarray(f, dtype=np.float64)
    if np.any(f < 0):
        raise InputError(f"forces must be ≥ 0, got min {f.min()}")
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(f > 0, f / (4 * PI) * np.log(np.where(f > 0, f, 1.0) / LAMBDA), 0.0)
    out = s - f * green_sum(lattice)
    return float(out) if out.ndim == 0 else out


def turning_force(lattice: str) -> float:
    """Turning force f_t (γR) with dx/df = 0 (uniform mode): Λ exp(4π ΣG − 1)."""
    return LAMBDA * math.exp(4 * PI * green_sum(lattice) - 1.0)


def validity_limit(lattice: str) -> float:
    """Force (γR) where ∇²Φ = s'(f) I − G stops being negative definite.

    f_valid = Λ exp(4π μ_min(G) − 1), μ_min the smallest eigenvalue of G.
    """
    lam = float(np.linalg.eigvalsh(green_matrix(lattice)).min())
    return LAMBDA * math.exp(4 * PI * lam - 1.0)


def force(x, lattice: str) -> float:
    """Equal contact force f (γR) on the loading branch with x(f) = x (x ≤ 0, in R).

    ModelValidityError when x is below the turning point x(f_t): no solution exists.
    """
    from scipy.optimize import brentq

    x = float(x)
    if x >= 0:
        return 0.0
    ft = turning_force(lattice)
    xmin = displacement(ft, lattice)
    if x < xmin:
        raise ModelValidityError(f"{lattice}: x = {x:.6g} is below the turning point "
                                 f"x(f_t = {ft:.4g}) = {xmin:.6g}: no equal-force solution")
    return brentq(lambda f: displacement(f, lattice) - x, 1e-300, ft, xtol=1e-16, rtol=1e-15)


def gas_fraction(x, lattice: str) -> float:
    """Gas fraction φ = n (4π/3) R³ / a³ (dimensionless) with a = 2R(1 + x)/(d/a)."""
    n, _, dfac, _ = _check(lattice)
    a = 2.0 * (1.0 + float(x)) / dfac
    return n * 4.0 * PI / 3.0 / a ** 3


def x_from_gas_fraction(phi, lattice: str) -> float:
    """Inverse of :func:`gas_fraction`: x = (d/2R) − 1 at gas fraction φ."""
    n, _, dfac, _ = _check(lattice)
    phi = float(phi)
    if not 0 < phi < 1:
        raise InputError(f"gas fraction must lie in (0, 1), got {phi}")
    a = (n * 4.0 * PI / 3.0 / phi) ** (1.0 / 3.0)
    return a * dfac / 2.0 - 1.0


def cell_edge(phi, lattice: str, radius: float = 1.0) -> float:
    """Cubic cell edge a at gas fraction φ (units of the radius)."""
    n = _check(lattice)[0]
    return radius * (n * 4.0 * PI / 3.0 / float(phi)) ** (1.0 / 3.0)


def pressure(f, x, lattice: str) -> float:
    """Virial osmotic pressure Π = (n/a³) z F d / 6 (units γ/R) at force f and overlap x."""
    n, z, dfac, _ = _check(lattice)
    d = 2.0 * (1.0 + float(x))
    a = d / dfac
    return n / a ** 3 * z * float(f) * d / 6.0


def positions(lattice: str, cells, a: float) -> np.ndarray:
    """(N, 3) centres of a cells[0]×cells[1]×cells[2] block of cubic cells of edge a.

    N = n cells[0] cells[1] cells[2]; positions in the unit of ``a``.
    """
    basis = _check(lattice)[3]
    cells = tuple(int(c) for c in np.broadcast_to(cells, (3,)))
    if min(cells) < 1:
        raise InputError(f"cells must be ≥ 1 along each axis, got {cells}")
    grid = np.array([[i, j, k] for i in range(cells[0]) for j in range(cells[1])
                     for k in range(cells[2])], float)
    return ((grid[:, None, :] + basis[None, :, :]) * a).reshape(-1, 3)
