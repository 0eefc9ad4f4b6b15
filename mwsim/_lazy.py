"""Lazy public names for packages (PEP 562), so that importing a package stays cheap."""

from __future__ import annotations

import importlib
import sys


def lazy_getattr(package: str, table: dict):
    """A module ``__getattr__`` resolving ``table[name]`` (a module path) on first access.

    The name is looked up in that module (a function or class); when the module has no such
    attribute, the module itself is the value (``mwsim.capillary`` → mwsim.theory.capillary).
    The value is cached in the package so the lookup happens once.
    """
    def __getattr__(name):
        if name in table:
            module = importlib.import_module(table[name])
            value = getattr(module, name, module)
            setattr(sys.modules[package], name, value)
            return value
        raise AttributeError(f"module {package!r} has no attribute {name!r}")

    return __getattr__
