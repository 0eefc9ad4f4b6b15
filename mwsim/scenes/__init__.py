"""Scenes: Python builders (:mod:`mwsim.scenes.builders`) and the scenario schema
(:mod:`mwsim.scenes.schema`). Builders are imported lazily."""

from __future__ import annotations

from mwsim._lazy import lazy_getattr

_LAZY = {name: "mwsim.scenes.builders" for name in (
    "capillary_train", "single_bubble", "plates_lattice", "periodic_lattice", "random_packing")}

__all__ = sorted(_LAZY)


__getattr__ = lazy_getattr(__name__, _LAZY)
