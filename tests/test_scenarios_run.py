"""Every scenario file in scenarios/ runs (reduced sizes here) and its result is physics.

Each check is independent of the engine: closed forms (mwsim.theory), the one-bubble
Morse-Witten solve (mwsim.models.morse_witten.solve_bubble) on the engine's own geometry,
symmetry and force balance.
"""

import json
import math
import pathlib
import warnings

import numpy as np
import pytest

from mwsim.models import morse_witten as mw
from mwsim.runner import outcome_json, run_scenario
from mwsim.scenes.scenario import apply_overrides
from mwsim.scenes.schema import load

SCEN = pathlib.Path(__file__).parents[1] / "scenarios"
ALL = sorted(p.name for p in SCEN.glob("*.toml"))


def run(name, tmp_path=None, **overrides):
    path = SCEN / name
    sc = load(path)
    if overrides:
        sc = apply_overrides(sc.text, overrides, str(path), str(SCEN))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        out = run_scenario(sc, trajectory=str(tmp_path / "t.h5") if tmp_path else "")
    assert out.error is None, out.error
    assert out.result.converged, out.result.reason
    return out, outcome_json(out)


def axial_film_force(res, lower):
    """Axial (z) component of the film force between bubble ``lower`` and the next one up."""
    t = res.contacts
    for c in range(len(t)):
        if {int(t.a[c]), int(t.b[c])} == {lower, lower + 1}:
            return float(t.force[c] * abs(t.normal[c][2]) / res.radii[lower])
    raise AssertionError(f"no film between {lower} and {lower + 1}")


def contacts_of(js, bubble):
    return js["bubbles"][bubble]["contacts"]


def by_partner(contacts):
    out = {}
    for c in contacts:
        out.setdefault(c["with"], []).append(c)
    return out


def test_every_scenario_file_is_checked_here():
    checked = {"capillary_train.toml", "capillary_unit_cell.toml", "experiment_w0775.toml",
               "monolayer_square.toml", "single_bubble_plates.toml", "fcc_crystal.toml",
               "random_packing.toml", "compare_models.toml", "custom_box.toml",
               "fcc_compress.toml", "column.toml",   # column.toml: tests/test_column.py
               "flow.toml"}                          # flow.toml: tests/test_flow.py
    evolver = {n for n in ALL if n.startswith("evolver_")}
    assert set(ALL) - evolver <= checked, set(ALL) - evolver - checked
    assert evolver == {"evolver_capillary_cell.toml", "evolver_cuboid.toml",
                       "evolver_isolated_capillary.toml", "evolver_plates.toml"}


def test_capillary_train_matches_appendix_a_bubble_by_bubble():
    from mwsim.theory import appendix_a

    out, js = run("capillary_train.toml")
    Bo, beta = 0.06, 10.0
    unit = 4 * math.pi / 3 * Bo * math.sin(math.radians(beta))
    res = out.result
    order = np.argsort(res.positions[:, 2])
    assert list(order) == list(range(12)), "bubble 0 is the lowest"
    for n in range(12):
        cs = by_partner(contacts_of(js, n))
        f_top = cs[n + 1][0]["force"] if n < 11 else cs["wall:cap"][0]["force"]
        f_bot = cs[n - 1][0]["force"] if n > 0 else 0.0
        # axial force balance: the film below carries the buoyancy of the bubbles below
        if n < 11:
            assert axial_film_force(res, n) == pytest.approx((n + 1) * unit, rel=1e-9)
        # neighbours sit at slightly different heights across the tube (their wall loads
        # differ), so films tilt by O(1e-4) rad and the force magnitude differs from its
        # axial part at O(1e-8): Appendix A (films exactly axial) is compared to that order
        assert f_top - f_bot == pytest.approx(unit, rel=1e-6)
        sol = appendix_a.solve(f_bot + unit, f_bot, 0.91, Bo, beta, warn=False)
        assert js["bubbles"][n]["axial_length"] / 2 == pytest.approx(sol.L_B_over_2R0, rel=2e-5)
        assert cs["wall:+x"][0]["force"] == pytest.approx(sol.f_Ct, rel=2e-4, abs=1e-6)
        assert cs["wall:+y"][0]["force"] == pytest.approx(sol.f_Cv, rel=2e-4)


def test_unit_cell_follows_the_closed_form():
    from mwsim.theory.capillary import force_from_length, wall_force

    out, js = run("capillary_unit_cell.toml")
    cs = by_partner(contacts_of(js, 0))
    assert len(cs[0]) == 2, "the bubble touches its own image on both sides"
    fB = force_from_length(0.95, 0.91)
    for c in cs[0]:
        assert c["force"] == pytest.approx(fB, rel=1e-8)
    for w in ("+x", "-x", "+y", "-y"):
        assert cs[f"wall:{w}"][0]["force"] == pytest.approx(wall_force(fB, 0.91), rel=1e-8)
    assert js["bubbles"][0]["axial_length"] == pytest.approx(1.9, rel=1e-10)


def test_experiment_example_in_millimetres():
    out, js = run("experiment_w0775.toml", **{"bubbles.count": 8})
    Bo = 998.2 * 9.80665 * 0.3875e-3 ** 2 / 0.034
    assert out.scene.bond == pytest.approx(Bo)
    unit = 4 * math.pi / 3 * Bo * 0.5
    z = [b["position"][2] for b in js["bubbles"]]
    assert np.all(np.diff(z) > 0) and js["bubbles"][0]["radius"] == pytest.approx(0.3875)
    L = [b["axial_length"] for b in js["bubbles"]]
    assert 0.6 < L[0] < 0.8 and np.all(np.diff(L) < 0), "lengths in mm, shorter up the train"
    for n in range(1, 8):
        assert axial_film_force(out.result, n - 1) == pytest.approx(n * unit, rel=1e-9)


def _directions_and_x(js, bubble, res):
    """The bubble's contact directions (unit) and x from the JSON/engine result."""
    t = res.contacts
    dirs, xs, fs = [], [], []
    for c in range(len(t)):
        for side, sign in ((t.a[c], 1.0), (t.b[c], -1.0)):
            if side == bubble:
                dirs.append(sign * t.normal[c])
                xs.append(t.x_a[c] if sign > 0 else t.x_b[c])
                fs.append(t.f_a[c] if sign > 0 else t.f_b[c])
    return np.array(dirs), np.array(xs), np.array(fs)


def test_square_monolayer_is_uniform_and_each_bubble_obeys_the_mw_law():
    out, js = run("monolayer_square.toml")
    res = out.result
    plate = [c["force"] for b in js["bubbles"] for c in b["contacts"] if str(c["with"]).startswith("wall:")]
    pair = [c["force"] for b in js["bubbles"] for c in b["contacts"] if not str(c["with"]).startswith("wall:")]
    assert len(plate) == 18 and len(pair) == 36
    np.testing.assert_allclose(plate, plate[0], rtol=1e-9)
    np.testing.assert_allclose(pair, pair[0], rtol=1e-9)
    n, x, f = _directions_and_x(js, 4, res)
    np.testing.assert_allclose(x[np.abs(n[:, 2]) > 0.9], 1.86 / 2 - 1, atol=1e-12)
    np.testing.assert_allclose(x[np.abs(n[:, 2]) < 0.1], 0.96 - 1, atol=1e-9)
    np.testing.assert_allclose(mw.solve_bubble(n, x, warn=False).forces, f, rtol=1e-8)
    assert js["pressure"] > 0


def test_single_bubble_between_plates_closed_form():
    from scipy.optimize import brentq

    out, js = run("single_bubble_plates.toml")
    x = 0.9 - 1
    f = brentq(lambda f: f / (4 * np.pi) * np.log(f / (8 * np.pi)) - x, 1e-9, 3.0, xtol=1e-15)
    forces = [c["force"] for c in js["bubbles"][0]["contacts"]]
    np.testing.assert_allclose(forces, [f, f], rtol=1e-9)
    assert js["pressure"] == pytest.approx(0.0, abs=1e-15)   # no in-plane contact


def test_fcc_crystal_lattice_law_and_virial_pressure():
    from mwsim.theory import lattices

    out, js = run("fcc_crystal.toml")
    f = [c["force"] for b in js["bubbles"] for c in b["contacts"]]
    assert len(f) == 32 * 12
    x = lattices.x_from_gas_fraction(0.80, "fcc")
    np.testing.assert_allclose(f, lattices.force(x, "fcc"), rtol=1e-8)
    assert js["pressure"] == pytest.approx(lattices.pressure(lattices.force(x, "fcc"), x, "fcc"),
                                           rel=1e-8)


def test_fcc_compress_follows_the_lattice_law_to_its_turning_point(tmp_path):
    """Every state of the protocol equals the fcc closed form at its gas fraction (eq.
    interactionlaw on twelve equal contacts), and the run ends cleanly where the law has no
    solution: between the last state and the next step lies the turning point."""
    from mwsim.theory import lattices

    path = SCEN / "fcc_compress.toml"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        out = run_scenario(load(path), trajectory=str(tmp_path / "t.h5"))
    js = outcome_json(out)
    assert out.error is None and out.ok
    states = js["states"]
    assert states[0]["gas_fraction"] == pytest.approx(0.75)
    for st in states:
        x = lattices.x_from_gas_fraction(st["gas_fraction"], "fcc")
        f = lattices.force(x, "fcc")
        assert st["max_force"] == pytest.approx(f, rel=1e-6)
        assert st["pressure"] == pytest.approx(lattices.pressure(f, x, "fcc"), rel=1e-6)
    phi_turn = lattices.gas_fraction(lattices.displacement(lattices.turning_force("fcc"),
                                                           "fcc"), "fcc")
    assert states[-1]["gas_fraction"] < phi_turn < states[-1]["gas_fraction"] + 0.01 + 1e-9
    assert js["stopped"]["reason"] == "no_solution"


def test_random_packing_reduced(tmp_path):
    out, js = run("random_packing.toml", tmp_path, **{"bubbles.count": 48, "output.every": 200})
    res = out.result
    assert res.residual < 1e-10 and js["pressure"] > 0
    assert np.isfinite(res.positions).all()
    # radii are polydisperse with mean R0 = 1
    r = np.array([b["radius"] for b in js["bubbles"]])
    assert r.mean() == pytest.approx(1.0) and r.std() > 0.02
    # every contact is listed under both bubbles with the same dimensional force
    for b in js["bubbles"]:
        for c in b["contacts"]:
            other = js["bubbles"][c["with"]]
            back = [d for d in other["contacts"] if d["with"] == b["id"]]
            F = c["force"] * b["radius"]
            assert any(abs(d["force"] * other["radius"] - F) < 1e-9 for d in back)


def test_compare_models_scene_differs_between_models():
    from mwsim.compare import compare_models

    sc = load(SCEN / "compare_models.toml")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cmp = compare_models(sc, ["morse-witten", "two-body"])
    L_mw = cmp.per_bubble["morse-witten"]["axial_length"]
    L_tb = cmp.per_bubble["two-body"]["axial_length"]
    assert np.all(np.diff(L_mw) < 0) and np.all(np.diff(L_tb) < 0)
    d = cmp.differences()["two-body"]
    assert d["axial_length"] > 1e-3 and d["contact_force"] > 1e-3


def test_custom_box_is_mirror_symmetric():
    out, js = run("custom_box.toml")
    res = out.result
    b0, b1 = js["bubbles"]
    # mirror symmetry x → 3.9 − x (the two side walls) exchanges the bubbles
    assert b0["position"][0] + b1["position"][0] == pytest.approx(3.9, abs=1e-9)
    f0 = sorted(c["force"] for c in b0["contacts"])
    f1 = sorted(c["force"] for c in b1["contacts"])
    np.testing.assert_allclose(f0, f1, rtol=1e-8)
    for b in (0, 1):
        n, x, f = _directions_and_x(js, b, res)
        np.testing.assert_allclose(mw.solve_bubble(n, x, warn=False).forces, f, rtol=1e-8)


def test_json_contract_keys_and_no_nan(tmp_path, capsys):
    from mwsim.cli import main

    rc = main(["run", str(SCEN / "capillary_unit_cell.toml"), "--json", "--quiet"])
    assert rc == 0
    js = json.loads(capsys.readouterr().out)
    assert {"converged", "residual", "iterations", "pressure", "validity", "bubbles"} <= set(js)
    assert set(js["validity"]) == {"max_force", "contacts_above_1", "bound", "margin",
                                   "max_overlap", "overlap_bound", "definiteness_margin",
                                   "definiteness_bubble", "definiteness_contacts",
                                   "model_error", "model_error_uncalibrated"}
    assert js["validity"]["margin"] == pytest.approx(1 - js["validity"]["max_force"] / js["validity"]["bound"])
    b = js["bubbles"][0]
    assert {"id", "position", "radius", "axial_length", "contacts"} <= set(b)
    assert {"with", "force", "x", "model_error"} == set(b["contacts"][0])
    assert js["pressure"] is None and js["converged"] is True


def test_json_text_is_the_object_one_bubble_per_line(tmp_path, capsys):
    """The printed --json equals the object (key order included), each bubble on its own
    line; NaN is refused; a value equal to the text's internal marker changes nothing."""
    from mwsim.cli import main
    from mwsim.runner import json_text

    rc = main(["run", str(SCEN / "capillary_train.toml"), "--json", "--quiet",
               "-o", str(tmp_path / "train.h5")])
    assert rc == 0
    text = capsys.readouterr().out
    js = json.loads(text)
    assert json.dumps(js) == json.dumps(json.loads(json_text(js)))
    lines = text.splitlines()
    rows = [json.loads(line.strip().rstrip(",")) for line in lines if line.startswith('  {"id"')]
    assert rows == js["bubbles"] and len(rows) == len(js["bubbles"]) > 1
    marked = {**js, "reason": "@bubbles@"}
    assert json.loads(json_text(marked)) == marked
    with pytest.raises(ValueError):
        json_text({**js, "bubbles": [{"id": 0, "radius": float("nan")}]})
    assert json.loads(json_text({**js, "bubbles": []}))["bubbles"] == []


# --- the Surface Evolver cross-check scenes also run in the engine --------------------------

def test_evolver_plates_scene_closed_form():
    from scipy.optimize import brentq

    out, js = run("evolver_plates.toml")
    f = brentq(lambda f: f / (4 * np.pi) * np.log(f / (8 * np.pi)) + 0.05, 1e-9, 3.0, xtol=1e-15)
    np.testing.assert_allclose([c["force"] for c in js["bubbles"][0]["contacts"]], [f, f], rtol=1e-9)


def test_evolver_unit_cell_scene_closed_form():
    from mwsim.theory.capillary import force_from_length, wall_force

    out, js = run("evolver_capillary_cell.toml")
    cs = by_partner(contacts_of(js, 0))
    fB = force_from_length(0.95, 0.95)
    np.testing.assert_allclose([c["force"] for c in cs[0]], [fB, fB], rtol=1e-8)
    assert cs["wall:+y"][0]["force"] == pytest.approx(wall_force(fB, 0.95), rel=1e-8)


def test_evolver_isolated_bubble_scene_has_the_isolated_length():
    from mwsim.theory.capillary import isolated_length, wall_force

    out, js = run("evolver_isolated_capillary.toml")
    b = js["bubbles"][0]
    assert b["axial_length"] / 2 == pytest.approx(isolated_length(0.91), rel=1e-9)
    assert len(b["contacts"]) == 4
    for c in b["contacts"]:
        assert c["force"] == pytest.approx(wall_force(0.0, 0.91), rel=1e-9)


def test_evolver_cuboid_scene_follows_the_cuboid_law():
    out, js = run("evolver_cuboid.toml")
    f = {c["with"]: c["force"] for c in js["bubbles"][0]["contacts"]}
    fk = np.array([f["wall:x-low"], f["wall:y-low"], f["wall:z-low"]])
    assert f["wall:x-high"] == pytest.approx(fk[0], rel=1e-9)
    xk = fk / (4 * np.pi) * np.log(fk / (8 * np.pi)) + (fk.sum() - fk) / (4 * np.pi)
    np.testing.assert_allclose(xk, [-0.05, -0.03, -0.01], atol=1e-11)


def test_random_monolayer_form_builds_and_relaxes():
    """[scene] kind = "monolayer" with a random [packing] (docs/scenarios.md), reduced size."""
    from mwsim.scenes.schema import loads

    text = ('[scene]\nkind = "monolayer"\n[bubbles]\ncount = 12\npolydispersity = 0.05\n'
            '[packing]\ngas_fraction = 0.80\nseed = 3\n[plates]\ngap = 1.8\n'
            '[model]\nname = "morse-witten"\n[solver]\nmethod = "newton"\n')
    sc = loads(text, "mono.toml")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        out = run_scenario(sc, trajectory="")
    assert out.error is None and out.result.converged, out.error or out.result.reason
    js = outcome_json(out)
    # every bubble is squeezed by both plates (gap 1.8 < 2R for every radius drawn)
    for b in js["bubbles"]:
        walls = {c["with"] for c in b["contacts"] if str(c["with"]).startswith("wall:")}
        assert walls == {"wall:bottom", "wall:top"}
    assert js["pressure"] is not None and js["pressure"] >= 0
    z = np.array([b["position"][2] for b in js["bubbles"]])
    np.testing.assert_allclose(z, 0.9, atol=1e-9)       # mid-gap by symmetry


def test_engine_trajectory_renders(tmp_path):
    """A trajectory written by `mwsim run` opens in the views: the PNG is the rendered
    frame, with the bubble and its force network drawn; the exported last frame holds the
    relaxed bubble and the unit cell's contact forces of eq. XBF4 (films) and eq. XCf3
    (walls) at L_B/2R0 = 0.95, W_C/2R0 = 0.91."""
    pv = pytest.importorskip("pyvista")
    import imageio.v3 as iio
    from mwsim.theory.capillary import force_from_length, wall_force
    from mwsim.views.export import export_frames
    from mwsim.views.render import render_frame

    out, js = run("capillary_unit_cell.toml", tmp_path)
    png = tmp_path / "cell.png"
    img = render_frame(str(tmp_path / "t.h5"), str(png), window_size=(400, 300))
    np.testing.assert_array_equal(iio.imread(png), img)
    assert img.shape[:2] == (300, 400)
    rgb = img[..., :3].astype(int)
    assert (rgb.sum(axis=-1) < 3 * 245).mean() > 0.02, "the bubble is drawn"
    assert ((rgb[..., 0] - np.maximum(rgb[..., 1], rgb[..., 2])) > 40).any(), \
        "the force network (crimson tubes) is drawn"
    files = export_frames(str(tmp_path / "t.h5"), str(tmp_path / "vtk"))
    bubbles = pv.read(files["bubbles"][-1])
    np.testing.assert_allclose(bubbles.points, out.result.positions, atol=1e-6)  # float32
    np.testing.assert_allclose(bubbles.point_data["radius"], [1.0])
    contacts = pv.read(files["contacts"][-1])
    force = np.asarray(contacts.cell_data["force"])
    is_wall = np.asarray(contacts.cell_data["wall"]) >= 0
    # four walls, and one row for the film with its own periodic image (the pair once)
    assert is_wall.sum() == 4 and (~is_wall).sum() == 1
    fB = force_from_length(0.95, 0.91)
    np.testing.assert_allclose(force[~is_wall], fB, rtol=1e-8)
    np.testing.assert_allclose(force[is_wall], wall_force(fB, 0.91), rtol=1e-8)


def test_solver_prerelax_runs_a_two_body_stage_first(tmp_path):
    """[solver] prerelax = "two-body": the run's result carries the stage and ends in MW
    force balance; an unknown model there is named."""
    out, js = run("random_packing.toml", tmp_path, **{"bubbles.count": 48, "output.every": 200,
                                                        "solver.prerelax": "two-body"})
    pre = out.result.info["prerelax"]
    assert pre["model"] == "two-body" and pre["steps"] > 0 and pre["converged"]
    assert out.result.residual < 1e-10
    from mwsim.scenes.schema import ScenarioError, loads
    text = (SCEN / "random_packing.toml").read_text().replace(
        'method = "lbfgs"', 'method = "lbfgs"\nprerelax = "lattice"')
    with pytest.raises(ScenarioError, match="prerelax"):
        loads(text, base_dir=str(SCEN))


def test_relative_trajectory_lands_in_the_current_directory(tmp_path, monkeypatch):
    """[output] trajectory = "cell.h5" is written in the current directory, never beside
    the scenario file (where the example scenarios live)."""
    folder, work = tmp_path / "scenarios", tmp_path / "work"
    folder.mkdir()
    work.mkdir()
    path = folder / "cell.toml"
    path.write_text((SCEN / "capillary_unit_cell.toml").read_text()
                    + '[output]\ntrajectory = "cell.h5"\n')
    monkeypatch.chdir(work)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        out = run_scenario(load(path))
    assert out.error is None and out.frames > 0
    assert (work / "cell.h5").is_file()
    assert not (folder / "cell.h5").exists()
    assert out.trajectory == "cell.h5"
