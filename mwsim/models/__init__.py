"""Interaction laws behind one interface: Morse-Witten (many-body) and pairwise laws.

``MODEL_NAMES`` lists the names accepted everywhere (CLI, scenario files, API);
``canonical_model_name`` maps aliases ("mw") and rejects unknown names clearly.
"""

from __future__ import annotations

from mwsim.errors import InputError

MODEL_NAMES = ("morse-witten", "two-body", "harmonic", "hertz")
MODEL_ALIASES = {"mw": "morse-witten", "morse_witten": "morse-witten", "twobody": "two-body",
                 "two_body": "two-body", "hertzian": "hertz"}


def canonical_model_name(name: str) -> str:
    """The canonical model name for ``name`` (case-insensitive, aliases allowed)."""
    key = str(name).strip().lower()
    key = MODEL_ALIASES.get(key, key)
    if key not in MODEL_NAMES:
        import difflib
        close = difflib.get_close_matches(key, MODEL_NAMES + tuple(MODEL_ALIASES), n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise InputError(f"unknown model {name!r}{hint}; allowed: {', '.join(MODEL_NAMES)} "
                         f"(alias: mw)")
    return key
