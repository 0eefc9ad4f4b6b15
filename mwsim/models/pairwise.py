r"""Pairwise (two-body) contact laws: each contact on its own, no coupling.

Every law is written for one contact of centre distance d (bubble–bubble: centre to
centre; bubble–wall: centre to wall plane) and rest length σ (R_a + R_b; wall: R_a),
with the dimensionless overlap x = d/σ − 1 (paper eq. overlap). Dimensional quantities
use γ = 1: forces F in units of γR0, energies U in γR0², F = −dU/dd.

Laws (``LAW_IDS``):

* ``two-body`` — Lacasse et al. (1996) / Mason et al. (1997), paper eq. masonlaw::

      f(x) = κ(z) α(z) [(1+x)^(−3) − 1]^(α(z)−1) / (1+x)^4   for x < 0, else 0,

  f = F/(γR̄), R̄ = σ/2 for a bubble pair (R̄ = R for equal bubbles) and R̄ = R_a for a
  wall (the wall acts as a mirror bubble). Energy U = (κ σ R̄ / 3) [(1+x)^(−3) − 1]^α.
  κ(z), α(z) from Lacasse's Table 1 (``LACASSE``): z = 6 (sc) κ = 0.78, α = 2.2 — the
  value the paper quotes for its own two-body curves (the table's sc entries span
  0.78–0.79; we keep the paper's so our two-body predictions are the paper's);
  z = 8 (bcc) κ = 1.01, α = 2.3; z = 12 (fcc) κ = 2.07, α = 2.5.
* ``harmonic`` — U = (k/2)(1 − d/σ)², F = (k/σ)(1 − d/σ) for d < σ (k in γR0², default 1).
* ``hertz`` — U = (2k/5)(1 − d/σ)^(5/2), F = (k/σ)(1 − d/σ)^(3/2) for d < σ.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from mwsim.errors import InputError

#: Lacasse et al. (1996) Table 1 (κ = 12π C), keyed by coordination number z.
LACASSE = {6: (0.78, 2.2), 8: (1.01, 2.3), 12: (2.07, 2.5)}

TWO_BODY = 0
HARMONIC = 1
HERTZ = 2
LAW_IDS = {"two-body": TWO_BODY, "harmonic": HARMONIC, "hertz": HERTZ}


@njit(cache=True)
def pair_law(law, p0, p1, d, sigma, rbar):
    """(F, U, dF/dd) of one contact. law: TWO_BODY (p0 = κ, p1 = α) or HARMONIC/HERTZ (p0 = k).

    F ≥ 0 is the repulsive force magnitude (γ = 1), U the energy, dF/dd ≤ 0 the stiffness.
    Zero for d ≥ σ.
    """
    if d >= sigma:
        return 0.0, 0.0, 0.0
    if law == TWO_BODY:
        kappa = p0
        alpha = p1
        y = d / sigma                      # 1 + x
        iy = 1.0 / y                       # integer powers of y by products, one exp·log for
        iy4 = (iy * iy) * (iy * iy)        # the two non-integer ones: y^−3, y^−4, y^−5, y^−8
        # P = y^−3 − 1 = (1 − y)(1 + y + y²) y^−3, without the cancellation near contact
        P = ((sigma - d) / sigma) * (1.0 + y + y * y) * (iy4 * y)
        if P > 0.0:
            Pa1 = math.exp((alpha - 1.0) * math.log(P))
        else:
            Pa1 = 0.0 if alpha > 1.0 else P ** (alpha - 1.0)
        f = kappa * alpha * Pa1 * iy4
        F = rbar * f
        U = kappa * sigma * rbar / 3.0 * Pa1 * P
        # df/dy = κα[(α−1) P^(α−2) (−3 y^−4) y^−4 − 4 P^(α−1) y^−5]
        if P > 0.0:
            dfdy = kappa * alpha * ((alpha - 1.0) * (Pa1 / P) * (-3.0) * (iy4 * iy4)
                                    - 4.0 * Pa1 * (iy4 * iy))
        else:
            dfdy = 0.0
        return F, U, rbar * dfdy / sigma
    k = p0
    u = 1.0 - d / sigma
    if law == HARMONIC:
        return k / sigma * u, 0.5 * k * u * u, -k / (sigma * sigma)
    # HERTZ
    su = math.sqrt(u)
    return k / sigma * u * su, 0.4 * k * u * u * su, -1.5 * k / (sigma * sigma) * su


@njit(cache=True)
def pair_law_many(law, p0, p1, d, sigma, rbar, F, U, dF):
    """Vectorised :func:`pair_law` over arrays (outputs written in place)."""
    for c in range(d.shape[0]):
        F[c], U[c], dF[c] = pair_law(law, p0, p1, d[c], sigma[c], rbar[c])


@dataclass(frozen=True)
class PairwiseLaw:
    """A pairwise contact law selected by name, with its parameters.

    ``name``: "two-body", "harmonic" or "hertz". ``z``: coordination number for the
    Lacasse table (two-body only; 6, 8 or 12). ``k``: stiffness in γR0² (harmonic, hertz).
    """

    name: str
    z: int = 6
    k: float = 1.0

    def __post_init__(self):
        if self.name not in LAW_IDS:
            raise InputError(f"unknown pairwise law {self.name!r}; allowed: {sorted(LAW_IDS)}")
        if self.name == "two-body" and self.z not in LACASSE:
            raise InputError(f"two-body law: coordination number z = {self.z} is not in "
                             f"Lacasse's table; allowed: {sorted(LACASSE)}")
        if not (self.k > 0 and math.isfinite(self.k)):
            raise InputError(f"pairwise stiffness k must be positive and finite, got {self.k}")

    @property
    def law_id(self) -> int:
        return LAW_IDS[self.name]

    @property
    def params(self) -> tuple[float, float]:
        if self.name == "two-body":
            return LACASSE[self.z]
        return (self.k, 0.0)

    def evaluate(self, d, sigma, rbar=None):
        """(F, U, dF/dd) arrays for centre distances d and rest lengths σ (γ = 1).

        ``rbar`` is the force scale R̄ of the two-body law (default σ/2, a bubble pair).
        """
        d = np.ascontiguousarray(d, dtype=np.float64).ravel()
        sigma = np.ascontiguousarray(np.broadcast_to(sigma, d.shape), dtype=np.float64)
        rbar = 0.5 * sigma if rbar is None else np.ascontiguousarray(
            np.broadcast_to(rbar, d.shape), dtype=np.float64)
        F = np.empty_like(d)
        U = np.empty_like(d)
        dF = np.empty_like(d)
        p0, p1 = self.params
        pair_law_many(self.law_id, p0, p1, d, sigma, rbar, F, U, dF)
        return F, U, dF


def _lacasse(z):
    if z not in LACASSE:
        raise InputError(f"two-body law: coordination number z = {z!r} is not in Lacasse's "
                         f"table; allowed: {sorted(LACASSE)}")
    return LACASSE[z]


def two_body_force(x, z: int = 6):
    """Dimensionless Lacasse force f(x) = κα[(1+x)^−3 − 1]^(α−1)/(1+x)^4 (x < 0), eq. masonlaw."""
    kappa, alpha = _lacasse(z)
    x = np.asarray(x, dtype=np.float64)
    y = 1.0 + np.minimum(x, 0.0)
    P = y ** -3 - 1.0
    return np.where(x < 0, kappa * alpha * P ** (alpha - 1.0) / y ** 4, 0.0)


def two_body_overlap(f, z: int = 6):
    """Inverse of :func:`two_body_force`: the overlap x ≤ 0 carrying force f ≥ 0."""
    from scipy.optimize import brentq

    _lacasse(z)

    def one(fi):
        if fi < 0:
            raise InputError(f"force must be ≥ 0, got {fi}")
        if fi == 0:
            return 0.0
        return brentq(lambda x: float(two_body_force(x, z)) - fi, -0.999, 0.0, xtol=1e-15, rtol=1e-15)

    return np.vectorize(one, otypes=[float])(np.asarray(f, dtype=np.float64))
