"""The public API: lazy, small, and `import mwsim` pulls in no heavy dependency."""

import subprocess
import sys


def test_import_mwsim_is_light():
    code = ("import sys, mwsim; heavy = [m for m in ('numba', 'h5py', 'matplotlib', 'pyvista', "
            "'dask', 'scipy') if m in sys.modules]; print(','.join(heavy))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""


def test_lazy_names_resolve_to_functions_classes_or_modules():
    import inspect

    import mwsim

    assert callable(mwsim.relax) and inspect.isfunction(mwsim.relax)
    assert inspect.isclass(mwsim.Scene) and inspect.isfunction(mwsim.sweep)
    assert inspect.ismodule(mwsim.capillary) and inspect.ismodule(mwsim.views)
    for name in mwsim.__all__:
        getattr(mwsim, name)


def test_cli_lists_every_command():
    from mwsim.cli import COMMANDS, build_parser

    text = build_parser().format_help()
    for name in COMMANDS:
        assert name.replace("_", "-") in text or name in text
