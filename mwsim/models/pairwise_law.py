r"""The pairwise laws (two-body, harmonic, Hertz) behind the contact-law interface.

Each contact on its own: F_c = law(d_c) (:func:`mwsim.models.pairwise.pair_law`), with
σ = R_a + R_b and R̄ = σ/2 for a bubble pair, σ = R̄ = R_a for a wall (the wall as a mirror
bubble). The "x on each side" of a pairwise contact is the overlap x = d/σ − 1 on both
sides: the film sits at R_a(1 + x) from a and R_b(1 + x) from b (the overlap split in
proportion to the radii). Units: lengths R0, forces γR0, energies γR0², k in γR0².

Validity (docs/models.md "Validity"): a pairwise law is a weak-deformation law like
Morse-Witten, compared with it where the Morse-Witten law holds, f < 1. Its contacts are
checked against f < 1 and against the overlap ξ = 1 − d/σ = −x (eq. overlap) that a
Morse-Witten contact reaches at f = 1 on its own, ξ₁ = −s(1) = (ln 8π − 5/6)/(4π) ≈ 0.190
(the self term of eq. interactionlaw): an overlap that a Morse-Witten bubble carries only
past its validity. The overlap bound holds whatever the stiffness, so a soft law whose
bubbles sink into each other is reported even while its forces stay small.

Default stiffness of the harmonic and Hertz laws: the k with which a contact between two
bubbles of radius R0 carries f = 1 at ξ₁, the force and deformation of a Morse-Witten
contact at the edge of its validity (f = F/(γR0) = k ξ^p/σ with σ = 2R0, p = 1 harmonic,
3/2 Hertz): k = 2/ξ₁ ≈ 10.51 and k = 2/ξ₁^(3/2) ≈ 24.10 γR0². Both bounds then meet at
the same contact for such a pair, and the comparison with Morse-Witten is made at the
forces and deformations of its own range.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from mwsim.models.law import ContactGraph, ContactLaw, LawSolution, Parameter
from mwsim.models.morse_witten import F_VALID, LAMBDA
from mwsim.models.pairwise import LACASSE, PairwiseLaw, pair_law, two_body_force

#: ξ₁ = −s(1): the overlap 1 − d/σ of a lone Morse-Witten contact at f = F_VALID = 1
#: (self term s(f) = (f/4π) ln(f/Λ) of eq. interactionlaw), ≈ 0.190; the overlap bound
#: of every pairwise law.
OVERLAP_BOUND = -F_VALID / (4.0 * math.pi) * math.log(F_VALID / LAMBDA)
#: Default harmonic k (γR0²): f = 1 at ξ₁ for two bubbles of radius R0 (σ = 2R0).
HARMONIC_K = 2.0 * F_VALID / OVERLAP_BOUND
#: Default Hertz k (γR0²): f = 1 at ξ₁ for two bubbles of radius R0 (σ = 2R0).
HERTZ_K = 2.0 * F_VALID / OVERLAP_BOUND ** 1.5


@njit(cache=True)
def pairwise_contact_forces(a, b, distance, radii, offsets, cidx, law, p0, p1):
    """A pairwise law over a contact table in one pass: (F, U total, dF/dd, x per entry,
    energy per bubble). Contact c: σ = R_a + R_b and R̄ = σ/2 for a pair, σ = R̄ = R_a for
    a wall (b < 0); x = d/σ − 1 on both sides; each contact's energy is split between its
    bubbles in proportion to their radii (R_b/σ; all of it to the bubble at a wall)."""
    m = a.shape[0]
    F = np.empty(m)
    dF = np.empty(m)
    Uc = np.empty(m)
    x = np.empty(m)
    U = 0.0
    for c in range(m):
        ra = radii[a[c]]
        if b[c] >= 0:
            sigma = ra + radii[b[c]]
            rbar = 0.5 * sigma
        else:
            sigma = ra
            rbar = ra
        F[c], Uc[c], dF[c] = pair_law(law, p0, p1, distance[c], sigma, rbar)
        U += Uc[c]
        x[c] = distance[c] / sigma - 1.0
    nb = offsets.shape[0] - 1
    xe = np.empty(cidx.shape[0])
    be = np.zeros(nb)
    for q in range(nb):
        Rq = radii[q]
        for e in range(offsets[q], offsets[q + 1]):
            c = cidx[e]
            xe[e] = x[c]
            be[q] += Uc[c] if b[c] < 0 else Uc[c] * Rq / (radii[a[c]] + radii[b[c]])
    return F, U, dF, xe, be


class PairwiseContactLaw(ContactLaw):
    """Common part of the pairwise laws: F_c from the contact's own centre distance.

    ``kernel_law()`` gives the :class:`mwsim.models.pairwise.PairwiseLaw` (law id and its
    two numbers) that the numba kernels take.
    """

    max_step = 0.1
    #: ξ bound of the validity report (module docstring)
    overlap_bound = OVERLAP_BOUND

    def kernel_law(self) -> PairwiseLaw:
        """The law as the fused pairwise kernels take it (name and parameters)."""
        raise NotImplementedError

    def overlap_of_force(self, forces, sigma, rbar) -> np.ndarray:
        """ξ = 1 − d/σ at which each contact carries F (γR0), with rest length σ and
        force scale R̄ (R0): the inverse of the law, which depends on d alone."""
        raise NotImplementedError

    def validity(self, forces, radius_a, radius_b=None, *, warn: bool = True,
                 where: str = "result"):
        """ValidityReport against f < ``validity_bound`` on either side and ξ <
        ``overlap_bound``, ξ from each contact's force (σ = R_a + R_b, R̄ = σ/2 for a
        pair; σ = R̄ = R_a for a wall: ``radius_b`` NaN or None)."""
        from mwsim.engine.validity import check_validity

        F = np.asarray(forces, dtype=np.float64)
        ra = np.broadcast_to(np.asarray(radius_a, dtype=np.float64), F.shape)
        rb = np.full(F.shape, np.nan) if radius_b is None else np.broadcast_to(
            np.asarray(radius_b, dtype=np.float64), F.shape)
        pair = np.isfinite(rb) & (rb > 0)
        sigma = np.where(pair, ra + np.where(pair, rb, 0.0), ra)
        rbar = np.where(pair, 0.5 * sigma, ra)
        xi = self.overlap_of_force(F, sigma, rbar)
        return check_validity(F, ra, rb, bound=self.validity_bound, warn=warn, where=where,
                              law=self, overlaps=xi, overlap_bound=self.overlap_bound)

    def validity_meaning(self) -> str:
        """What a contact past f = 1 or ξ₁ means for a pairwise law."""
        return (f"past f = {self.validity_bound:g} or an overlap ξ = 1 − d/σ of "
                f"{self.overlap_bound:.3f} (a lone Morse-Witten contact's at f = 1) the "
                f"bubbles are outside the weak-deformation regime in which the "
                f"{self.name} law stands for bubbles and is compared with Morse-Witten "
                f"(docs/models.md, Validity)")

    def solve(self, graph: ContactGraph, warm, tol: float) -> LawSolution:
        """Forces, energies and dF/dd of every contact in one pass (no iteration)."""
        cs = graph.contacts
        kl = self.kernel_law()
        p0, p1 = kl.params
        F, U, dF, xe, be = pairwise_contact_forces(cs.a, cs.b, cs.distance, graph.radii,
                                                   graph.offsets, graph.entry_contact,
                                                   kl.law_id, p0, p1)
        return LawSolution(F, xe, be, float(U), stiffness=dF)

    def contact_stiffness(self, ev) -> np.ndarray:
        """−dF/dd per contact (0 where open and for a bubble's own image)."""
        cs = ev.contacts
        k = -np.asarray(ev.stiffness, dtype=np.float64)
        k[~(k > 0.0) | (np.asarray(cs.a) == np.asarray(cs.b))] = 0.0
        return k

    def contact_coupling(self, ev):
        """diag(dF/dd): a pairwise contact force depends on its own distance only."""
        import scipy.sparse as sp
        return sp.diags(np.asarray(ev.stiffness, dtype=np.float64))

    def newton_step(self, ev, n_bubbles: int, mu: float, cache: dict | None = None):
        """dX from the sparse pairwise Jacobian (mwsim.engine.newton.pairwise_jacobian)."""
        from mwsim.engine.newton import pairwise_newton_step
        return pairwise_newton_step(ev, n_bubbles, mu)

    def dense_jacobian(self, ev, n_bubbles: int) -> np.ndarray:
        """J = ∂r/∂X, dense (mwsim.engine.newton.pairwise_jacobian)."""
        from mwsim.engine.newton import pairwise_jacobian
        return pairwise_jacobian(ev, n_bubbles).toarray()


class TwoBodyLaw(PairwiseContactLaw):
    """Lacasse et al. (1996) / Mason et al. (1997) two-body law, paper eq. masonlaw:
    f(x) = κ(z) α(z) [(1+x)^(−3) − 1]^(α(z)−1) / (1+x)^4 for x < 0, f = F/(γR̄).

    ``z``: coordination number choosing κ(z), α(z) from Lacasse's Table 1 (6, 8 or 12);
    not set, the scene's lattice coordination (``Scene.coordination``) where it has one,
    else 6 (the value the paper uses for its two-body curves).
    """

    name = "two-body"
    aliases = ("twobody", "two_body")
    summary = "Lacasse/Mason two-body law, κ(z), α(z) (paper eq. masonlaw)"
    parameters = (Parameter("z", "int", "coordination number of Lacasse's table (default: "
                            "the lattice's coordination, else 6)", choices=tuple(LACASSE)),)

    def for_scene(self, scene) -> "TwoBodyLaw":
        """The law with z filled in from the scene's lattice coordination (else 6)."""
        if self.z is not None:
            return self
        z = getattr(scene, "coordination", None)
        return TwoBodyLaw(z=z if z in LACASSE else 6)

    def kernel_law(self) -> PairwiseLaw:
        """PairwiseLaw("two-body", z) (z = 6 while unset)."""
        return PairwiseLaw("two-body", z=6 if self.z is None else self.z)

    def error_model_name(self) -> str:
        """The table of :mod:`mwsim.models.model_error` for this law's z."""
        return f"two-body z={self.kernel_law().z}"

    def overlap_of_force(self, forces, sigma, rbar) -> np.ndarray:
        """ξ with f(−ξ) = F/R̄ (eq. masonlaw, :func:`mwsim.models.pairwise.two_body_force`),
        by bisection on ξ ∈ [0, 1) (f rises with ξ), vectorised over the contacts (the
        scalar inverse is mwsim.models.pairwise.two_body_overlap)."""
        z = self.kernel_law().z
        f = np.asarray(forces, dtype=np.float64) / np.asarray(rbar, dtype=np.float64)
        lo = np.zeros_like(f)
        hi = np.full_like(f, 1.0 - 1e-9)
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            above = two_body_force(-mid, z) > f
            hi = np.where(above, mid, hi)
            lo = np.where(above, lo, mid)
        return np.where(f > 0, 0.5 * (lo + hi), 0.0)


class HarmonicLaw(PairwiseContactLaw):
    """Harmonic repulsion U = (k/2)(1 − d/σ)², F = (k/σ)(1 − d/σ) for d < σ.

    ``k`` defaults to HARMONIC_K = 2/ξ₁ ≈ 10.51 γR0², f = 1 at the overlap ξ₁ of a lone
    Morse-Witten contact at f = 1 for two bubbles of radius R0 (module docstring).
    """

    name = "harmonic"
    summary = "harmonic repulsion U = (k/2)(1 − d/σ)²"
    parameters = (Parameter("k", "float", "stiffness (default 2/ξ₁: f = 1 at a lone "
                            "Morse-Witten contact's overlap at f = 1, docs/models.md)",
                            default=HARMONIC_K, min=0.0, min_open=True, units="γR0²"),)

    def kernel_law(self) -> PairwiseLaw:
        """PairwiseLaw("harmonic", k)."""
        return PairwiseLaw("harmonic", k=self.k)

    def overlap_of_force(self, forces, sigma, rbar) -> np.ndarray:
        """ξ = Fσ/k."""
        return np.asarray(forces, dtype=np.float64) * sigma / self.k


class HertzLaw(PairwiseContactLaw):
    """Hertzian repulsion U = (2k/5)(1 − d/σ)^(5/2), F = (k/σ)(1 − d/σ)^(3/2) for d < σ.

    ``k`` defaults to HERTZ_K = 2/ξ₁^(3/2) ≈ 24.10 γR0², f = 1 at the overlap ξ₁ of a lone
    Morse-Witten contact at f = 1 for two bubbles of radius R0 (module docstring).
    """

    name = "hertz"
    aliases = ("hertzian",)
    summary = "Hertzian repulsion U = (2k/5)(1 − d/σ)^(5/2)"
    parameters = (Parameter("k", "float", "stiffness (default 2/ξ₁^(3/2): f = 1 at a lone "
                            "Morse-Witten contact's overlap at f = 1, docs/models.md)",
                            default=HERTZ_K, min=0.0, min_open=True, units="γR0²"),)

    def kernel_law(self) -> PairwiseLaw:
        """PairwiseLaw("hertz", k)."""
        return PairwiseLaw("hertz", k=self.k)

    def overlap_of_force(self, forces, sigma, rbar) -> np.ndarray:
        """ξ = (Fσ/k)^(2/3)."""
        return (np.asarray(forces, dtype=np.float64) * sigma / self.k) ** (2.0 / 3.0)
