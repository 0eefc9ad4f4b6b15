"""Prints the table of docs/mw-extended.md, "Against the Surface Evolver sweep": the relative
error of Morse-Witten and of the extended law against the stored SE forces
(docs/evolver/cells.json), each law solved at SE's own planes (mwsim.models.morse_witten
and mwsim.models.mw_extended.solve_bubble: forces from the plane displacements x = d − 1).

Per cell kind and force range, the median and the largest |error| over the plane groups
that carry at least 5 % of their bubble's largest force, and how many points the law has
no solution for. SE's mesh error is 0.1–1 % (δF per point in the JSON). Plates are compared
with the exact plate solution instead (mwsim.models.mw_extended_plates), which the stored
SE points match within their mesh error (tests/test_evolver_sweep.py).

Usage: python docs/evolver/laws_against_se.py
"""

import json
import warnings
from collections import defaultdict
from pathlib import Path

import numpy as np

from mwsim.models import morse_witten as mw
from mwsim.models import mw_extended as ext
from mwsim.models.mw_extended_plates import plate_force

DATA = Path(__file__).with_name("cells.json")
#: the force ranges (γR0) of the table
RANGES = ((0.0, 0.3), (0.3, 1.5))
LAWS = {"MW": lambda n, x: mw.solve_bubble(n, x, warn=False).forces,
        "mw-extended": ext.solve_bubble}


def errors():
    """{(kind, range index, law): [relative errors or None where no solution]}."""
    out = defaultdict(list)
    for p in json.loads(DATA.read_text())["points"]:
        if p["status"] != "ok":
            continue
        n = np.array([pl["normal"] for pl in p["planes"]])
        x = np.array([pl["distance"] - 1.0 for pl in p["planes"]])
        names = [pl["group"] for pl in p["planes"]]
        solved = {}
        for law, solve in LAWS.items():
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                try:
                    solved[law] = solve(n, x)
                except Exception:            # no solution (or no convergence) there
                    solved[law] = None
        fmax = max(g["F_inf"] for g in p["groups"].values())
        for group, g in p["groups"].items():
            ref = plate_force(p["parameters"]["x"]) if p["kind"] == "plates" else g["F_inf"]
            if g["F_inf"] < 0.05 * fmax:
                continue
            k = next((i for i, (lo, hi) in enumerate(RANGES) if lo < ref <= hi), None)
            if k is None:
                continue
            i = names.index(group)
            for law, f in solved.items():
                out[p["kind"], k, law].append(None if f is None else f[i] / ref - 1.0)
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
