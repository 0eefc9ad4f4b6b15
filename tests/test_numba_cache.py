"""numba's cache folder keyed by a hash of mwsim's sources (mwsim/_numba_cache.py,
docs/numba-cache.md): chosen when mwsim is imported, in fresh interpreters; a user's
NUMBA_CACHE_DIR respected; any edit of any module gives another folder."""

import os
import shutil
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import mwsim
from mwsim import _numba_cache as nc

PACKAGE = Path(mwsim.__file__).parent
ROOT = PACKAGE.parent


def _env(tmp_path, **extra):
    """A clean environment for a fresh interpreter: no NUMBA_CACHE_DIR (nor mwsim's mark
    of its own choice), the cache base under tmp_path, this checkout importable."""
    env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_CACHE_DIR", nc._OWN_MARK)}
    env["XDG_CACHE_HOME"] = str(tmp_path / "xdg")
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT)] + [p for p in [env.get("PYTHONPATH")] if p])
    env.update(extra)
    return env


def _run(code, env, *args):
    """stdout lines of ``code`` run in a fresh interpreter."""
    out = subprocess.run([sys.executable, "-c", textwrap.dedent(code), *args], env=env,
                         capture_output=True, text=True, timeout=240, check=True)
    return out.stdout.split()


def test_import_points_numba_at_the_hashed_folder(tmp_path):
    """(a) In a fresh interpreter, importing mwsim sets NUMBA_CACHE_DIR to
    $XDG_CACHE_HOME/mwsim/numba/<hash of the sources>, also when numba was imported
    first (numba.config.CACHE_DIR follows), and a kernel compiled afterwards writes its
    cache there."""
    expected = tmp_path / "xdg" / "mwsim" / "numba" / nc.source_hash(PACKAGE)
    env = _env(tmp_path)
    after = _run("""
        import os, mwsim, numba
        print(os.environ["NUMBA_CACHE_DIR"]); print(numba.config.CACHE_DIR)
        """, env)
    assert after == [str(expected)] * 2
    before = _run("""
        import os, numba
        assert not numba.config.CACHE_DIR
        import mwsim
        print(os.environ["NUMBA_CACHE_DIR"]); print(numba.config.CACHE_DIR)
        from mwsim.models.linalg import next_shift
        assert next_shift(0.0) == 1e-3
        """, env)
    assert before == [str(expected)] * 2
    assert any(p.suffix == ".nbi" for p in expected.rglob("*"))


def test_a_user_numba_cache_dir_is_respected(tmp_path):
    """(c) NUMBA_CACHE_DIR set by the user is left as it is; one that mwsim chose itself
    and a subprocess inherited (marked) is chosen again."""
    user = tmp_path / "mine"
    got = _run("""
        import os, numba, mwsim
        print(os.environ["NUMBA_CACHE_DIR"]); print(numba.config.CACHE_DIR)
        """, _env(tmp_path, NUMBA_CACHE_DIR=str(user)))
    assert got == [str(user)] * 2
    inherited = str(tmp_path / "parent-choice")
    got = _run("import os, mwsim; print(os.environ['NUMBA_CACHE_DIR'])",
               _env(tmp_path, NUMBA_CACHE_DIR=inherited, **{nc._OWN_MARK: inherited}))
    assert got == [str(tmp_path / "xdg" / "mwsim" / "numba" / nc.source_hash(PACKAGE))]


def _tiny_package(root):
    """A package whose jitted caller and callee live in two modules."""
    pkg = root / "pkg"
    pkg.mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "callee.py").write_text(
        "from numba import njit\n\n@njit(cache=True)\ndef f():\n    return 1\n")
    (pkg / "caller.py").write_text(
        "from numba import njit\nfrom pkg.callee import f\n\n"
        "@njit(cache=True)\ndef g():\n    return 10 * f()\n")
    return pkg


def test_editing_a_callee_changes_the_hash(tmp_path):
    """(b) The hash covers every module: editing the callee alone changes it (so does
    adding or renaming a module); the same sources give the same hash wherever they
    lie. On a temporary copy of mwsim's own sources, editing one kernel changes it too."""
    pkg = _tiny_package(tmp_path / "a")
    h0 = nc.source_hash(pkg)
    assert h0 == nc.source_hash(_tiny_package(tmp_path / "b"))
    (pkg / "callee.py").write_text((pkg / "callee.py").read_text().replace("1", "2"))
    h1 = nc.source_hash(pkg)
    assert h1 != h0
    (pkg / "extra.py").write_text("")
    h2 = nc.source_hash(pkg)
    assert h2 not in (h0, h1)
    (pkg / "extra.py").rename(pkg / "other.py")
    assert nc.source_hash(pkg) not in (h0, h1, h2)

    copy = tmp_path / "mwsim"
    shutil.copytree(PACKAGE, copy, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    assert nc.source_hash(copy) == nc.source_hash(PACKAGE)
    linalg = copy / "models" / "linalg.py"
    linalg.write_text(linalg.read_text().replace("SHIFT_GROWTH = 10.0", "SHIFT_GROWTH = 8.0"))
    assert nc.source_hash(copy) != nc.source_hash(PACKAGE)


def test_an_edited_callee_is_compiled_again(tmp_path):
    """(b) End to end on the tiny package: its caller, cached under the hash of the
    package's sources, sees an edit of the callee in the other module (numba's own cache
    key, the caller's file, has not changed)."""
    pkg = _tiny_package(tmp_path)
    code = """
        import os, sys
        from mwsim._numba_cache import hashed_cache_dir
        os.environ["NUMBA_CACHE_DIR"] = str(hashed_cache_dir(sys.argv[1]))
        sys.path.insert(0, os.path.dirname(sys.argv[1]))
        import pkg.caller
        print(pkg.caller.g())
        """
    env = _env(tmp_path)
    assert _run(code, env, str(pkg)) == ["10"]
    assert _run(code, env, str(pkg)) == ["10"]
    (pkg / "callee.py").write_text((pkg / "callee.py").read_text().replace("1", "2"))
    assert _run(code, env, str(pkg)) == ["20"]


def test_old_hash_folders_are_pruned(tmp_path):
    """The current folder and the KEEP most recently used others stay; older ones go,
    unless used within IN_USE_S seconds."""
    base = tmp_path / "numba"
    now = time.time()
    ages = {f"h{i}": 86400.0 * (i + 1) for i in range(8)}
    ages["recent"] = 10.0
    for name, age in ages.items():
        (base / name / "sub").mkdir(parents=True)
        os.utime(base / name, (now - age, now - age))
    current = base / "current"
    current.mkdir()
    removed = nc.prune(base, current, keep=3)
    left = sorted(p.name for p in base.iterdir())
    assert left == sorted(["current", "recent", "h0", "h1"])
    assert sorted(p.name for p in removed) == ["h2", "h3", "h4", "h5", "h6", "h7"]
    # a folder used within the last IN_USE_S seconds is kept whatever its rank
    os.utime(base / "h1", (now - 5.0, now - 5.0))
    assert nc.prune(base, current, keep=0) == [base / "h0"]


def test_falls_back_to_the_temporary_directory(tmp_path, monkeypatch):
    """When the cache base cannot be written, the hashed folder lies under the
    temporary directory instead."""
    blocker = tmp_path / "not-a-dir"
    blocker.write_text("")
    monkeypatch.setenv("XDG_CACHE_HOME", str(blocker))
    monkeypatch.setattr("tempfile.tempdir", str(tmp_path / "tmp"))
    (tmp_path / "tmp").mkdir()
    pkg = _tiny_package(tmp_path / "src")
    path = nc.hashed_cache_dir(pkg)
    assert path.parent.parent == tmp_path / "tmp" and path.name == nc.source_hash(pkg)
    assert path.is_dir()


def test_hashing_is_fast():
    """Hashing mwsim's sources at import stays a small part of ``import mwsim``."""
    t = time.perf_counter()
    nc.source_hash(PACKAGE)
    assert time.perf_counter() - t < 0.5


# -- parallel kernels called from cached kernels -----------------------------------------
#
# numba (0.68 and before) loads a cached kernel that calls a *cached* parallel=True kernel
# with a dangling reference when the callee's cache entry was written by another process
# (the caller compiled later, its callee loaded from the cache): the next process to load
# the caller crashes (SIGSEGV). mwsim's rule (docs/numba-cache.md): a parallel kernel that
# other kernels call is not cached itself, so it is always compiled in the same process
# as its cached callers; Python calls it through a cached entry kernel.

def _jit_options(node):
    """{option: value} of ``node``'s @njit / @jit decorator, or None if it has none."""
    import ast

    for d in node.decorator_list:
        name = d.func if isinstance(d, ast.Call) else d
        name = getattr(name, "id", getattr(name, "attr", None))
        if name in ("njit", "jit"):
            if not isinstance(d, ast.Call):
                return {}
            return {k.arg: getattr(k.value, "value", True) for k in d.keywords}
    return None


def _kernels_and_calls():
    """({(module, name): jit options} of every kernel in mwsim, [(caller key or None for
    Python code, callee key)] of every call by name of a kernel, names resolved within the
    module and through ``from mwsim... import``)."""
    import ast

    trees = {p: ast.parse(p.read_text()) for p in PACKAGE.rglob("*.py")}
    modname = {p: ".".join(("mwsim",) + p.relative_to(PACKAGE).with_suffix("").parts)
               .removesuffix(".__init__") for p in trees}
    kernels = {}
    for p, tree in trees.items():
        for node in ast.walk(tree):
            if isinstance(node, ast.FunctionDef) and (opts := _jit_options(node)) is not None:
                kernels[(modname[p], node.name)] = opts
    calls = []
    for p, tree in trees.items():
        scope = {name: (m, name) for (m, name) in kernels if m == modname[p]}
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("mwsim"):
                for alias in node.names:
                    if (node.module, alias.name) in kernels:
                        scope[alias.asname or alias.name] = (node.module, alias.name)
        kernel_nodes = {id(n): (modname[p], n.name) for n in ast.walk(tree)
                        if isinstance(n, ast.FunctionDef) and (modname[p], n.name) in kernels}

        def visit(node, caller):
            if isinstance(node, ast.FunctionDef):
                caller = kernel_nodes.get(id(node), None)
            if (isinstance(node, ast.Call) and isinstance(node.func, ast.Name)
                    and node.func.id in scope and scope[node.func.id] != caller):
                calls.append((caller, scope[node.func.id]))
            for child in ast.iter_child_nodes(node):
                visit(child, caller)

        visit(tree, None)
    return kernels, calls


def test_no_cached_kernel_calls_a_cached_parallel_kernel():
    kernels, calls = _kernels_and_calls()
    nested = {callee for caller, callee in calls if caller is not None}
    bad = sorted(f"{m}.{n}" for (m, n) in nested
                 if kernels[(m, n)].get("parallel") and kernels[(m, n)].get("cache"))
    assert not bad, f"parallel kernels called from other kernels must not be cached: {bad}"
    assert len(nested & {k for k, o in kernels.items() if o.get("parallel")}) >= 10


def test_python_calls_uncached_parallel_kernels_only_through_a_cached_entry():
    # an uncached kernel called from Python would compile again in every process
    kernels, calls = _kernels_and_calls()
    bad = sorted(f"{m}.{n}" for caller, (m, n) in calls if caller is None
                 and kernels[(m, n)].get("parallel") and not kernels[(m, n)].get("cache"))
    assert not bad, f"called from Python, not cached: {bad}"


def test_no_ufunc_loop_is_built_at_import():
    """The scalar laws are ufuncs without signatures (docs/design.md, numba): importing the
    models builds none of their loops, which a declared signature would do at every
    process start, cache or not. Their first call builds the float64 loop, and they stay
    ufuncs: they broadcast over arrays and take Python ints."""
    code = textwrap.dedent("""
        import numpy as np
        from numba.np.ufunc.dufunc import DUFunc
        import mwsim.models
        from mwsim.models import morse_witten, mw_extended
        fs = {id(v): v for m in (morse_witten, mw_extended) for v in vars(m).values()
              if isinstance(v, DUFunc)}.values()
        print(len(fs), sum(len(f.types) for f in fs))
        s = morse_witten.s
        print(float(s(1)) == float(s(np.array([1.0, 2.0]))[0]), s(np.zeros((2, 3))).shape)
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.split("\n")
    n, loops = map(int, out[0].split())
    assert n == 11 and loops == 0
    assert out[1] == "True (2, 3)"
