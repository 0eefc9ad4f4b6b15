"""Surface Evolver cross-check of the Morse-Witten law (paper, "Surface Evolver simulations").

One bubble (R0 = 1, volume 4π/3, tension γ = 1) confined by one-sided planes (the scenario
forms, and the cells of mwsim.evolver.cells: plates, capillary, cube, fcc, bcc, monolayers)
with a zero contact angle, meshed as an octant with mirror planes; forces on the planes by virtual work
(F = −dE/dw, central difference on the converged mesh) cross-checked against p·A and compared
with the Morse-Witten predictions. See docs/evolver.md.
"""

from mwsim.evolver.cells import (KIND_PARAMETERS, bcc_cell, capillary_cell, cell_of_kind,
                                 cube_cell, fcc_cell, hexagonal_monolayer_cell, plates_cell,
                                 square_monolayer_cell)
from mwsim.evolver.datafile import (BUBBLE_VOLUME, EvolverCell, Plane, cell_from_scenario,
                                    initial_mesh, write_datafile)
from mwsim.evolver.run import (EvolverFailed, EvolverNotFound, EvolverResult, LevelResult,
                               PlaneResult, extrapolated_force, find_evolver, format_result,
                               group_force, morse_witten_forces, run_cell)

__all__ = ["BUBBLE_VOLUME", "KIND_PARAMETERS", "EvolverCell", "EvolverFailed", "EvolverNotFound",
           "EvolverResult", "LevelResult", "Plane", "PlaneResult", "bcc_cell", "capillary_cell",
           "cell_from_scenario", "cell_of_kind", "cube_cell", "extrapolated_force", "fcc_cell",
           "find_evolver", "format_result", "group_force", "hexagonal_monolayer_cell",
           "initial_mesh", "morse_witten_forces", "plates_cell", "run_cell",
           "square_monolayer_cell", "write_datafile"]
