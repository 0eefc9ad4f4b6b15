r"""A toy many-body contact law, written against the contact-law interface alone.

It is the acceptance test of that interface (docs/laws.md): one file, one
``mwsim.models.register`` call, and FIRE, L-BFGS, Newton, the preconditioner, the scenario
schema and its docs serve it without knowing it.

Each bubble b stores an energy that couples all its contacts,

    E_b = (k/2) Q_b + (λ/4) (Q_b² − Σ_{e∈b} ξ_e⁴),   Q_b = Σ_{e∈b} ξ_e²,   ξ_e = w_e δ_c,

with δ_c = σ_c − d_c > 0 the overlap of contact c (σ = R_a + R_b; a wall: σ = R_a) and
w_e = R_q/σ_c the share of bubble q of entry e (1 at a wall), so the contact planes sit at
R_q (1 + x) with x = −δ/σ on both sides, as for the pairwise laws. The contact force is

    F_c = −∂U/∂d_c = Σ_{e∈c} w_e ξ_e (k + λ (Q_b − ξ_e²)):

each contact stiffens with the squared overlaps of its bubbles' other contacts, so it
depends on every contact of both bubbles (λ = 0 is a harmonic-like pairwise law), and it
vanishes with its own overlap (no force at first touch). Units: k in γ, λ in γ/R0²,
lengths R0, forces γR0.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from mwsim.models.law import ContactGraph, ContactLaw, LawSolution, Parameter


class ToyVolumeLaw(ContactLaw):
    """The toy law of the module docstring: ``k`` (γ) per contact, ``coupling`` λ (γ/R0²)
    by each bubble's other overlaps."""

    name = "toy-volume"
    aliases = ("toy",)
    summary = "toy many-body law: E_b = (k/2) Σ ξ² + (λ/2) (Σ ξ)²"
    parameters = (Parameter("k", "float", "stiffness of each contact", default=50.0, min=0.0,
                            min_open=True, units="γ"),
                  Parameter("coupling", "float", "stiffening λ by a bubble's other overlaps",
                            default=200.0, min=0.0, units="γ/R0²"))

    def _shares(self, graph: ContactGraph):
        cs = graph.contacts
        a = np.asarray(cs.a, np.int64)
        b = np.asarray(cs.b, np.int64)
        R = graph.radii
        sigma = np.where(b >= 0, R[a] + R[np.maximum(b, 0)], R[a])
        delta = np.maximum(0.0, sigma - np.asarray(cs.distance))
        q = np.asarray(graph.entry_bubble, np.int64)
        c = np.asarray(graph.entry_contact, np.int64)
        w = np.where(b[c] >= 0, R[q] / sigma[c], 1.0)
        return sigma, delta, q, c, w

    def solve(self, graph: ContactGraph, warm, tol: float) -> LawSolution:
        """Closed form: ξ, Q_b, then F_c and E_b (no iteration, no warm start)."""
        sigma, delta, q, c, w = self._shares(graph)
        xi = w * delta[c]
        Q = np.bincount(q, weights=xi * xi, minlength=graph.n_bubbles)
        per_entry = w * xi * (self.k + self.coupling * (Q[q] - xi * xi))
        F = np.bincount(c, weights=per_entry, minlength=len(graph.contacts))
        quartic = np.bincount(q, weights=xi ** 4, minlength=graph.n_bubbles)
        E = 0.5 * self.k * Q + 0.25 * self.coupling * (Q * Q - quartic)
        return LawSolution(F, -delta[c] / sigma[c], E, float(E.sum()))

    def coupling_matrix(self, ev) -> sp.csr_matrix:
        """K = ∂F/∂d (m × m), with the Hessian of E_b in the entries,
        H_ef = δ_ef (k + λ (Q_b − 3 ξ_e²)) + 2 λ ξ_e ξ_f, K = −W H Wᵀ (W: contact × entry
        shares w_e)."""
        graph = ContactGraph(ev.contacts, ev.radii, ev.offsets, ev.entry_contact,
                             ev.entry_sign, None, _entry_bubble(ev.offsets))
        _sigma, delta, q, c, w = self._shares(graph)
        w = np.where(delta[c] > 0, w, 0.0)           # open contacts carry nothing
        xi = w * delta[c]
        Q = np.bincount(q, weights=xi * xi, minlength=graph.n_bubbles)
        m, n = len(ev.contacts), graph.n_bubbles
        diag = np.bincount(c, weights=w * w * (self.k + self.coupling * (Q[q] - 3 * xi * xi)),
                           minlength=m)
        V = sp.csr_matrix((w * xi, (c, q)), shape=(m, n))   # contact × bubble: w_e ξ_e
        return (-sp.diags(diag) - 2.0 * self.coupling * (V @ V.T)).tocsr()

    def contact_coupling(self, ev):
        """∂F/∂d for Newton (:meth:`coupling_matrix`)."""
        return self.coupling_matrix(ev)

    def contact_stiffness(self, ev) -> np.ndarray:
        """−∂F_c/∂d_c ≥ 0 per contact (0 for a bubble's own image)."""
        k = -self.coupling_matrix(ev).diagonal()
        k[np.asarray(ev.contacts.a) == np.asarray(ev.contacts.b)] = 0.0
        return np.maximum(k, 0.0)


def _entry_bubble(offsets) -> np.ndarray:
    """The bubble of each CSR entry."""
    counts = np.diff(np.asarray(offsets))
    return np.repeat(np.arange(counts.shape[0]), counts)
