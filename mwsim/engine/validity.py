"""Validity of a result (issue 3 §6): contacts above the Morse-Witten bound f = 1.

f = F/(γR_b) is the dimensionless force seen by each side of a contact (bubble a and, for
a bubble pair, bubble b); a contact counts once if either side exceeds F_VALID = 1. The
law's expected range is f < 1 (paper, after eq. XBF4). Results above it are returned
with a ValidityWarning; a problem that has no solution at all raises ModelValidityError
in the inner solve instead.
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
    bound: the bound used (F_VALID = 1)."""

    n_above: int
    worst: float
    worst_contact: int
    bound: float = F_VALID

    @property
    def ok(self) -> bool:
        return self.n_above == 0

    def __str__(self) -> str:
        if self.ok:
            return f"valid: all contacts below f = {self.bound:g} (largest {self.worst:.4g})"
        return (f"{self.n_above} contact(s) above f = {self.bound:g}, worst f = "
                f"{self.worst:.4g} (contact {self.worst_contact})")


def check_validity(forces, radius_a, radius_b=None, *, bound: float = F_VALID,
                   warn: bool = True, where: str = "result",
                   model: str = "morse-witten") -> ValidityReport:
    """ValidityReport for contact forces F (γR0) with the radii of each side.

    ``radius_b`` may hold NaN or be None for wall contacts (only side a counts). The warning
    names what the bound means for ``model``: the Morse-Witten law's own validity, or for a
    pairwise law the weak-deformation regime in which bubbles are compared (f < 1).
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
        why = ("the Morse-Witten law is meant for f < {b:g}" if model == "morse-witten" else
               "bubbles are this far outside the weak-deformation regime (f < {b:g}) in which "
               "the Morse-Witten and pairwise pictures are compared")
        warnings.warn(f"{where}: {rep}; {why.format(b=bound)}", ValidityWarning, stacklevel=3)
    return rep
