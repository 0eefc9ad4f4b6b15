"""What a protocol returns: its states and where and why it stopped."""

from __future__ import annotations

from dataclasses import dataclass, field

#: ``Stopped.reason`` values
STOP_REASONS = ("end", "no_solution", "not_converged", "pressure_reached", "jammed",
                "outside_interval")


@dataclass
class Stopped:
    """Where and why a protocol stopped.

    ``reason``: "end" (the stop value was reached), "no_solution" (the law has no
    solution at the next gas fraction: ModelValidityError or ContactGeometryError),
    "not_converged" (the relaxation ran out of steps), "pressure_reached" / "jammed"
    (the pressure and jamming protocols' own ends), "outside_interval" (a target pressure
    beyond the protocol's gas fractions); ``gas_fraction``: the gas fraction
    it stopped at (the one it could not reach, or the stop value); ``bubble`` and
    ``contacts``: where the law failed (None / empty otherwise); ``margin``: the validity
    margin of the last state reached (None without one); ``message``: the same in words.
    """

    reason: str
    gas_fraction: float
    bubble: int | None = None
    contacts: tuple = ()
    margin: float | None = None
    message: str = ""

    def to_dict(self) -> dict:
        """JSON-able form with the keys reason, gas_fraction, bubble, contacts, margin,
        message."""
        return {"reason": self.reason, "gas_fraction": float(self.gas_fraction),
                "bubble": self.bubble, "contacts": [int(c) for c in self.contacts],
                "margin": None if self.margin is None else float(self.margin),
                "message": self.message}


@dataclass
class ProtocolResult:
    """``kind`` ("compress", "decompress", "pressure", "jamming"), ``model`` (the law's
    name), ``states`` (list of :class:`mwsim.protocols.state.State`, in protocol order),
    ``stopped`` (:class:`Stopped`), ``jamming`` ({"gas_fraction", "uncertainty",
    "undecided"} for the jamming kind, :func:`mwsim.protocols.targets.jamming`; else
    None)."""

    kind: str
    model: str
    states: list = field(default_factory=list)
    stopped: Stopped | None = None
    jamming: dict | None = None

    @property
    def last(self):
        """The last state reached (None if none was)."""
        return self.states[-1] if self.states else None

    def to_dict(self) -> dict:
        """JSON-able form: kind, model, states, stopped and (jamming kind) jamming."""
        out = {"kind": self.kind, "model": self.model,
               "states": [s.to_dict() for s in self.states],
               "stopped": None if self.stopped is None else self.stopped.to_dict()}
        if self.jamming is not None:
            out["jamming"] = dict(self.jamming)
        return out
