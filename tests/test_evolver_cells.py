"""Surface Evolver cells beyond the scenario forms: the cube, the fcc and bcc Wigner-Seitz
cells, square and hexagonal monolayers between plates (mwsim.evolver.cells).

Without Evolver: each cell's planes bound the polyhedron of the lattice (its faces and its
volume per bubble, computed by half-space intersection). With Evolver (skipped when absent,
a failure under CI=true), at level 2: the volume is kept, contacts equivalent by a symmetry
the octant mesh does not enforce carry equal forces within the mesh error, and the force
extrapolated over levels 1–2 agrees with Morse-Witten at small deformation (the cube's
closed form x = (f/4π) ln(e² f/8π), the crystals' x = s(f) − f ΣG of mwsim.theory.lattices)
within the model error (≈ 0.21 f on converged meshes, docs/evolver.md) plus the mesh error.
"""

import math
import os

import numpy as np
import pytest
from scipy.optimize import brentq
from scipy.spatial import ConvexHull, HalfspaceIntersection

from mwsim.errors import InputError
from mwsim.evolver import (BUBBLE_VOLUME, bcc_cell, cube_cell, extrapolated_force, fcc_cell,
                           find_evolver, group_force, hexagonal_monolayer_cell, initial_mesh,
                           run_cell, square_monolayer_cell)
from mwsim.evolver.run import EvolverNotFound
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

def _evolver():
    try:
        return find_evolver()
    except EvolverNotFound as exc:
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail(f"CI=true and Surface Evolver is missing: {exc}")
        pytest.skip(str(exc))


@pytest.fixture(scope="module")
def evolver():
    return _evolver()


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
