"""Validity of a result: contacts above the bound of the law's range (f = 1 by default).

f = F/(γR_b) is the dimensionless force seen by each side of a contact (bubble a and, for
a bubble pair, bubble b); a contact counts once if either side exceeds the bound. The
Morse-Witten law's expected range is f < 1 (paper, after eq. XBF4); each law states its
own bound (``ContactLaw.validity_bound``) and what exceeding it means. Results above it
are returned with a ValidityWarning; a problem that has no solution at all raises
ModelValidityError in the law's solve instead.

Every report carries ``margin`` = 1 − f_max / bound: positive while every contact lies
inside the law's range, 0 on its edge, negative outside (1 without contacts).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from mwsim.errors import ValidityWarning
from mwsim.models.morse_witten import F_VALID


@dataclass
class ValidityReport:
    """n_above: contacts with f > bound on either side; worst: largest f (0 without
    contacts); worst_contact: its index in the result's contact table (−1 if none);
    bound: the bound used (the law's, F_VALID = 1 for Morse-Witten)."""

    n_above: int
    worst: float
    worst_contact: int
    bound: float = F_VALID

    @property
    def ok(self) -> bool:
        """True when no contact exceeds the bound."""
        return self.n_above == 0

    @property
    def margin(self) -> float:
        """1 − f_max / bound: > 0 inside the law's range, < 0 outside (dimensionless)."""
        return 1.0 - self.worst / self.bound

    def to_dict(self) -> dict:
        """JSON-able form: max_force, contacts_above_1 (above the bound), bound, margin."""
        return {"max_force": float(self.worst), "contacts_above_1": int(self.n_above),
                "bound": float(self.bound), "margin": float(self.margin)}

    def __str__(self) -> str:
        if self.ok:
            return f"valid: all contacts below f = {self.bound:g} (largest {self.worst:.4g})"
        return (f"{self.n_above} contact(s) above f = {self.bound:g}, worst f = "
                f"{self.worst:.4g} (contact {self.worst_contact})")


def check_validity(forces, radius_a, radius_b=None, *, bound: float = F_VALID,
                   warn: bool = True, where: str = "result", law=None) -> ValidityReport:
    """ValidityReport for contact forces F (γR0) with the radii of each side.

    ``radius_b`` may hold NaN or be None for wall contacts (only side a counts). The warning
    says what the bound means for ``law`` (a ContactLaw: ``validity_meaning()``; default
    the Morse-Witten law's own range).
    """
    F = np.asarray(forces, dtype=np.float64)
    fa = F / np.asarray(radius_a, dtype=np.float64)
    if radius_b is None:
        f = fa
    else:
        rb = np.asarray(radius_b, dtype=np.float64)
        fb = np.where(np.isfinite(rb) & (rb > 0), F / np.where(rb > 0, rb, 1.0), 0.0)
        f = np.maximum(fa, fb)
    if f.size == 0:
        return ValidityReport(0, 0.0, -1, bound)
    worst_c = int(np.argmax(f))
    rep = ValidityReport(int(np.count_nonzero(f > bound)), float(f[worst_c]), worst_c, bound)
    if warn and not rep.ok:
        why = (f"the Morse-Witten law is meant for f < {bound:g}" if law is None
               else law.validity_meaning())
        warnings.warn(f"{where}: {rep}; {why}", ValidityWarning, stacklevel=3)
    return rep
