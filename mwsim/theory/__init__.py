"""Closed forms of the theory: capillary trains (Bo → 0 and Appendix A), lattices, and the
depletion estimate of Appendix B."""

from mwsim.theory.depletion import (DepletionEstimate, depletion_at_contact, depletion_force,
                                    micelle_pressure, surface_free_energy)

__all__ = ["DepletionEstimate", "depletion_at_contact", "depletion_force", "micelle_pressure",
           "surface_free_energy"]
