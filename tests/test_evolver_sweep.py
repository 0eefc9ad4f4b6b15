"""The stored Surface Evolver sweep over the symmetric cells (docs/evolver/cells.json, made by
docs/evolver/cells.py), checked against physics that does not come from the code:

* the Morse-Witten limit: at the smallest forces of each 3D cell MW's closed forms (plates
  x = (f/4π) ln(f/8π), the cube x = (f/4π) ln(e² f/8π), the fcc and bcc lattice law) agree
  with SE's F_∞ within MW's small-f model error 0.21 f relative (docs/evolver.md) plus 2δF;
* symmetry: contacts equivalent by a rotation the octant mesh does not enforce (the cube's
  three axes, fcc's three face orientations, bcc's square faces, the monolayers' in-plane
  films) carry equal forces within twice the mesh error of their difference,
  2(δ_a² + δ_b²)^½ (δ: δF where F converges monotonically over the last three levels, the
  larger of the last two level steps where it does not yet), and so do the walls and the films of the capillary unit cell at
  W_C/2R0 = L_B/2R0 (a cube);
* F(x) increases monotonically with the compression along every series;
* between plates, the exact plate solution (mwsim.models.mw_extended_plates) within twice
  the mesh error plus 0.3 %;
* the stored commands reproduce the stored planes, and one cheap stored point recomputed
  with Evolver (skipped when absent, a failure under CI=true) gives the stored forces to
  1e-6 relative at the same levels.
"""

import importlib.util
import itertools
import json
import math
import shlex
from pathlib import Path

import pytest
from scipy.optimize import brentq

from mwsim.theory import lattices

DOCS = Path(__file__).resolve().parents[1] / "docs" / "evolver"
#: MW's relative error at small force, per unit force (plates, docs/evolver.md)
MW_SMALL_F_ERROR = 0.21
#: a contact counts as small-force below this (γR0)
SMALL_F = 0.1


def _records():
    return json.loads((DOCS / "cells.json").read_text())["points"]


RECORDS = _records()
OK = [r for r in RECORDS if r["status"] == "ok"]


def _ok(kind):
    return [r for r in OK if r["kind"] == kind]


def _root(g, x, upper):
    """Small-force root of g(f) = x on (0, upper]."""
    return brentq(lambda f: g(f) - x, 1e-12, upper)


def _plates_mw(x):
    return _root(lambda f: f / (4 * math.pi) * math.log(f / (8 * math.pi)), x, 8 * math.pi / math.e)


def _cube_mw(x):
    return _root(lambda f: f / (4 * math.pi) * math.log(math.e**2 * f / (8 * math.pi)), x,
                 8 * math.pi / math.e**3)


MW_CLOSED_FORM = {"plates": ("plates", _plates_mw), "cube": ("walls x", _cube_mw),
                  "fcc": ("films xy", lambda x: lattices.force(x, "fcc")),
                  "bcc": ("films 111", lambda x: lattices.force(x, "bcc"))}


def test_every_point_is_stored_with_its_planes_levels_and_volume_or_a_failure_message():
    assert len(RECORDS) >= 40
    for r in RECORDS:
        assert r["planes"] and r["command"].startswith("mwsim evolver cell ")
        if r["status"] == "ok":
            assert r["volume_rel_error"] <= 1e-8
            assert len(r["facets"]) == r["levels"] + 1
            for g in {p["group"] for p in r["planes"]}:
                assert len(r["groups"][g]["force"]) == r["levels"] + 1
        else:
            assert r["status"] == "failed" and r["error"]


def test_stored_commands_build_the_stored_planes():
    from mwsim.cli import build_parser
    from mwsim.commands.evolver import cell_from_options

    parser = build_parser()
    for r in RECORDS:
        args = parser.parse_args(shlex.split(r["command"])[1:])
        cell = cell_from_options(args)
        assert [(p.name, list(p.normal), p.distance, p.group) for p in cell.planes] == [
            (p["name"], p["normal"], p["distance"], p["group"]) for p in r["planes"]]


@pytest.mark.parametrize("kind", list(MW_CLOSED_FORM))
def test_morse_witten_limit_at_the_smallest_forces(kind):
    group, closed_form = MW_CLOSED_FORM[kind]
    small = [r for r in _ok(kind) if r["groups"][group]["F_inf"] <= SMALL_F]
    assert small, f"no {kind} point below f = {SMALL_F}"
    for r in small:
        g = r["groups"][group]
        f_se, f_mw = g["F_inf"], closed_form(r["parameters"]["x"])
        assert abs(f_mw - f_se) <= MW_SMALL_F_ERROR * f_se * f_se + 2.0 * g["dF"], r["id"]


EQUIVALENT = {"cube": ["walls x", "walls y", "walls z"],
              "fcc": ["films xy", "films xz", "films yz"],
              "bcc": ["films 100 x", "films 100 y", "films 100 z"],
              "square": ["films x", "films y"],
              "hexagonal": ["films 0", "films 60"]}


@pytest.mark.parametrize("kind", list(EQUIVALENT))
def test_contacts_equivalent_by_an_unenforced_rotation_carry_equal_forces(kind):
    assert _ok(kind)
    for r in _ok(kind):
        groups = [r["groups"][g] for g in EQUIVALENT[kind]]
        for a, b in itertools.combinations(groups, 2):
            assert abs(a["F_inf"] - b["F_inf"]) <= _twice_the_error_of_the_difference(a, b), \
                r["id"]


def _mesh_error(group):
    """Mesh error of a group's F_∞. Where the force converges monotonically over the last
    three levels (the asymptotic range Richardson's extrapolation assumes) the stored δF;
    where the last two steps change sign the mesh is not yet in that range (the oblique
    films of the hexagonal and fcc cells, the most compressed cube), and the error is
    bounded only by the steps themselves: max(|F_L − F_{L−1}|, |F_{L−1} − F_{L−2}|)."""
    f = group["force"]
    last, before = f[-1] - f[-2], f[-2] - f[-3]
    if last * before >= 0.0:
        return group["dF"]
    return max(abs(last), abs(before))


def test_plates_against_the_exact_plate_solution():
    """Between two plates the shape is known exactly (a constant-mean-curvature profile
    meeting each plate tangentially, mwsim.models.mw_extended_plates.plate_force): every
    stored plate point, up to f ≈ 1.6, lies within twice its mesh error plus 0.3 % of the
    exact force. At x = −0.15 level 3 falls 2.8 % below level 2 (level 4, 0.52647, is again
    within 0.03 % of the exact 0.52663): the mesh there is not in its asymptotic range, and
    the error estimate says so."""
    from mwsim.models.mw_extended_plates import plate_force

    points = _ok("plates")
    assert len(points) >= 6 and max(r["groups"]["plates"]["F_inf"] for r in points) > 1.5
    for r in points:
        g = r["groups"]["plates"]
        exact = plate_force(r["parameters"]["x"])
        assert abs(g["F_inf"] - exact) <= 2 * _mesh_error(g) + 3e-3 * exact, r["id"]


def _twice_the_error_of_the_difference(a, b):
    """2δ of F_a − F_b, the mesh errors of the two groups independent."""
    return 2.0 * math.hypot(_mesh_error(a), _mesh_error(b))


def test_capillary_cell_with_equal_walls_and_period_is_a_cube():
    """W_C/2R0 = L_B/2R0: walls and films are faces of a cube, equal by cubic symmetry."""
    cubes = [r for r in _ok("capillary") if "period" in r["parameters"]
             and math.isclose(r["parameters"]["period"] / 2.0, r["parameters"]["confinement"])]
    assert len(cubes) >= 2
    for r in cubes:
        walls, films = r["groups"]["walls"], r["groups"]["films z"]
        assert walls["F_inf"] > 0.1
        assert abs(walls["F_inf"] - films["F_inf"]) <= _twice_the_error_of_the_difference(
            walls, films)


def _series():
    """Stored ok points by series: (kind, fixed parameters) -> [(compression, record)],
    compression increasing (x, gap, spacing or period decreasing)."""
    out = {}
    for r in OK:
        par = r["parameters"]
        if r["kind"] in MW_CLOSED_FORM:
            key, varied = (r["kind"],), "x"
        elif r["kind"] in ("square", "hexagonal"):
            varied = "gap" if par["spacing"] == 2.0 else "spacing"
            key = (r["kind"], varied)
        elif "period" in par:
            key, varied = (r["kind"], par["confinement"]), "period"
        else:
            continue
        out.setdefault(key, []).append((-par[varied], r))
    return {k: [r for _, r in sorted(v, key=lambda t: t[0])] for k, v in out.items()}


def test_forces_increase_with_the_compression_along_every_series():
    series = _series()
    assert len(series) >= 10
    for key, rows in series.items():
        for a, b in zip(rows, rows[1:]):
            for g, ga in a["groups"].items():
                gb = b["groups"][g]
                assert gb["F_inf"] >= ga["F_inf"] - 2.0 * (ga["dF"] + gb["dF"]), (key, g, b["id"])
            # the compressed contacts themselves: strictly
            assert max(b["groups"][g]["F_inf"] - a["groups"][g]["F_inf"]
                       for g in a["groups"]) > 0.0, (key, b["id"])


# --------------------------------------------------------------------------- with Evolver

def _sweep_script():
    spec = importlib.util.spec_from_file_location("evolver_cells", DOCS / "cells.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module




def test_stored_point_is_what_the_code_computes(evolver):
    """The first two levels of the stored isolated bubble at W_C/2R0 = 0.91 (about 1 s): the
    schedule of a level does not depend on the levels after it."""
    script = _sweep_script()
    ref = next(r for r in OK if r["id"] == "capillary confinement=0.91")
    new = script.one_point({"kind": "capillary", "confinement": 0.91}, levels=1)
    assert new["status"] == "ok"
    assert new["energy"] == pytest.approx(ref["energy"][:2], rel=1e-6)
    assert new["groups"]["walls"]["force"] == pytest.approx(ref["groups"]["walls"]["force"][:2],
                                                           rel=1e-6)
