"""Checks of output paths, made before any work so that a run does not fail at its end.

:func:`check_output_path` raises :class:`~mwsim.errors.InputError` (exit status 2 of the
CLI) with a message naming the path and what is wrong with it: a directory where a file
is expected, a missing or read-only folder, a read-only file.
"""

from __future__ import annotations

import os

from mwsim.errors import InputError


def check_output_path(path, what: str = "output", *, must_exist: bool = False) -> str:
    """Check that the file ``path`` can be written; returns it as a str.

    ``what`` names the path in the message (e.g. "trajectory"); ``must_exist``: the file
    is continued, not created (``mwsim run --resume``), so it must exist already.
    """
    path = os.fspath(path)
    if os.path.isdir(path):
        raise InputError(f"{what} {path!r} is a directory; give a file path")
    folder = os.path.dirname(os.path.abspath(path))
    if not os.path.exists(folder):
        raise InputError(f"{what} {path!r}: directory {folder!r} does not exist")
    if not os.path.isdir(folder):
        raise InputError(f"{what} {path!r}: {folder!r} is not a directory")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise InputError(f"{what} {path!r}: directory {folder!r} is not writable")
    if must_exist and not os.path.exists(path):
        raise InputError(f"{what} {path!r} does not exist")
    if os.path.exists(path) and not os.access(path, os.W_OK):
        raise InputError(f"{what} {path!r} is read-only")
    return path
