"""mwsim: soft deformable particles (bubbles, droplets) with non-pairwise Morse-Witten contacts.

The public API is imported lazily so that ``import mwsim`` stays fast; heavy
dependencies (h5py, matplotlib, pyvista, dask) are imported only where used.
"""

from __future__ import annotations

from mwsim._lazy import lazy_getattr
from mwsim._numba_cache import configure_numba_cache
configure_numba_cache()

__version__ = "0.1.0"

#: public name → module that defines it (resolved on first access)
_LAZY = {
    "models": "mwsim.models",
    "theory": "mwsim.theory",
    "capillary": "mwsim.theory.capillary",
    "appendix_a": "mwsim.theory.appendix_a",
    "errors": "mwsim.errors",
    "Scene": "mwsim.engine.state", "relax": "mwsim.engine.relax", "RelaxResult": "mwsim.engine.relax", "scenes": "mwsim.scenes", "capillary_train": "mwsim.scenes.builders", "periodic_lattice": "mwsim.scenes.builders", "random_packing": "mwsim.scenes.builders", "lattices": "mwsim.theory.lattices",
    "geometry": "mwsim.geometry", "Box": "mwsim.geometry", "Wall": "mwsim.geometry", "Walls": "mwsim.geometry", "capillary_walls": "mwsim.geometry", "plates": "mwsim.geometry", "find_contacts": "mwsim.geometry", "NeighbourList": "mwsim.geometry", "FireParams": "mwsim.engine.fire", "FireState": "mwsim.engine.fire", "fire_relax": "mwsim.engine.fire",
    "analysis": "mwsim.analysis", "analyze": "mwsim.analysis.pipeline",
    "evolver": "mwsim.evolver",
    "views": "mwsim.views",
    "sweep": "mwsim.sweeps", "sweeps": "mwsim.sweeps",
    "run_bench": "mwsim.bench.report",
    "protocols": "mwsim.protocols", "dynamics": "mwsim.dynamics", "integrate": "mwsim.dynamics",
}

__all__ = sorted(_LAZY)


__getattr__ = lazy_getattr(__name__, _LAZY)
