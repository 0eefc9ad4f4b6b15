r"""The contact-law interface: what every interaction law gives the engine.

A law turns a table of candidate contacts (centre distances, gaps, directions, the
per-bubble lists of contacts) into contact forces, in the spirit of ASE's ``Calculator``:
the relaxation methods (FIRE, L-BFGS, Newton), the preconditioner and the validity check
call the methods below and never ask which law it is. Laws are registered by name
(:mod:`mwsim.models`, one registry, as LAMMPS names its pair styles) and take the
parameters they declare (:class:`Parameter`), which the scenario schema, its error
messages and docs/scenarios.md read from the declaration.

Units: lengths R0, forces γR0, energies γR0², stiffnesses γ (force per length).

Conventions shared by every law (docs/laws.md):

* Contact forces are radial, F_c ≥ 0, pushing the two bubbles of a contact apart (a wall
  contact pushes its bubble away from the wall); the residual of bubble b is
  r_b = Σ_c (−F_c u_{b,c}) + F_buoy,b with u_{b,c} the unit vector from b toward c.
* "x on each side": the dimensionless displacement of each side's contact plane from
  its centre (the plane at R_b (1 + x) from b), reported per contact entry.
* The energy, where the law has one, is the work of the contact forces: F_c = −∂U/∂d_c
  at fixed directions (exact for pairwise laws; for Morse-Witten the radial residual omits
  the terms of G(θ) moving with the directions, the energy is Σ_b Φ-based, eq. XBF4's
  potential).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from mwsim.errors import InputError


@dataclass(frozen=True)
class Parameter:
    """One ``[model]`` parameter a law declares: its name, type, default and allowed values.

    ``type`` is "int" or "float"; ``choices`` (a tuple) or ``min`` (with ``min_open`` for a
    strict bound) constrain the value; ``units`` is printed in the docs ("γR0²", "" for a
    pure number). ``default`` None means "not set": the law then chooses (its docstring
    says how, e.g. from the scene).
    """

    name: str
    type: str
    doc: str
    default: Any = None
    choices: tuple | None = None
    min: float | None = None
    min_open: bool = False
    units: str = ""

    def allowed(self) -> str:
        """What values are allowed, in words (for error messages and the docs)."""
        if self.choices is not None:
            return "one of " + ", ".join(repr(c) for c in self.choices)
        kind = "an integer" if self.type == "int" else "a finite number"
        if self.min is None:
            return kind
        return f"{kind} {'>' if self.min_open else '≥'} {self.min:g}"

    def check(self, law: str, value):
        """``value`` converted to the declared type; InputError naming the law, the
        parameter, the value and what is allowed otherwise."""
        bad = InputError(f"model {law!r}: parameter {self.name} = {value!r} not allowed; "
                         f"allowed: {self.allowed()}")
        if isinstance(value, bool):
            raise bad
        try:
            if self.type == "int":
                if isinstance(value, float) and not value.is_integer():
                    raise bad
                v = int(value)
            else:
                v = float(value)
        except (TypeError, ValueError):
            raise bad from None
        if self.type == "float" and not math.isfinite(v):
            raise bad
        if self.choices is not None and v not in self.choices:
            raise bad
        if self.min is not None and (v < self.min or (self.min_open and v == self.min)):
            raise bad
        return v


@dataclass
class LawSolution:
    """What a law returns for one contact table (one configuration).

    forces (m,) F_c ≥ 0 (γR0); x_entries (E,) x of each side in CSR entry order;
    bubble_energy (N,) and energy (γR0²; NaN where the law has none); stiffness (m,)
    dF_c/dd_c (γ; ≤ 0) for laws whose forces depend on their own contact only, else None;
    state: whatever the law needs later to linearise this solution (Newton, the
    preconditioner), opaque to the engine; iterations: work of an iterative solve (0 for
    closed forms); bulge (N,): how far each bubble's free surface may bulge outward under
    these forces (R0), which decides which open gaps are candidate contacts next time,
    None for laws whose contacts are exactly the overlapping pairs.
    """

    forces: np.ndarray
    x_entries: np.ndarray
    bubble_energy: np.ndarray
    energy: float
    stiffness: np.ndarray | None = None
    state: Any = None
    iterations: int = 0
    bulge: np.ndarray | None = None


@dataclass
class ContactGraph:
    """A contact table with its per-bubble lists, as a law receives it.

    contacts: mwsim.geometry.ContactSet (a, b (−1: wall), wall, shift, normal (a → b),
    distance, gap = distance − R_a − R_b (walls: − R_a)); radii (N,); offsets (N+1,),
    entry_contact (E,), entry_sign (E,: +1 on a contact's bubble a, −1 on its b): bubble
    q's entries are offsets[q]:offsets[q+1]; c_ent (m, 2): each contact's entries (lower
    bubble first, −1 for a wall's missing second entry); entry_bubble (E,).
    """

    contacts: Any
    radii: np.ndarray
    offsets: np.ndarray
    entry_contact: np.ndarray
    entry_sign: np.ndarray
    c_ent: np.ndarray
    entry_bubble: np.ndarray

    @property
    def n_bubbles(self) -> int:
        return int(self.offsets.shape[0] - 1)


class ContactLaw(ABC):
    """Base class of every interaction law (see the module docstring).

    A subclass sets the class attributes ``name`` (canonical, lower case), ``aliases``,
    ``summary`` (one line for the docs), ``parameters`` (its :class:`Parameter`
    declarations), and implements :meth:`solve` and :meth:`contact_stiffness`; Newton
    uses :meth:`newton_step`, which by default linearises through
    :meth:`contact_coupling`. Instances are immutable values: ``Law(**params)`` checks
    every parameter against the declaration.

    Class attributes that describe how the engine serves the law:

    * ``warm_start``: the solve is iterative and starts from the previous configuration's
      forces (matched by contact identity), moved along each contact's stiffness.
    * ``contact_margin``: smallest open gap (R0) kept as a candidate contact (a surface
      that bulges can close an open gap; 0 for laws whose contacts are the overlaps).
    * ``neighbour_cutoff``: extra neighbour-list reach beyond R_a + R_b (R0).
    * ``validity_bound``: the dimensionless force f = F/(γR) up to which the law is meant
      to hold (:meth:`validity`).
    """

    name: ClassVar[str] = ""
    aliases: ClassVar[tuple[str, ...]] = ()
    summary: ClassVar[str] = ""
    parameters: ClassVar[tuple[Parameter, ...]] = ()
    warm_start: ClassVar[bool] = False
    contact_margin: ClassVar[float] = 0.0
    neighbour_cutoff: ClassVar[float] = 0.0
    validity_bound: ClassVar[float] = 1.0
    #: the relaxation's largest per-bubble step (R0) for FIRE and L-BFGS
    max_step: ClassVar[float] = 0.1

    def __init__(self, **params):
        declared = {p.name: p for p in self.parameters}
        unknown = sorted(set(params) - set(declared))
        if unknown:
            allowed = ", ".join(declared) or "none"
            raise InputError(f"model {self.name!r}: unknown parameter(s) {', '.join(unknown)}; "
                             f"this law takes: {allowed}")
        values = {}
        for p in self.parameters:
            v = params.get(p.name, p.default)
            values[p.name] = None if v is None else p.check(self.name, v)
        object.__setattr__(self, "_params", values)

    def __getattr__(self, item):
        params = self.__dict__.get("_params", {})
        if item in params:
            return params[item]
        raise AttributeError(f"{type(self).__name__!s} has no attribute {item!r}")

    def __setattr__(self, key, value):
        raise AttributeError(f"{type(self).__name__} is immutable; make a new law with "
                             f"{type(self).__name__}(**params) instead")

    @property
    def params(self) -> dict:
        """The law's parameters, name → value (None: left to the law)."""
        return dict(self._params)

    def __eq__(self, other) -> bool:
        return type(other) is type(self) and other._params == self._params

    def __hash__(self) -> int:
        return hash((type(self), tuple(sorted(self._params.items()))))

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={v!r}" for k, v in self._params.items() if v is not None)
        return f"{type(self).__name__}({args})"

    def describe(self) -> dict:
        """JSON-able ``{"name": ..., "parameters": {...}}`` (what a run reports)."""
        return {"name": self.name, "parameters": self.params}

    # -- binding to a scene --------------------------------------------------
    def for_scene(self, scene) -> "ContactLaw":
        """This law with every parameter the scene decides filled in (default: itself)."""
        return self

    # -- evaluation ----------------------------------------------------------
    @abstractmethod
    def solve(self, graph: ContactGraph, warm, tol: float) -> LawSolution:
        """Contact forces on ``graph`` (:class:`ContactGraph`).

        ``warm()``, when called, gives the previous configuration's forces carried to this
        table (laws with ``warm_start``); ``tol`` is the tolerance of an iterative solve
        (a length, R0). Raises ModelValidityError when the law has no solution here.
        """

    def bulge(self, offsets, entry_contact, forces) -> np.ndarray | None:
        """How far each bubble's free surface may bulge outward (N,) (R0) under contact
        forces (m,) on the per-bubble lists (offsets, entry_contact); None for laws whose
        contacts are exactly the overlapping pairs (no open gap can close)."""
        return None

    def warm_stiffness(self, a, b, radii, forces) -> np.ndarray | None:
        """k_c (γ) per contact (a, b, forces) with which a warm start is moved to a new
        configuration, F ≈ F_prev − k (δ − δ_prev); None: carried as it is."""
        return None

    @abstractmethod
    def contact_stiffness(self, ev) -> np.ndarray:
        """k_c ≥ 0 (γ) of every contact of Evaluation ``ev``: the normal stiffness
        −dF_c/dδ_c the preconditioner assembles (0 for open contacts and a bubble's
        contact with its own periodic image)."""

    def contact_coupling(self, ev):
        """∂F/∂d (m × m, scipy sparse, γ) at fixed directions: how each contact force
        changes with every centre distance (diagonal for pairwise laws; a bubble's own
        contacts couple for many-body laws). Used by the default :meth:`newton_step`."""
        raise NotImplementedError(f"model {self.name!r} gives no contact coupling: "
                                  f"Newton is not available for it")

    def gap_turning(self, ev, n_bubbles: int):
        """T = ∂(Σ_e R_b x_e)/∂X at fixed forces (m × 3N, scipy sparse, or None): how the
        contact displacements a many-body law gives change as the directions between a
        bubble's contacts turn (its coupling depends on the angles θ_ij). None for laws
        whose force depends on the distance alone."""
        return None

    def newton_step(self, ev, n_bubbles: int, mu: float, cache: dict | None = None):
        """dX (N, 3) solving (J − μI) dX = −r at ``ev`` (J = ∂r/∂X, mwsim.engine.newton)."""
        from mwsim.engine.newton import coupled_newton_step
        return coupled_newton_step(ev, n_bubbles, self.contact_coupling(ev), mu,
                                   gap_turning=self.gap_turning(ev, n_bubbles))

    def dense_jacobian(self, ev, n_bubbles: int) -> np.ndarray:
        """J = ∂r/∂X (3N × 3N, dense; tests and small scenes)."""
        from mwsim.engine.newton import coupled_jacobian
        return coupled_jacobian(ev, n_bubbles, self.contact_coupling(ev),
                                gap_turning=self.gap_turning(ev, n_bubbles)).toarray()

    # -- results -------------------------------------------------------------
    def free_pole(self, directions, f, pole) -> float:
        """Distance (units of the bubble's R) from the centre to its free surface along
        the unit vector ``pole``, given the bubble's loaded contact directions (k, 3) and
        their f = F/R: 1 for laws that do not deform the free surface."""
        return 1.0

    def validity(self, forces, radius_a, radius_b=None, *, warn: bool = True,
                 where: str = "result"):
        """ValidityReport of contact forces F (γR0) against ``validity_bound`` on either
        side (f = F/R; ``radius_b`` NaN or None for walls), with ``margin`` = 1 −
        f_max/bound (> 0 inside the law's range) and a ValidityWarning when outside."""
        from mwsim.engine.validity import check_validity
        return check_validity(forces, radius_a, radius_b, bound=self.validity_bound,
                              warn=warn, where=where, law=self)

    def definiteness(self, report, table, *, warn: bool = True, where: str = "result"):
        """``report`` (:meth:`validity` of a result) with the margin to the edge of the
        law's solutions, given the result's ContactTable ``table``: a law whose forces
        maximise a concave potential adds the margin to the loss of its definiteness (the
        Morse-Witten law: mwsim.engine.validity.with_definiteness); the pairwise laws have
        no such edge and return ``report`` unchanged."""
        return report

    def validity_meaning(self) -> str:
        """Why a contact past ``validity_bound`` matters, for the warning."""
        return (f"bubbles are this far outside the weak-deformation regime "
                f"(f < {self.validity_bound:g}) in which the Morse-Witten and pairwise "
                f"pictures are compared")

    def error_model_name(self) -> str | None:
        """The name of the law's error model against Surface Evolver
        (:mod:`mwsim.models.model_error`): its own name where the shipped table has one,
        None otherwise (a law that is not a model of bubbles: harmonic, Hertz)."""
        from mwsim.models.model_error import law_table

        return self.name if law_table(self.name) is not None else None

    # -- solver defaults -----------------------------------------------------
    def fire_params(self):
        """FireParams relax uses for this law unless given (step cap ``max_step``)."""
        from mwsim.engine.fire import FireParams
        return FireParams(max_step=self.max_step)

    def lbfgs_params(self):
        """LbfgsParams relax uses for this law unless given (step cap ``max_step``)."""
        from mwsim.engine.lbfgs import LbfgsParams
        return LbfgsParams(max_step=self.max_step)
