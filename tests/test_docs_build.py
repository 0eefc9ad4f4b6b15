"""The documentation site builds without a warning: `mkdocs build --strict`.

Strict mode turns every warning into a failure: a page in the navigation that does not
exist, a link to a missing page or anchor, a docstring griffe cannot parse, an API block
(``::: mwsim.module``) naming a module that is gone. The site is written to a temporary
folder. Without mkdocs the test is skipped with the reason, except under CI (CI=true),
where the docs tools come with the ``test`` extra and their absence is a failure.
"""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
TOOLS = ("mkdocs", "mkdocstrings", "mkdocstrings_handlers.python")


def _missing_tools() -> list[str]:
    return [name for name in TOOLS if importlib.util.find_spec(name.split(".")[0]) is None
            or importlib.util.find_spec(name) is None]


def test_mkdocs_build_is_strict_clean(tmp_path):
    missing = _missing_tools()
    if missing:
        reason = (f"docs tools not importable ({', '.join(missing)}); "
                  f"install them with pip install -e '.[test]'")
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail(reason)
        pytest.skip(reason)
    site = tmp_path / "site"
    proc = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--config-file",
         str(ROOT / "mkdocs.yml"), "--site-dir", str(site)],
        cwd=ROOT, capture_output=True, text=True, timeout=600)
    log = proc.stdout + proc.stderr
    warnings = [line for line in log.splitlines() if "WARNING" in line or "ERROR" in line]
    assert proc.returncode == 0, "mkdocs build --strict failed:\n" + "\n".join(warnings or [log])
    assert (site / "index.html").is_file()
    assert (site / "api" / "engine" / "index.html").is_file()
