"""Geometry: the box (periodic or open), walls (signed-distance planes), neighbour lists
and the contact table. Models see distances and directions only through these objects.

Public names: Box, Wall, Walls, capillary_walls, plates, validate_walls, ContactSet,
find_contacts, NeighbourList, DEFAULT_CUTOFF, DEFAULT_SKIN (see each module's docstring).
"""

from mwsim.geometry.box import Box
from mwsim.geometry.walls import Wall, Walls, capillary_walls, plates, validate_walls, as_walls
from mwsim.geometry.contacts import ContactSet, find_contacts
from mwsim.geometry.neighbours import NeighbourList, DEFAULT_CUTOFF, DEFAULT_SKIN

__all__ = ["Box", "Wall", "Walls", "capillary_walls", "plates", "validate_walls", "as_walls",
           "ContactSet", "find_contacts", "NeighbourList", "DEFAULT_CUTOFF", "DEFAULT_SKIN"]
