"""The engine: scene state, the inner contact-force solve, relaxation (FIRE, Newton, L-BFGS).

Public names (imported lazily): Scene, gravity_from_tilt (state); relax, RelaxResult,
ContactTable, ForceField (relax); solve_contact_forces, InnerProblem (inner);
ValidityReport, check_validity (validity). See docs/engine.md.
"""

from __future__ import annotations

from mwsim._lazy import lazy_getattr

_LAZY = {
    "Scene": "mwsim.engine.state",
    "gravity_from_tilt": "mwsim.engine.state",
    "relax": "mwsim.engine.relax",
    "RelaxResult": "mwsim.engine.relax",
    "ContactTable": "mwsim.engine.relax",
    "ForceField": "mwsim.engine.relax",
    "solve_contact_forces": "mwsim.engine.inner",
    "InnerProblem": "mwsim.engine.inner",
    "ValidityReport": "mwsim.engine.validity",
    "check_validity": "mwsim.engine.validity",
}

__all__ = sorted(_LAZY)


__getattr__ = lazy_getattr(__name__, _LAZY)
