"""Evolver cells from scenario files, initial meshes and datafiles (no Evolver needed)."""

import math
from pathlib import Path

import numpy as np
import pytest

from mwsim.errors import InputError
from mwsim.evolver import (BUBBLE_VOLUME, EvolverCell, Plane, cell_from_scenario, initial_mesh,
                           write_datafile)
from mwsim.evolver.run import _check_run_args

SCEN = Path(__file__).resolve().parents[1] / "scenarios"

PLATES = {"scene": {"kind": "monolayer"},
          "lattice": {"type": "hexagonal", "cells": [1, 1], "spacing": 4.0},
          "plates": {"gap": 1.9}}


def _volume(v, t):
    """Signed volume enclosed by triangles (divergence theorem, eq. V = ⅓∮ r·n dA)."""
    return np.einsum("ij,ij->i", v[t[:, 0]], np.cross(v[t[:, 1]], v[t[:, 2]])).sum() / 6.0


def test_four_scenario_files_map_to_cells():
    cells = {f: cell_from_scenario(SCEN / f"evolver_{f}.toml")
             for f in ("capillary_cell", "isolated_capillary", "plates", "cuboid")}
    cap = cells["capillary_cell"]
    assert cap.kind == "capillary_unit_cell"
    assert {p.name for p in cap.planes} == {"+x", "-x", "+y", "-y", "film+z", "film-z"}
    assert all(math.isclose(p.x, -0.05) for p in cap.planes)
    assert len(cap.groups["walls"]) == 4
    iso = cells["isolated_capillary"]
    assert iso.kind == "isolated_capillary" and len(iso.planes) == 4
    assert all(math.isclose(p.distance, 0.91) for p in iso.planes)
    pl = cells["plates"]
    assert pl.kind == "plates"
    d = {p.name: p.distance for p in pl.planes}
    assert d == pytest.approx({"top": 0.95, "bottom": 0.95, "film+x": 1.5, "film-x": 1.5,
                               "film+y": 1.5, "film-y": 1.5})
    cub = cells["cuboid"]
    d = {p.name: p.distance for p in cub.planes}
    assert d == pytest.approx({"x-low": 0.95, "x-high": 0.95, "y-low": 0.97, "y-high": 0.97,
                               "z-low": 0.99, "z-high": 0.99})
    # outward normals point from the bubble to each wall
    n = {p.name: p.normal for p in cub.planes}
    assert n["x-high"] == (1.0, 0.0, 0.0) and n["z-low"] == (0.0, 0.0, -1.0)


def test_lengths_are_in_units_of_the_radius_and_width_gives_confinement():
    c = cell_from_scenario({"scene": {"kind": "capillary_train"},
                            "bubbles": {"count": 1, "radius": 0.5},
                            "capillary": {"width": 0.9, "period": 1.0}})
    d = {p.name: p.distance for p in c.planes}
    assert d["+x"] == pytest.approx(0.9)      # W_C/2R0 = 0.9/1.0
    assert d["film+z"] == pytest.approx(1.0)  # period/2R0


def test_square_monolayer_cell_has_image_films():
    c = cell_from_scenario({**PLATES, "lattice": {"type": "square", "cells": [1, 1],
                                                  "spacing": 2.2}})
    d = {p.name: p.distance for p in c.planes}
    assert d["film+x"] == pytest.approx(1.1) and d["top"] == pytest.approx(0.95)


@pytest.mark.parametrize("patch, words", [
    ({"scene": {"kind": "periodic"}}, ["[scene] kind", "'periodic'", "capillary_train"]),
    ({"gravity": {"bond": 0.05}}, ["[gravity] bond", "0.05", "no gravity"]),
    ({"lattice": {"type": "square", "cells": [2, 2], "spacing": 3.0}},
     ["[lattice] cells", "[2, 2]", "[1, 1]"]),
    ({"lattice": {"type": "hexagonal", "cells": [1, 1], "spacing": 2.0}},
     ["[lattice] spacing", "2.0", "touch its images"]),
    ({"lattice": {"type": "kagome", "cells": [1, 1], "spacing": 3.0}},
     ["[lattice] type", "'kagome'", "square, hexagonal"]),
    ({"plates": {"gap": -1.0}}, ["[plates] gap", "-1.0", "> 0"]),
    ({"plates": {"gap": "wide"}}, ["[plates] gap", "'wide'", "number"]),
])
def test_bad_plates_scenes_name_table_key_value_and_allowed(patch, words):
    with pytest.raises(InputError) as exc:
        cell_from_scenario({**PLATES, **patch})
    for w in words:
        assert w in str(exc.value)


@pytest.mark.parametrize("cap, bubbles, words", [
    ({"confinement": 0.9, "end_cap": True}, {"count": 1}, ["[capillary] end_cap", "True"]),
    ({"confinement": 0.9}, {"count": 3}, ["[bubbles] count", "3", "allowed: 1"]),
    ({"confinement": 0.9, "width": 1.8}, {"count": 1}, ["exactly one of confinement"]),
    ({}, {"count": 1}, ["exactly one of confinement"]),
    ({"confinement": 0.9, "period": 0.0}, {"count": 1}, ["[capillary] period", "> 0"]),
])
def test_bad_capillary_scenes(cap, bubbles, words):
    with pytest.raises(InputError) as exc:
        cell_from_scenario({"scene": {"kind": "capillary_train"}, "bubbles": bubbles,
                            "capillary": cap})
    for w in words:
        assert w in str(exc.value)


def _cuboid(tmp_path, walls, csv="x,y,z,radius\n0,0,0,1\n"):
    (tmp_path / "b.csv").write_text(csv)
    lines = ['[scene]\nkind = "custom"\n[bubbles]\nfile = "b.csv"\n']
    for name, point, normal in walls:
        lines.append(f'[[walls]]\nname = "{name}"\npoint = {point}\nnormal = {normal}\n')
    path = tmp_path / "s.toml"
    path.write_text("\n".join(lines))
    return path


SIX = [("a", [-0.9, 0, 0], [1, 0, 0]), ("b", [0.9, 0, 0], [-1, 0, 0]),
       ("c", [0, -0.9, 0], [0, 1, 0]), ("d", [0, 0.9, 0], [0, -1, 0]),
       ("e", [0, 0, -0.9], [0, 0, 1]), ("f", [0, 0, 0.9], [0, 0, -1])]


def test_cuboid_cell_is_centred_between_its_walls(tmp_path):
    walls = [(n, [c + 0.3 if k == 0 else c for k, c in enumerate(p)], nn) for n, p, nn in SIX]
    cell = cell_from_scenario(_cuboid(tmp_path, walls, "x,y,z,radius\n0.3,0,0,1\n"))
    assert all(p.distance == pytest.approx(0.9) for p in cell.planes)


@pytest.mark.parametrize("walls, csv, words", [
    (SIX[:5], None, ["5 walls", "allowed 6"]),
    ([SIX[0], SIX[0]] + SIX[2:], None, ["no wall with normal -x"]),
    ([("a", [-0.9, 0, 0], [1, 1, 0])] + SIX[1:], None, ["normal", "±x, ±y or ±z"]),
    (SIX, "x,y,z,radius\n2.0,0,0,1\n", ["not between walls", "'a'", "'b'"]),
    (SIX, "x,y,z,radius\n0,0,0,1\n1,1,1,1\n", ["2 bubbles", "allowed 1"]),
    (SIX, "x,y,r\n0,0,1\n", ["header", "x,y,z,radius"]),
])
def test_bad_cuboid_scenes(tmp_path, walls, csv, words):
    path = _cuboid(tmp_path, walls, csv or "x,y,z,radius\n0,0,0,1\n")
    with pytest.raises(InputError) as exc:
        cell_from_scenario(path)
    for w in words:
        assert w in str(exc.value)
    assert str(path) in str(exc.value) or "b.csv" in str(exc.value)


def test_missing_and_broken_files(tmp_path):
    with pytest.raises(InputError, match="does not exist"):
        cell_from_scenario(tmp_path / "nope.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[scene\nkind=")
    with pytest.raises(InputError, match="not valid TOML"):
        cell_from_scenario(bad)


def test_asymmetric_cell_is_refused():
    with pytest.raises(InputError, match="mirror image"):
        EvolverCell("plates", (Plane("top", (0.0, 0.0, 1.0), 0.9, "p"),
                               Plane("bottom", (0.0, 0.0, -1.0), 0.8, "p")))


@pytest.mark.parametrize("kw, words", [
    (dict(levels=9), ["levels = 9", "0..6"]), (dict(eps=0.5), ["eps = 0.5"]),
    (dict(tol=1.0), ["tol = 1.0"]), (dict(max_chunks=0), ["max_chunks = 0"]),
    (dict(polish=-1), ["polish = -1"]),
])
def test_bad_run_arguments(kw, words):
    args = dict(levels=1, eps=1e-3, tol=1e-10, max_chunks=10, polish=1)
    args.update(kw)
    with pytest.raises(InputError) as exc:
        _check_run_args(*args.values(), cell_from_scenario(PLATES))
    for w in words:
        assert w in str(exc.value)


@pytest.mark.parametrize("name", ["capillary_cell", "isolated_capillary", "plates", "cuboid"])
def test_initial_meshes_lie_inside_the_cell(name):
    cell = cell_from_scenario(SCEN / f"evolver_{name}.toml")
    full = initial_mesh(cell, octant=False)
    octant = initial_mesh(cell, octant=True)
    for mesh in (full, octant):
        for p in cell.planes:
            assert np.all(mesh.vertices @ np.array(p.normal) <= p.distance + 1e-12)
    # closed, outward-oriented sphere: Euler characteristic 2, positive volume below 4π/3
    nv, nf = len(full.vertices), len(full.triangles)
    edges = {tuple(sorted(e)) for t in full.triangles for e in ((t[0], t[1]), (t[1], t[2]),
                                                              (t[2], t[0]))}
    assert nv - len(edges) + nf == 2
    vol = _volume(full.vertices, full.triangles)
    assert 0.7 * BUBBLE_VOLUME < vol < BUBBLE_VOLUME
    # the octant is one eighth of the full mesh, its mirror vertices on the mirror planes
    assert len(full.triangles) == 8 * len(octant.triangles)
    assert _volume(octant.vertices, octant.triangles) == pytest.approx(vol / 8, rel=1e-12)
    for v, axes in zip(octant.vertices, octant.mirrors):
        assert all(v[a] == 0.0 for a in axes)
        assert np.all(v >= 0.0)


def test_datafile_declares_planes_mirrors_and_volume(tmp_path):
    cell = cell_from_scenario(SCEN / "evolver_cuboid.toml")
    text = write_datafile(cell, tmp_path / "b.fe")
    assert (tmp_path / "b.fe").read_text() == text
    assert text.count("nonpositive") == 6
    for a in "xyz":
        assert f"formula: {a} = 0" in text
    body = text.split("\nbodies\n")[1].splitlines()[0]
    assert float(body.split("volume")[1]) == pytest.approx(BUBBLE_VOLUME / 8, rel=1e-15)
    full = write_datafile(cell, octant=False)
    assert "formula: x = 0" not in full and "mw_scale = 1" in full
    assert float(full.split("\nbodies\n")[1].splitlines()[0].split("volume")[1]) == \
        pytest.approx(BUBBLE_VOLUME, rel=1e-15)
