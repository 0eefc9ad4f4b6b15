r"""The extended Morse-Witten law behind the contact-law interface ("mw-extended").

Each bubble's contact displacements are the gradient x = ∇Φ_b(f) of the concave potential
of :mod:`mwsim.models.mw_extended` (MW's eq. interactionlaw with the Green's function
averaged over finite contact disks and the self-term to order f³, fixed by the exact
plate solution; docs/mw-extended.md). As for Morse-Witten, all contact forces of a
packing at fixed centroids maximise the concave complementary energy

    Π*(F) = Σ_b R_b² Φ_b(F/R_b) − Σ_c F_c δ_c,      F_c ≥ 0      (units γR0²),

whose gradient is g_c = Σ_{entries e of c} R_b x_e − δ_c (one flat film per loaded
contact) and whose Hessian H = Σ_b ∇²Φ_b is a sum of per-bubble blocks (docs/energy.md).
It is solved by the projected Newton method of the Morse-Witten inner solve, compiled in
:mod:`mwsim.models.mw_extended_inner` (restarts of contacts that ask for load, the
ε-active set, per-bubble shifts to negative definiteness, matrix-free conjugate gradients
for the Newton system, an Armijo arc search). At the solution every bubble's ∇²Φ_b on its
loaded contacts must be negative definite, otherwise the law has no solution there
(ModelValidityError).

Newton's linearisation is ∂F/∂d = H_AA⁻¹ on the loaded set A at fixed directions (the
contact coupling of the default Newton step); the preconditioner and the warm start use
each contact's flat-film stiffness −1/H_cc.

Units: lengths R0, forces γR0, energies γR0², stiffnesses γ.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from mwsim.errors import ContactGeometryError, ConvergenceError, ModelValidityError
from mwsim.geometry.contact_table import MIN_MARGIN, bubble_loads
from mwsim.models import mw_extended_inner as inner
from mwsim.models.law import ContactGraph, ContactLaw, LawSolution
from mwsim.models.morse_witten import MIN_CONTACT_ANGLE_DEG, green_dcos
from mwsim.models.mw_extended import BULGE_PER_FORCE, F_VALID_EXT, self_terms

_COS_MIN_ANGLE = math.cos(math.radians(MIN_CONTACT_ANGLE_DEG))
#: smallest relative CG residual of one inexact Newton step of the inner solve
CG_RTOL = 1e-10


# ---------------------------------------------------------------------------
# the inner solve
# ---------------------------------------------------------------------------

@njit(cache=True)
def _gap_turning_triplets(offsets, entry_contact, entry_bubble, dirs, partner, dist, radii, F):
    """COO triplets (contact row, coordinate column, value) of T = ∂(Σ_e R_b x_e)/∂X at
    fixed forces: for loaded entries i ≠ j of bubble b, ∂x_i/∂c_ij = −[G'(c) f_j +
    D'(c)(2 f_i f_j + f_j²)] (f = F/R_b, c = cos θ_ij; D' = [−2G' + 3/4π]/16π), times
    ∂c_ij/∂X: (u_j − c u_i)/d_i on a moving partner of i (the pair direction turns,
    (I − u uᵀ)/d), the opposite on bubble b itself; likewise for j. Walls and a bubble's
    own image keep their direction."""
    cap = 0
    for b in range(offsets.shape[0] - 1):
        k = offsets[b + 1] - offsets[b]
        cap += 12 * k * k
    rows = np.empty(cap, dtype=np.int64)
    cols = np.empty(cap, dtype=np.int64)
    vals = np.empty(cap)
    n = 0
    for b in range(offsets.shape[0] - 1):
        R = radii[b]
        for ei in range(offsets[b], offsets[b + 1]):
            ci = entry_contact[ei]
            if F[ci] <= 0.0:
                continue
            fi = F[ci] / R
            for ej in range(offsets[b], offsets[b + 1]):
                cj = entry_contact[ej]
                if ej == ei or F[cj] <= 0.0:
                    continue
                fj = F[cj] / R
                c = (dirs[ei, 0] * dirs[ej, 0] + dirs[ei, 1] * dirs[ej, 1]
                     + dirs[ei, 2] * dirs[ej, 2])
                g1 = green_dcos(c)
                d1 = (-2.0 * g1 + 3.0 / (4.0 * math.pi)) / (16.0 * math.pi)
                coef = -R * (g1 * fj + d1 * (2.0 * fi * fj + fj * fj))
                for e, o, p in ((ei, ej, partner[ei]), (ej, ei, partner[ej])):
                    if p < 0 or p == b:
                        continue
                    w = coef / dist[e]
                    for q in range(3):
                        v = w * (dirs[o, q] - c * dirs[e, q])
                        rows[n] = ci
                        cols[n] = 3 * p + q
                        vals[n] = v
                        n += 1
                        rows[n] = ci
                        cols[n] = 3 * b + q
                        vals[n] = -v
                        n += 1
    return rows[:n], cols[:n], vals[:n]


class ExtendedProblem:
    """The inner problem of one contact table under the extended law, with the state of
    its solution (forces, ∇²Φ_b blocks) kept for the linearisation (Newton, the
    preconditioner)."""

    def __init__(self, graph: ContactGraph):
        cs = graph.contacts
        self.radii = np.ascontiguousarray(graph.radii, dtype=np.float64)
        self.offsets = np.ascontiguousarray(graph.offsets, dtype=np.int64)
        # index arrays as the contact graph holds them (int32 or int64: the kernels take both)
        self.entry_contact = np.ascontiguousarray(graph.entry_contact)
        self.entry_bubble = np.ascontiguousarray(graph.entry_bubble)
        self.c_ent = np.ascontiguousarray(graph.c_ent)
        self.gaps = np.ascontiguousarray(cs.gap, dtype=np.float64)
        self.a = np.asarray(cs.a)
        self.b = np.asarray(cs.b)
        normal = np.asarray(cs.normal, dtype=np.float64)
        self.dirs = np.ascontiguousarray(np.asarray(graph.entry_sign, dtype=np.float64)[:, None]
                                         * normal[self.entry_contact])
        self.m = self.gaps.shape[0]
        self.hoff = inner.block_offsets(self.offsets)
        self.GD, self._cos_max = inner.coupling_blocks(self.offsets, self.dirs, self.hoff)
        self._pairs = None
        self.forces = np.zeros(self.m)
        self.xe = np.zeros(self.entry_contact.shape[0])
        self.pot = np.zeros(self.offsets.shape[0] - 1)
        self.Hf = np.empty(self.hoff[-1])          # every block written by each evaluation
        self.cg_iterations = 0

    def evaluate(self, F):
        """(Π*(F), g(F)), leaving x, the potentials and the blocks at F."""
        g = np.empty(self.m)
        psi = inner._evaluate(self.offsets, self.entry_contact, self.entry_bubble, self.radii,
                              self.hoff, self.GD, np.ascontiguousarray(F, np.float64),
                              self.gaps, self.xe, self.pot, self.Hf, g)
        return float(psi), g

    def hessian(self, use, shifts=None):
        """H = Σ_b ∇²Φ_b (sparse, m × m) restricted to the contacts ``use``, each bubble's
        block shifted by −shifts[b] on its diagonal (both triangles from the packed
        blocks)."""
        import scipy.sparse as sp

        vals = self._shifted_blocks(shifts)
        rows, cols = self._rows, self._cols
        keep = use[rows] & use[cols]
        off = keep & (self._diagonal_mask() == 0)
        H = sp.coo_matrix((np.concatenate([vals[keep], vals[off]]),
                           (np.concatenate([rows[keep], cols[off]]),
                            np.concatenate([cols[keep], rows[off]]))),
                          shape=(self.m, self.m)).tocsc()
        idx = np.flatnonzero(use)
        return H[idx][:, idx], idx

    def _shifted_blocks(self, shifts) -> np.ndarray:
        """The packed ∇²Φ_b blocks, each bubble's diagonal shifted by −shifts[b] (None:
        none)."""
        vals = self.Hf.copy()
        if shifts is not None and np.any(shifts > 0):
            vals[self._diagonal_positions()] -= np.asarray(shifts)[self.entry_bubble]
        return vals

    def _diagonal_positions(self) -> np.ndarray:
        """Position in the packed blocks of every entry's diagonal value (entry order):
        hoff[b] + i k_b − i(i − 1)/2 for entry i of bubble b."""
        b = np.asarray(self.entry_bubble, dtype=np.int64)
        i = np.arange(b.shape[0], dtype=np.int64) - self.offsets[b]
        k = np.diff(self.offsets)[b]
        return self.hoff[b] + i * k - (i * (i - 1)) // 2

    def _diagonal_mask(self) -> np.ndarray:
        """1 on the packed values that lie on a block's diagonal, 0 elsewhere."""
        mask = np.zeros(self.Hf.shape[0], dtype=np.int8)
        mask[self._diagonal_positions()] = 1
        return mask

    def shifts(self, use):
        """Per-bubble shifts to negative definiteness on ``use``, and the first bubble that
        needed one (−1: none)."""
        sh = np.zeros(self.offsets.shape[0] - 1)
        first = inner.definite_shifts(self.offsets, self.entry_contact, self.hoff, self.Hf,
                                         np.ascontiguousarray(use), sh)
        return sh, int(first)

    def newton_direction(self, use, g, rtol: float = 1e-13):
        """(d, shifts): d solving −(H − diag τ) d = g on the contacts ``use`` (0 elsewhere)
        by the inner solve's conjugate gradients over the compacted blocks, τ_b the
        per-bubble shifts to negative definiteness (the Newton step of
        :func:`mwsim.models.mw_extended_inner.solve_kernel`)."""
        nb = self.offsets.shape[0] - 1
        use = np.ascontiguousarray(use, dtype=np.bool_)
        nfree = np.empty(nb, dtype=np.int64)
        foff = np.empty(nb + 1, dtype=np.int64)
        fidx = np.empty(self.entry_contact.shape[0], dtype=np.int64)
        A = np.empty(self.Hf.shape[0])
        shifts = np.zeros(nb)
        inner.free_blocks(self.offsets, self.entry_contact, self.hoff, self.Hf, use, nfree,
                          foff, fidx, A)
        inner.shift_blocks(nfree, foff, A, shifts)
        d = np.zeros(self.m)
        its = inner.pcg(self.offsets, nfree, foff, fidx, A, use,
                        np.ascontiguousarray(g, dtype=np.float64), d, rtol, 10 * self.m + 50)
        if its < 0:
            raise ConvergenceError("extended Morse-Witten Newton system: CG met non-positive "
                                   "curvature after the shifts")
        return d, shifts

    def no_solution(self, bubble: int, why: str) -> ModelValidityError:
        """ModelValidityError naming ``bubble`` and its loaded contacts, with the last
        solvable forces of their load pattern (scaled to the loss of definiteness of
        ∇²Φ_b, mwsim.models.mw_extended.edge_forces), not the iterate's. A bubble none of
        whose contacts is loaded yet (its restarts ran away) is given the pattern of its
        overlaps, f ∝ −δ on the contacts that overlap."""
        from mwsim.engine.validity import no_solution_error
        from mwsim.models.mw_extended import edge_forces

        lo, hi = int(self.offsets[bubble]), int(self.offsets[bubble + 1])
        load = self.forces
        entries = [e for e in range(lo, hi) if load[self.entry_contact[e]] > 0.0]
        if not entries:
            load = np.maximum(-self.gaps, 0.0)
            entries = [e for e in range(lo, hi) if load[self.entry_contact[e]] > 0.0]
        if not entries:
            return ModelValidityError(f"bubble {bubble}: {why}: the extended Morse-Witten "
                                      f"law has no solution here", bubble=bubble)
        contacts = [int(self.entry_contact[e]) for e in entries]
        f = load[contacts] / self.radii[bubble]
        return no_solution_error(bubble, why, contacts, f, self.dirs[entries],
                                 edge_of=edge_forces, law_name="extended Morse-Witten")

    def solve(self, F0=None, tol: float | None = None, maxiter: int = 200) -> int:
        """Forces maximising Π* from the warm start F0 (into ``forces``), by the compiled
        projected Newton method of :mod:`mwsim.models.mw_extended_inner`; returns the
        Newton iterations. Raises ModelValidityError, ContactGeometryError or
        ConvergenceError."""
        m = self.m
        F = np.zeros(m) if F0 is None else np.array(F0, dtype=np.float64).reshape(m)
        F[~np.isfinite(F) | (F < 0)] = 0.0
        if tol is None:
            tol = 1e-13 * float(self.radii.max()) if self.radii.size else 1e-13
        if m == 0:
            self.forces = F
            return 0
        status, its, bad, self.cg_iterations = inner.solve_kernel(
            self.offsets, self.entry_contact, self.entry_bubble, self.c_ent, self.radii,
            self.hoff, self.GD, self.gaps, F, float(tol), int(maxiter), CG_RTOL,
            self.xe, self.pot, self.Hf)
        self.forces = F
        if status == inner.OK:
            self._final_checks()
            return int(its)
        if status in (inner.RUNAWAY, inner.RESTART_RUNAWAY):
            bubble = int(self.entry_bubble[self.c_ent[bad, 0]])
            why = ("its forces run away" if status == inner.RUNAWAY else
                   f"contact {bad} cannot be loaded to its gap (its force runs away)")
            raise self.no_solution(bubble, why)
        if status == inner.NO_ASCENT:
            raise ConvergenceError("extended Morse-Witten inner solve: no ascent along the "
                                   "Newton direction")
        raise ConvergenceError(f"extended Morse-Witten inner solve did not converge in "
                               f"{maxiter} Newton iterations ({m} contacts)")

    def _final_checks(self):
        """Angles between loaded contacts, then negative definiteness per bubble."""
        F = self.forces
        b, c = -1, -1.0
        if self._cos_max > _COS_MIN_ANGLE:        # some bubble has two entries that close
            b, ci, cj, c = inner.closest_loaded_pair(self.offsets, self.entry_contact,
                                                     self.dirs, F)
        if b >= 0 and c > _COS_MIN_ANGLE:
            ang = math.degrees(math.acos(min(1.0, c)))
            raise ContactGeometryError(
                f"contacts {ci} and {cj} of bubble {b} are {ang:.3g}° apart; the Green's "
                f"function diverges as θ → 0 and loaded contacts closer than "
                f"{MIN_CONTACT_ANGLE_DEG}° are not allowed (MIN_CONTACT_ANGLE_DEG)",
                bubble=int(b), contacts=(int(ci), int(cj)), angle_deg=ang)
        _sh, first = self.shifts(F > 0.0)
        if first >= 0:
            raise self.no_solution(first, "∇²Φ is not negative definite on its loaded contacts")

    def energies(self):
        """(E_b per bubble, U): R_b² (Φ_b − f·x_b), the deformation energy (γR0²)."""
        fx = self.forces[self.entry_contact] * self.xe * self.radii[self.entry_bubble]
        E = self.pot - np.bincount(self.entry_bubble, weights=fx,
                                   minlength=self.pot.shape[0])
        return E, float(E.sum())

    def coupling(self):
        """∂F/∂d = H_AA⁻¹ on the loaded contacts A (zero elsewhere; m × m sparse)."""
        import scipy.sparse as sp

        loaded = self.forces > 0.0
        H, idx = self.hessian(loaded)
        if idx.size == 0:
            return sp.csr_matrix((self.m, self.m))
        K = np.linalg.inv(H.toarray())
        rows = np.repeat(idx, idx.size)
        cols = np.tile(idx, idx.size)
        return sp.csr_matrix((K.ravel(), (rows, cols)), shape=(self.m, self.m))

    def stiffness(self):
        """k_c = −1/H_cc per loaded contact (γ; 0 where F = 0 and for a bubble's contact
        with its own image), H_cc from the bubbles' blocks
        (:func:`mwsim.models.mw_extended_inner.contact_diagonal`)."""
        diag = inner.contact_diagonal(self.c_ent, self.entry_bubble, self.offsets, self.hoff,
                                      self.Hf)
        k = np.zeros(self.m)
        on = (self.forces > 0.0) & (diag < 0.0) & (self.a != self.b)
        k[on] = -1.0 / diag[on]
        return k

    @property
    def _rows(self):
        """Row contact of every entry of the flat blocks (built on first use)."""
        return self._block_pairs()[0]

    @property
    def _cols(self):
        """Column contact of every entry of the flat blocks (built on first use)."""
        return self._block_pairs()[1]

    def _block_pairs(self):
        if self._pairs is None:
            self._pairs = inner.block_pairs(self.offsets, self.entry_contact, self.hoff)
        return self._pairs


# ---------------------------------------------------------------------------
# the law
# ---------------------------------------------------------------------------

@njit(cache=True)
def _flat_film_stiffness(a, b, radii, F):
    """k_c = 1/(c_a + c_b), c = −(s + s₂ + s₃)'(F/R) the compliance of one side (1/γ; a
    wall has none; a side whose self-term has turned, c ≤ 0, adds none); 0 where F = 0,
    a == b, or neither side is compliant (γ)."""
    m = F.shape[0]
    k = np.zeros(m)
    for c in range(m):
        if not (F[c] > 0.0) or a[c] == b[c]:
            continue
        comp = 0.0
        for side in (a[c], b[c]):
            if side < 0:
                continue
            _s, ds, _p = self_terms(F[c] / radii[side])
            if ds < 0.0:
                comp -= ds
        if comp > 0.0:
            k[c] = 1.0 / comp
    return k


class ExtendedMorseWittenLaw(ContactLaw):
    """Morse-Witten contacts over finite contact disks, with the self-term to order f³
    fixed by the exact plate solution (docs/mw-extended.md; mwsim.models.mw_extended). No
    parameters; no constant fitted to simulation data."""

    name = "mw-extended"
    aliases = ("mw_extended",)
    summary = ("extended Morse-Witten law: Green's function over finite contact disks, "
               "self-term to order f³ from the exact plate solution")
    parameters = ()
    warm_start = True
    contact_margin = MIN_MARGIN
    validity_bound = F_VALID_EXT
    max_step = 0.02

    @property
    def neighbour_cutoff(self) -> float:
        """Neighbour-list reach beyond R_a + R_b covering the free-surface bulge (R0)."""
        from mwsim.geometry import DEFAULT_CUTOFF
        return DEFAULT_CUTOFF

    def solve(self, graph: ContactGraph, warm, tol: float) -> LawSolution:
        """The inner problem at fixed centroids, from the warm start ``warm()``."""
        problem = ExtendedProblem(graph)
        its = problem.solve(warm(), tol=tol)
        E, U = problem.energies()
        return LawSolution(problem.forces.copy(), problem.xe.copy(), E, U, state=problem,
                           iterations=its,
                           bulge=self.bulge(graph.offsets, graph.entry_contact, problem.forces))

    def bulge(self, offsets, entry_contact, forces) -> np.ndarray:
        """BULGE_PER_FORCE · L_b per bubble, L_b = Σ_{c of b} F_c (R0)."""
        return BULGE_PER_FORCE * bubble_loads(offsets, entry_contact, forces)

    def warm_stiffness(self, a, b, radii, forces) -> np.ndarray:
        """k_c = 1/(−(s + s₂ + s₃)'(F/R_a) − (s + s₂ + s₃)'(F/R_b)) per contact (walls: a's
        side only; 0 where F = 0 or a == b): the flat-film stiffness of the self-terms
        (:func:`_flat_film_stiffness`)."""
        return _flat_film_stiffness(np.ascontiguousarray(a, dtype=np.int64),
                                    np.ascontiguousarray(b, dtype=np.int64),
                                    np.ascontiguousarray(radii, dtype=np.float64),
                                    np.ascontiguousarray(forces, dtype=np.float64))

    def contact_stiffness(self, ev) -> np.ndarray:
        """−1/H_cc of every contact at ``ev`` (the bubbles' ∇²Φ_b diagonals, couplings
        included)."""
        return ev.state.stiffness()

    def contact_coupling(self, ev):
        """∂F/∂d = H_AA⁻¹ at fixed directions (dense over the loaded contacts)."""
        return ev.state.coupling()

    def gap_turning(self, ev, n_bubbles: int):
        """T = ∂(Σ_e R_b x_e)/∂X at fixed forces (m × 3N): G(θ_ij) and D(θ_ij) change as
        the pair directions between a bubble's loaded contacts turn
        (:func:`_gap_turning_triplets`), so Newton's Jacobian is exact off symmetry."""
        import scipy.sparse as sp

        from mwsim.engine.newton import _partners

        p = ev.state
        partner, dist = _partners(ev)
        rows, cols, vals = _gap_turning_triplets(p.offsets, p.entry_contact, p.entry_bubble,
                                                 p.dirs, partner, dist, p.radii, p.forces)
        return sp.csr_matrix((vals, (rows, cols)), shape=(p.m, 3 * n_bubbles))

    def free_pole(self, directions, f, pole) -> float:
        """r(pole)/R = 1 − Σ_j f_j [G(θ_j) + f_j D(θ_j)] (mwsim.models.mw_extended)."""
        from mwsim.models.mw_extended import free_surface
        return float(free_surface(directions, f, np.reshape(pole, (1, 3)))[0])

    def definiteness(self, report, table, *, warn: bool = True, where: str = "result"):
        """``report`` with each bubble's margin to the loss of definiteness of its ∇²Φ_b,
        1 − 1/τ* (mwsim.models.mw_extended.definiteness_margins), and a ValidityWarning
        below DEFINITE_MARGIN_WARN (mwsim.engine.validity.with_definiteness)."""
        from mwsim.engine.validity import with_definiteness
        from mwsim.models.mw_extended import definiteness_margins
        return with_definiteness(report, table, warn=warn, where=where,
                                 margins_of=definiteness_margins,
                                 law_name="extended Morse-Witten")

    def validity_meaning(self) -> str:
        """The extended law's own range."""
        return (f"the extended Morse-Witten law is meant for f < {self.validity_bound:g} "
                f"(docs/mw-extended.md)")

    def fire_params(self):
        """max_step 0.02 R0 and dt_max 1.0, as for Morse-Witten."""
        from mwsim.engine.fire import FireParams
        return FireParams(max_step=self.max_step, dt_max=1.0)

    def lbfgs_params(self):
        """max_step 0.02 R0 and the contact-stiffness preconditioner."""
        from mwsim.engine.lbfgs import LbfgsParams
        return LbfgsParams(max_step=self.max_step, precondition=True)
