r"""The extended Morse-Witten law behind the contact-law interface ("mw-extended").

Each bubble's contact displacements are the gradient x = ∇Φ_b(f) of the concave potential
of :mod:`mwsim.models.mw_extended` (MW's eq. interactionlaw with the Green's function
averaged over finite contact disks and the self-term to order f³, fixed by the exact
plate solution; docs/mw-extended.md). As for Morse-Witten, all contact forces of a
packing at fixed centroids maximise the concave complementary energy

    Π*(F) = Σ_b R_b² Φ_b(F/R_b) − Σ_c F_c δ_c,      F_c ≥ 0      (units γR0²),

whose gradient is g_c = Σ_{entries e of c} R_b x_e − δ_c (one flat film per loaded
contact) and whose Hessian H = Σ_b ∇²Φ_b is a sum of per-bubble blocks (docs/energy.md).
This module solves it by projected Newton (the method of mwsim.engine.inner, with a
direct sparse solve of each Newton system): contacts at F = 0 that ask for load restart
by an exact 1-D maximisation, damped by 1/(restarts of the busier bubble); the ε-active
set (Bertsekas) releases unloading contacts; an Armijo arc search on Π*; each bubble's
block is shifted to negative definiteness where it is not (modified Newton). At the
solution every bubble's ∇²Φ_b on its loaded contacts must be negative definite,
otherwise the law has no solution there (ModelValidityError).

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
from mwsim.models.law import ContactGraph, ContactLaw, LawSolution
from mwsim.models.linalg import cholesky_in_place, next_shift
from mwsim.models.morse_witten import F_RUNAWAY, MIN_CONTACT_ANGLE_DEG, green_dcos, s_prime
from mwsim.models.mw_extended import (BULGE_PER_FORCE, F_VALID_EXT, bubble_terms,
                                      coupling_matrices, s2_prime, s3_prime)

_COS_MIN_ANGLE = math.cos(math.radians(MIN_CONTACT_ANGLE_DEG))
#: Armijo constant of the arc search
ARMIJO = 1e-4
#: upper end of the ε-active band, relative to the largest force
EPS_ACTIVE = 1e-3
#: Newton systems up to this many contacts are solved densely (Cholesky, LAPACK)
DENSE_NEWTON = 1500


# ---------------------------------------------------------------------------
# per-bubble kernels over the CSR lists
# ---------------------------------------------------------------------------

@njit(cache=True)
def _block_offsets(offsets):
    """Start of each bubble's k_b × k_b block in the flat block arrays."""
    nb = offsets.shape[0] - 1
    boff = np.zeros(nb + 1, dtype=np.int64)
    for b in range(nb):
        k = offsets[b + 1] - offsets[b]
        boff[b + 1] = boff[b] + k * k
    return boff


@njit(cache=True)
def _block_pairs(offsets, entry_contact, boff):
    """(row, column) contact of every entry of the flat blocks (row-major per bubble)."""
    nb = offsets.shape[0] - 1
    rows = np.empty(boff[nb], dtype=np.int64)
    cols = np.empty(boff[nb], dtype=np.int64)
    for b in range(nb):
        lo = offsets[b]
        k = offsets[b + 1] - lo
        for i in range(k):
            for j in range(k):
                rows[boff[b] + i * k + j] = entry_contact[lo + i]
                cols[boff[b] + i * k + j] = entry_contact[lo + j]
    return rows, cols


@njit(cache=True)
def _coupling_blocks(offsets, dirs, boff):
    """G and D of every bubble, flattened (row-major) at ``boff``."""
    nb = offsets.shape[0] - 1
    Gf = np.zeros(boff[nb])
    Df = np.zeros(boff[nb])
    for b in range(nb):
        lo = offsets[b]
        k = offsets[b + 1] - lo
        if k == 0:
            continue
        Gm, Dm = coupling_matrices(dirs[lo:lo + k])
        Gf[boff[b]:boff[b] + k * k] = Gm.ravel()
        Df[boff[b]:boff[b] + k * k] = Dm.ravel()
    return Gf, Df


@njit(cache=True)
def _evaluate(offsets, entry_contact, radii, boff, Gf, Df, F, xe, pot, Hf):
    """Every bubble's x = ∇Φ_b (into ``xe``), R_b² Φ_b (into ``pot``) and ∇²Φ_b (into
    ``Hf``) at the contact forces F (f = F/R_b)."""
    nb = offsets.shape[0] - 1
    for b in range(nb):
        lo = offsets[b]
        k = offsets[b + 1] - lo
        if k == 0:
            pot[b] = 0.0
            continue
        R = radii[b]
        f = np.empty(k)
        for i in range(k):
            f[i] = F[entry_contact[lo + i]] / R
        Gm = Gf[boff[b]:boff[b] + k * k].reshape((k, k))
        Dm = Df[boff[b]:boff[b] + k * k].reshape((k, k))
        x = np.empty(k)
        H = np.empty((k, k))
        pot[b] = R * R * bubble_terms(f, Gm, Dm, x, H)
        xe[lo:lo + k] = x
        Hf[boff[b]:boff[b] + k * k] = H.ravel()


@njit(cache=True)
def _gradient(entry_contact, entry_bubble, radii, xe, gaps, g):
    """g_c = Σ_{entries e of c} R_b x_e − δ_c (a length, R0)."""
    for c in range(gaps.shape[0]):
        g[c] = -gaps[c]
    for e in range(xe.shape[0]):
        g[entry_contact[e]] += radii[entry_bubble[e]] * xe[e]


@njit(cache=True)
def _restart_gap(b, c, t, offsets, entry_contact, radii, boff, Gf, Df, F):
    """Σ over bubble b's entries of contact c of R_b x_e with contact c's force set to t
    (the others as in F)."""
    lo = offsets[b]
    k = offsets[b + 1] - lo
    R = radii[b]
    f = np.empty(k)
    for i in range(k):
        ci = entry_contact[lo + i]
        f[i] = (t if ci == c else F[ci]) / R
    Gm = Gf[boff[b]:boff[b] + k * k].reshape((k, k))
    Dm = Df[boff[b]:boff[b] + k * k].reshape((k, k))
    x = np.empty(k)
    H = np.empty((k, k))
    bubble_terms(f, Gm, Dm, x, H)
    tot = 0.0
    for i in range(k):
        if entry_contact[lo + i] == c:
            tot += R * x[i]
    return tot


@njit(cache=True)
def _restart_residual(c, t, c_ent, entry_bubble, offsets, entry_contact, radii, boff, Gf, Df,
                      F, gaps):
    """g_c with contact c alone moved to force t."""
    tot = -gaps[c]
    b0 = entry_bubble[c_ent[c, 0]]
    tot += _restart_gap(b0, c, t, offsets, entry_contact, radii, boff, Gf, Df, F)
    if c_ent[c, 1] >= 0:
        b1 = entry_bubble[c_ent[c, 1]]
        if b1 != b0:
            tot += _restart_gap(b1, c, t, offsets, entry_contact, radii, boff, Gf, Df, F)
    return tot


@njit(cache=True)
def _restart(starts, weights, c_ent, entry_bubble, offsets, entry_contact, radii, boff, Gf,
             Df, F, gaps, rmin):
    """Contacts ``starts`` (at F = 0, asking for load) moved to ``weights`` times their
    exact 1-D maximisers of Π* (bisection on g_c = 0, monotone while Π* is concave along
    the coordinate). Returns the first contact whose maximiser runs past F_RUNAWAY, or −1."""
    Fnew = np.empty(starts.shape[0])
    for n in range(starts.shape[0]):
        c = starts[n]
        hi = 1e-3 * rmin
        while _restart_residual(c, hi, c_ent, entry_bubble, offsets, entry_contact, radii, boff,
                                Gf, Df, F, gaps) > 0.0:
            hi *= 4.0
            if hi > F_RUNAWAY * rmin:
                return c
        lo = 0.0
        for _ in range(200):
            mid = math.sqrt(lo * hi) if lo > 0.0 else 0.5 * hi
            if _restart_residual(c, mid, c_ent, entry_bubble, offsets, entry_contact, radii,
                                 boff, Gf, Df, F, gaps) > 0.0:
                lo = mid
            else:
                hi = mid
            if hi - lo <= 1e-15 * hi:
                break
        Fnew[n] = 0.5 * (lo + hi)
    for n in range(starts.shape[0]):
        F[starts[n]] = weights[n] * Fnew[n]
    return -1


@njit(cache=True)
def _definite_shifts(offsets, entry_contact, boff, Hf, use, shifts):
    """Per bubble, the smallest diagonal shift τ ≥ 0 (from mwsim.models.linalg.next_shift)
    with ∇²Φ_b − τ I negative definite on the entries whose contact is in ``use``;
    returns the first bubble that needed a shift (−1: none)."""
    nb = offsets.shape[0] - 1
    first = -1
    for b in range(nb):
        shifts[b] = 0.0
        lo = offsets[b]
        k = offsets[b + 1] - lo
        idx = np.empty(k, dtype=np.int64)
        n = 0
        for i in range(k):
            if use[entry_contact[lo + i]]:
                idx[n] = i
                n += 1
        if n == 0:
            continue
        L = np.zeros((n, n))
        tau = 0.0
        while True:
            for a in range(n):
                for q in range(a + 1):
                    L[a, q] = -Hf[boff[b] + idx[a] * k + idx[q]]
                L[a, a] += tau
            if cholesky_in_place(L, n):
                break
            tau = next_shift(tau)
            if tau > 1e12:
                break
        shifts[b] = tau
        if tau > 0.0 and first < 0:
            first = b
    return first


@njit(cache=True)
def _closest_loaded_pair(offsets, entry_contact, dirs, F):
    """(bubble, contact, contact, cos θ) of the two most nearly parallel loaded entries of
    one bubble (distinct contacts)."""
    best = -2.0
    bb, ci, cj = -1, -1, -1
    nb = offsets.shape[0] - 1
    for b in range(nb):
        for e in range(offsets[b], offsets[b + 1]):
            if F[entry_contact[e]] <= 0.0:
                continue
            for q in range(e + 1, offsets[b + 1]):
                if F[entry_contact[q]] <= 0.0 or entry_contact[q] == entry_contact[e]:
                    continue
                c = dirs[e, 0] * dirs[q, 0] + dirs[e, 1] * dirs[q, 1] + dirs[e, 2] * dirs[q, 2]
                if c > best:
                    best = c
                    bb, ci, cj = b, entry_contact[e], entry_contact[q]
    return bb, ci, cj, best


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


def _projected_gradient(F, g) -> float:
    """max |P g| over the contacts: g where F > 0, its positive part where F = 0 (the KKT
    residual of max Π* subject to F ≥ 0; a length, R0)."""
    return float(np.abs(np.where(F > 0.0, g, np.maximum(g, 0.0))).max())


class ExtendedProblem:
    """The inner problem of one contact table under the extended law, with the state of
    its solution (forces, ∇²Φ_b blocks) kept for the linearisation (Newton, the
    preconditioner)."""

    def __init__(self, graph: ContactGraph):
        cs = graph.contacts
        self.radii = np.ascontiguousarray(graph.radii, dtype=np.float64)
        self.offsets = np.ascontiguousarray(graph.offsets, dtype=np.int64)
        self.entry_contact = np.ascontiguousarray(graph.entry_contact, dtype=np.int64)
        self.entry_bubble = np.ascontiguousarray(graph.entry_bubble, dtype=np.int64)
        self.c_ent = np.ascontiguousarray(graph.c_ent, dtype=np.int64)
        self.gaps = np.ascontiguousarray(cs.gap, dtype=np.float64)
        self.a = np.asarray(cs.a)
        self.b = np.asarray(cs.b)
        normal = np.asarray(cs.normal, dtype=np.float64)
        self.dirs = np.ascontiguousarray(np.asarray(graph.entry_sign, dtype=np.float64)[:, None]
                                         * normal[self.entry_contact])
        self.m = self.gaps.shape[0]
        self.boff = _block_offsets(self.offsets)
        self.Gf, self.Df = _coupling_blocks(self.offsets, self.dirs, self.boff)
        # (row, col) contact pairs of every block entry, for assembling H
        self._rows, self._cols = _block_pairs(self.offsets, self.entry_contact, self.boff)
        self.forces = np.zeros(self.m)
        self.xe = np.zeros(self.entry_contact.shape[0])
        self.pot = np.zeros(self.offsets.shape[0] - 1)
        self.Hf = np.zeros(self.boff[-1])

    def evaluate(self, F):
        """(Π*(F), g(F)), leaving x, the potentials and the blocks at F."""
        _evaluate(self.offsets, self.entry_contact, self.radii, self.boff, self.Gf, self.Df,
                  F, self.xe, self.pot, self.Hf)
        g = np.empty(self.m)
        _gradient(self.entry_contact, self.entry_bubble, self.radii, self.xe, self.gaps, g)
        return float(self.pot.sum() - F @ self.gaps), g

    def hessian(self, use, shifts=None):
        """H = Σ_b ∇²Φ_b (sparse, m × m) restricted to the contacts ``use``, each bubble's
        block shifted by −shifts[b] on its diagonal."""
        import scipy.sparse as sp

        vals = self._shifted_blocks(shifts)
        keep = use[self._rows] & use[self._cols]
        H = sp.coo_matrix((vals[keep], (self._rows[keep], self._cols[keep])),
                          shape=(self.m, self.m)).tocsc()
        idx = np.flatnonzero(use)
        return H[idx][:, idx], idx

    def _shifted_blocks(self, shifts) -> np.ndarray:
        """The flat ∇²Φ_b blocks, each bubble's diagonal shifted by −shifts[b] (None: none)."""
        vals = self.Hf.copy()
        if shifts is not None and np.any(shifts > 0):
            for q in np.flatnonzero(shifts > 0):
                k = self.offsets[q + 1] - self.offsets[q]
                vals[self.boff[q] + np.arange(k) * (k + 1)] -= shifts[q]
        return vals

    def dense_hessian(self, use, shifts=None) -> np.ndarray:
        """H of :meth:`hessian` as a dense array over the contacts ``use`` (in index order),
        assembled directly: for the small and medium systems of one packing this is far
        cheaper than scipy's sparse constructors and factorisation."""
        vals = self._shifted_blocks(shifts)
        where = np.full(self.m, -1, np.int64)
        idx = np.flatnonzero(use)
        where[idx] = np.arange(idx.size)
        r, c = where[self._rows], where[self._cols]
        keep = (r >= 0) & (c >= 0)
        H = np.zeros((idx.size, idx.size))
        np.add.at(H, (r[keep], c[keep]), vals[keep])
        return H

    def newton_direction(self, use, shifts, g_use) -> np.ndarray:
        """d solving −H d = g on the contacts ``use`` (H shifted per bubble to negative
        definiteness, so −H is symmetric positive definite): Cholesky of the dense matrix
        up to DENSE_NEWTON contacts, sparse LU above (or where Cholesky finds −H not
        numerically definite)."""
        from scipy.linalg import LinAlgError, cho_factor, cho_solve
        from scipy.sparse.linalg import splu

        from mwsim.engine.newton import single_threaded_blas

        if g_use.size <= DENSE_NEWTON:
            A = -self.dense_hessian(use, shifts)
            try:
                with single_threaded_blas():
                    return cho_solve(cho_factor(A, check_finite=False), g_use,
                                     check_finite=False)
            except LinAlgError:
                pass
        H, _idx = self.hessian(use, shifts)
        return splu((-H).tocsc()).solve(g_use)

    def shifts(self, use):
        """Per-bubble shifts to negative definiteness on ``use``, and the first bubble that
        needed one (−1: none)."""
        sh = np.zeros(self.offsets.shape[0] - 1)
        first = _definite_shifts(self.offsets, self.entry_contact, self.boff, self.Hf,
                                 np.ascontiguousarray(use), sh)
        return sh, int(first)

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
        """Forces maximising Π* from the warm start F0 (into ``forces``); returns the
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
        rmin = float(self.radii.min())
        for it in range(maxiter):
            psi, g = self.evaluate(F)
            starts = np.flatnonzero((F <= 0.0) & (g > 0.0))
            if starts.size:
                self._restart(F, starts)
                psi, g = self.evaluate(F)
            pg = _projected_gradient(F, g)
            if pg < tol:
                self.forces = F
                self._final_checks()
                return it
            eps = min(EPS_ACTIVE * float(F.max()), float(np.abs(F - np.maximum(F + g, 0.0)).max()))
            release = (F > 0.0) & (F <= eps) & (g < 0.0)
            free = (F > 0.0) & ~release
            shifts, _first = self.shifts(free)
            d = np.zeros(m)
            idx = np.flatnonzero(free)
            if idx.size:
                d[idx] = self.newton_direction(free, shifts, g[idx])
            d[release] = -F[release]
            t = 1.0
            for _ls in range(60):
                Ft = np.maximum(F + t * d, 0.0)
                Ft[release] = 0.0
                psi_t, g_t = self.evaluate(Ft)
                if psi_t >= psi + ARMIJO * float(g @ (Ft - F)) or (
                        t == 1.0 and (psi_t >= psi - 1e-15 * (1.0 + abs(psi))
                                      or _projected_gradient(Ft, g_t) <= 0.5 * pg)):
                    # near the maximum Π* changes below its own round-off: a full Newton
                    # step that halves the projected gradient is taken as it is
                    break
                t *= 0.5
            else:
                if pg < 1e3 * tol:
                    self.evaluate(F)
                    self.forces = F
                    self._final_checks()
                    return it
                raise ConvergenceError("extended Morse-Witten inner solve: no ascent along "
                                       "the Newton direction")
            F = Ft
            runaway = np.flatnonzero(F > F_RUNAWAY * rmin)
            if runaway.size:
                self.forces = F
                bub = int(self.entry_bubble[self.c_ent[runaway[0], 0]])
                raise self.no_solution(bub, "its forces run away")
        self.forces = F
        raise ConvergenceError(f"extended Morse-Witten inner solve did not converge in "
                               f"{maxiter} Newton iterations ({m} contacts)")

    def _restart(self, F, starts):
        """Exact 1-D restarts of ``starts``, each damped by 1/max(n_a, n_b)."""
        eb = self.entry_bubble[self.c_ent[starts, 0]]
        second = self.c_ent[starts, 1]
        eb2 = np.where(second >= 0, self.entry_bubble[np.maximum(second, 0)], eb)
        count = np.bincount(np.concatenate([eb, eb2[eb2 != eb]]),
                            minlength=self.offsets.shape[0] - 1)
        w = 1.0 / np.maximum(count[eb], count[eb2])
        bad = _restart(np.ascontiguousarray(starts, dtype=np.int64), w, self.c_ent,
                       self.entry_bubble, self.offsets, self.entry_contact, self.radii,
                       self.boff, self.Gf, self.Df, F, self.gaps, float(self.radii.min()))
        if bad >= 0:
            self.forces = F
            raise self.no_solution(int(self.entry_bubble[self.c_ent[bad, 0]]),
                                   f"contact {bad} cannot be loaded to its gap (its force "
                                   f"runs away)")

    def _final_checks(self):
        """Angles between loaded contacts, then negative definiteness per bubble."""
        F = self.forces
        b, ci, cj, c = _closest_loaded_pair(self.offsets, self.entry_contact, self.dirs, F)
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
        with its own image)."""
        diag = np.bincount(self._rows[self._rows == self._cols],
                           weights=self.Hf[self._diag_positions()], minlength=self.m)
        k = np.zeros(self.m)
        on = (self.forces > 0.0) & (diag < 0.0) & (self.a != self.b)
        k[on] = -1.0 / diag[on]
        return k

    def _diag_positions(self):
        """Positions in the flat blocks of the entries whose row and column contact agree."""
        return np.flatnonzero(self._rows == self._cols)


# ---------------------------------------------------------------------------
# the law
# ---------------------------------------------------------------------------

def _self_stiffness(f):
    """−1/(s + s₂ + s₃)'(f) of one side (γ), +inf where f ≤ 0 or the self-term has turned
    (no compliance from that side)."""
    f = np.asarray(f, dtype=np.float64)
    on = f > 0.0
    comp = np.zeros(f.shape)
    comp[on] = -(s_prime(f[on]) + s2_prime(f[on]) + s3_prime(f[on]))
    out = np.full(f.shape, np.inf)
    good = on & (comp > 0.0)
    out[good] = 1.0 / comp[good]
    return out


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
        """k_c = 1/(−(s + s₂)'(F/R_a) − (s + s₂)'(F/R_b)) per contact (walls: a's side
        only; 0 where F = 0 or a == b): the flat-film stiffness of the self-terms."""
        a = np.asarray(a)
        b = np.asarray(b)
        radii = np.asarray(radii, dtype=np.float64)
        F = np.asarray(forces, dtype=np.float64)
        ka = _self_stiffness(F / radii[a])
        kb = np.where(b >= 0, _self_stiffness(F / radii[np.maximum(b, 0)]), np.inf)
        with np.errstate(divide="ignore"):
            k = 1.0 / (1.0 / ka + 1.0 / kb)
        k[(F <= 0.0) | (a == b) | ~np.isfinite(k)] = 0.0
        return k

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
