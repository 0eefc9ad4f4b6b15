"""Every public function and class of mwsim has a docstring.

Public: a module-level function, numba dispatcher or class whose name does not start with
``_``, defined in (not imported into) a module whose dotted name has no part starting with
``_``. A dataclass or named tuple without a docstring of its own counts as undocumented
(Python fills in its signature). Modules whose optional imports fail (pyvista, dask, ...)
are skipped with the reason.
"""

from __future__ import annotations

import dataclasses
import importlib
import inspect
import pkgutil

import pytest

import mwsim


def _public_module_names() -> list[str]:
    names = []
    for info in pkgutil.walk_packages(mwsim.__path__, prefix="mwsim.", onerror=lambda name: None):
        if any(part.startswith("_") for part in info.name.split(".")):
            continue
        names.append(info.name)
    return sorted(names)


def _is_function(obj) -> bool:
    """A plain function or a numba dispatcher (which wraps one as ``py_func``)."""
    return inspect.isfunction(obj) or inspect.isfunction(getattr(obj, "py_func", None))


def _generated_docstring(cls) -> str | None:
    """The docstring Python writes for a dataclass or named tuple that has none."""
    if dataclasses.is_dataclass(cls):
        try:
            return cls.__name__ + str(inspect.signature(cls)).replace(" -> None", "")
        except (TypeError, ValueError):
            return None
    fields = getattr(cls, "_fields", None)
    if issubclass(cls, tuple) and fields is not None:
        return f"{cls.__name__}({', '.join(fields)})"
    return None


def _has_docstring(obj) -> bool:
    doc = obj.__doc__
    if not doc or not doc.strip():
        return False
    if inspect.isclass(obj):
        generated = _generated_docstring(obj)
        if generated is not None and doc.strip() == generated.strip():
            return False
    return True


def _undocumented(module) -> list[str]:
    missing = []
    for name, obj in sorted(vars(module).items()):
        if name.startswith("_"):
            continue
        if not (inspect.isclass(obj) or _is_function(obj)):
            continue
        if getattr(obj, "__module__", None) != module.__name__:
            continue
        if not _has_docstring(obj):
            missing.append(name)
    return missing


MODULES = _public_module_names()


def test_the_package_walk_finds_the_modules():
    assert "mwsim.theory.capillary" in MODULES
    assert "mwsim.engine.relax" in MODULES
    assert not any(part.startswith("_") for name in MODULES for part in name.split("."))


@pytest.mark.parametrize("module_name", MODULES)
def test_public_names_have_docstrings(module_name):
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        absent = getattr(exc, "name", None) or ""
        if absent.startswith("mwsim") or (not absent and "mwsim" in str(exc)):
            raise                       # mwsim itself is broken: not an optional import
        pytest.skip(f"{module_name}: optional import failed ({exc})")
    missing = _undocumented(module)
    assert not missing, (f"{module_name}: public names without a docstring: "
                         + ", ".join(missing))


def test_the_check_sees_a_missing_docstring():
    """The check flags a bare function, numba dispatcher, class and dataclass, not the others."""
    import types

    import numba

    module = types.ModuleType("mwsim_docstring_probe")

    def bare(x):
        return x

    def documented(x):
        """Return x."""
        return x

    class Bare:
        pass

    @dataclasses.dataclass
    class BareData:
        a: int

    @dataclasses.dataclass
    class Data:
        """A documented dataclass."""
        a: int

    def bare_kernel(x):
        return x

    def documented_kernel(x):
        """Return x."""
        return x

    for obj in (bare, documented, Bare, BareData, Data, bare_kernel, documented_kernel):
        obj.__module__ = module.__name__
    for obj in (bare, documented, Bare, BareData, Data):
        setattr(module, obj.__name__, obj)
    module.bare_kernel = numba.njit(bare_kernel)             # compiled lazily: never called
    module.documented_kernel = numba.njit(documented_kernel)
    module._private = bare
    assert _undocumented(module) == ["Bare", "BareData", "bare", "bare_kernel"]
