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

A many-body law whose forces maximise a concave potential (Morse-Witten, docs/energy.md)
has a second, sharper edge: the Hessian ∇²Φ_b = diag(s'(f_i)) − G(θ_ij) of a bubble on
its loaded contacts must stay negative definite, or the bubble has no solution at all
(fcc loses it at f_t ≈ 0.561, far inside f < 1). Since s'(f) = [ln(f/Λ) + 1]/(4π),
scaling a bubble's forces f → τf shifts every eigenvalue of ∇²Φ_b by ln τ/(4π), so the
forces can grow by the factor τ* = exp(−4π λ_max(∇²Φ_b)) before definiteness is lost.
The definiteness margin of a bubble is 1 − 1/τ* = 1 − exp(4π λ_max(∇²Φ_b)): 1 as f → 0,
0 on the loss of definiteness, and for an equal-force lattice 1 − f/f_valid exactly
(f_valid = Λ exp(4π μ_min(G) − 1), mwsim.theory.lattices.validity_limit).
:func:`with_definiteness` adds the worst bubble's margin to a report and warns below
DEFINITE_MARGIN_WARN (docs/morse-witten.md, "The margin to the loss of definiteness").
Another concave law passes its own margins of a stack of bubbles (the extended law: 1 −
1/τ*, its τ* found numerically, mwsim.models.mw_extended.definiteness_margins).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from mwsim.errors import ModelValidityError, ValidityWarning
from mwsim.models.morse_witten import F_VALID, LAMBDA

#: a solved bubble whose forces are within this fraction of the load at which ∇²Φ_b stops
#: being negative definite (definiteness margin below it) is reported with a ValidityWarning
DEFINITE_MARGIN_WARN = 0.1


@dataclass
class ValidityReport:
    """n_above: contacts past the law's range (f > bound on either side, or ξ > overlap_bound);
    worst: largest f (0 without contacts); worst_contact: index, in the result's contact
    table, of the contact furthest outside (relative to its bound; −1 if none); bound: the
    force bound used (the law's, F_VALID = 1 for Morse-Witten); max_overlap: largest
    overlap ξ = 1 − d/σ (None for laws that do not bound it); overlap_bound: ξ bound
    (None likewise); definite_margin: the smallest definiteness margin 1 − exp(4π
    λ_max(∇²Φ_b)) over the bubbles (module docstring; None for laws without ∇²Φ),
    definite_bubble: its bubble (−1 if none), definite_contacts: that bubble's loaded
    contacts, indices in the result's contact table; model_error: the largest estimated
    relative force error of a contact against Surface Evolver (None for a law without an
    error model; :mod:`mwsim.models.model_error`), model_error_uncalibrated: the loaded
    contact sides beyond that model's calibrated range."""

    n_above: int
    worst: float
    worst_contact: int
    bound: float = F_VALID
    max_overlap: float | None = None
    overlap_bound: float | None = None
    definite_margin: float | None = None
    definite_bubble: int = -1
    definite_contacts: tuple = ()
    model_error: float | None = None
    model_error_uncalibrated: int = 0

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

    @property
    def near_loss_of_definiteness(self) -> bool:
        """True when some bubble's definiteness margin is below DEFINITE_MARGIN_WARN."""
        return self.definite_margin is not None and self.definite_margin < DEFINITE_MARGIN_WARN

    def to_dict(self) -> dict:
        """JSON-able form: max_force, contacts_above_1 (contacts outside the law's range),
        bound, margin, max_overlap and overlap_bound (null where the law has no overlap
        bound), definiteness_margin, definiteness_bubble and definiteness_contacts (the
        worst bubble's margin to the loss of definiteness of ∇²Φ_b, null / [] where the
        law has none; the bubble null without loaded contacts), model_error and
        model_error_uncalibrated."""
        named = self.definite_margin is not None and self.definite_bubble >= 0
        return {"max_force": float(self.worst), "contacts_above_1": int(self.n_above),
                "bound": float(self.bound), "margin": float(self.margin),
                "max_overlap": _float_or_none(self.max_overlap),
                "overlap_bound": _float_or_none(self.overlap_bound),
                "definiteness_margin": _float_or_none(self.definite_margin),
                "definiteness_bubble": int(self.definite_bubble) if named else None,
                "definiteness_contacts": [int(c) for c in self.definite_contacts],
                "model_error": _float_or_none(self.model_error),
                "model_error_uncalibrated": int(self.model_error_uncalibrated)}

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


def definiteness_margin(f, directions) -> float:
    """1 − exp(4π λ_max(∇²Φ_b)) of one bubble (dimensionless; module docstring).

    ``f`` (k,) the loaded forces F/R_b (γR_b) and ``directions`` (k, 3) their unit contact
    directions; ∇²Φ_b = diag(s'(f_i)) − G(θ_ij) (eqs. interactionlaw, green). 1 without
    loaded contacts, 0 where ∇²Φ_b loses negative definiteness, < 0 past it.
    """
    f = np.asarray(f, dtype=np.float64)
    if f.size == 0:
        return 1.0
    return float(-np.expm1(4.0 * np.pi * _largest_hessian_eigenvalue(f, directions)))


def edge_of_definiteness(f, directions) -> np.ndarray:
    """The forces τ* f (γR_b) of one bubble scaled to the loss of definiteness of ∇²Φ_b,
    τ* = exp(−4π λ_max(∇²Φ_b)): the largest load of this pattern with a solution."""
    f = np.asarray(f, dtype=np.float64)
    if f.size == 0:
        return f
    return f * np.exp(-4.0 * np.pi * _largest_hessian_eigenvalue(f, directions))


def _largest_hessian_eigenvalue(f, directions) -> float:
    """λ_max of ∇²Φ_b = diag(s'(f_i)) − G(θ_ij) (1/γ) of one bubble, f > 0."""
    f = np.asarray(f, dtype=np.float64)
    return float(_largest_eigenvalues(f[None], np.reshape(directions, (1, -1, 3)))[0])


def _largest_eigenvalues(f, directions) -> np.ndarray:
    """λ_max of ∇²Φ_b for a stack of bubbles with k loaded contacts each: f (nb, k) > 0,
    directions (nb, k, 3) unit vectors; G(θ) = −[1/2 + 4c/3 + c ln((1 − c)/2)]/(4π) with
    c = cos θ (eq. green), +∞ for parallel contacts."""
    n = np.asarray(directions, dtype=np.float64)
    c = np.clip(np.einsum("bid,bjd->bij", n, n), -1.0, 1.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        G = -(0.5 + 4.0 * c / 3.0 + c * np.log(0.5 * (1.0 - c))) / (4.0 * np.pi)
    G = np.where(c >= 1.0, np.inf, G)
    k = f.shape[1]
    G[:, np.arange(k), np.arange(k)] = 0.0
    s_prime = (np.log(f / LAMBDA) + 1.0) / (4.0 * np.pi)
    H = -G
    H[:, np.arange(k), np.arange(k)] = s_prime
    if not np.all(np.isfinite(H)):          # parallel contacts: G = +∞, never definite
        out = np.full(f.shape[0], np.inf)
        ok = np.all(np.isfinite(H), axis=(1, 2))
        out[ok] = np.linalg.eigvalsh(H[ok])[:, -1] if ok.any() else out[ok]
        return out
    return np.linalg.eigvalsh(H)[:, -1]


#: matrix elements n k² per batch of :func:`_largest_eigenvalues` in
#: :func:`with_definiteness` (n bubbles of k loaded contacts): the batch's (n, k, k) work
#: arrays take a fixed amount of memory (a few 32 KiB arrays) whatever the packing's size
DEFINITE_BATCH = 4096


def _loaded_sides(table):
    """The loaded sides of a result's contact table, grouped by bubble: (src, side_row,
    n_a, starts, bubbles). Side s is row side_row[s] of the table seen from its bubble a
    (s < n_a: along normal[c], with f_a) or from its bubble b (along −normal[c], with f_b):
    every loaded row once from a, and once more from b where b is a bubble (a self-image
    contact twice, a wall once). ``src`` orders the sides by bubble (stable: within a
    bubble, a-sides first, each in row order); bubble ``bubbles[g]`` holds the sides
    src[starts[g]:starts[g + 1]]."""
    a, b = np.asarray(table.a), np.asarray(table.b)
    largest = max(a.shape[0], int(np.max(a, initial=-1)) + 1, int(np.max(b, initial=-1)) + 1)
    index = np.int32 if largest < 2**31 - 1 else np.int64   # rows and bubbles in 4 bytes
    rows = np.flatnonzero(np.asarray(table.force) > 0.0).astype(index)
    pair = rows[b[rows] >= 0]
    bubble = np.concatenate([a[rows], b[pair]]).astype(index)
    n_a = rows.shape[0]
    side_row = np.concatenate([rows, pair])
    del rows, pair
    src = np.argsort(bubble, kind="stable").astype(index)
    bubble = bubble[src]
    starts = np.zeros(1, np.int64)
    if bubble.size:
        starts = np.concatenate([[0], np.flatnonzero(np.diff(bubble)) + 1, [bubble.size]])
    return src, side_row, n_a, starts, bubble[starts[:-1]]


def _side_arrays(table, sides, side_row, n_a):
    """(contact rows, f, directions) of the loaded sides ``sides`` (any shape) of
    :func:`_loaded_sides`; a direction points from the side's bubble toward the contact."""
    row = side_row[sides]
    on_b = sides >= n_a
    f = np.where(on_b, np.asarray(table.f_b)[row], np.asarray(table.f_a)[row])
    n = np.asarray(table.normal, dtype=np.float64)[row]
    n[on_b] *= -1.0
    return row, f, n


def bubble_entries(table) -> dict:
    """{bubble: (rows, f, directions)} of the loaded contacts of a result's contact table:
    bubble a sees row c along normal[c] with f_a, bubble b along −normal[c] with f_b (a
    self-image contact twice, a wall once). A dict of small arrays per bubble, for
    inspecting a few bubbles (:func:`with_definiteness` works on the grouped sides)."""
    src, side_row, n_a, starts, bubbles = _loaded_sides(table)
    row, f, n = _side_arrays(table, src, side_row, n_a)
    return {int(b): (row[lo:hi], f[lo:hi], n[lo:hi])
            for b, lo, hi in zip(bubbles, starts[:-1], starts[1:])}


def morse_witten_margins(f, directions) -> np.ndarray:
    """The definiteness margins 1 − exp(4π λ_max(∇²Φ_b)) of a stack of bubbles (f (nb, k)
    > 0, directions (nb, k, 3); module docstring)."""
    return -np.expm1(4.0 * np.pi * _largest_eigenvalues(f, directions))


def _worst_of_size(table, k, src, side_row, n_a, starts, bubbles,
                   margins_of=morse_witten_margins):
    """(margin, bubble, contact rows, f) of the bubble with the smallest definiteness
    margin among those with k loaded sides (the first such bubble on ties), the margins
    (``margins_of`` a stack of bubbles) computed in batches of DEFINITE_BATCH / k² bubbles;
    None without any."""
    groups = np.flatnonzero(np.diff(starts) == k)
    if groups.size == 0:
        return None
    best_margin, best_group = np.inf, -1
    batch = max(1, DEFINITE_BATCH // (k * k))
    for lo in range(0, groups.size, batch):
        g = groups[lo:lo + batch]
        sides = src[starts[g][:, None] + np.arange(k)]
        _row, f, n = _side_arrays(table, sides, side_row, n_a)
        margins = margins_of(f, n)
        i = int(np.argmin(margins))
        if margins[i] < best_margin or best_group < 0:
            best_margin, best_group = float(margins[i]), int(g[i])
    sides = src[starts[best_group]:starts[best_group + 1]]
    row, f, _n = _side_arrays(table, sides, side_row, n_a)
    return best_margin, int(bubbles[best_group]), row, f


def with_definiteness(report: ValidityReport, table, *, warn: bool = True,
                      where: str = "result", margins_of=morse_witten_margins,
                      law_name: str = "Morse-Witten") -> ValidityReport:
    """``report`` with the smallest definiteness margin over the bubbles of ``table`` (a
    result's ContactTable), and a ValidityWarning naming the bubble, its contacts and the
    margin when it is below DEFINITE_MARGIN_WARN. Bubbles with the same number k of
    loaded contacts are taken together (one (n, k, k) eigenvalue problem per batch).
    ``margins_of`` gives the margins of a stack of bubbles (f (nb, k), directions
    (nb, k, 3)) under the law named ``law_name``: Morse-Witten's by default, another
    concave law's its own (mwsim.models.mw_extended.definiteness_margins)."""
    worst, bubble, rows, f_worst = 1.0, -1, (), np.zeros(0)
    grouped = _loaded_sides(table)
    for k in np.unique(np.diff(grouped[3])).tolist():
        found = _worst_of_size(table, int(k), *grouped, margins_of=margins_of)
        if found is None:
            continue
        margin, b, r, f = found
        if margin < worst or (margin == worst and bubble > b):
            worst, bubble, f_worst = margin, b, f
            rows = tuple(int(c) for c in dict.fromkeys(r.tolist()))
    from dataclasses import replace
    rep = replace(report, definite_margin=worst, definite_bubble=bubble,
                  definite_contacts=rows)
    if warn and rep.near_loss_of_definiteness:
        warnings.warn(
            f"{where}: bubble {bubble} is close to the loss of definiteness of ∇²Φ_b "
            f"(contacts {rows}, f = {np.array2string(f_worst, precision=4)}): definiteness "
            f"margin {worst:.3g} < {DEFINITE_MARGIN_WARN:g}, its forces can grow by only "
            f"{100 * worst / max(1.0 - worst, 1e-300):.3g}% before the {law_name} law has "
            f"no solution", ValidityWarning, stacklevel=3)
    return rep


def no_solution_error(bubble: int, why: str, contacts, f, directions, *,
                      edge_of=edge_of_definiteness,
                      law_name: str = "Morse-Witten") -> ModelValidityError:
    """ModelValidityError for a bubble without a solution within the model: names the
    bubble and its loaded ``contacts`` and reports the last solvable forces of that load
    pattern, f scaled back to the loss of definiteness of ∇²Φ_b (``edge_of``: by default
    Morse-Witten's :func:`edge_of_definiteness`, for an equal-force lattice the turning
    force, mwsim.theory.lattices.turning_force), not the values an iterate reached past
    it."""
    f = np.asarray(f, dtype=np.float64)
    contacts = tuple(int(c) for c in contacts)
    edge = edge_of(f, directions)
    return ModelValidityError(
        f"bubble {bubble}: the {law_name} law has no solution here: {why} (contacts "
        f"{contacts}); the last solvable forces of this load are f = "
        f"{np.array2string(edge, precision=4)} (γR_b), where ∇²Φ_b stops being negative "
        f"definite: the scene is pressed past that point", bubble=int(bubble),
        contacts=contacts, last_solvable=edge)


def inner_no_solution(problem, F, bubble: int, why: str) -> ModelValidityError:
    """:func:`no_solution_error` for ``bubble`` of an inner problem
    (mwsim.engine.inner.InnerProblem) at its forces F (γR0): its loaded entries, their
    directions and f = F/R_b."""
    lo, hi = int(problem.offsets[bubble]), int(problem.offsets[bubble + 1])
    entries = [e for e in range(lo, hi) if F[problem.entry_contact[e]] > 0.0]
    contacts = [int(problem.entry_contact[e]) for e in entries]
    f = np.asarray(F, dtype=np.float64)[contacts] / problem.radii[bubble]
    return no_solution_error(bubble, why, contacts, f, problem.directions()[entries])
