"""Validity of a result: contacts outside the range of the law that produced them.

f = F/(γR_b) is the dimensionless force seen by each side of a contact (bubble a and, for
a bubble pair, bubble b); a contact counts once if either side exceeds the bound. The
Morse-Witten law's expected range is f < 1 (paper, after eq. XBF4); each law states its
own bound (``ContactLaw.validity_bound``) and what exceeding it means. A law whose force
depends on the overlap alone (the pairwise laws, docs/models.md "Validity") also bounds
the overlap ξ = 1 − d/σ = −x of each contact (eq. overlap): a contact counts when it is
past either bound. Results outside are returned with a ValidityWarning; a problem that
has no solution at all raises ModelValidityError in the law's solve instead.

Every report carries ``margin`` = 1 − max(f_max/bound, ξ_max/ξ_bound) (the overlap term
only where the law bounds the overlap): positive while every contact lies inside the
law's range, 0 on its edge, negative outside (1 without contacts).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from mwsim.errors import ValidityWarning
from mwsim.models.morse_witten import F_VALID


@dataclass
class ValidityReport:
    """n_above: contacts past the law's range (f > bound on either side, or ξ > overlap_bound);
    worst: largest f (0 without contacts); worst_contact: index, in the result's contact
    table, of the contact furthest outside (relative to its bound; −1 if none); bound: the
    force bound used (the law's, F_VALID = 1 for Morse-Witten); max_overlap: largest
    overlap ξ = 1 − d/σ (None for laws that do not bound it); overlap_bound: ξ bound
    (None likewise)."""

    n_above: int
    worst: float
    worst_contact: int
    bound: float = F_VALID
    max_overlap: float | None = None
    overlap_bound: float | None = None

    @property
    def ok(self) -> bool:
        """True when no contact lies outside the law's range."""
        return self.n_above == 0

    @property
    def margin(self) -> float:
        """1 − max(f_max/bound, ξ_max/ξ_bound): > 0 inside the law's range, < 0 outside."""
        used = self.worst / self.bound
        if self.overlap_bound is not None and self.max_overlap is not None:
            used = max(used, self.max_overlap / self.overlap_bound)
        return 1.0 - used

    def to_dict(self) -> dict:
        """JSON-able form: max_force, contacts_above_1 (contacts outside the law's range),
        bound, margin, max_overlap and overlap_bound (null where the law has no overlap
        bound)."""
        return {"max_force": float(self.worst), "contacts_above_1": int(self.n_above),
                "bound": float(self.bound), "margin": float(self.margin),
                "max_overlap": _float_or_none(self.max_overlap),
                "overlap_bound": _float_or_none(self.overlap_bound)}

    def __str__(self) -> str:
        overlap = ("" if self.overlap_bound is None else
                   f" and overlap ξ = {self.overlap_bound:.3g}")
        if self.ok:
            largest = f"largest {self.worst:.4g}" + (
                "" if self.overlap_bound is None else f", ξ {self.max_overlap:.3g}")
            return f"valid: all contacts below f = {self.bound:g}{overlap} ({largest})"
        worst_xi = ("" if self.overlap_bound is None else
                    f", worst ξ = {self.max_overlap:.3g}")
        return (f"{self.n_above} contact(s) above f = {self.bound:g}{overlap}, worst f = "
                f"{self.worst:.4g}{worst_xi} (contact {self.worst_contact})")


def _float_or_none(v):
    return None if v is None else float(v)


def side_forces(forces, radius_a, radius_b=None) -> np.ndarray:
    """max(F/R_a, F/R_b) per contact (f on its more loaded side; walls: side a only)."""
    F = np.asarray(forces, dtype=np.float64)
    fa = F / np.asarray(radius_a, dtype=np.float64)
    if radius_b is None:
        return fa
    rb = np.asarray(radius_b, dtype=np.float64)
    fb = np.where(np.isfinite(rb) & (rb > 0), F / np.where(rb > 0, rb, 1.0), 0.0)
    return np.maximum(fa, fb)


def check_validity(forces, radius_a, radius_b=None, *, bound: float = F_VALID,
                   warn: bool = True, where: str = "result", law=None, overlaps=None,
                   overlap_bound: float | None = None) -> ValidityReport:
    """ValidityReport for contact forces F (γR0) with the radii of each side.

    ``radius_b`` may hold NaN or be None for wall contacts (only side a counts).
    ``overlaps`` (ξ = 1 − d/σ per contact) with ``overlap_bound``: the overlap check of
    laws that bound it. The warning says what the bounds mean for ``law`` (a ContactLaw:
    ``validity_meaning()``; default the Morse-Witten law's own range).
    """
    f = side_forces(forces, radius_a, radius_b)
    if f.size == 0:
        return ValidityReport(0, 0.0, -1, bound, None if overlap_bound is None else 0.0,
                              overlap_bound)
    used = f / bound
    outside = f > bound
    xi_max = None
    if overlap_bound is not None:
        xi = np.asarray(overlaps, dtype=np.float64)
        xi_max = float(xi.max())
        used = np.maximum(used, xi / overlap_bound)
        outside |= xi > overlap_bound
    worst_c = int(np.argmax(used))
    rep = ValidityReport(int(np.count_nonzero(outside)), float(f.max()), worst_c, bound,
                         xi_max, overlap_bound)
    if warn and not rep.ok:
        why = (f"the Morse-Witten law is meant for f < {bound:g}" if law is None
               else law.validity_meaning())
        warnings.warn(f"{where}: {rep}; {why}", ValidityWarning, stacklevel=3)
    return rep
