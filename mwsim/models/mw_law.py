r"""The Morse-Witten law behind the contact-law interface.

At every configuration all contact forces of the packing come at once from the inner
problem (:mod:`mwsim.engine.inner`): each bubble's displacements are the gradient of a
concave potential, x = ∇Φ(f) (eq. interactionlaw with the self-term s(f) and the Green's
function G(θ_ij), eq. green; docs/theory.md "An energy for the engine"), and the forces
maximise Σ_b Φ_b − F·δ under F ≥ 0. The solve is warm-started from the previous
configuration's forces moved along each contact's flat-film stiffness.

Open gaps are candidate contacts when the free surfaces could close them: a bubble's free
surface bulges out by at most |min G| L_b with L_b = Σ_c F_c of its contacts
(BULGE_PER_FORCE = 0.0475, just above |min G(θ)| = |G_MIN| = 0.0468 at θ ≈ 75°,
mwsim.geometry.neighbours.G_MIN), which :meth:`solve` returns per
bubble so the engine can widen the candidate set where needed.

Units: lengths R0, forces γR0, energies γR0².
"""

from __future__ import annotations

import numpy as np

from mwsim.models.law import ContactGraph, ContactLaw, LawSolution
from mwsim.models.morse_witten import F_VALID

from mwsim.geometry.contact_table import MIN_MARGIN, bubble_loads

#: a bound on the outward bulge per unit force of the MW free surface, just above
#: |G_MIN| = |min G(θ)| (the candidate set errs on the safe side)
BULGE_PER_FORCE = 0.0475


class MorseWittenLaw(ContactLaw):
    """Morse-Witten contacts (paper eqs. interactionlaw, green, XBF4): many-body through
    the Green's function of each bubble; no parameters (lengths in R0, γ = 1)."""

    name = "morse-witten"
    aliases = ("mw", "morse_witten")
    summary = "Morse-Witten law: many-body contacts through the Green's function (eq. green)"
    parameters = ()
    warm_start = True
    contact_margin = MIN_MARGIN
    validity_bound = F_VALID
    #: a step larger than the MW range of x would jump outside the model's validity
    max_step = 0.02

    @property
    def neighbour_cutoff(self) -> float:
        """Neighbour-list reach beyond R_a + R_b covering the free-surface bulge (R0)."""
        from mwsim.geometry import DEFAULT_CUTOFF
        return DEFAULT_CUTOFF

    def solve(self, graph: ContactGraph, warm, tol: float) -> LawSolution:
        """The inner problem at fixed centroids, from the warm start ``warm()``."""
        from mwsim.engine.inner import InnerProblem, solve_contact_forces

        cs = graph.contacts
        problem = InnerProblem(graph.radii, graph.offsets, graph.entry_contact, None, cs.gap,
                               contact_normal=cs.normal, entry_sign=graph.entry_sign,
                               c_ent=graph.c_ent, entry_bubble=graph.entry_bubble)
        sol = solve_contact_forces(problem, warm(), tol=tol, overwrite_f0=True)
        return LawSolution(sol.forces, sol.x_entries, sol.bubble_energy, sol.energy,
                           state=problem, iterations=sol.iterations,
                           bulge=self.bulge(graph.offsets, graph.entry_contact, sol.forces))

    def bulge(self, offsets, entry_contact, forces) -> np.ndarray:
        """|min G| L_b per bubble, L_b = Σ_{c of b} F_c (R0)."""
        return BULGE_PER_FORCE * bubble_loads(offsets, entry_contact, forces)

    def warm_stiffness(self, a, b, radii, forces) -> np.ndarray:
        """k_c = 1/(−s'(F/R_a) − s'(F/R_b)) per contact (walls: a's side only; 0 where
        F = 0 or a == b): the flat-film stiffness that moves a warm start
        (mwsim.engine.precondition.mw_contact_stiffness)."""
        from mwsim.engine.precondition import mw_contact_stiffness
        return mw_contact_stiffness(np.ascontiguousarray(a), np.ascontiguousarray(b),
                                    np.ascontiguousarray(radii, dtype=np.float64),
                                    np.ascontiguousarray(forces, dtype=np.float64))

    def contact_stiffness(self, ev) -> np.ndarray:
        """The flat-film stiffness of every contact at ``ev``'s forces (:meth:`warm_stiffness`)."""
        cs = ev.contacts
        return self.warm_stiffness(cs.a, cs.b, ev.radii, ev.forces)

    def newton_step(self, ev, n_bubbles: int, mu: float, cache: dict | None = None):
        """dX from the bordered system with the implicit derivative of the inner solve
        (mwsim.engine.newton.mw_newton_step)."""
        from mwsim.engine.newton import mw_newton_step
        return mw_newton_step(ev, n_bubbles, mu, cache)

    def dense_jacobian(self, ev, n_bubbles: int) -> np.ndarray:
        """J = D − C H_AA⁻¹ B, dense (mwsim.engine.newton.mw_dense_jacobian)."""
        from mwsim.engine.newton import mw_dense_jacobian
        return mw_dense_jacobian(ev, n_bubbles)

    def free_pole(self, directions, f, pole) -> float:
        """r(pole)/R = 1 − Σ_j G(θ_j) f_j (mwsim.models.morse_witten.free_surface)."""
        from mwsim.models.morse_witten import free_surface
        return float(free_surface(directions, f, np.reshape(pole, (1, 3)))[0])

    def definiteness(self, report, table, *, warn: bool = True, where: str = "result"):
        """``report`` with each bubble's margin to the loss of definiteness of ∇²Φ_b =
        diag(s'(f_i)) − G at the forces of ``table`` (the result's ContactTable), where the
        law stops having a solution; a ValidityWarning names the bubble when that margin
        is below DEFINITE_MARGIN_WARN (mwsim.engine.validity.with_definiteness)."""
        from mwsim.engine.validity import with_definiteness
        return with_definiteness(report, table, warn=warn, where=where)

    def validity_meaning(self) -> str:
        """The Morse-Witten law's own range."""
        return f"the Morse-Witten law is meant for f < {self.validity_bound:g}"

    def fire_params(self):
        """max_step 0.02 R0 and dt_max 1.0 (MW relaxations take fewer FIRE steps with the
        larger time step; docs/engine.md "FIRE")."""
        from mwsim.engine.fire import FireParams
        return FireParams(max_step=self.max_step, dt_max=1.0)

    def lbfgs_params(self):
        """max_step 0.02 R0 and the contact-stiffness preconditioner
        (mwsim.engine.precondition; docs/engine.md "L-BFGS")."""
        from mwsim.engine.lbfgs import LbfgsParams
        return LbfgsParams(max_step=self.max_step, precondition=True)

