"""Appendix B (depletion): eqs. B1–B3 of docs/appendix-b.md against independent references.

* eq. B1 (Derjaguin): the interaction energy of two spheres of radius R + r, integrated
  numerically over their exact gap profile with the planar film free energy
  W(H) = P_mic (H − r) − 2σ_∞ (no micelle in a gap H < r), differentiated by finite
  differences: F = −dU/dh.
* eq. B2: the exact virial series of hard spheres of diameter r (B2 = 4η, B3 = 10η²,
  B4 = 18.3648η³, B5 = 28.2245η⁴).
* eq. B3: the low-density limit from the Gibbs adsorption equation, the adsorption at a hard
  wall computed by integrating the excluded volume the wall cuts off.
* the paper's printed inputs: |F_D(0)|/γR0 ≈ 1.8e-2, not its printed 1e-3.
"""

import json
import math

import pytest
from scipy import constants, integrate

from mwsim.cli import main
from mwsim.errors import InputError
from mwsim.theory import depletion as D
from mwsim.theory import depletion_at_contact, depletion_force

T = 293.0
GAMMA = 0.034
R_BUBBLE = 0.5e-3


def _sphere_gap(rho, a, h):
    """Surface separation of two spheres of radius a (closest gap h) at distance rho from
    the axis: h + 2(a − √(a² − ρ²)), written without cancellation."""
    return h + 2.0 * rho**2 / (a + math.sqrt(a * a - rho * rho))


def _interaction_energy(h, a, r, p_mic, sigma):
    """U(h) = ∫ W(gap) dA over the region gap < r, exact sphere geometry (J)."""
    rho_c = math.sqrt(a * a - (a - (r - h) / 2.0) ** 2)

    def integrand(rho):
        return (p_mic * (_sphere_gap(rho, a, h) - r) - 2.0 * sigma) * 2.0 * math.pi * rho

    val, _ = integrate.quad(integrand, 0.0, rho_c, epsabs=0.0, epsrel=1e-12, limit=200)
    return val


@pytest.mark.parametrize("r,phi", [(2e-9, 1e-2), (0.2e-9, 1e-3), (3e-9, 0.1)])
@pytest.mark.parametrize("h_over_r", [0.0, 0.3, 0.8])
def test_B1_is_minus_the_derivative_of_the_energy_integrated_over_the_gap(r, phi, h_over_r):
    a = R_BUBBLE + r
    p_mic = D.micelle_pressure(phi, r, T)
    sigma = D.surface_free_energy(phi, r, T)
    h, dh = h_over_r * r, 1e-2 * r
    U = [_interaction_energy(h + k * dh, a, r, p_mic, sigma) for k in (-1, 0, 1, 2)]
    if h_over_r == 0.0:
        force = -(-3.0 * U[1] + 4.0 * U[2] - U[3]) / (2.0 * dh)
    else:
        force = -(U[2] - U[0]) / (2.0 * dh)
    # the exact geometry departs from the Derjaguin form by O(r/R) ~ 1e-5
    assert depletion_force(h, R_BUBBLE, r, phi, T) == pytest.approx(force, rel=2e-5)


@pytest.mark.parametrize("phi", [1e-3, 1e-2])
def test_B2_is_the_hard_sphere_virial_series_with_r_the_diameter(phi):
    kT = constants.k * T
    r = 2e-9
    number_density = phi / (math.pi * r**3 / 6.0)
    virial = [1.0, 4.0, 10.0, 18.3648, 28.2245]     # B_n/(v0)^(n−1), exact to B5
    z = sum(b * phi**n for n, b in enumerate(virial))
    assert D.micelle_pressure(phi, r, T) == pytest.approx(number_density * kT * z, rel=1e-6)


def test_B3_has_the_low_density_limit_of_the_gibbs_adsorption_at_a_hard_wall():
    r = 2e-9      # hard-sphere diameter d = r: centres stay at z ≥ 0 (closest approach)
    d = 1.0       # lengths in units of d

    def cut_volume(z):
        """Part of the exclusion sphere (radius d) of a centre at height z that the wall
        removes (z' < 0)."""
        val, _ = integrate.quad(lambda zp: math.pi * (d * d - (zp - z) ** 2), z - d, 0.0)
        return val

    # ρ(z) = ρ (1 + ρ V_cut(z)) to first order; adsorption Γ = c ρ², c = ∫ V_cut dz
    c, _ = integrate.quad(cut_volume, 0.0, d)
    # Gibbs: dσ = −Γ dμ, β dμ = dρ/ρ  ⇒  βσ = −c ρ²/2, ρ = 6φ/(π d³)
    phi = 1e-5
    rho = 6.0 * phi / (math.pi * d**3)
    beta_sigma_d2 = -c * rho**2 / 2.0
    kT = constants.k * T
    assert D.surface_free_energy(phi, r, T) * r**2 / kT == pytest.approx(beta_sigma_d2,
                                                                          rel=1e-4)


def test_the_papers_printed_inputs_give_1p8e_minus_2_not_1e_minus_3():
    printed = depletion_at_contact(0.2e-9, 1e-3, T, GAMMA, R_BUBBLE)
    # leading order in φ and r/R: |F_D(0)| ≈ 6 φ kT R / r²
    lead = 6.0 * 1e-3 * constants.k * T / (GAMMA * (0.2e-9) ** 2)
    assert printed.force_reduced == pytest.approx(lead, rel=1e-2)
    assert printed.force_reduced == pytest.approx(1.8e-2, rel=0.02)
    assert printed.force_N < 0.0                       # an attraction
    corrected = depletion_at_contact(2e-9, 1e-2, T, GAMMA, R_BUBBLE)
    assert corrected.force_reduced == pytest.approx(1.8e-3, rel=0.03)


def test_the_reduced_force_does_not_depend_on_the_bubble_size_to_order_r_over_R():
    small = depletion_at_contact(2e-9, 1e-2, T, GAMMA, 0.1e-3).force_reduced
    large = depletion_at_contact(2e-9, 1e-2, T, GAMMA, 1e-3).force_reduced
    assert small == pytest.approx(large, rel=1e-4)


@pytest.mark.parametrize("kwargs", [dict(h=-1e-10), dict(h=3e-9), dict(phi=1.0),
                                    dict(phi=-0.1), dict(r=0.0), dict(radius=float("nan")),
                                    dict(temperature=-1.0)])
def test_out_of_range_inputs_raise(kwargs):
    args = dict(h=0.0, radius=R_BUBBLE, r=2e-9, phi=1e-2, temperature=T) | kwargs
    with pytest.raises(InputError):
        depletion_force(**args)


DEPLETION_ARGS = ["--micelle-radius", "2", "--micelle-fraction", "0.01", "--temperature",
                  "293", "--gamma", "0.034", "--radius", "0.5"]


def test_cli_json_gives_the_estimate_in_newton_and_in_gamma_R0(capsys):
    rc = main(["capillary", *DEPLETION_ARGS, "--json"])
    out = capsys.readouterr()
    assert rc == 0, out.err
    d = json.loads(out.out)["depletion"]
    assert d["force_over_gamma_R0"] == pytest.approx(abs(d["force_N"]) / (0.034 * 0.5e-3))
    assert d["force_over_gamma_R0"] == pytest.approx(1.8e-3, rel=0.03)
    assert d["negligible_above_f"] == pytest.approx(100 * d["force_over_gamma_R0"])
    assert d["micelle_radius_nm"] == 2.0 and d["radius_mm"] == 0.5


def test_cli_text_prints_the_force(capsys):
    assert main(["capillary", *DEPLETION_ARGS]) == 0
    out = capsys.readouterr().out
    assert "F_D(0)" in out and "1.83" in out


@pytest.mark.parametrize("swap,name", [
    (("--micelle-radius", "-2"), "--micelle-radius"),
    (("--micelle-fraction", "1.5"), "--micelle-fraction"),
    (("--temperature", "0"), "--temperature"),
    (("--gamma", "nan"), "--gamma"),
    (("--radius", "inf"), "--radius"),
])
def test_cli_bad_values_exit_2_naming_the_option(capsys, swap, name):
    argv = list(DEPLETION_ARGS)
    argv[argv.index(swap[0]) + 1] = swap[1]
    assert main(["capillary", *argv]) == 2
    assert name in capsys.readouterr().err


def test_cli_missing_option_or_capillary_options_exit_2(capsys):
    assert main(["capillary", "--micelle-radius", "2"]) == 2
    assert "--gamma" in capsys.readouterr().err
    assert main(["capillary", *DEPLETION_ARGS, "--confinement", "0.9"]) == 2
    assert "--confinement" in capsys.readouterr().err
    assert main(["capillary"]) == 2
    assert "--confinement" in capsys.readouterr().err
