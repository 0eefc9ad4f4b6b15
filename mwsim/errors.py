"""Exceptions and warnings shared by every part of mwsim.

They carry enough context (bubble index, contact indices, values) that a user can
find the offending part of a scene without a debugger.
"""

from __future__ import annotations


class MwsimError(Exception):
    """Base class of every error raised on purpose by mwsim."""


class InputError(MwsimError, ValueError):
    """Input that makes no sense: names the argument, the value and what is allowed."""


class ContactGeometryError(MwsimError, ValueError):
    """Contact directions that the Morse-Witten law cannot handle (e.g. nearly parallel).

    Attributes
    ----------
    bubble : int or None
        Index of the bubble whose contacts are at fault.
    contacts : tuple of int
        Local (per-bubble) or global contact indices, as documented by the raiser.
    angle_deg : float or None
        The offending angle between two contact directions, in degrees.
    """

    def __init__(self, message: str, bubble: int | None = None,
                 contacts: tuple[int, ...] = (), angle_deg: float | None = None):
        super().__init__(message)
        self.bubble = bubble
        self.contacts = tuple(contacts)
        self.angle_deg = angle_deg


class ModelValidityError(MwsimError, ArithmeticError):
    """The model has no solution here (e.g. ∇²Φ is not negative definite).

    Raised instead of returning a result outside the model's range of validity.
    ``bubble`` and ``contacts`` name where the failure happened; ``last_solvable`` (or
    None) the forces f = F/R_b (γR_b) of that bubble's loaded contacts at the edge of the
    model's solutions, the loss of definiteness of ∇²Φ_b
    (mwsim.engine.validity.no_solution_error).
    """

    def __init__(self, message: str, bubble: int | None = None,
                 contacts: tuple[int, ...] = (), last_solvable=None):
        super().__init__(message)
        self.bubble = bubble
        self.contacts = tuple(contacts)
        self.last_solvable = last_solvable


class ConvergenceError(MwsimError, RuntimeError):
    """An iterative solve did not reach its tolerance within its iteration budget."""


class ValidityWarning(UserWarning):
    """A result exists but lies outside the model's stated validity (e.g. f > 1)."""
