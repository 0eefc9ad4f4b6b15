"""Surface Evolver cells beyond the scenario forms: the cube, the fcc and bcc Wigner-Seitz
cells, square and hexagonal monolayers between plates (mwsim.evolver.cells), and the
command ``mwsim evolver cell`` (each kind exported with the planes of its cell, bad options
refused with exit 2, the plates run at levels 0–1 against Morse-Witten).

Without Evolver: each cell's planes bound the polyhedron of the lattice (its faces and its
volume per bubble, computed by half-space intersection). With Evolver (skipped when absent,
a failure under CI=true), at level 2: the volume is kept, contacts equivalent by a symmetry
the octant mesh does not enforce carry equal forces within the mesh error, and the force
extrapolated over levels 1–2 agrees with Morse-Witten at small deformation (the cube's
closed form x = (f/4π) ln(e² f/8π), the crystals' x = s(f) − f ΣG of mwsim.theory.lattices)
within the model error (≈ 0.21 f on converged meshes, docs/evolver.md) plus the mesh error.
"""

import json
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import brentq
from scipy.spatial import ConvexHull, HalfspaceIntersection

from mwsim.errors import InputError
from mwsim.evolver import (BUBBLE_VOLUME, bcc_cell, cube_cell, extrapolated_force, fcc_cell,
                           group_force, hexagonal_monolayer_cell, initial_mesh, run_cell,
                           square_monolayer_cell)
from mwsim.theory import lattices


def _polyhedron(cell):
    """(volume, number of distinct faces) of the region n·r ≤ d of the cell's planes."""
    halfspaces = np.array([[*p.normal, -p.distance] for p in cell.planes])
    hull = ConvexHull(HalfspaceIntersection(halfspaces, np.zeros(3)).intersections)
    faces = {tuple(np.round(eq, 9)) for eq in hull.equations}
    return hull.volume, len(faces)


@pytest.mark.parametrize("x", [-0.02, -0.1])
def test_fcc_cell_is_the_rhombic_dodecahedron_of_the_lattice(x):
    volume, faces = _polyhedron(fcc_cell(x))
    assert faces == 12
    a = 2.0 * (1.0 + x) * math.sqrt(2.0)            # cubic cell edge, 4 bubbles per cell
    assert volume == pytest.approx(a**3 / 4.0, rel=1e-9)
    assert BUBBLE_VOLUME / volume == pytest.approx(lattices.gas_fraction(x, "fcc"), rel=1e-9)


@pytest.mark.parametrize("x", [-0.02, -0.1])
def test_bcc_cell_is_the_truncated_octahedron_of_the_lattice(x):
    volume, faces = _polyhedron(bcc_cell(x))
    assert faces == 14                                # 8 hexagons + 6 squares, none redundant
    a = 2.0 * (1.0 + x) * 2.0 / math.sqrt(3.0)      # cubic cell edge, 2 bubbles per cell
    assert volume == pytest.approx(a**3 / 2.0, rel=1e-9)
    assert BUBBLE_VOLUME / volume == pytest.approx(lattices.gas_fraction(x, "bcc"), rel=1e-9)


def test_cube_and_monolayer_cells_have_the_volume_per_bubble_of_their_lattice():
    assert _polyhedron(cube_cell(-0.05)) == (pytest.approx(1.9**3, rel=1e-9), 6)
    assert _polyhedron(square_monolayer_cell(1.8, 2.1)) == (pytest.approx(1.8 * 2.1**2,
                                                                          rel=1e-9), 6)
    hex_volume, hex_faces = _polyhedron(hexagonal_monolayer_cell(1.8, 2.1))
    assert hex_faces == 8
    assert hex_volume == pytest.approx(1.8 * math.sqrt(3.0) / 2.0 * 2.1**2, rel=1e-9)


@pytest.mark.parametrize("make", [lambda: cube_cell(-0.05), lambda: fcc_cell(-0.05),
                                  lambda: bcc_cell(-0.05),
                                  lambda: square_monolayer_cell(1.9, 2.0),
                                  lambda: hexagonal_monolayer_cell(1.9, 2.0)])
def test_initial_octant_mesh_lies_inside_every_plane(make):
    cell = make()
    mesh = initial_mesh(cell)
    for p in cell.planes:
        assert np.all(mesh.vertices @ np.asarray(p.normal) <= p.distance + 1e-12)


@pytest.mark.parametrize("call", [lambda: cube_cell(0.7), lambda: fcc_cell(float("nan")),
                                  lambda: square_monolayer_cell(-1.0, 2.0),
                                  lambda: hexagonal_monolayer_cell(1.9, 0.0)])
def test_bad_cell_arguments_raise(call):
    with pytest.raises(InputError):
        call()


# --------------------------------------------------------------------------- with Evolver



@pytest.fixture(scope="module")
def cube(evolver):
    return run_cell(cube_cell(-0.03), levels=2)


@pytest.fixture(scope="module")
def fcc(evolver):
    return run_cell(fcc_cell(-0.02), levels=2)


@pytest.fixture(scope="module")
def bcc(evolver):
    # level-0 divisions 8: levels 0 and 1 have the facets of levels 1 and 2 of the others
    return run_cell(bcc_cell(-0.03), levels=1)


@pytest.fixture(scope="module")
def hexagonal(evolver):
    return run_cell(hexagonal_monolayer_cell(1.9, 2.0), levels=2)


@pytest.fixture(scope="module")
def square(evolver):
    return run_cell(square_monolayer_cell(1.9, 2.0), levels=2)


def _cube_closed_form(x):
    """Small-force root of x = (f/4π) ln(e² f/8π) (six equal wall forces, eqs. Gpi2, Gpi)."""
    return brentq(lambda f: f / (4 * math.pi) * math.log(math.e**2 * f / (8 * math.pi)) - x,
                  1e-12, 8 * math.pi / math.e**3)


def _assert_equal_within_mesh_error(result, groups):
    forces = [group_force(result.final, g) for g in groups]
    errors = [extrapolated_force(result, g)[1] for g in groups]
    assert min(forces) > 0.0
    assert max(forces) - min(forces) <= max(errors)


def _assert_agrees_with_mw(result, group, f_mw, f_max=None):
    """F_∞ within the model error, 0.3 f_max relative (f_max: the bubble's largest force),
    plus twice the finest level's mesh error (the extrapolation is uncertain by about as
    much again)."""
    f_inf, err = extrapolated_force(result, group)
    f_max = f_mw if f_max is None else f_max
    assert abs(f_inf - f_mw) <= 0.3 * f_max * f_mw + 2.0 * err


@pytest.mark.parametrize("name", ["cube", "fcc", "bcc", "hexagonal", "square"])
def test_volume_is_kept_at_every_level(request, name):
    for lev in request.getfixturevalue(name).levels:
        assert lev.volume == pytest.approx(BUBBLE_VOLUME, rel=1e-8)


def test_cube_axes_carry_equal_forces_and_match_the_closed_form(cube):
    _assert_equal_within_mesh_error(cube, ["walls x", "walls y", "walls z"])
    f_mw = _cube_closed_form(-0.03)
    for group in ("walls x", "walls y", "walls z"):
        _assert_agrees_with_mw(cube, group, f_mw)
    # the mesh error shrinks under refinement
    f = [group_force(lev, "walls x") for lev in cube.levels]
    assert abs(f[2] - f[1]) < abs(f[1] - f[0])


def test_fcc_faces_carry_equal_forces_and_match_the_lattice_law(fcc):
    groups = ["films xy", "films xz", "films yz"]
    _assert_equal_within_mesh_error(fcc, groups)
    f_mw = lattices.force(-0.02, "fcc")
    for group in groups:
        _assert_agrees_with_mw(fcc, group, f_mw)


def test_bcc_hexagons_match_the_lattice_law_and_squares_stay_free(bcc):
    assert bcc.final.facets_full == 2048                  # level 1 with 8 divisions
    _assert_agrees_with_mw(bcc, "films 111", lattices.force(-0.03, "bcc"))
    for axis in "xyz":
        assert group_force(bcc.final, f"films 100 {axis}") == 0.0


@pytest.mark.parametrize("name,films", [("hexagonal", ["films 0", "films 60"]),
                                        ("square", ["films x", "films y"])])
def test_monolayer_films_carry_equal_forces_and_match_morse_witten(request, name, films):
    """Plates at x = −0.05, films with the images at x = 0: the films carry a force only
    through the coupling of the contacts (a pairwise law gives none at zero overlap)."""
    result = request.getfixturevalue(name)
    _assert_equal_within_mesh_error(result, films)
    byname = {p.group: p for p in result.final.planes}
    f_max = byname["plates"].force_mw
    for group in ["plates", *films]:
        _assert_agrees_with_mw(result, group, byname[group].force_mw, f_max)
        assert byname[group].force_mw > 0.0


@pytest.mark.parametrize("make", [lambda: fcc_cell(-0.05), lambda: bcc_cell(-0.05),
                                  lambda: hexagonal_monolayer_cell(1.9, 2.0)])
def test_octant_datafile_attaches_only_the_planes_that_bound_the_octant(make):
    """In x, y, z ≥ 0 a plane with a negative normal component is implied by its mirror
    image; every plane stays declared (its group's parameter moves it)."""
    from mwsim.evolver import write_datafile

    cell = make()
    text = write_datafile(cell)
    assert text.count("nonpositive") == len(cell.planes)
    bounding = {str(k + 1) for k, p in enumerate(cell.planes) if min(p.normal) >= 0.0}
    vertices = text.split("\nvertices\n")[1].split("\n\n")[0].splitlines()
    for line in vertices:
        ids = set(line.split("constraints ")[1].split(","))
        assert bounding <= ids and ids - bounding <= {str(len(cell.planes) + a) for a in (1, 2, 3)}


# --------------------------------------------------------------------------- mwsim evolver cell

def _cell_cli(argv, capsys):
    from mwsim.cli import main

    rc = main(["evolver", "cell", *argv])
    out = capsys.readouterr()
    return rc, out.out, out.err


def _declared_planes(text):
    """(normal, distance) of each one-sided constraint of a datafile, read from its text."""
    params = dict(line.split()[1:4:2] for line in text.splitlines()
                  if line.startswith("parameter mw_d"))
    planes = []
    lines = text.splitlines()
    for k, line in enumerate(lines):
        if "nonpositive" in line:
            lhs, rhs = lines[k + 1].removeprefix("formula: ").split(" = ")
            normal = [float(t.split(")")[0]) for t in lhs.split("(")[1:]]
            planes.append((normal, float(params[rhs])))
    return planes


@pytest.mark.parametrize("argv,volume", [
    (["plates", "--x", "-0.1"], None),
    (["cube", "--x", "-0.05"], 1.9**3),
    (["fcc", "--x", "-0.02"], (2.0 * 0.98 * math.sqrt(2.0))**3 / 4.0),
    (["bcc", "--x", "-0.03"], (2.0 * 0.97 * 2.0 / math.sqrt(3.0))**3 / 2.0),
    (["square", "--gap", "1.8", "--spacing", "2.1"], 1.8 * 2.1**2),
    (["hexagonal", "--gap", "1.8", "--spacing", "2.1"], 1.8 * math.sqrt(3.0) / 2.0 * 2.1**2),
    (["capillary", "--confinement", "0.91", "--period", "1.78"], (2 * 0.91)**2 * 1.78),
    (["capillary", "--confinement", "0.91"], None),
])
def test_cell_command_exports_the_cell_of_its_options(tmp_path, capsys, argv, volume):
    """The exported datafile's planes bound the cell of the options: the volume per bubble
    of the lattice (half-space intersection of the planes read back from the file), the
    plates at ±(1 + x), the capillary walls at ±W_C/2R0 (open along z without a period)."""
    fe = tmp_path / "cell.fe"
    rc, out, _ = _cell_cli([*argv, "--export", str(fe)], capsys)
    assert rc == 0 and str(fe) in out
    planes = _declared_planes(fe.read_text())
    if volume is not None:
        halfspaces = np.array([[*n, -d] for n, d in planes])
        hull = ConvexHull(HalfspaceIntersection(halfspaces, np.zeros(3)).intersections)
        assert hull.volume == pytest.approx(volume, rel=1e-9)
    elif argv[0] == "plates":
        assert sorted((tuple(n), d) for n, d in planes) == [((0.0, 0.0, -1.0), 0.9),
                                                             ((0.0, 0.0, 1.0), 0.9)]
    else:
        assert len(planes) == 4 and all(n[2] == 0.0 and d == 0.91 for n, d in planes)


def test_capillary_cell_command_writes_the_datafile_of_the_scenario_form(tmp_path, capsys):
    """--confinement W_C/2R0 and --period L_B/R0 mean what the scenario form's keys mean."""
    from mwsim.evolver import cell_from_scenario, write_datafile

    fe = tmp_path / "cell.fe"
    assert _cell_cli(["capillary", "--confinement", "0.95", "--period", "1.9", "--export",
                      str(fe)], capsys)[0] == 0
    scene = cell_from_scenario(Path(__file__).resolve().parents[1] / "scenarios"
                               / "evolver_capillary_cell.toml")
    body = fe.read_text().split("\n", 2)[2]             # past the label and source lines
    assert body == write_datafile(scene).split("\n", 2)[2]


@pytest.mark.parametrize("argv,words", [
    (["cube"], ["--x", "missing", "cube"]),
    (["cube", "--x", "-0.05", "--gap", "1.9"], ["--gap", "1.9", "cube", "--x"]),
    (["fcc", "--x", "0.7"], ["--x", "0.7", "< x < 0.5"]),
    (["square", "--gap", "1.9"], ["--spacing", "missing"]),
    (["hexagonal", "--gap", "1.9", "--spacing", "-1"], ["--spacing", "-1", "> 0"]),
    (["capillary", "--period", "1.9"], ["--confinement", "missing"]),
    (["capillary", "--confinement", "0", "--period", "1.9"], ["--confinement", "0", "> 0"]),
    (["plates", "--x", "-0.1", "--levels", "9"], ["levels", "9", "0..6"]),
])
def test_bad_cell_options_exit_2_naming_option_value_and_allowed(capsys, argv, words):
    rc, _, err = _cell_cli(argv, capsys)
    assert rc == 2
    for w in words:
        assert w in err, (w, err)


@pytest.mark.parametrize("argv", [["dodecahedron", "--x", "0.1"], ["plates", "--x", "abc"]])
def test_cell_command_usage_errors_exit_2(capsys, argv):
    with pytest.raises(SystemExit) as exc:
        _cell_cli(argv, capsys)
    assert exc.value.code == 2


def test_cell_command_runs_plates_and_matches_morse_witten_at_small_force(evolver, capsys):
    """Levels 0–1 of the plates at x = −0.05 as JSON: the volume 4π/3 at both levels, and
    the force against MW's closed form x = (f/4π) ln(f/8π) within MW's model error
    −0.21 f (docs/evolver.md) plus the level-1 mesh error (≈ 1 %, bounded here by 2 %)."""
    rc, out, _ = _cell_cli(["plates", "--x", "-0.05", "--levels", "1", "--json"], capsys)
    assert rc == 0
    data = json.loads(out)
    assert [lev["volume"] for lev in data["levels"]] == pytest.approx([BUBBLE_VOLUME] * 2,
                                                                      rel=1e-8)
    f_mw = brentq(lambda f: f / (4 * math.pi) * math.log(f / (8 * math.pi)) + 0.05, 1e-9, 1.0)
    f_se = data["levels"][-1]["planes"][0]["force_vw"]
    assert abs((f_mw - f_se) / f_se + 0.21 * f_se) <= 0.02
