r"""The model error of a contact law: how far its contact forces lie from Surface Evolver's.

A law of bubbles is a model, and its error is measured against the shapes Surface Evolver
(SE) finds for the same geometry: the project's SE sweep of one-bubble cells (plates,
square and hexagonal monolayer cells, capillary cells, the cube, the bcc and fcc
Wigner-Seitz cells; docs/evolver.md, data docs/evolver/cells.json). Each law is solved
at the planes of every SE point, and each plane group's relative error
e = F_law/F_SE − 1 is one residual (plates against the exact plate solution,
:func:`mwsim.models.mw_extended_plates.plate_force`, which the SE points match within
their mesh error).

The error model (docs/model-error.md) is the envelope of these residuals per geometry
class, by the bubble's number n of loaded contacts: ``"2"`` (n ≤ 2: a bubble pressed from
two opposite sides), ``"3-8"`` (monolayer cells, capillary cells, the cube, bcc: walls
and films alike), ``"9+"`` (fcc). Within a class the residuals are ordered by their
bubble's largest f = F/(γR) (the bubble's deformation sets every one of its contacts'
errors, a weak contact on a strongly pressed bubble included), and the estimate at a
calibration point is the running largest of |e| and of SE_UNCERTAINTY_FACTOR times SE's
own relative uncertainty δF/F, over the points up to it. A contact's estimate is that
of its bubble's class at the first calibration point at or above the bubble's largest f:
an upper estimate, where the error grows with the deformation, of the relative error of
its force as far as the sweep's geometries represent it (plane groups below
WEAK_FRACTION of their bubble's largest force are left out, SE resolving them only to
several per cent; the estimate of a contact that weak is its bubble's). A bubble beyond
the class's last point the law solves has none (NaN; None in JSON): the scene is then
outside the law's calibrated range (:func:`scene_model_error` counts such contact
sides).

Laws without a model of bubbles (harmonic, Hertz) have no error model
(:meth:`mwsim.models.law.ContactLaw.error_model_name` None). The two-body law's table
depends on its z (Lacasse's κ(z), α(z)), one table per z.

The table ships as model_error.json beside this module; ``python
docs/evolver/model_error.py`` makes it from docs/evolver/cells.json (:func:`calibrate`),
and tests/test_model_error.py checks that the shipped table is the one the data give.
"""

from __future__ import annotations

import json
import math
import warnings
from functools import lru_cache
from pathlib import Path

import numpy as np

#: geometry classes: name, fewest and most loaded contacts of the bubble
CLASSES = (("2", 0, 2), ("3-8", 3, 8), ("9+", 9, math.inf))
#: plane groups carrying less than this fraction of their bubble's largest force are left
#: out of the calibration: SE resolves their relative force only to several per cent
WEAK_FRACTION = 0.05
#: the estimate is at least this multiple of SE's own relative uncertainty δF/F
SE_UNCERTAINTY_FACTOR = 2.0
TABLE = Path(__file__).with_name("model_error.json")


def geometry_class(n_loaded: int) -> str:
    """The class name of a bubble with ``n_loaded`` loaded contacts (CLASSES)."""
    return CLASSES[int(_class_index(np.asarray(n_loaded)))][0]


def _class_index(n_loaded: np.ndarray) -> np.ndarray:
    """Index into CLASSES of each bubble's number of loaded contacts."""
    highs = np.array([hi for _, _, hi in CLASSES[:-1]])
    return np.searchsorted(highs, n_loaded, side="left")


def law_table(name: str | None) -> dict | None:
    """The shipped table of the error model ``name`` ({class: cell}), None without one."""
    return shipped_table()["laws"].get(name) if name else None


def _solvers() -> dict:
    """{error-model name: solve(normals, x) -> forces (γR)} of the laws with a table."""
    from mwsim.models import morse_witten as mw
    from mwsim.models import mw_extended as ext
    from mwsim.models.pairwise import LACASSE, two_body_force

    out = {"morse-witten": lambda n, x: mw.solve_bubble(n, x, warn=False).forces,
           "mw-extended": ext.solve_bubble}
    for z in sorted(LACASSE):
        out[f"two-body z={z}"] = lambda n, x, z=z: two_body_force(np.asarray(x), z)
    return out


def residuals(points) -> list[dict]:
    """One row per loaded plane group (WEAK_FRACTION of its bubble's largest force or
    more) of every converged SE point of ``points`` (the
    "points" of docs/evolver/cells.json) and per law of :func:`_solvers`: kind, class,
    the bubble's largest f, the group's f, e = F_law/F_SE − 1 (None where the law has
    no solution at the point's planes) and SE's δF/F."""
    from mwsim.models.mw_extended_plates import plate_force

    rows, solvers = [], _solvers()
    for p in points:
        if p["status"] != "ok":
            continue
        normals = np.array([pl["normal"] for pl in p["planes"]])
        x = np.array([pl["distance"] - 1.0 for pl in p["planes"]])
        names = [pl["group"] for pl in p["planes"]]
        loaded = {g for g, v in p["groups"].items() if v["F_inf"] > 0}
        n_loaded = sum(name in loaded for name in names)
        exact = plate_force(p["parameters"]["x"]) if p["kind"] == "plates" else None
        refs = {g: exact if exact is not None else p["groups"][g]["F_inf"] for g in loaded}
        f_max = max(refs.values())
        resolved = sorted(g for g in loaded if refs[g] >= WEAK_FRACTION * f_max)
        for law, solve in solvers.items():
            forces = _solved(solve, normals, x)
            for g in resolved:
                ref, i = refs[g], names.index(g)
                rows.append({"law": law, "kind": p["kind"], "point": p["id"],
                             "class": geometry_class(n_loaded), "f_max": f_max, "f": ref,
                             "error": None if forces is None else float(forces[i] / ref - 1),
                             "se": p["groups"][g]["dF"] / p["groups"][g]["F_inf"]})
    return rows


def _solved(solve, normals, x):
    """The law's forces at the planes, None where it has no solution there."""
    from mwsim.errors import ConvergenceError, ModelValidityError

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            return np.asarray(solve(normals, x), dtype=np.float64)
        except (ModelValidityError, ConvergenceError):
            return None


def calibrate(points) -> dict:
    """The error table of the residuals of ``points`` (module docstring): {"classes",
    "se_uncertainty_factor", "laws": {law: {class: {"f_max": the calibration points'
    largest f, ascending, "estimate": the running largest of max(|e|,
    SE_UNCERTAINTY_FACTOR δF/F) up to each, "groups": residuals per point, "unsolved":
    plane groups the law has no solution for}}}}."""
    by = {}
    for r in residuals(points):
        cell = by.setdefault(r["law"], {}).setdefault(r["class"], {})
        if r["error"] is None:
            cell["unsolved"] = cell.get("unsolved", 0) + 1
            continue
        value = max(abs(r["error"]), SE_UNCERTAINTY_FACTOR * r["se"])
        cell.setdefault("points", {}).setdefault(r["f_max"], []).append(value)
    laws = {}
    for law in _solvers():
        laws[law] = {}
        for name, _, _ in CLASSES:
            cell = by.get(law, {}).get(name, {})
            f_max = sorted(cell.get("points", {}))
            running = np.maximum.accumulate([max(cell["points"][f]) for f in f_max]).tolist() \
                if f_max else []
            laws[law][name] = {"f_max": f_max, "estimate": running,
                               "groups": [len(cell["points"][f]) for f in f_max],
                               "unsolved": cell.get("unsolved", 0)}
    return {"classes": [name for name, _, _ in CLASSES],
            "se_uncertainty_factor": SE_UNCERTAINTY_FACTOR, "laws": laws}


@lru_cache(maxsize=1)
def shipped_table() -> dict:
    """The error table of model_error.json."""
    return json.loads(TABLE.read_text())


def estimate(law_name: str | None, n_loaded: int, f_max) -> np.ndarray | float | None:
    """The estimated relative force error of a contact of a bubble with ``n_loaded``
    loaded contacts and largest f ``f_max`` (a number or an array) under the error model
    ``law_name``: the estimate at the first calibration point of the bubble's class at or
    above ``f_max`` (module docstring); NaN beyond the class's last point, None for a
    name without a table."""
    table = law_table(law_name)
    if table is None:
        return None
    cell = table[geometry_class(int(n_loaded))]
    return _at_or_above(cell, np.asarray(f_max, dtype=np.float64))


def _at_or_above(cell, f_max: np.ndarray):
    """The class's estimate at its first calibration point ≥ each ``f_max`` (NaN beyond)."""
    points = np.asarray(cell["f_max"], dtype=np.float64)
    values = np.append(np.asarray(cell["estimate"], dtype=np.float64), np.nan)
    return values[np.searchsorted(points, f_max, side="left")]


def contact_model_errors(law, table, n_bubbles: int):
    """((m,), (m,)) estimated relative errors of the contacts of a result's contact
    ``table`` on side a and side b (NaN where there is none: beyond the calibrated
    range, an unloaded contact, or the wall side); None for a law without an error
    model."""
    cells = law_table(law.error_model_name()) if law is not None else None
    if cells is None:
        return None
    a, b = np.asarray(table.a), np.asarray(table.b)
    if not a.size:
        return np.zeros(0), np.zeros(0)
    loaded = np.asarray(table.force) > 0
    pair = loaded & (b >= 0)
    fa, fb = np.asarray(table.f_a, float), np.asarray(table.f_b, float)
    count = (np.bincount(a[loaded], minlength=n_bubbles)
             + np.bincount(b[pair], minlength=n_bubbles))
    f_max = np.zeros(n_bubbles)
    np.maximum.at(f_max, a[loaded], fa[loaded])
    np.maximum.at(f_max, b[pair], fb[pair])
    klass = _class_index(count)
    per_bubble = np.full(n_bubbles, np.nan)
    for i, (cname, _, _) in enumerate(CLASSES):
        sel = klass == i
        per_bubble[sel] = _at_or_above(cells[cname], f_max[sel])
    side_a = np.where(loaded, per_bubble[a], np.nan)
    side_b = np.where(pair, per_bubble[np.maximum(b, 0)], np.nan)
    return side_a, side_b


def scene_model_error(law, table, n_bubbles: int) -> tuple[float | None, int]:
    """(the largest estimate over the loaded contact sides, None without an error model
    or without loaded contacts; the number of loaded contact sides beyond the calibrated
    range)."""
    errs = contact_model_errors(law, table, n_bubbles)
    if errs is None:
        return None, 0
    loaded = np.asarray(table.force) > 0
    pair = loaded & (np.asarray(table.b) >= 0)
    sides = np.concatenate([errs[0][loaded], errs[1][pair]])
    known = sides[np.isfinite(sides)]
    return (float(known.max()) if known.size else None,
            int(np.count_nonzero(~np.isfinite(sides))))


def with_model_error(report, table, law, n_bubbles: int, *, warn: bool = True,
                     where: str = "result"):
    """``report`` (a :class:`mwsim.engine.validity.ValidityReport`) with the scene's
    largest model error and its uncalibrated contact sides (:func:`scene_model_error`),
    and a ValidityWarning when some lie beyond the calibrated range."""
    from dataclasses import replace

    from mwsim.errors import ValidityWarning

    worst, outside = scene_model_error(law, table, n_bubbles)
    if warn and outside:
        warnings.warn(
            f"{where}: {outside} contact side(s) on bubbles beyond the calibrated range of "
            f"the {law.name} law's error model (a bubble's largest f above the largest "
            f"of the Surface Evolver points of its geometry class that the law solves): "
            f"their model error is unknown", ValidityWarning, stacklevel=3)
    return replace(report, model_error=worst, model_error_uncalibrated=outside)
