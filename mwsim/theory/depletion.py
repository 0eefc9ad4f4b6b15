r"""Paper Appendix B: the depletion attraction between two bubbles in a micellar solution.

The micelles are treated as a hard-sphere fluid of volume fraction φ and size r. Between
two bubbles of radius R whose surfaces are h apart, the Derjaguin approximation gives
(Appendix B, eq. B1 of docs/appendix-b.md; the paper's equations carry no labels)::

    F_D(h) = π (R + r) [P_mic (h − r) − 2 σ_∞],                                   (B1)
    P_mic  = (kT/r³) (6/π) φ (1 + φ + φ² − φ³)/(1 − φ)³,                           (B2)
    σ_∞    = −(kT/r²) (9/(2π)) φ² (1 + φ)/(1 − φ)³,                                (B3)

P_mic the osmotic pressure of the micelles (the Carnahan-Starling pressure of hard spheres
of diameter r: number density 6φ/(π r³)) and σ_∞ the excess surface free energy of that
fluid at a flat wall. F_D > 0 is a repulsion, F_D < 0 an attraction. Eq. B1 holds while no
micelle fits into the gap, 0 ≤ h ≤ r; its strongest value is the attraction at contact,
F_D(0) = −π (R + r) (P_mic r + 2 σ_∞).

Inputs are SI (m, K, N/m); forces come in N and in units of γR0 with R0 = R, the force
unit of the contact laws. To leading order in φ and r/R,
|F_D(0)|/(γR) ≈ 6 φ kT/(γ r²): independent of the bubble size.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from mwsim.errors import InputError

#: Boltzmann constant k_B (J/K), exact in the SI since 2019.
BOLTZMANN = 1.380649e-23


def _check_positive(name: str, value: float) -> float:
    value = float(value)
    if not (math.isfinite(value) and value > 0.0):
        raise InputError(f"{name} must be a finite number > 0, got {value:g}")
    return value


def _check_fraction(phi: float) -> float:
    phi = float(phi)
    if not (math.isfinite(phi) and 0.0 <= phi < 1.0):
        raise InputError(f"micelle volume fraction φ must lie in [0, 1), got {phi:g}")
    return phi


def micelle_pressure(phi: float, r: float, temperature: float) -> float:
    """Osmotic pressure P_mic of the micelles (Pa), eq. B2.

    phi: micelle volume fraction; r: micelle size (m); temperature: T (K).
    """
    phi = _check_fraction(phi)
    r = _check_positive("micelle radius r", r)
    kT = BOLTZMANN * _check_positive("temperature T", temperature)
    return kT / r**3 * (6.0 / math.pi) * phi * (1.0 + phi + phi**2 - phi**3) / (1.0 - phi)**3


def surface_free_energy(phi: float, r: float, temperature: float) -> float:
    """Excess surface free energy σ_∞ of the micelle fluid at a wall (N/m), eq. B3; ≤ 0."""
    phi = _check_fraction(phi)
    r = _check_positive("micelle radius r", r)
    kT = BOLTZMANN * _check_positive("temperature T", temperature)
    return -kT / r**2 * (9.0 / (2.0 * math.pi)) * phi**2 * (1.0 + phi) / (1.0 - phi)**3


def depletion_force(h: float, radius: float, r: float, phi: float, temperature: float) -> float:
    """Derjaguin depletion force F_D(h) between two bubbles of radius *radius* (N), eq. B1.

    h: surface separation (m), 0 ≤ h ≤ r; radius: bubble radius R (m); r: micelle size (m);
    phi: micelle volume fraction; temperature: T (K). Negative: attraction.
    """
    radius = _check_positive("bubble radius R", radius)
    r = _check_positive("micelle radius r", r)
    h = float(h)
    if not (math.isfinite(h) and 0.0 <= h <= r):
        raise InputError(f"separation h must lie in [0, r] = [0, {r:g}] m (eq. B1 holds while "
                         f"no micelle fits into the gap), got {h:g}")
    p_mic = micelle_pressure(phi, r, temperature)
    sigma = surface_free_energy(phi, r, temperature)
    return math.pi * (radius + r) * (p_mic * (h - r) - 2.0 * sigma)


@dataclass(frozen=True)
class DepletionEstimate:
    """The Appendix B estimate at contact (h = 0) for one solution and bubble size.

    Attributes: ``force_N`` F_D(0) (N, negative: attraction); ``force_reduced``
    |F_D(0)|/(γR0) (the scale of the contact forces f); ``micelle_pressure_Pa`` P_mic
    (Pa, eq. B2); ``surface_free_energy_N_per_m`` σ_∞ (N/m, eq. B3); and the inputs
    ``micelle_radius_m``, ``micelle_fraction``, ``temperature_K``, ``gamma_N_per_m``,
    ``radius_m``.
    """

    force_N: float
    force_reduced: float
    micelle_pressure_Pa: float
    surface_free_energy_N_per_m: float
    micelle_radius_m: float
    micelle_fraction: float
    temperature_K: float
    gamma_N_per_m: float
    radius_m: float

    def as_dict(self) -> dict:
        """JSON-ready dict of the fields."""
        return dict(self.__dict__)


def depletion_at_contact(r: float, phi: float, temperature: float, gamma: float,
                         radius: float) -> DepletionEstimate:
    """F_D(0), eq. B1 at h = 0, in N and in γR0 (R0 = *radius*).

    r: micelle size (m); phi: volume fraction; temperature: T (K); gamma: surface tension
    γ (N/m); radius: bubble radius R (m).
    """
    gamma = _check_positive("surface tension γ", gamma)
    force = depletion_force(0.0, radius, r, phi, temperature)
    return DepletionEstimate(
        force_N=force, force_reduced=abs(force) / (gamma * float(radius)),
        micelle_pressure_Pa=micelle_pressure(phi, r, temperature),
        surface_free_energy_N_per_m=surface_free_energy(phi, r, temperature),
        micelle_radius_m=float(r), micelle_fraction=float(phi),
        temperature_K=float(temperature), gamma_N_per_m=gamma, radius_m=float(radius))


def min_contact_force(force_reduced: float, tolerance: float = 0.01) -> float:
    """The smallest contact force f (γR0) against which a depletion force of
    *force_reduced* (γR0) stays below the relative *tolerance*: f = f_D / tolerance."""
    tolerance = _check_positive("tolerance", tolerance)
    return float(force_reduced) / tolerance
