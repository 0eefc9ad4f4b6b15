"""Prints the table of docs/mw-extended.md, "Against the Surface Evolver sweep": the relative
error of Morse-Witten and of the extended law against the stored SE forces
(docs/evolver/cells.json), each law solved at SE's own planes (the residuals of
mwsim.models.model_error: forces from the plane displacements x = d − 1).

Per cell kind and force range, the median and the largest |error| over the plane groups
that carry at least 5 % of their bubble's largest force, and how many points the law has
no solution for. SE's mesh error is 0.1–1 % (δF per point in the JSON). Plates are compared
with the exact plate solution instead (mwsim.models.mw_extended_plates), which the stored
SE points match within their mesh error (tests/test_evolver_sweep.py).

Usage: python docs/evolver/laws_against_se.py
"""

import json
from collections import defaultdict
from pathlib import Path

import numpy as np

from mwsim.models.model_error import residuals

DATA = Path(__file__).with_name("cells.json")
#: the force ranges (γR0) of the table
RANGES = ((0.0, 0.3), (0.3, 1.5))
#: the table's columns: its name of each law of mwsim.models.model_error
LAWS = {"MW": "morse-witten", "mw-extended": "mw-extended"}


def errors():
    """{(kind, range index, law): [relative errors or None where no solution]}, from the
    residuals of mwsim.models.model_error (plane groups of 5 % or more of their bubble's
    largest force), by the group's own force."""
    out = defaultdict(list)
    names = {v: k for k, v in LAWS.items()}
    for r in residuals(json.loads(DATA.read_text())["points"]):
        k = next((i for i, (lo, hi) in enumerate(RANGES) if lo < r["f"] <= hi), None)
        if r["law"] in names and k is not None:
            out[r["kind"], k, names[r["law"]]].append(r["error"])
    return out


def table(out):
    kinds = sorted({k for k, _, _ in out}, key=["plates", "square", "hexagonal", "capillary",
                                               "cube", "bcc", "fcc"].index)
    lines = ["| cell | f (γR0) | groups | MW: median / largest error | mw-extended: median / "
             "largest error |", "|---|---|---|---|---|"]
    for kind in kinds:
        for k, (lo, hi) in enumerate(RANGES):
            cells = []
            count = 0
            for law in LAWS:
                e = out.get((kind, k, law), [])
                count = len(e)
                ok = np.abs([v for v in e if v is not None])
                none = sum(v is None for v in e)
                text = (f"{100 * np.median(ok):.1f} / {100 * ok.max():.1f} %" if ok.size
                        else "—")
                cells.append(text + (f" ({none} without solution)" if none else ""))
            if count:
                lines.append(f"| {kind} | {lo:g}–{hi:g} | {count} | {cells[0]} | {cells[1]} |")
    return "\n".join(lines)


if __name__ == "__main__":
    print(table(errors()))
