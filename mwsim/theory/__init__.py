"""Closed forms of the theory: capillary trains (Bo → 0 and Appendix A), lattices."""
