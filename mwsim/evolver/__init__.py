"""Surface Evolver cross-check of the Morse-Witten law (paper, "Surface Evolver simulations").

One bubble (R0 = 1, volume 4π/3, tension γ = 1) confined by one-sided planes with a zero
contact angle, meshed as an octant with mirror planes; forces on the planes by virtual work
(F = −dE/dw, central difference on the converged mesh) cross-checked against p·A and compared
with the Morse-Witten predictions. See docs/evolver.md.
"""

from mwsim.evolver.datafile import (BUBBLE_VOLUME, EvolverCell, Plane, cell_from_scenario,
                                    initial_mesh, write_datafile)
from mwsim.evolver.run import (EvolverFailed, EvolverNotFound, EvolverResult, LevelResult,
                               PlaneResult, find_evolver, format_result, morse_witten_forces,
                               run_cell)

__all__ = ["BUBBLE_VOLUME", "EvolverCell", "EvolverFailed", "EvolverNotFound", "EvolverResult",
           "LevelResult", "Plane", "PlaneResult", "cell_from_scenario", "find_evolver",
           "format_result", "initial_mesh", "morse_witten_forces", "run_cell", "write_datafile"]
