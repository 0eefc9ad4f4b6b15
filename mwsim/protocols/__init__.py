"""Protocols across gas fraction: quasi-static compression and decompression.

``compress(scene, model, gas_fraction=(start, stop), step=...)`` and ``decompress`` walk
a periodic packing (3D, or a monolayer between plates) across gas fraction, one relaxed
:class:`State` per step (:mod:`mwsim.protocols.quasistatic`); ``at_pressure`` finds the
packing at target osmotic pressures and ``jamming`` its jamming point
(:mod:`mwsim.protocols.targets`); the result's ``states``
hold the observables of each (:mod:`mwsim.protocols.state`) and ``stopped`` says where
and why the protocol ended (:mod:`mwsim.protocols.result`); :mod:`mwsim.protocols.scaling`
measures Π and z against φ − φ_J of one packing above its jamming point. docs/compression.md.
"""

from mwsim.protocols.packing import gas_fraction, gas_fraction_3d, rescaled
from mwsim.protocols.quasistatic import compress, decompress
from mwsim.protocols.result import ProtocolResult, Stopped
from mwsim.protocols.state import STATE_KEYS, State, observe
from mwsim.protocols.targets import at_pressure, jamming

__all__ = ["compress", "decompress", "at_pressure", "jamming", "gas_fraction",
           "gas_fraction_3d", "rescaled", "ProtocolResult", "Stopped", "State", "STATE_KEYS",
           "observe"]
