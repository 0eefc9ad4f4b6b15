"""Inputs that run but mean nothing: pairwise laws outside their range, scenes that cannot
exist, and capillary confinements without a Morse-Witten solution."""

import json
import math
import warnings

import numpy as np
import pytest

from mwsim.cli import main as cli_main
from mwsim.engine.relax import relax
from mwsim.engine.state import Scene
from mwsim.errors import InputError, ValidityWarning
from mwsim.geometry import Box
from mwsim.models import get_law
from mwsim.models.morse_witten import F_TURN, s
from mwsim.models.pairwise_law import HARMONIC_K, HERTZ_K, OVERLAP_BOUND
from mwsim.scenes.builders import capillary_train, single_bubble

TRAIN = ('[scene]\nkind = "capillary_train"\n[bubbles]\ncount = {count}\n'
         '[capillary]\nconfinement = {c}\ntilt_deg = 90.0\nend_cap = true\n'
         '[gravity]\nbond = {bond}\n[model]\n{model}\n[solver]\nmethod = "lbfgs"\n')


def _cli(args, capsys):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rc = cli_main(args)
    out = capsys.readouterr()
    return rc, out.out, out.err


# -- pairwise laws: validity and defaults ------------------------------------------------

def test_overlap_bound_and_default_stiffness_are_the_mw_contact_at_f_1():
    """ξ₁ = −s(1); the default k makes a pair of R0 bubbles carry f = 1 at ξ₁."""
    assert OVERLAP_BOUND == pytest.approx(-float(s(1.0)), rel=1e-14)
    assert OVERLAP_BOUND == pytest.approx((math.log(8 * math.pi) - 5 / 6) / (4 * math.pi))
    d = np.array([2.0 * (1.0 - OVERLAP_BOUND)])
    for name, k in (("harmonic", HARMONIC_K), ("hertz", HERTZ_K)):
        law = get_law(name).for_scene(None)
        assert law.k == pytest.approx(k)
        F, _, _ = law.kernel_law().evaluate(d, 2.0)
        assert F[0] == pytest.approx(1.0, rel=1e-12)           # f = F/(γR0) = 1


@pytest.mark.parametrize("name", ["harmonic", "hertz", "two-body"])
def test_pairwise_overlap_is_recovered_from_the_force(name):
    law = get_law(name).for_scene(None)
    d = np.array([1.9, 1.7, 1.2])
    F, _, _ = law.kernel_law().evaluate(d, 2.0)
    np.testing.assert_allclose(law.overlap_of_force(F, 2.0, 1.0), 1 - d / 2, rtol=1e-9)


def test_soft_harmonic_bubbles_sinking_into_each_other_are_reported():
    """k = 1 between plates 0.5 R0 apart: f stays small but ξ = 0.5; a ValidityWarning
    and a negative margin (1 − ξ/ξ₁), as Morse-Witten past f = 1."""
    sc = single_bubble("plates", (1, 1, 0.5))
    with pytest.warns(ValidityWarning, match="overlap"):
        r = relax(sc, get_law("harmonic", k=1.0))
    v = r.validity
    assert r.converged and v.worst < 1.0 and v.n_above == 2
    assert v.max_overlap == pytest.approx(0.5, abs=1e-8)
    assert v.margin == pytest.approx(1 - 0.5 / OVERLAP_BOUND, abs=1e-7)
    d = v.to_dict()
    assert d["overlap_bound"] == pytest.approx(OVERLAP_BOUND) and d["contacts_above_1"] == 2


def test_default_harmonic_train_stays_in_range():
    """The same train the soft law collapses stays inside ξ₁ with the default k."""
    sc = capillary_train(4, 0.93, tilt_deg=90.0, bond=0.02)
    with warnings.catch_warnings():
        warnings.simplefilter("error", ValidityWarning)
        r = relax(sc, "harmonic", method="lbfgs")
    assert r.converged and r.validity.ok and 0 < r.validity.margin < 1
    assert np.min(np.diff(r.positions[:, 2])) > 2 * (1 - OVERLAP_BOUND)


def test_compare_says_when_a_model_is_outside_its_range(tmp_path, capsys):
    path = tmp_path / "train.toml"
    path.write_text(TRAIN.format(count=3, c=0.93, bond=0.02, model='name = "harmonic"\nk = 1.0'))
    rc, out, _ = _cli(["compare", str(path), "--models", "harmonic,two-body", "--json"], capsys)
    js = json.loads(out)
    assert rc == 0 and js["validity"]["harmonic"]["contacts_above_1"] > 0
    assert js["validity"]["harmonic"]["max_overlap"] > OVERLAP_BOUND
    assert js["validity"]["two-body"]["margin"] > 0
    rc, out, _ = _cli(["compare", str(path), "--models", "harmonic,two-body"], capsys)
    assert "warning: harmonic is outside its range" in out
    assert "warning: two-body" not in out


# -- scenes that cannot exist ---------------------------------------------------------

def test_bubbles_larger_than_their_periodic_box_are_refused():
    with pytest.raises(InputError, match=r"volume.*gas fraction 1.24 > 1"):
        Scene(np.zeros((1, 3)), box=Box.periodic_cube(1.5))
    # only merely hard: a bubble flattened between its own images along one axis
    Scene(np.zeros((1, 3)), box=Box.from_lengths([1.5, 6.0, 6.0]))


def test_buoyancy_past_the_mw_turning_point_is_refused():
    with pytest.raises(InputError, match=r"Bo = 50.*F_TURN"):
        capillary_train(3, 0.93, tilt_deg=90.0, bond=50.0)
    bo_max = F_TURN / (4 * math.pi / 3)
    capillary_train(3, 0.93, tilt_deg=90.0, bond=0.99 * bo_max)
    with pytest.raises(InputError, match="F_TURN"):
        capillary_train(3, 0.93, tilt_deg=90.0, bond=1.01 * bo_max)


def test_run_names_the_file_of_an_impossible_scene(tmp_path, capsys):
    path = tmp_path / "heavy.toml"
    path.write_text(TRAIN.format(count=3, c=0.93, bond=50, model='name = "morse-witten"'))
    rc, out, err = _cli(["run", str(path), "--quiet"], capsys)
    assert rc == 2 and str(path) in err and "[gravity] bond" in err and "F_TURN" in err


# -- capillary confinements without a Morse-Witten solution ----------------------------

def test_capillary_below_the_isolated_bubble_limit_says_why_once(capsys):
    rc, out, err = _cli(["capillary", "--confinement", "0.5"], capsys)
    assert rc == 2 and out == ""
    assert err.count("\n") == 1 and "1 − 2/e² ≈ 0.7293" in err and "−1/e" in err
    assert "elongating" in err
    rc, out, _ = _cli(["capillary", "--confinement", "0.5", "--model", "two-body"], capsys)
    assert rc == 0 and "two-body" in out


def test_run_below_the_isolated_bubble_limit_names_file_and_table_once(tmp_path, capsys):
    path = tmp_path / "narrow.toml"
    path.write_text(TRAIN.format(count=3, c=0.5, bond=0.02, model='name = "morse-witten"'))
    rc, _, err = _cli(["run", str(path), "--quiet"], capsys)
    assert rc == 2 and err.count(str(path)) == 1
    assert err.count("= 0.5") == 1 and "1 − 2/e²" in err
    assert err.count("[capillary] confinement = 0.5") == 1
