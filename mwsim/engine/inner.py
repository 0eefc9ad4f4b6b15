r"""The inner problem: all contact forces of a packing at fixed centroids (Morse-Witten).

docs/engine.md, "The inner problem", derives it and gives the design reasons. Contact c
joins bubbles a, b (or a and a wall); its force F_c ≥ 0 (units γR0, γ = 1) and gap δ_c
(centre distance − R_a − R_b; wall: distance − R_a; units R0) are given. The forces
maximise the concave complementary energy

    Π*(F) = Σ_b R_b² Φ_b(F/R_b) − Σ_c F_c δ_c,      F_c ≥ 0      (units γR0²),

Φ_b the Morse-Witten potential of bubble b (eq. interactionlaw is x = ∇Φ). Its gradient
is g_c = Σ_{entries e of c} R_b x_{b,e}(F/R_b) − δ_c (a flat film R_a x_a + R_b x_b = δ_c
on loaded contacts; walls R_a x_a = δ_c), its Hessian H_cc' = Σ_b ∇²Φ_b[e, e'] (the R_b
factors cancel), a sum of per-bubble blocks. max Π* = U = Σ_b R_b² E_b, the elastic
energy, and ∂U/∂δ_c = −F_c.

Method (provably convergent for a concave objective under bounds): projected Newton
with the ε-active set of Bertsekas (1982) and an Armijo arc search on Π*:

1. contacts at F = 0 whose gradient asks for load (g_c > 0) are (re)started by an exact
   1-D maximisation of Π* along that coordinate (s'(0) = −∞: a Newton step cannot leave
   F = 0), all at once, each to w_c = 1/max(n_a, n_b) of its 1-D maximiser (n_b: how many
   contacts of bubble b restart): by concavity of each bubble's Φ_b this raises Π*
   without a line search (:mod:`mwsim.engine.coordinate_ascent`);
2. the Newton direction on the free set solves (−H_FF) d = g_F by conjugate gradients
   with a Jacobi (diagonal) preconditioner (relative tolerance from :func:`_cg_forcing`),
   matrix-free over the per-bubble blocks (:mod:`mwsim.engine.inner_hessian`): only G is
   stored, packed (:mod:`mwsim.engine.green_blocks`), ∇²Φ_b = diag(s') − G is applied
   from G and the per-entry diagonal (s' comes with every evaluation, one logarithm per
   entry for s, s' and φ: :mod:`mwsim.engine.inner_evaluate`). While CG meets only
   positive curvature its iterate is an ascent direction; when it does not (possible far
   from the solution), every bubble whose block is not negative definite on its free
   contacts gets a diagonal shift (modified Newton, a Cholesky per bubble) and CG runs
   again;
3. contacts with 0 < F_c ≤ ε and g_c < 0 are moved straight to 0 (ε-active set) so a
   contact that unloads cannot stall the arc search;
4. local finish: when a Newton step leaves only a few contacts above tol, and at most
   LOCAL_MAX_FRACTION of them above LOCAL_TARGET × tol, they are finished by exact
   coordinate ascent instead of a second global Newton step (Gauss-Seidel on them and on
   the neighbours each update disturbs, down to LOCAL_TARGET × tol; then only the bubbles
   whose forces changed are evaluated again). Each update is the exact 1-D maximiser of
   Π*, so Π* still increases and the iteration keeps its convergence;
5. converged when the projected gradient max_c |P(g)_c| < tol (a length, default 1e-13
   R̄); then each bubble's ∇²Φ_b on its loaded contacts must be negative definite
   (per-bubble Gershgorin test, Cholesky where it is not conclusive), otherwise the model
   has no solution there.

A SELF-IMAGE contact (one-bubble periodic cell) appears twice in its bubble's list (+n
and −n): its gradient is R x_+ + R x_− − δ and its 1-D restart includes the G(π)
coupling between its two entries.

Layout: per-bubble CSR lists (``offsets``, ``entry_contact``; the direction of an entry
from the bubble's centre toward the contact is sign · normal of its contact, or a row per
entry: :class:`InnerProblem`) as given by ``ContactSet.bubble_csr``; ``gaps`` per
contact. Everything hot is a numba kernel; no Python loop over bubbles or contacts.
Per-bubble kernels run in parallel over bubbles (prange) and write only their bubble's
entries; sums over contacts are serial gathers through ``c_ent``, so results do not
depend on the thread count.

This module holds the driver (:func:`solve_kernel`, :func:`solve_contact_forces`) and the
CSR tables; the kernels it drives live in the modules named above, and the names other
code imports from here are re-exported from them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from mwsim.engine.coordinate_ascent import _counts_above, _local_finish, _restart_damped
from mwsim.engine.green_blocks import _direction, _max_block, green_blocks
from mwsim.engine.inner_evaluate import _bubble_energies, _evaluate, _evaluate_bubbles
from mwsim.engine.inner_hessian import (_definite_shifts, _hessian_diagonal, definite_shifts,
                                         pcg)
from mwsim.errors import ContactGeometryError, ConvergenceError, InputError
from mwsim.models.morse_witten import (F_RUNAWAY, MAXITER, MIN_CONTACT_ANGLE_DEG, NOT_DEFINITE,
                                       OK, RUNAWAY, projected_gradient_norm)

# Names that other modules and the tests import from here, re-exported from the modules
# that define them (the driver above uses the rest of those modules' kernels).
from mwsim.engine.green_blocks import (_COS_CLAMP, _green_in_place, _pk,  # noqa: F401
                                       _split_half_gap)
from mwsim.engine.inner_hessian import _diagonally_dominant, _hessian_blocks  # noqa: F401
from mwsim.engine.vector_log import (GREEN_BLOCK, _TINY, _log_of_split,  # noqa: F401
                                     block_log, log_input, log_over_lambda)

#: largest relative CG residual of one inexact Newton step (:func:`_cg_forcing`)
ETA_MAX = 1e-2
_COS_MIN_ANGLE = math.cos(math.radians(MIN_CONTACT_ANGLE_DEG))
#: the local finish (:func:`mwsim.engine.coordinate_ascent._local_finish`) drives every
#: contact to LOCAL_TARGET × tol. It runs when at most LOCAL_MAX_FRACTION of the contacts
#: is above that target after a Newton step (beyond that a global Newton step costs
#: less), and gives up after LOCAL_UPDATES_PER_CONTACT updates per contact above the
#: target (+ 1024). docs/engine.md, "The inner problem", gives the reasons for the values.
LOCAL_MAX_FRACTION = 1.0 / 16.0
LOCAL_TARGET = 0.1
LOCAL_UPDATES_PER_CONTACT = 4


# ---------------------------------------------------------------------------
# the solver
# ---------------------------------------------------------------------------

@njit(cache=True)
def _arc_search(offsets, entry_contact, c_ent, entry_bubble, G, gofs, radii, F, gaps, g, d,
                psi0, pg0, xe, pot, hd):
    """Armijo backtracking along the projected arc P(F + t d). Returns (accepted, Π*).

    Each trial Ft is evaluated in place into (xe, g, pot, hd): on acceptance F becomes Ft and
    they hold its evaluation (the common case costs no copies); when every trial fails F is
    kept and they are restored by one evaluation at F. The trial point and the gradient at
    F are allocated here, after CG has returned its work arrays, so they do not add to the
    solve's peak memory.

    Near the solution the gain g·ΔF falls below the round-off of Π* (1e-13 |Π*|); a step
    is then accepted when Π* did not drop beyond round-off AND the projected gradient
    decreased (pg0 → smaller), so the iteration cannot cycle.
    """
    m = F.shape[0]
    Ft = np.empty(m)
    g0 = g.copy()
    t = 1.0
    noise = 1e-13 * (1.0 + abs(psi0))
    for _ls in range(80):
        gain = 0.0
        for c in range(m):
            v = F[c] + t * d[c]
            Ft[c] = v if v > 0.0 else 0.0
            gain += g0[c] * (Ft[c] - F[c])
        psi = _evaluate(offsets, entry_contact, c_ent, entry_bubble, G, gofs, radii, Ft, gaps,
                        xe, g, pot, hd)
        accept = False
        if gain < noise:
            # round-off regime: Π* cannot resolve the gain; the projected gradient must fall
            if pg0 > 0.0 and psi >= psi0 - noise:
                accept = projected_gradient_norm(Ft, g) < (1.0 - 1e-3) * pg0
        else:
            accept = psi >= psi0 + 1e-4 * gain
        if accept:
            F[:] = Ft
            return True, psi
        t *= 0.5
    _evaluate(offsets, entry_contact, c_ent, entry_bubble, G, gofs, radii, F, gaps, xe, g, pot,
              hd)
    return False, psi0


@njit(cache=True)
def _cg_forcing(pg, tol, cg_rtol):
    """Relative CG tolerance of one inexact Newton step (Eisenstat–Walker-like).

    η = min(1e-2, pg) gives quadratic convergence and lands far below a tight ``tol``
    (the default 1e-13 R̄ is near round-off, and Newton on the outer problem needs the
    forces to ~1e-15). A loose ``tol`` (> 1e-11: FIRE far from equilibrium) is met in one
    step with η = 0.05 tol/pg, so CG stops there instead (fewer iterations per step).
    """
    eta = pg
    if tol > 1e-11 and pg > 0.0:
        eta = max(pg, 0.05 * tol / pg)
    return max(cg_rtol, min(ETA_MAX, eta))


@njit(cache=True)
def _final_status(offsets, entry_contact, G, hd, gofs, F, free, shifts, kmax):
    """(status, bubble) at a converged F: (OK, −1), or (NOT_DEFINITE, the first bubble
    whose ∇²Φ_b on its loaded contacts is not negative definite: no solution there).
    ``free`` becomes the loaded set F > 0."""
    for c in range(F.shape[0]):
        free[c] = F[c] > 0.0
    bad = _definite_shifts(offsets, entry_contact, G, hd, gofs, free, shifts, kmax)
    return (NOT_DEFINITE if bad >= 0 else OK), bad


@njit(cache=True)
def solve_kernel(offsets, entry_contact, entry_bubble, rows, index, sign, c_ent, radii,
                 gaps, F, tol, maxiter, cg_rtol, xe, pot):
    """Maximise Π* under F ≥ 0 (see module docstring). ``F`` (m,), forces in γR0, is the
    warm start and the result, in place; radii (N,) and gaps (m,) in R0, ``tol`` on the
    projected gradient in R0.

    Entry directions from (rows, index, sign) (:func:`mwsim.engine.green_blocks._direction`).
    On return ``xe`` (E,) holds x of every entry (units of its bubble's radius) and
    ``pot`` (N,) R_b² Φ_b (γR0²) at the final F.
    Returns (status, iterations, bad_bubble, cg_iterations_total, cos_max), cos_max the
    largest cos θ between two entries of one bubble
    (:func:`mwsim.engine.green_blocks.green_blocks`).
    status: OK, MAXITER, NOT_DEFINITE (∇²Φ_b of bubble bad_bubble is not negative
    definite on its loaded contacts at the solution) or RUNAWAY (forces past F_RUNAWAY
    R_b: no bounded maximiser, i.e. no solution within the model).
    """
    m = F.shape[0]
    ne = entry_contact.shape[0]
    nb = offsets.shape[0] - 1
    gofs, G, cmax = green_blocks(offsets, rows, index, sign)
    cos_max = -1.0
    for b in range(nb):
        cos_max = max(cos_max, cmax[b])
    kmax = _max_block(offsets)
    g = np.empty(m)
    d = np.zeros(m)
    free = np.zeros(m, dtype=np.bool_)
    shifts = np.zeros(nb)
    hd = np.empty(ne)
    count = np.zeros(nb, dtype=np.int32)
    rmax = 0.0
    for b in range(nb):
        rmax = max(rmax, radii[b])
    cg_total = 0
    for c in range(m):
        if not (F[c] > 0.0):
            F[c] = 0.0
    psi = _evaluate(offsets, entry_contact, c_ent, entry_bubble, G, gofs, radii, F, gaps, xe,
                    g, pot, hd)
    for it in range(maxiter):
        # 1. restart the unloaded contacts that ask for load (damped: Π* increases)
        # (d, free until CG fills it, holds the restarted point)
        if _restart_damped(offsets, entry_contact, entry_bubble, G, gofs, radii, F, g,
                           c_ent, d, count) > 0:
            psi = _evaluate(offsets, entry_contact, c_ent, entry_bubble, G, gofs, radii, d,
                            gaps, xe, g, pot, hd)
            F[:] = d
        pg = projected_gradient_norm(F, g)
        if pg < tol:
            status, bad = _final_status(offsets, entry_contact, G, hd, gofs, F, free, shifts,
                                        kmax)
            return status, it, bad, cg_total, cos_max
        # 2. ε-active set: loaded contacts about to unload go straight to zero
        eps = min(1e-6 * rmax, 10.0 * pg)
        for c in range(m):
            free[c] = F[c] > 0.0 and not (F[c] <= eps and g[c] < 0.0)
        # Newton direction (inexact): loose CG far from the solution and when tol is loose. CG runs
        # on −H_FF itself; as long as it meets only positive curvature every iterate is an
        # ascent direction (g·d = Σ α_i r_i·z_i > 0, as in Steihaug's truncated CG), so the
        # per-bubble shifts (a Cholesky per bubble) are computed only when it does not
        eta = _cg_forcing(pg, tol, cg_rtol)
        shifts[:] = 0.0
        ncg = pcg(offsets, entry_contact, c_ent, entry_bubble, G, gofs, hd, shifts, free, g,
                  d, eta, 4 * m + 50)
        if ncg < 0:
            cg_total -= ncg
            _definite_shifts(offsets, entry_contact, G, hd, gofs, free, shifts, kmax)
            ncg = pcg(offsets, entry_contact, c_ent, entry_bubble, G, gofs, hd, shifts, free,
                      g, d, eta, 4 * m + 50)
        if ncg < 0:
            # negative curvature despite the shifts (round-off): fall back to the
            # diagonally scaled gradient, still an ascent direction
            for c in range(m):
                d[c] = g[c] * 1e-3 if free[c] else 0.0
            ncg = -ncg
        cg_total += ncg
        for c in range(m):              # d holds CG's solution on the free set, 0 elsewhere
            if not free[c] and F[c] > 0.0:
                d[c] = -F[c]
        ok, psi_t = _arc_search(offsets, entry_contact, c_ent, entry_bubble, G, gofs, radii, F,
                                gaps, g, d, psi, pg, xe, pot, hd)
        if not ok:
            # the Newton step acts on loaded contacts only; unloaded contacts that ask for
            # load (g > 0 at F = 0: e.g. reached by the bulge of a contact just restarted)
            # are started by the next iteration's restart, which always gains
            asking = False
            for c in range(m):
                if F[c] <= 0.0 and g[c] > 0.0:
                    asking = True
                    break
            if asking:
                continue
            # no ascent possible in floating point: stationary to round-off?
            if pg < 1e3 * tol:
                status, bad = _final_status(offsets, entry_contact, G, hd, gofs, F, free,
                                            shifts, kmax)
                return status, it, bad, cg_total, cos_max
            return MAXITER, it, -1, cg_total, cos_max
        psi = psi_t                     # F, xe, g, pot, hd: the accepted trial and its evaluation
        # runaway past the turning point: the maximiser is unbounded
        for b in range(nb):
            for e in range(offsets[b], offsets[b + 1]):
                if F[entry_contact[e]] > F_RUNAWAY * radii[b]:
                    return RUNAWAY, it, b, cg_total, cos_max
        # a Newton step leaves only a few contacts above tol: finish them locally
        # (when at most a fraction of the contacts is above the finish's target)
        nv, na = _counts_above(F, g, tol, LOCAL_TARGET * tol)
        if 0 < nv and na <= LOCAL_MAX_FRACTION * m:
            _u, nt = _local_finish(offsets, entry_contact, c_ent, entry_bubble, G, gofs,
                                   radii, F, g, LOCAL_TARGET * tol,
                                   LOCAL_UPDATES_PER_CONTACT * na + 1024, count)
            psi = _evaluate_bubbles(offsets, entry_contact, c_ent, entry_bubble, G, gofs,
                                    radii, F, gaps, xe, g, pot, hd, count, nt)
            if projected_gradient_norm(F, g) < tol:
                status, bad = _final_status(offsets, entry_contact, G, hd, gofs, F, free,
                                            shifts, kmax)
                return status, it + 1, bad, cg_total, cos_max
    return MAXITER, maxiter, -1, cg_total, cos_max


@njit(cache=True)
def contact_entries(offsets, entry_contact, m):
    """(m, 2) table of the entries of each contact (−1 where a contact has one entry) and
    the bubble of each entry, int32 (entries and bubbles are counted far below 2³¹)."""
    c_ent = -np.ones((m, 2), dtype=np.int32)
    nb = offsets.shape[0] - 1
    entry_bubble = np.empty(entry_contact.shape[0], dtype=np.int32)
    for b in range(nb):
        for e in range(offsets[b], offsets[b + 1]):
            entry_bubble[e] = b
            c = entry_contact[e]
            if c_ent[c, 0] < 0:
                c_ent[c, 0] = e
            else:
                c_ent[c, 1] = e
    return c_ent, entry_bubble


@njit(cache=True)
def close_loaded_pair(offsets, entry_contact, rows, index, sign, F, cos_min):
    """First (bubble, entry i, entry j, cos θ_ij) of two LOADED contacts (F > 0) of one
    bubble whose directions are closer than the limit, cos θ_ij > ``cos_min``
    (dimensionless); (−1, −1, −1, 1.0) if none."""
    nb = offsets.shape[0] - 1
    for b in range(nb):
        lo = offsets[b]
        hi = offsets[b + 1]
        for i in range(lo, hi):
            if not (F[entry_contact[i]] > 0.0):
                continue
            u0, u1, u2 = _direction(rows, index, sign, i)
            for j in range(i + 1, hi):
                if not (F[entry_contact[j]] > 0.0):
                    continue
                v0, v1, v2 = _direction(rows, index, sign, j)
                c = u0 * v0 + u1 * v1 + u2 * v2
                if c > cos_min:
                    return b, i, j, c
    return -1, -1, -1, 1.0


# ---------------------------------------------------------------------------
# Python API
# ---------------------------------------------------------------------------

@dataclass
class InnerSolution:
    """Result of :func:`solve_contact_forces`.

    forces (m,) F_c ≥ 0 in γR0; x_entries (E,) x of each bubble-side entry (units of that
    bubble's radius); bubble_energy (N,) R_b² E_b in γR0²; energy U = Σ bubble_energy;
    iterations (Newton), cg_iterations (total CG iterations).
    """

    forces: np.ndarray
    x_entries: np.ndarray
    bubble_energy: np.ndarray
    energy: float
    iterations: int
    cg_iterations: int


@dataclass
class InnerProblem:
    """The CSR description of a packing's contacts for the inner solve.

    radii (N,) in R0; offsets (N+1,); entry_contact (E,); gaps (m,) δ_c in R0 (centre
    distance minus the radii; negative: overlapping); the unit direction of
    each entry from its bubble's centre toward the contact, given either as ``entry_dir``
    (E, 3) or, as the engine does, by the contacts' normals ``contact_normal`` (m, 3) and
    ``entry_sign`` (E,) (+1 on a contact's bubble a, −1 on its b: the direction is
    sign · normal, and no (E, 3) copy is kept; :meth:`directions` builds one on demand).
    Derived: c_ent, entry_bubble (:func:`contact_entries`, unless the caller built them
    with its CSR, as the engine does). Index arrays are held as int32, offsets as int64.
    """

    radii: np.ndarray
    offsets: np.ndarray
    entry_contact: np.ndarray
    entry_dir: np.ndarray | None
    gaps: np.ndarray
    contact_normal: np.ndarray | None = None
    entry_sign: np.ndarray | None = None
    c_ent: np.ndarray | None = None
    entry_bubble: np.ndarray | None = None

    def __post_init__(self):
        self.radii = np.ascontiguousarray(self.radii, dtype=np.float64)
        self.offsets = np.ascontiguousarray(self.offsets, dtype=np.int64)
        self.entry_contact = np.ascontiguousarray(self.entry_contact, dtype=np.int32)
        self.gaps = np.ascontiguousarray(self.gaps, dtype=np.float64)
        n_entries = self.entry_contact.shape[0]
        if self.entry_dir is not None:
            self.entry_dir = np.ascontiguousarray(np.reshape(self.entry_dir, (-1, 3)),
                                                  dtype=np.float64)
            self._rows = self.entry_dir
            self._index = np.arange(n_entries, dtype=np.int32)
            self._sign = np.ones(n_entries, dtype=np.int8)
        elif self.contact_normal is not None and self.entry_sign is not None:
            self.contact_normal = np.ascontiguousarray(
                np.reshape(self.contact_normal, (-1, 3)), dtype=np.float64)
            self.entry_sign = np.ascontiguousarray(self.entry_sign, dtype=np.int8)
            self._rows = self.contact_normal
            self._index = self.entry_contact
            self._sign = self.entry_sign
        else:
            raise InputError("InnerProblem needs entry_dir (E, 3), or contact_normal (m, 3) "
                             "and entry_sign (E,)")
        if self.c_ent is None or self.entry_bubble is None:
            self.c_ent, self.entry_bubble = contact_entries(self.offsets, self.entry_contact,
                                                            self.gaps.shape[0])

    @property
    def direction_arrays(self) -> tuple:
        """(rows, index, sign): entry e points along sign[e] · rows[index[e]]."""
        return self._rows, self._index, self._sign

    def directions(self) -> np.ndarray:
        """(E, 3) unit direction of every entry (a copy where only normals are kept)."""
        if self.entry_dir is not None:
            return self.entry_dir
        return self._sign[:, None] * self._rows[self._index]

    @property
    def n_contacts(self) -> int:
        """Number of contacts m."""
        return int(self.gaps.shape[0])

    def global_contacts_of(self, bubble: int) -> tuple[int, ...]:
        """Indices of the contacts of ``bubble``, in its CSR order (a self-image contact
        twice)."""
        lo, hi = self.offsets[bubble], self.offsets[bubble + 1]
        return tuple(int(c) for c in self.entry_contact[lo:hi])


def solve_contact_forces(problem: InnerProblem, F0=None, *, tol: float | None = None,
                         maxiter: int = 200, cg_rtol: float = 1e-10,
                         overwrite_f0: bool = False) -> InnerSolution:
    """All contact forces of a packing at fixed centroids (Morse-Witten, docs/engine.md).

    ``F0`` warm start (m,) in γR0 (default zeros). ``tol``: projected-gradient tolerance,
    a length in R0 (default 1e-13 · max R). ``maxiter`` Newton iterations at most;
    ``cg_rtol`` the smallest relative CG residual of a Newton step; ``overwrite_f0``: the
    solve may iterate in F0 itself (a float64 (m,) array the caller does not read again,
    such as a warm start built for this solve), instead of in a copy of it (one array of m
    fewer at the solve's peak). Returns the forces, x of every entry and the energies
    (:class:`InnerSolution`).

    Raises ModelValidityError (naming the bubble and its global contact indices) when no
    solution exists within the model, ContactGeometryError when two loaded contacts of one
    bubble are closer than MIN_CONTACT_ANGLE_DEG (15°), ConvergenceError when the
    iteration budget runs out.
    """
    p = problem
    m = p.n_contacts
    if F0 is None:
        F = np.zeros(m)
    elif overwrite_f0:
        F = np.ascontiguousarray(F0, dtype=np.float64).reshape(m)
    else:
        F = np.array(F0, dtype=np.float64).reshape(m)
    F[~np.isfinite(F)] = 0.0
    if tol is None:
        tol = 1e-13 * (float(p.radii.max()) if p.radii.size else 1.0)
    if m == 0:
        return InnerSolution(F, np.zeros(0), np.zeros(p.radii.shape[0]), 0.0, 0, 0)
    xe = np.empty(p.entry_contact.shape[0])
    pot = np.zeros(p.radii.shape[0])
    status, its, bad, ncg, cos_max = solve_kernel(p.offsets, p.entry_contact, p.entry_bubble,
                                                  *p.direction_arrays, p.c_ent, p.radii,
                                                  p.gaps, F, tol, maxiter, cg_rtol, xe, pot)
    if cos_max > _COS_MIN_ANGLE:
        _check_geometry(p, F)          # some bubble has two entries closer than the limit
    if status in (NOT_DEFINITE, RUNAWAY):
        from mwsim.engine.validity import inner_no_solution
        why = ("∇²Φ is not negative definite on its loaded contacts" if status == NOT_DEFINITE
               else "its forces run away past the turning point of the Morse-Witten law")
        raise inner_no_solution(p, F, int(bad), why)
    if status == MAXITER:
        # An iteration that ends where Π* is not concave has crept toward a saddle (e.g. a
        # bubble squeezed between plates to x ≈ −0.7: a stationary point exists, but no
        # maximiser within the model): that is the model having no solution, named by
        # bubble, not a budget problem.
        bad = _first_indefinite_bubble(p, F)
        if bad >= 0:
            from mwsim.engine.validity import inner_no_solution
            raise inner_no_solution(p, F, int(bad), "∇²Φ is not negative definite on its "
                                    f"loaded contacts after {maxiter} iterations")
        worst = _worst_bubble(p, F, xe)
        raise ConvergenceError(f"inner contact-force solve did not converge in {maxiter} "
                               f"Newton iterations ({m} contacts; largest projected gradient "
                               f"at bubble {worst})")
    return _energies(p, F, xe, pot, int(its), int(ncg))


def _first_indefinite_bubble(p: InnerProblem, F) -> int:
    """First bubble whose ∇²Φ_b on its loaded contacts is not negative definite (−1: none)."""
    gofs, G, _ = green_blocks(p.offsets, *p.direction_arrays)
    hd = np.empty(p.entry_contact.shape[0])
    _hessian_diagonal(p.offsets, p.entry_contact, p.radii, F, hd)
    nb = p.radii.shape[0]
    kmax = max(1, int(np.diff(p.offsets).max())) if nb else 1
    return int(definite_shifts(p.offsets, p.entry_contact, G, hd, gofs, F > 0.0, np.zeros(nb),
                               kmax))


def _worst_bubble(p: InnerProblem, F, xe) -> int:
    """Bubble holding the contact with the largest projected gradient |P(g)_c| at F."""
    g = np.bincount(p.entry_contact, weights=p.radii[p.entry_bubble] * xe,
                    minlength=p.n_contacts) - p.gaps
    pg = np.abs(np.where(F > 0.0, g, np.maximum(g, 0.0)))
    c = int(np.argmax(pg))
    return int(p.entry_bubble[p.c_ent[c, 0]])


def _energies(p: InnerProblem, F, xe, pot, its, ncg) -> InnerSolution:
    """Per-bubble energies R_b² E_b = R_b² Φ_b − Σ_e F_e R_b x_e."""
    be = _bubble_energies(p.offsets, p.entry_contact, p.radii, F, xe, pot)
    return InnerSolution(F, xe, be, float(be.sum()), its, ncg)


def _check_geometry(p: InnerProblem, F) -> None:
    b, i, j, c = close_loaded_pair(p.offsets, p.entry_contact, *p.direction_arrays, F,
                                   _COS_MIN_ANGLE)
    if b >= 0:
        ang = math.degrees(math.acos(min(1.0, max(-1.0, c))))
        ci, cj = int(p.entry_contact[i]), int(p.entry_contact[j])
        raise ContactGeometryError(
            f"bubble {b}: loaded contacts {ci} and {cj} are {ang:.3g}° apart; the "
            f"Morse-Witten Green's function diverges as θ → 0 and directions closer than "
            f"{MIN_CONTACT_ANGLE_DEG}° are not allowed (MIN_CONTACT_ANGLE_DEG)",
            bubble=int(b), contacts=(ci, cj), angle_deg=ang)

