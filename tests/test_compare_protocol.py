"""``mwsim compare`` on a [protocol] scene: an fcc crystal (4 bubbles, R = 1) compressed
under the Morse-Witten, harmonic and two-body laws.

References, each model's Π of the equal-force fcc lattice at gas fraction φ:

* Morse-Witten: the lattice law of mwsim.theory.lattices (paper, fcc closed form);
* harmonic and two-body, from the bond force and the virial: cell edge
  a = (16π/(3φ))^(1/3) (4 bubbles of volume 4π/3 per cubic cell), 12 neighbours at
  d = a/√2, so Π = Σ_c F d / (3V) = 6 F d / (3 a³/4) = 8 F d / a³; harmonic
  F = (k/σ)(1 − d/σ) with σ = 2; two-body F = R f(d/σ − 1) with Lacasse's fcc κ, α (z = 12,
  eq. masonlaw; R = 1).
"""

import json
import math

import pytest

from mwsim.cli import main
from mwsim.models import get_law
from mwsim.models.pairwise import two_body_force
from mwsim.theory import lattices as lat
from protocol_scenes import fcc_compress

FCC = fcc_compress(0.78, 0.82)
PHI = (0.78, 0.80, 0.82)


def fcc_bond(phi):
    """(cell edge a, neighbour distance d) of the fcc crystal of R = 1 at gas fraction φ."""
    a = (16 * math.pi / (3 * phi)) ** (1 / 3)
    return a, a / math.sqrt(2)


def pairwise_fcc_pressure(phi, force_of_distance):
    a, d = fcc_bond(phi)
    return 8 * force_of_distance(d) * d / a**3


def mw_fcc_pressure(phi):
    x = lat.x_from_gas_fraction(phi, "fcc")
    return lat.pressure(lat.force(x, "fcc"), x, "fcc")


def closed_forms(two_body_z):
    k = get_law("harmonic").k
    return {
        "morse-witten": mw_fcc_pressure,
        "harmonic": lambda phi: pairwise_fcc_pressure(phi, lambda d: (k / 2) * (1 - d / 2)),
        "two-body": lambda phi: pairwise_fcc_pressure(
            phi, lambda d: float(two_body_force(d / 2 - 1, two_body_z))),
    }


@pytest.fixture(scope="module")
def compared(tmp_path_factory):
    path = tmp_path_factory.mktemp("cmp") / "fcc.toml"
    path.write_text(FCC)
    figure = path.with_suffix(".png")
    return path, figure


def test_tabulated_pressures_equal_each_laws_fcc_closed_form(compared, capsys):
    path, figure = compared
    code = main(["compare", str(path), "--models", "morse-witten,harmonic,two-body",
                 "--json", "--plot", str(figure)])
    out = json.loads(capsys.readouterr().out)
    assert code == 0
    assert figure.stat().st_size > 0
    assert out["models"] == ["morse-witten", "harmonic", "two-body"]
    assert "two-body: z = 12" in out["stiffness"]["two-body"]     # Lacasse's fcc row
    assert out["stiffness"]["harmonic"].startswith("harmonic: k = 10.51")
    assert out["stiffness"]["morse-witten"] == ""
    forms = closed_forms(12)
    assert [r["gas_fraction"] for r in out["rows"]] == pytest.approx(PHI, abs=1e-12)
    for row in out["rows"]:
        for m, form in forms.items():
            assert row[m]["pressure"] == pytest.approx(form(row["gas_fraction"]), rel=1e-6)
            assert row[m]["z_nonrattler"] == pytest.approx(12.0)
        ref = row["morse-witten"]["pressure"]
        for m in ("harmonic", "two-body"):
            assert row[m]["pressure_difference"] == pytest.approx(row[m]["pressure"] - ref)
    for m in forms:
        assert out["protocols"][m]["stopped"]["reason"] == "end"


def test_table_names_stops_and_stiffness(compared, capsys):
    path, _ = compared
    assert main(["compare", str(path), "--models", "morse-witten,harmonic"]) == 0
    text = capsys.readouterr().out
    assert "Pi[harmonic]" in text and "dPi[harmonic]" in text
    assert "stiffness: harmonic: k = 10.51" in text
    assert "reached the stop value" in text
