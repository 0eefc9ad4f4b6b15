"""`mwsim capillary`: the JSON contract, validity flags, gravity, --plot and bad input."""

import json

import pytest

from mwsim.cli import main
from mwsim.theory import appendix_a as A
from mwsim.theory import capillary as cap


def _strict_json(text):
    """json.loads that refuses NaN/Infinity (they are not JSON)."""
    def bad(name):
        raise AssertionError(f"non-JSON constant {name} in the output")
    return json.loads(text, parse_constant=bad)


def run_json(capsys, *argv):
    rc = main(["capillary", *argv, "--json"])
    out = capsys.readouterr()
    assert rc == 0, out.err
    return _strict_json(out.out)


def test_json_contract_one_confinement(capsys):
    obj = run_json(capsys, "--confinement", "0.91", "--fb", "0.1,0.5")
    assert set(obj) >= {"confinement", "bond", "tilt_deg", "model", "points"}
    assert obj["confinement"] == 0.91 and obj["model"] == "morse-witten"
    assert obj["bond"] == 0.0 and obj["tilt_deg"] == 0.0
    assert [p["f_B"] for p in obj["points"]] == [0.1, 0.5]
    for p in obj["points"]:
        assert set(p) >= {"f_B", "L_B_over_2R0", "f_C", "valid", "status"}
        assert p["L_B_over_2R0"] == pytest.approx(cap.axial_length(p["f_B"], 0.91), rel=1e-15)
        assert p["f_C"] == pytest.approx(cap.wall_force(p["f_B"], 0.91), rel=1e-15)
        assert p["valid"] is True and p["status"] == "ok"


def test_json_list_for_several_confinements_and_models_and_mw_alias(capsys):
    objs = run_json(capsys, "--confinement", "1.0,0.83", "--fb", "0:0.5:3", "--model", "all")
    assert isinstance(objs, list) and len(objs) == 4
    assert [(o["confinement"], o["model"]) for o in objs] == [
        (1.0, "morse-witten"), (1.0, "two-body"), (0.83, "morse-witten"), (0.83, "two-body")]
    tb = objs[3]["points"][1]
    pred = cap.two_body_prediction(0.25, 0.83)
    assert tb["L_B_over_2R0"] == pytest.approx(pred.L_B_over_2R0) and tb["f_C"] == pytest.approx(pred.f_C)
    alias = run_json(capsys, "--confinement", "0.91", "--fb", "0.3", "--model", "mw")
    assert alias["model"] == "morse-witten"


def test_default_range_and_validity_flags(capsys):
    obj = run_json(capsys, "--confinement", "0.83")
    fbs = [p["f_B"] for p in obj["points"]]
    assert fbs[0] == 0.0 and fbs[-1] == pytest.approx(1.5) and len(fbs) == 61
    by_status = {p["status"] for p in obj["points"]}
    assert by_status == {"ok", "force-above-1", "not-negative-definite", "no-solution"}
    for p in obj["points"]:
        if p["status"] == "no-solution":
            assert p["f_B"] > cap.max_force_real(0.83) and p["L_B_over_2R0"] is None
        elif p["status"] == "not-negative-definite":
            assert p["f_B"] > cap.validity_limit(0.83)
        assert p["valid"] == (p["status"] == "ok")


def test_isolated(capsys):
    objs = run_json(capsys, "--confinement", "0.91", "--isolated", "--model", "all")
    mw, tb = objs
    assert len(mw["points"]) == 1 and mw["points"][0]["f_B"] == 0.0
    assert mw["points"][0]["L_B_over_2R0"] == pytest.approx(cap.isolated_length(0.91), rel=1e-15)
    assert tb["points"][0]["L_B_over_2R0"] == 1.0


def test_gravity_uses_appendix_a(capsys):
    obj = run_json(capsys, "--confinement", "0.91", "--fb", "0.1,0.3", "--bond", "0.087",
                   "--tilt-deg", "30")
    low, p = obj["points"]
    assert obj["bond"] == 0.087 and obj["tilt_deg"] == 30.0
    sol = A.solve_mean(0.3, 0.91, 0.087, 30.0)
    for key in ("f_Ct", "f_Cb", "f_Cv"):
        assert p[key] == pytest.approx(getattr(sol, key), rel=1e-14)
    assert p["f_B"] == pytest.approx(0.5 * (p["f_Bt"] + p["f_Bb"]), rel=1e-15)
    assert p["L_B_over_2R0"] == pytest.approx(sol.L_B_over_2R0, rel=1e-15)
    # the smallest mean force is (2π/3) Bo sin β = 0.0911: 0.1 has a solution, 0.05 none
    assert low["status"] == "ok"
    below = run_json(capsys, "--confinement", "0.91", "--fb", "0.05", "--bond", "0.087",
                     "--tilt-deg", "30")["points"][0]
    assert below["status"] == "no-solution" and below["f_Ct"] is None and below["valid"] is False
    default = run_json(capsys, "--confinement", "1.0", "--bond", "0.087", "--tilt-deg", "30")
    assert default["points"][0]["f_B"] == pytest.approx(A.minimum_mean_force(0.087, 30.0))


def test_plot_draws_a_png(tmp_path, capsys):
    path = tmp_path / "fig.png"
    rc = main(["capillary", "--confinement", "1.0,0.93,0.91,0.83", "--fb", "0:1.5:16",
               "--plot", str(path)])
    assert rc == 0
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20000


@pytest.mark.parametrize("argv,name", [
    (["--confinement", "0"], "--confinement"),
    (["--confinement", "0.9,-1"], "--confinement"),
    (["--confinement", "abc"], "--confinement"),
    (["--confinement", "0.9", "--fb", "0.1,-0.2"], "--fb"),
    (["--confinement", "0.9", "--fb", "nan"], "--fb"),
    (["--confinement", "0.9", "--model", "pairwise"], "--model"),
    (["--confinement", "0.9", "--model", "hertz"], "--model"),
    (["--confinement", "0.9", "--bond", "-0.1"], "--bond"),
    (["--confinement", "0.9", "--bond", "0.1", "--tilt-deg", "120"], "--tilt-deg"),
    (["--confinement", "0.9", "--isolated", "--bond", "0.1", "--tilt-deg", "30"], "--isolated"),
])
def test_bad_arguments_exit_nonzero_naming_the_argument(capsys, argv, name):
    rc = main(["capillary", *argv])
    err = capsys.readouterr().err
    assert rc != 0 and name in err


def test_console_script_exit_code(tmp_path):
    import subprocess
    import sys
    r = subprocess.run([sys.executable, "-m", "mwsim.cli", "capillary", "--confinement", "-1"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "--confinement" in r.stderr
