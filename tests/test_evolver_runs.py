"""Surface Evolver runs: the datafile is valid, volume 4π/3, virtual work vs p·A, octant vs
full bubble, and the Morse-Witten comparison at small forces.

Skipped when Surface Evolver is not installed, except under CI=true, where a skip is a
failure (.ci/install-system installs the Debian package evolver-nox).
"""

import json
import math
import subprocess
from pathlib import Path

import pytest

from mwsim.evolver import BUBBLE_VOLUME, cell_from_scenario, run_cell

SCEN = Path(__file__).resolve().parents[1] / "scenarios"




def plates(x):
    """A bubble between plates at distance 1 + x from its centre (hexagonal wide cell)."""
    return cell_from_scenario({"scene": {"kind": "monolayer"},
                               "lattice": {"type": "hexagonal", "cells": [1, 1],
                                           "spacing": 4.0},
                               "plates": {"gap": 2.0 * (1.0 + x)}})


@pytest.fixture(scope="module")
def plates_05(evolver):
    return run_cell(plates(-0.05), levels=2)


@pytest.fixture(scope="module")
def plates_02(evolver):
    return run_cell(plates(-0.02), levels=2)


@pytest.mark.parametrize("name", ["capillary_cell", "isolated_capillary", "plates", "cuboid"])
def test_datafile_of_each_scene_runs_and_keeps_the_volume(evolver, name):
    res = run_cell(cell_from_scenario(SCEN / f"evolver_{name}.toml"), levels=0)
    lev = res.final
    assert lev.volume == pytest.approx(BUBBLE_VOLUME, rel=1e-8)
    # a truncated sphere has more area than the sphere of the same volume
    assert lev.energy > 4 * math.pi
    # Laplace pressure: Euler's relation 3pV = 2E + Σ F d to first order in f gives
    # p = 2 + Σ f/4π (γ/R0); the level-0 mesh's energy excess raises p by up to 0.026
    p_mw = 2.0 + sum(f for f in res.mw_forces.values() if f) / (4 * math.pi)
    assert lev.pressure == pytest.approx(p_mw, abs=0.06)
    # the relation itself on the mesh: dE/dV against (2E + Σ F_vw d)/3V (measured ≤ 2e-6)
    assert lev.pressure_vw == pytest.approx(lev.pressure_scaling, rel=5e-6)


def test_exported_datafile_is_read_by_evolver(evolver, tmp_path):
    from mwsim.cli import main

    fe = tmp_path / "bubble.fe"
    assert main(["evolver", "export", str(SCEN / "evolver_cuboid.toml"), "-o", str(fe)]) == 0
    cmd = tmp_path / "c.cmd"
    cmd.write_text('g 10; printf "VOL %.15g\\n", body[1].volume*mw_scale;\nquit\n')
    out = subprocess.run([evolver, "-x", "-f", str(cmd), str(fe)], stdin=subprocess.DEVNULL,
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stdout[-2000:]
    vol = float(next(ln for ln in out.stdout.splitlines() if ln.startswith("VOL")).split()[1])
    assert vol == pytest.approx(BUBBLE_VOLUME, rel=1e-8)


def test_volume_is_kept_at_every_level_and_virtual_work(plates_05):
    for lev in plates_05.levels:
        assert lev.volume == pytest.approx(BUBBLE_VOLUME, rel=1e-8)
        assert lev.facets_full == 8 * lev.facets == 128 * 4 ** lev.level


def test_mirror_planes_carry_equal_forces_and_energy_decreases_under_refinement(plates_05):
    e = [lev.energy for lev in plates_05.levels]
    assert e[0] > e[1] > e[2] > 4 * math.pi
    # O(h²) energy convergence: successive differences shrink by about 4
    assert (e[0] - e[1]) / (e[1] - e[2]) > 2.5
    top, bottom = plates_05.final.planes
    assert top.force_vw == bottom.force_vw and top.area == bottom.area


def test_virtual_work_against_p_times_area(plates_05):
    """p·A is biased high by the facets along the tangential contact line; the bias
    shrinks under refinement while F_vw barely moves (documented in docs/evolver.md)."""
    l1, l2 = plates_05.levels[1].planes[0], plates_05.levels[2].planes[0]
    assert abs(l2.force_vw - l1.force_vw) < 0.01 * l2.force_vw
    bias1 = l1.force_pA / l1.force_vw - 1.0
    bias2 = l2.force_pA / l2.force_vw - 1.0
    assert 0.0 < bias2 < bias1 < 0.6
    # the bias is of order h/a (mesh edge / contact radius)
    lev = plates_05.levels[2]
    a = math.sqrt(l2.area / math.pi)
    assert bias2 < lev.edge_length / a


def test_plates_agree_with_morse_witten_and_better_as_f_goes_to_zero(plates_05, plates_02):
    """MW is asymptotic: its relative error grows like f, ≈ −0.21 f against the finest
    meshes (level 4, docs/evolver.md). At level 2 F_vw is low by 0.4–0.7 % against level 4,
    which raises (F_MW − F_vw)/F_vw by as much (measured 0.4 % and 0.65 % here)."""
    for res in (plates_05, plates_02):
        p = res.final.planes[0]
        f_closed = _plates_closed_form(p.x)
        assert p.force_mw == pytest.approx(f_closed, rel=1e-9)
        assert p.rel_diff_mw == pytest.approx(-0.21 * p.force_vw, abs=0.013)
    assert abs(plates_02.final.planes[0].rel_diff_mw) < abs(plates_05.final.planes[0].rel_diff_mw)


def _plates_closed_form(x):
    """Solve x = (f/4π) ln(f/8π) (paper eq. interactionlaw with two opposite contacts,
    G(π) = 5/24π) for the small-force root, by bisection."""
    lo, hi = 1e-12, 8 * math.pi / math.e
    g = lambda f: f / (4 * math.pi) * math.log(f / (8 * math.pi)) - x  # noqa: E731
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if g(mid) > 0 else (lo, mid)
    return 0.5 * (lo + hi)


def test_octant_and_full_bubble_agree(evolver):
    cell = plates(-0.05)
    octant = run_cell(cell, levels=1)
    full = run_cell(cell, levels=1, octant=False)
    assert full.final.facets == octant.final.facets_full
    assert full.final.energy == pytest.approx(octant.final.energy, rel=1e-6)
    assert full.final.planes[0].force_vw == pytest.approx(octant.final.planes[0].force_vw,
                                                          rel=2e-3)
    assert full.final.planes[0].force_pA == pytest.approx(octant.final.planes[0].force_pA,
                                                          rel=2e-2)


def test_cube_unit_cell_walls_and_films_carry_the_same_force(evolver):
    """W_C/2R0 = L_B/2R0 = 0.95: six equivalent contacts, x = (f/4π) ln(e² f/8π)."""
    res = run_cell(cell_from_scenario(SCEN / "evolver_capillary_cell.toml"), levels=1)
    byname = {p.name: p for p in res.final.planes}
    assert byname["+x"].force_vw == pytest.approx(byname["film+z"].force_vw, rel=2e-3)
    f = byname["+x"].force_mw
    assert f / (4 * math.pi) * math.log(math.e ** 2 * f / (8 * math.pi)) == \
        pytest.approx(-0.05, rel=1e-9)
    assert byname["+x"].rel_diff_mw == pytest.approx(0.0, abs=0.3 * f + 0.02)


def test_cli_run_prints_json(evolver, capsys):
    from mwsim.cli import main

    assert main(["evolver", "run", str(SCEN / "evolver_plates.toml"), "--levels", "1",
                 "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["kind"] == "plates" and len(data["levels"]) == 2
    planes = {p["name"]: p for p in data["levels"][-1]["planes"]}
    assert planes["top"]["force_vw"] > 0 and planes["top"]["force_mw"] > 0
    # the films with the images at ±1.5 are never touched: no force on them
    assert planes["film+x"]["force_vw"] == 0.0 and planes["film+x"]["force_mw"] == 0.0
    assert data["levels"][-1]["volume"] == pytest.approx(BUBBLE_VOLUME, rel=1e-8)


def test_pressure_obeys_the_scaling_identity(plates_05):
    """2E = 3pV − Σ F_w d_w (area is homogeneous of degree 2 in lengths): p = dE/dV by
    virtual work against the energy and the wall forces by virtual work; Evolver's volume
    multiplier agrees more loosely (it is off on some steps, docs/evolver.md)."""
    for lev in plates_05.levels:
        assert lev.pressure_vw == pytest.approx(lev.pressure_scaling, rel=1e-4)
        assert lev.pressure == pytest.approx(lev.pressure_vw, rel=1e-2)
    # and against Laplace: p → 2γ/R0 as the confinement vanishes (x = −0.05 raises it ~1 %)
    assert 2.0 < plates_05.final.pressure_vw < 2.03


def test_isolated_bubble_length_matches_eq_aspectratio(evolver):
    """Free pole of an isolated bubble in a capillary, W_C/2R0 = 0.91: paper eq. aspectratio
    L_B/2R0 = 1 + 2x_C / W₋₁(x_C e/2) = 1.05466. Converged Evolver meshes give 1.0564
    (docs/evolver.md); level 1 is within 0.003 of it."""
    from scipy.special import lambertw

    res = run_cell(cell_from_scenario(SCEN / "evolver_isolated_capillary.toml"), levels=1)
    xc = -0.09
    lb_mw = 1 + 2 * xc / lambertw(xc * math.e / 2, -1).real
    assert res.final.extent[0] == pytest.approx(0.91, abs=1e-8)   # pressed on the walls
    assert res.final.extent[2] == pytest.approx(lb_mw, abs=5e-3)
    assert res.final.extent[2] > lb_mw                           # MW is a little short
