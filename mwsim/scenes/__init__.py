"""Scenes: Python builders (:mod:`mwsim.scenes.builders`) and the scenario schema
(:mod:`mwsim.scenes.schema`). Builders are imported lazily."""

from __future__ import annotations

import importlib

_LAZY = {name: "mwsim.scenes.builders" for name in (
    "capillary_train", "single_bubble", "plates_lattice", "periodic_lattice", "random_packing")}

__all__ = sorted(_LAZY)


def __getattr__(name):
    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'mwsim.scenes' has no attribute {name!r}")
