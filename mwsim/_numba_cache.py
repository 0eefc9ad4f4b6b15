"""numba's on-disk cache, kept in step with every source file of mwsim.

numba's ``cache=True`` keys a kernel's cached machine code on the source file that
defines it (its modification time and size) and on the argument types, not on the
kernels it calls: after an edit of a jitted callee in *another* module, a caller would
load its stale compiled code, the old callee inlined. Here the whole cache is put in a
folder named by a hash of the source of every ``mwsim/**/*.py`` file, so any edit of
any module starts from an empty cache (a one-time recompilation) and callers and callees
may live in different modules. docs/numba-cache.md is the user's and developer's page.

:func:`configure_numba_cache` runs when ``mwsim`` is imported, before any kernel module
is (kernels bind their cache location when they are defined). It leaves a
``NUMBA_CACHE_DIR`` the user set alone.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

#: hash folders kept beside the current one (the most recently used ones)
KEEP = 4
#: a folder used within this many seconds is never pruned (another process, e.g. another
#: checkout with other sources, may be using it)
IN_USE_S = 3600.0
#: environment variable through which mwsim marks a NUMBA_CACHE_DIR as its own choice
#: (inherited by subprocesses, which then recompute it rather than take it for the user's)
_OWN_MARK = "MWSIM_NUMBA_CACHE_DIR"
_HASH_CHARS = 16


def source_hash(root: str | os.PathLike) -> str:
    """Hex digest (16 characters) of every ``*.py`` file under ``root``: their paths
    relative to ``root`` and their contents, in sorted order (BLAKE2b). Any edit, added,
    removed or renamed module changes it."""
    root = Path(root)
    h = hashlib.blake2b(digest_size=_HASH_CHARS // 2)
    for path in sorted(root.rglob("*.py")):
        rel = path.relative_to(root).as_posix()
        h.update(rel.encode() + b"\0")
        h.update(path.read_bytes())
        h.update(b"\0")
    return h.hexdigest()


def cache_base() -> Path:
    """Folder that holds the hash folders: ``$XDG_CACHE_HOME/mwsim/numba`` (default
    ``~/.cache/mwsim/numba``)."""
    xdg = os.environ.get("XDG_CACHE_HOME")
    base = Path(xdg) if xdg else Path.home() / ".cache"
    return base / "mwsim" / "numba"


def _temporary_base() -> Path:
    """Fallback for :func:`cache_base`: ``<temporary directory>/mwsim-numba-<uid>``."""
    user = getattr(os, "getuid", lambda: "user")()
    return Path(tempfile.gettempdir()) / f"mwsim-numba-{user}"


def _writable_dir(path: Path) -> bool:
    """Create ``path`` if needed; whether files can be written there."""
    try:
        path.mkdir(parents=True, exist_ok=True)
        probe = path / f".probe-{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
        return True
    except OSError:
        return False


def prune(base: Path, current: Path, keep: int = KEEP, in_use_s: float = IN_USE_S) -> list[Path]:
    """Remove the hash folders under ``base`` other than ``current`` and the ``keep`` most
    recently used, except those used within ``in_use_s`` seconds. Returns those removed.
    Errors (a folder another process removes first) are ignored."""
    try:
        others = [p for p in base.iterdir() if p.is_dir() and p != current]
    except OSError:
        return []
    others.sort(key=_last_used, reverse=True)
    now = time.time()
    removed = []
    for p in others[keep:]:
        if now - _last_used(p) < in_use_s:
            continue
        shutil.rmtree(p, ignore_errors=True)
        removed.append(p)
    return removed


def _last_used(path: Path) -> float:
    """When ``path`` was last used (its modification time; +∞ when it cannot be read, so
    that it is kept)."""
    try:
        return path.stat().st_mtime
    except OSError:
        return float("inf")


def hashed_cache_dir(root: str | os.PathLike | None = None) -> Path:
    """The cache folder for the sources under ``root`` (default: this package):
    ``cache_base()/<source_hash>``, or the same name under the temporary directory when
    that base is not writable. Created, and its use recorded (its time stamp)."""
    root = Path(__file__).parent if root is None else Path(root)
    digest = source_hash(root)
    try:
        bases = (cache_base(), _temporary_base())
    except RuntimeError:                # no home directory
        bases = (_temporary_base(),)
    for base in bases:
        path = base / digest
        if _writable_dir(path):
            try:
                os.utime(path)
            except OSError:
                pass
            prune(base, path)
            return path
    return Path(tempfile.mkdtemp(prefix=f"mwsim-numba-{digest}-"))


def user_cache_dir() -> str | None:
    """The ``NUMBA_CACHE_DIR`` the user set, or None (unset, empty, or mwsim's own choice
    inherited from a parent process)."""
    value = os.environ.get("NUMBA_CACHE_DIR", "")
    if not value or value == os.environ.get(_OWN_MARK):
        return None
    return value


def configure_numba_cache() -> str:
    """Point numba's cache at :func:`hashed_cache_dir` unless the user set
    ``NUMBA_CACHE_DIR``; returns the folder in use. Sets the environment variable (read
    when numba is imported, and by subprocesses) and, where numba is already imported,
    ``numba.config.CACHE_DIR`` as well. Does not import numba. Where no folder can be
    created at all, numba's own default (``__pycache__``) stays and "" is returned."""
    user = user_cache_dir()
    if user is not None:
        return user
    try:
        path = str(hashed_cache_dir())
    except OSError:
        return ""
    os.environ["NUMBA_CACHE_DIR"] = path
    os.environ[_OWN_MARK] = path
    config = sys.modules.get("numba.core.config")
    if config is not None:
        config.CACHE_DIR = path
    return path
