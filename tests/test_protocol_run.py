"""``mwsim run`` of a [protocol] scenario: one H5MD frame per state with its box, the
--json states and stopped objects, --resume after the last complete state, bad input.

The fcc crystal's states are checked against the equal-force lattice law
(mwsim.theory.lattices), its box against the cell edge a = (16π/3φ)^(1/3) R.
"""

import json
import math

import numpy as np
import pytest

from mwsim.cli import main
from mwsim.io.h5md import read_frame, read_static, truncate_copy
from mwsim.protocols.state import STATE_KEYS
from mwsim.theory import lattices as lat
from protocol_scenes import fcc_compress

FCC = fcc_compress(0.80, 0.86)


def run(tmp_path, capsys, *extra, text=FCC):
    (tmp_path / "s.toml").write_text(text)
    code = main(["run", str(tmp_path / "s.toml"), "-o", str(tmp_path / "t.h5"), "--json",
                 "--quiet", *extra])
    out = capsys.readouterr().out
    return code, json.loads(out)


def closed_form_pressure(phi):
    x = lat.x_from_gas_fraction(phi, "fcc")
    return lat.pressure(lat.force(x, "fcc"), x, "fcc")


@pytest.fixture(scope="module")
def fcc_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("fcc")
    (tmp / "s.toml").write_text(FCC)
    import contextlib
    import io
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        code = main(["run", str(tmp / "s.toml"), "-o", str(tmp / "t.h5"), "--json",
                     "--quiet"])
    return tmp, code, json.loads(buf.getvalue())


def test_run_writes_one_frame_per_state_and_stops_at_the_turning_point(fcc_run):
    tmp, code, out = fcc_run
    assert code == 0                       # ended at the end of the law's solvability
    phis = [s["gas_fraction"] for s in out["states"]]
    np.testing.assert_allclose(phis, [0.80, 0.82, 0.84], atol=1e-12)
    for s in out["states"]:
        assert list(s) == list(STATE_KEYS)
        assert s["pressure"] == pytest.approx(closed_form_pressure(s["gas_fraction"]), abs=1e-6)
        assert set(s["force_histogram"]) == {"edges", "counts"}
        assert sum(s["force_histogram"]["counts"]) == 24        # 4 bubbles × 12 / 2
    stop = out["stopped"]
    assert {"reason", "gas_fraction", "bubble", "contacts", "margin"} <= set(stop)
    assert stop["reason"] == "no_solution" and stop["gas_fraction"] == pytest.approx(0.86)
    assert len(out["bubbles"]) == 4
    assert out["pressure"] == pytest.approx(out["states"][-1]["pressure"], rel=1e-12)
    path = str(tmp / "t.h5")
    assert read_static(path)["frames"] == 3
    for i, phi in enumerate(phis):
        edge = (16 * math.pi / 3 / phi) ** (1 / 3)              # fcc cell, 4 bubbles
        np.testing.assert_allclose(read_frame(path, i).box, edge * np.eye(3), rtol=1e-12)


def test_resume_continues_after_the_last_complete_state(fcc_run, tmp_path, capsys):
    tmp, _, full = fcc_run
    text = (tmp / "s.toml").read_text()
    (tmp_path / "s.toml").write_text(text)
    path = tmp_path / "t.h5"
    w = truncate_copy(str(tmp / "t.h5"), 1, lock=False)           # as if killed after state 0
    w.close()
    (tmp / "t.h5").rename(path)
    code = main(["run", str(tmp_path / "s.toml"), "-o", str(path), "--json", "--quiet",
                 "--resume"])
    out = json.loads(capsys.readouterr().out)
    assert code == 0 and read_static(str(path))["frames"] == 3
    assert [read_frame(str(path), i).step for i in range(3)] == [0, 1, 2]
    for a, b in zip(out["states"], full["states"]):
        assert a["gas_fraction"] == pytest.approx(b["gas_fraction"], abs=1e-12)
        assert a["pressure"] == pytest.approx(b["pressure"], abs=1e-10)
    assert out["stopped"]["reason"] == "no_solution"


@pytest.mark.parametrize("edit, words", [
    (("step = 0.02", "step = 0.0"), "[protocol] step = 0.0: must be > 0"),
    (("step = 0.02", "step = -0.02"), "[protocol] step = -0.02: must be > 0"),
    (("[0.80, 0.86]", "[0.80, 1.5]"), "[protocol] gas_fraction = [0.8, 1.5]: every entry "
                                      "must be < 1"),
    (("cells = [1, 1, 1]", "cells = [1, 1, 1]\ngas_fraction = 0.8"),
     "[lattice] gas_fraction = 0.8: must be absent with [protocol]"),
    (('kind = "compress"', 'kind = "pressure"\npressure = [-0.1]'),
     "[protocol] pressure = [-0.1]: every entry must be > 0"),
    (("step = 0.02", "step = 0.02\n[dynamics]\nduration = 1.0"),
     "[protocol] kind = 'compress': is quasi-static and cannot be combined with [dynamics]"),
])
def test_bad_protocol_input_exits_2_and_writes_nothing(tmp_path, capsys, edit, words):
    code, out = run(tmp_path, capsys, text=FCC.replace(*edit))
    assert code == 2 and words in out["error"]
    assert not (tmp_path / "t.h5").exists()


def test_protocol_on_a_capillary_is_refused(tmp_path, capsys):
    text = ('[scene]\nkind = "capillary_train"\n[bubbles]\ncount = 2\n[capillary]\n'
            'confinement = 0.9\n[protocol]\nkind = "compress"\ngas_fraction = [0.7, 0.8]\n')
    code, out = run(tmp_path, capsys, text=text)
    assert code == 2 and "[protocol] kind = 'compress': needs a periodic box" in out["error"]
    assert not (tmp_path / "t.h5").exists()


def test_scene_is_built_at_the_protocol_start():
    from mwsim.protocols import gas_fraction, gas_fraction_3d
    from mwsim.scenes.scenario import build_scene
    from mwsim.scenes.schema import loads

    mono = loads('[scene]\nkind = "monolayer"\n[lattice]\ntype = "square"\ncells = [2, 2]\n'
                 '[plates]\ngap = 1.8\n[protocol]\nkind = "compress"\n'
                 'gas_fraction = [0.82, 0.9]\n')
    scene = build_scene(mono)
    assert gas_fraction(scene) == pytest.approx(0.82, rel=1e-12)       # φ₂ = 4π/(L_x L_y)
    L = math.sqrt(4 * math.pi / 0.82)
    np.testing.assert_allclose(scene.box.lengths[:2], [L, L], rtol=1e-12)
    assert gas_fraction_3d(scene) == pytest.approx(4 * 4 * math.pi / 3 / (L * L * 1.8))


def test_bubbles_radii_make_a_discrete_mixture():
    from mwsim.scenes.builders import mixture_radii
    from mwsim.scenes.scenario import build_scene
    from mwsim.scenes.schema import loads

    # 10 × (1/3, 2/3) = 3.33, 6.67: the larger remainder takes the tenth bubble
    np.testing.assert_array_equal(mixture_radii(10, [1.0, 1.4], [1, 2]), [1.0] * 3 + [1.4] * 7)
    text = ('[scene]\nkind = "periodic"\n[bubbles]\ncount = 8\nradii = [1.0, 1.4]\n'
            '[packing]\nseed = 1\n[protocol]\nkind = "decompress"\ngas_fraction = [0.7, 0.6]\n')
    scene = build_scene(loads(text))
    assert sorted(scene.radii) == [1.0] * 4 + [1.4] * 4                # 50:50 by default
    volume = 4 * math.pi / 3 * (4 + 4 * 1.4 ** 3)
    assert volume / scene.box.volume == pytest.approx(0.7, rel=1e-12)
