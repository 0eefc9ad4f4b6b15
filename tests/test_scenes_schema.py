"""Scenario-file validation: each class of schema error has a message test; units resolve."""

import math
import pathlib

import pytest

from mwsim.scenes import schema
from mwsim.scenes.schema import SCHEMA, ScenarioError, loads

TRAIN = """
[scene]
kind = "capillary_train"
[bubbles]
count = 12
radius = 1.0
[capillary]
confinement = 0.91
tilt_deg = 10.0
end_cap = true
[gravity]
bond = 0.06
[model]
name = "morse-witten"
[solver]
method = "fire"
force_tol = 1e-10
[output]
trajectory = "train.h5"
every = 10
"""


def err(text, source="s.toml", **kw):
    with pytest.raises(ScenarioError) as e:
        loads(text, source, **kw)
    return str(e.value)


def test_the_example_scenario_validates_with_defaults_filled():
    sc = loads(TRAIN, "train.toml")
    c = sc.config
    assert sc.kind == "capillary_train"
    assert c["capillary"]["confinement"] == 0.91 and c["capillary"]["width"] == pytest.approx(1.82)
    assert c["gravity"]["bond"] == 0.06 and c["solver"]["force_tol"] == 1e-10
    assert c["output"] == {"trajectory": "train.h5", "every": 10}
    assert c["bubbles"]["polydispersity"] == 0.0


@pytest.mark.parametrize("old,new,expect", [
    ("confinement = 0.91", "confinment = 0.91", "[capillary] confinment: unknown key (did you mean 'confinement'?)"),
    ("[model]", "[modle]", "[modle]: unknown table (did you mean 'model'?)"),
    ("count = 12", "count = 1.5", "[bubbles] count = 1.5: must be an integer"),
    ("count = 12", "count = 0", "[bubbles] count = 0: must be ≥ 1"),
    ("confinement = 0.91", "confinement = -1", "[capillary] confinement = -1.0: must be > 0"),
    ("tilt_deg = 10.0", "tilt_deg = 100.0", "[capillary] tilt_deg = 100.0: must be ≤ 90"),
    ('method = "fire"', 'method = "fir"', "[solver] method = 'fir': allowed: auto, fire, newton, lbfgs (did you mean 'fire'?)"),
    ('name = "morse-witten"', 'name = "morse"', "[model] name = 'morse': allowed:"),
    ("end_cap = true", 'end_cap = "yes"', "[capillary] end_cap = 'yes': must be true or false"),
    ("end_cap = true", "end_cap = true\nperiod = 1.9", "[capillary] end_cap = True: a periodic train"),
    ("confinement = 0.91", "width = 1.8\nconfinement = 0.91", "give exactly one of confinement"),
    ("count = 12", "", "[bubbles] count: is required for kind = 'capillary_train'"),
    ('kind = "capillary_train"', 'kind = "train"', "[scene] kind = 'train': allowed: capillary_train, monolayer"),
    ("[gravity]", "[plates]\ngap = 1.0\n[gravity]", "[plates]: is not used by kind = 'capillary_train'"),
    ("force_tol = 1e-10", "force_tol = 0", "[solver] force_tol = 0.0: must be > 0"),
])
def test_each_error_class_names_file_table_key_value_and_allowed(old, new, expect):
    assert old in TRAIN
    msg = err(TRAIN.replace(old, new, 1), "train.toml")
    assert msg.startswith("train.toml: ")
    assert expect in msg


def test_toml_syntax_error_and_missing_file(tmp_path):
    assert "not valid TOML" in err("[scene\nkind = 1")
    with pytest.raises(ScenarioError, match="cannot read scenario file"):
        schema.load(tmp_path / "nope.toml")
    assert "[scene] kind: is required" in err("[bubbles]\ncount = 2\n")


def test_units_give_the_bond_number_and_lengths_in_R0():
    text = TRAIN.replace("[gravity]\nbond = 0.06\n", "").replace("radius = 1.0", "radius = 0.3875")
    text = text.replace("confinement = 0.91", "width = 0.775")
    text += '[units]\nlength = "mm"\nsurface_tension = 0.034\ndensity_difference = 1000.0\n'
    sc = loads(text)
    # the paper's first example: W_C = 0.775 mm at W_C/2R0 = 1.0, Bo ≈ 0.044
    assert sc.config["capillary"]["confinement"] == pytest.approx(1.0)
    assert sc.config["gravity"]["bond"] == pytest.approx(1000 * 9.80665 * 0.3875e-3 ** 2 / 0.034)
    assert sc.config["gravity"]["bond"] == pytest.approx(0.0433, abs=1e-3)
    assert sc.R0 == 0.3875 and sc.unit_name == "mm" and sc.length_unit_m == pytest.approx(0.3875e-3)
    assert "not both" in err(text.replace("[model]", "[gravity]\nbond = 0.1\n[model]"))
    assert "go together" in err(text.replace("surface_tension = 0.034\n", ""))
    assert "[units] length: is required" in err(text.replace('length = "mm"\n', ""))


def test_periodic_and_monolayer_forms():
    lat = loads('[scene]\nkind = "periodic"\n[lattice]\ntype = "fcc"\ncells = [2, 2, 2]\n'
                'gas_fraction = 0.80\n[bubbles]\nradius = 1.0\n').config
    assert lat["lattice"] == {"type": "fcc", "cells": [2, 2, 2], "gas_fraction": 0.8}
    rnd = loads('[scene]\nkind = "periodic"\n[bubbles]\ncount = 2000\nradius = 1.0\n'
                'polydispersity = 0.1\n[packing]\ngas_fraction = 0.72\nseed = 7\n').config
    assert rnd["packing"] == {"gas_fraction": 0.72, "seed": 7}
    mono = loads('[scene]\nkind = "monolayer"\n[lattice]\ntype = "square"\ncells = [3, 3]\n'
                 'spacing = 1.92\n[plates]\ngap = 1.86\n').config
    assert mono["plates"]["gap"] == 1.86 and mono["lattice"]["cells"] == [3, 3]
    assert "allowed for kind = 'periodic': sc, bcc, fcc" in err(
        '[scene]\nkind = "periodic"\n[lattice]\ntype = "square"\ncells = [2, 2]\ngas_fraction = 0.8\n')
    assert "[lattice] cells = [3, 3]: must list 3 integers" in err(
        '[scene]\nkind = "periodic"\n[lattice]\ntype = "sc"\ncells = [3, 3]\ngas_fraction = 0.8\n')
    assert "either a [lattice] or a random [packing]" in err(
        '[scene]\nkind = "periodic"\n[bubbles]\ncount = 5\n')
    assert "[plates] gap: is required" in err(
        '[scene]\nkind = "monolayer"\n[lattice]\ntype = "square"\ncells = [1, 1]\nspacing = 3.0\n')
    assert "gas_fraction = 1.2: must be < 1" in err(
        '[scene]\nkind = "periodic"\n[lattice]\ntype = "sc"\ncells = [1,1,1]\ngas_fraction = 1.2\n')


def test_custom_scene_csv_and_walls(tmp_path):
    (tmp_path / "p.csv").write_text("x,y,z,radius\n0,0,1,2.0\n3,0,1,2.0\n")
    text = ('[scene]\nkind = "custom"\n[bubbles]\nfile = "p.csv"\n[box]\nperiodic = [8.0, 8.0, 0]\n'
            '[[walls]]\nname = "floor"\npoint = [0, 0, -1.0]\nnormal = [0, 0, 1]\n')
    c = loads(text, base_dir=str(tmp_path)).config
    assert c["bubbles"]["count"] == 2
    assert c["bubbles"]["table"][:, 3].tolist() == [1.0, 1.0]          # R0 = mean CSV radius
    assert c["box"]["periodic"] == [4.0, 4.0, 0.0]
    assert c["walls"][0]["point"] == [0.0, 0.0, -0.5]
    (tmp_path / "bad.csv").write_text("x,y,radius\n0,0,1\n")
    assert "header line x,y,z,radius" in err(text.replace("p.csv", "bad.csv"), base_dir=str(tmp_path))
    (tmp_path / "neg.csv").write_text("x,y,z,radius\n0,0,0,-1\n")
    assert "line 2: values must be finite and the radius > 0" in err(
        text.replace("p.csv", "neg.csv"), base_dir=str(tmp_path))
    assert "cannot be read" in err(text.replace("p.csv", "gone.csv"), base_dir=str(tmp_path))
    assert "[walls.0] normal" in err(text.replace("normal = [0, 0, 1]", "normal = [0, 0, 0]"),
                                     base_dir=str(tmp_path))
    dup = text + '[[walls]]\nname = "floor"\npoint = [0, 0, 9.0]\nnormal = [0, 0, -1]\n'
    assert "wall names must be unique" in err(dup, base_dir=str(tmp_path))
    assert "[walls.0] name: is required" in err(text.replace('name = "floor"\n', ""), base_dir=str(tmp_path))


def test_docs_document_every_key():
    doc = (pathlib.Path(__file__).parents[1] / "docs" / "scenarios.md").read_text()
    for table, keys in SCHEMA.items():
        assert f"[{table}]" in doc
        for key in keys:
            assert f"`{key}`" in doc, (table, key)
