"""Elastic moduli of relaxed periodic packings (mwsim.protocols.moduli, docs/moduli.md).

References, each independent of the engine:

* fcc under a pairwise law (harmonic, two-body): the affine response of a Bravais lattice
  (every bubble a centre of inversion, so the affine map is in equilibrium) in closed
  form, C11 = sℓ²/v − Π/2, C12 = sℓ²/2v + 5Π/4, C44 = sℓ²/2v − 3Π/4
  (mwsim.theory.lattices.fcc_pair_cubic, derived in docs/moduli.md), itself checked
  against the strain derivative of the lattice stress; to 1e-6 relative.
* fcc under Morse-Witten: the 12-contact system of eq. interactionlaw solved at the
  strained contact directions and distances (mwsim.theory.lattices.mw_lattice_stress,
  Newton on the paper's equations, its own Green's function) and differentiated by a
  fourth-order difference; to 1e-6 relative (the engine's central difference at
  ε = 1e-5 carries an O(ε²) error ~ 1e-8).
* K against φ dΠ/dφ of the equal-force lattice law's equation of state.
* a harmonic disordered packing: the linear response from the dense Hessian, affine minus
  non-affine, built here from the bond law over the packing's minimum-image pairs;
  to 1e-5 of K per entry (the difference quotient's noise, force_tol ξ̄/(F̄ ε) ≲ 1e-6 of
  C, and its O(ε²) error are below; 1e-6 is seen).
* near jamming (O'Hern et al., PRE 68, 011306 (2003)): G falls toward φ_J far faster than
  K in one small packing (marked slow); the exponents of the seed average are
  tests/test_moduli_scaling.py's.
"""

import json

import numpy as np
import pytest

from mwsim.errors import InputError
from mwsim.models.pairwise import _lacasse, two_body_force
from mwsim.models.pairwise_law import HARMONIC_K
from mwsim.protocols.moduli import (VOIGT, bulk_modulus, cubic_constants, default_strain,
                                    elastic_constants, isotropic_shear_modulus, moduli)
from mwsim.protocols.quasistatic import protocol_options
from mwsim.scenes.builders import periodic_lattice, random_packing
from mwsim.theory import lattices as lat

PHI = 0.8


def harmonic_force(ell, k=HARMONIC_K, sigma=2.0):
    """F = (k/σ)(1 − ℓ/σ) for ℓ < σ (γR0)."""
    return np.where(ell < sigma, k / sigma * (1.0 - ell / sigma), 0.0)


def harmonic_stiffness(ell, k=HARMONIC_K, sigma=2.0):
    """s = −dF/dℓ = k/σ² inside contact."""
    return np.where(ell < sigma, k / sigma ** 2, 0.0)


def two_body_stiffness(ell, z=12, sigma=2.0):
    """−dF/dℓ of eq. masonlaw, F = f(x) with x = ℓ/σ − 1 (R̄ = 1): f = κα P^(α−1) y^−4,
    P = y^−3 − 1, y = 1 + x, differentiated by hand."""
    kappa, alpha = _lacasse(z)
    y = ell / sigma
    P = y ** -3 - 1.0
    df = kappa * alpha * ((alpha - 1.0) * P ** (alpha - 2.0) * (-3.0) * y ** -8
                          - 4.0 * P ** (alpha - 1.0) * y ** -5)
    return -df / sigma


def two_body_pair_force(ell, z=12, sigma=2.0):
    return two_body_force(ell / sigma - 1.0, z)


def fcc_moduli(model, cells=(1, 1, 1), phi=PHI, **kw):
    return moduli(periodic_lattice("fcc", cells, phi), model, **kw)


def assert_cubic(C, ref, rel):
    got = cubic_constants(C)
    for key in ("C11", "C12", "C44"):
        assert got[key] == pytest.approx(ref[key], rel=rel), key
    pattern = np.zeros((6, 6), bool)
    pattern[:3, :3] = True
    pattern[3:, 3:] = np.eye(3, dtype=bool)
    scale = np.abs(C).max()
    assert np.abs(C[~pattern]).max() < 1e-8 * scale               # cubic symmetry
    assert np.allclose(np.diag(C)[:3], got["C11"], rtol=1e-9)
    assert np.allclose(np.diag(C)[3:], got["C44"], rtol=1e-9)


# -- the closed forms themselves --------------------------------------------------

@pytest.mark.parametrize("pair", [(harmonic_force, harmonic_stiffness),
                                  (two_body_pair_force, two_body_stiffness)])
def test_fcc_pair_closed_form_is_the_strain_derivative_of_the_lattice_stress(pair):
    force, stiffness = pair
    ref = lat.fcc_pair_cubic(PHI, force, stiffness)
    C = lat.strain_derivative(lambda F: lat.pair_lattice_stress("fcc", PHI, F, force))
    assert_cubic(C, ref, 1e-8)
    sigma = lat.pair_lattice_stress("fcc", PHI, np.eye(3), force)
    assert -np.trace(sigma) / 3 == pytest.approx(ref["pressure"], rel=1e-12)
    assert bulk_modulus(C) == pytest.approx(ref["K"], rel=1e-8)


def test_two_body_stiffness_is_the_derivative_of_the_force():
    ell, h = np.array([1.9, 1.95, 1.99]), 1e-6
    fd = -(two_body_pair_force(ell + h) - two_body_pair_force(ell - h)) / (2 * h)
    assert np.allclose(two_body_stiffness(ell), fd, rtol=1e-7)


def test_mw_lattice_stress_unstrained_is_the_equal_force_law():
    sigma = lat.mw_lattice_stress("fcc", PHI)
    assert np.allclose(sigma, sigma[0, 0] * np.eye(3), atol=1e-15)
    assert -sigma[0, 0] == pytest.approx(lat.mw_lattice_pressure(PHI, "fcc"), rel=1e-12)


def lattice_eos_bulk_modulus(phi, h=1e-5):
    """φ dΠ/dφ of the equal-force lattice law, fourth-order difference."""
    P = {k: lat.mw_lattice_pressure(phi + k * h, "fcc") for k in (-2, -1, 1, 2)}
    return phi * (8 * (P[1] - P[-1]) - (P[2] - P[-2])) / (12 * h)


def test_mw_lattice_moduli_bulk_modulus_is_phi_dPi_dphi():
    # the strained 12-contact solve and the equal-force equation of state are two routes
    C = lat.mw_lattice_moduli("fcc", PHI)
    assert bulk_modulus(C) == pytest.approx(lattice_eos_bulk_modulus(PHI), rel=1e-7)


def test_mw_lattice_moduli_carry_the_angles():
    # freezing the Green's matrix at the unstrained angles changes C44: the closed form
    # would be wrong without the θ_cd of the strained lattice
    G0 = lat.green_of_directions(lat.neighbour_directions("fcc"))
    f_eq = lat.force(lat.x_from_gas_fraction(PHI, "fcc"), "fcc")

    def frozen_angles(F):
        r, v = lat.strained_contacts("fcc", PHI, F)
        ell = np.linalg.norm(r, axis=1)
        f = lat.mw_contact_forces(ell / 2 - 1, G0, np.full(12, f_eq))
        return lat.contact_stress(r, f, v)

    full = cubic_constants(lat.mw_lattice_moduli("fcc", PHI))["C44"]
    frozen = cubic_constants(lat.strain_derivative(frozen_angles))["C44"]
    assert abs(full - frozen) > 0.05 * abs(full)


# -- the engine against them ------------------------------------------------------

def test_harmonic_fcc_moduli_are_the_analytic_ones():
    m, ref = fcc_moduli("harmonic", cells=(2, 2, 2))
    analytic = lat.fcc_pair_cubic(PHI, harmonic_force, harmonic_stiffness)
    assert_cubic(m.C, analytic, 1e-6)
    assert m.K == pytest.approx(analytic["K"], rel=1e-6)
    assert m.G == pytest.approx(analytic["C44"], rel=1e-6)      # G = dσ_xy/dγ = C44


def test_two_body_fcc_moduli_are_the_analytic_ones():
    m, _ = fcc_moduli("two-body")
    assert_cubic(m.C, lat.fcc_pair_cubic(PHI, two_body_pair_force, two_body_stiffness), 1e-6)


@pytest.fixture(scope="module")
def mw_fcc():
    return fcc_moduli("morse-witten")


def test_mw_fcc_moduli_are_the_strained_lattice_law(mw_fcc):
    m, ref = mw_fcc
    C = lat.mw_lattice_moduli("fcc", PHI)
    assert_cubic(m.C, cubic_constants(C), 1e-6)
    assert np.allclose(m.C, C, atol=1e-6 * np.abs(C).max())


def test_mw_fcc_bulk_modulus_is_phi_dPi_dphi_of_the_lattice_law(mw_fcc):
    m, ref = mw_fcc
    assert m.K == pytest.approx(lattice_eos_bulk_modulus(PHI), rel=1e-6)
    assert -np.trace(m.stress) / 3 == pytest.approx(ref.pressure, rel=1e-12)


def test_mw_fcc_moduli_do_not_depend_on_the_strain(mw_fcc):
    m, ref = mw_fcc
    half = elastic_constants(ref, ref.law, strain=m.strain / 2)
    assert np.allclose(half.C, m.C, atol=1e-7 * np.abs(m.C).max())


def test_moduli_of_a_larger_crystal_are_the_same(mw_fcc):
    # every bubble of a Bravais lattice is equivalent: 1 cell and 2×2×2 cells agree
    m, _ = mw_fcc
    big, _ = fcc_moduli("morse-witten", cells=(2, 2, 2))
    assert np.allclose(big.C, m.C, atol=1e-9 * np.abs(m.C).max())


# -- a disordered harmonic packing against its Hessian ------------------------------

def bonds(positions, radii, box):
    """(i, j, r_ij) of every overlapping pair, r_ij = r_i − r_j at the minimum image."""
    n = len(radii)
    i, j = np.triu_indices(n, 1)
    r = box.minimum_image(positions[i] - positions[j])
    keep = np.linalg.norm(r, axis=1) < radii[i] + radii[j]
    return i[keep], j[keep], r[keep]


def hessian_moduli(positions, radii, box, k=HARMONIC_K):
    """C = affine − non-affine (6,6) of a harmonic packing, the Cauchy-stress tangent:
    H du = Ξ, dσ = ∂σ/∂ε + ∂σ/∂u du, with r = F(ε) r0 + u (docs/moduli.md)."""
    i, j, r = bonds(positions, radii, box)
    n, V = len(radii), float(np.prod(box.lengths))
    sigma_c = radii[i] + radii[j]
    ell = np.linalg.norm(r, axis=1)
    nn = r / ell[:, None]
    F = k / sigma_c * (1 - ell / sigma_c)
    dF = -k / sigma_c ** 2
    kb = (dF[:, None, None] * nn[:, :, None] * nn[:, None, :]
          + (F / ell)[:, None, None] * (np.eye(3) - nn[:, :, None] * nn[:, None, :]))
    H = np.zeros((3 * n, 3 * n))
    for c in range(len(i)):
        a, b = 3 * i[c], 3 * j[c]
        H[a:a + 3, a:a + 3] -= kb[c]
        H[b:b + 3, b:b + 3] -= kb[c]
        H[a:a + 3, b:b + 3] += kb[c]
        H[b:b + 3, a:a + 3] += kb[c]
    g = F / ell
    dg = dF / ell - F / ell ** 2
    sigma0 = -np.einsum("c,ci,cj->ij", g, r, r) / V

    def dsigma(dr):                       # −(1/V) d Σ (F/ℓ) r⊗r for bond displacements dr
        proj = np.einsum("ci,ci->c", nn, dr)
        return -(np.einsum("c,ci,cj->ij", dg * proj, r, r)
                 + np.einsum("c,ci,cj->ij", g, dr, r)
                 + np.einsum("c,ci,cj->ij", g, r, dr)) / V

    Hp = np.linalg.pinv(H, rcond=1e-10, hermitian=True)
    C = np.empty((6, 6))
    for col, (a, b) in enumerate(VOIGT):
        E = np.zeros((3, 3))
        E[a, b] = 1.0
        dr_aff = r @ E.T
        xi = np.zeros((n, 3))
        fb = np.einsum("cij,cj->ci", kb, dr_aff)
        np.add.at(xi, i, fb)
        np.add.at(xi, j, -fb)
        du = (Hp @ xi.ravel()).reshape(n, 3)
        d = dsigma(dr_aff) - sigma0 * np.trace(E) + dsigma(du[i] - du[j])
        C[:, col] = [d[p, q] for p, q in VOIGT]
    return C, -np.trace(sigma0) / 3


@pytest.fixture(scope="module")
def harmonic_packing():
    scene = random_packing(64, 0.70, mixture=([1.0, 1.4], [0.5, 0.5]), seed=3)
    return moduli(scene, "harmonic")


def test_harmonic_packing_moduli_are_the_hessian_linear_response(harmonic_packing):
    m, ref = harmonic_packing
    C, pressure = hessian_moduli(ref.positions, ref.radii, ref.scene.box)
    assert pressure == pytest.approx(ref.pressure, rel=1e-9)     # the same contacts
    assert np.allclose(m.C, C, atol=1e-5 * m.K)
    # the non-affine relaxation matters: the affine shear modulus is far larger
    assert isotropic_shear_modulus(C) < 0.9 * isotropic_shear_modulus(affine_part(ref))


def affine_part(ref):
    """C of the affine map alone (no relaxation), from the bond sums."""
    i, j, r0 = bonds(ref.positions, ref.radii, ref.scene.box)
    V0, sigma_c = float(np.prod(ref.scene.box.lengths)), ref.radii[i] + ref.radii[j]

    def stress(F):
        r = r0 @ F.T
        ell = np.linalg.norm(r, axis=1)
        g = harmonic_force(ell, sigma=sigma_c) / ell
        return -np.einsum("c,ci,cj->ij", g, r, r) / (V0 * np.linalg.det(F))

    return lat.strain_derivative(stress, 1e-6)


def test_harmonic_packing_moduli_do_not_depend_on_the_strain(harmonic_packing):
    m, ref = harmonic_packing
    assert m.strain == pytest.approx(default_strain(ref, protocol_options().force_tol))
    half = elastic_constants(ref, ref.law, strain=m.strain / 2)
    assert np.allclose(half.C, m.C, atol=1e-5 * m.K)


def test_moduli_need_a_periodic_box_and_a_positive_strain():
    from mwsim.scenes.builders import plates_lattice

    with pytest.raises(InputError, match="periodic along x, y and z"):
        moduli(plates_lattice((2, 2)), "harmonic")
    for bad in (0.0, -1e-5, float("nan"), 0.5):
        with pytest.raises(InputError, match="strain"):
            fcc_moduli("harmonic", strain=bad)


# -- the scenario form: [protocol] kind = "moduli", moduli = true ------------------

MODULI_SCENARIO = """
[scene]
kind = "periodic"
[lattice]
type = "fcc"
cells = [1, 1, 1]
[solver]
method = "lbfgs"
[protocol]
kind = "moduli"
gas_fraction = [0.80]
"""


def run_json(tmp_path, capsys, text):
    from mwsim.cli import main

    (tmp_path / "s.toml").write_text(text)
    code = main(["run", str(tmp_path / "s.toml"), "-o", str(tmp_path / "t.h5"), "--json",
                 "--quiet"])
    out = capsys.readouterr()
    return code, (json.loads(out.out) if code == 0 else out.err)


def test_run_json_moduli_of_fcc_are_the_lattice_law(tmp_path, capsys):
    code, out = run_json(tmp_path, capsys, MODULI_SCENARIO)
    assert code == 0
    C = np.array(out["moduli"]["C"])
    ref = lat.mw_lattice_moduli("fcc", PHI)
    assert C.shape == (6, 6)
    assert np.allclose(C, ref, atol=1e-6 * np.abs(ref).max())
    assert out["moduli"]["G"] == pytest.approx(ref[5, 5], rel=1e-6)
    assert out["moduli"]["K"] == pytest.approx(lattice_eos_bulk_modulus(PHI), rel=1e-6)
    assert out["stopped"]["reason"] == "end" and len(out["states"]) == 1
    assert out["states"][0]["moduli"]["C"] == out["moduli"]["C"]


def test_compression_states_carry_their_moduli(tmp_path, capsys):
    text = MODULI_SCENARIO.replace('kind = "moduli"\ngas_fraction = [0.80]',
                                   'kind = "compress"\ngas_fraction = [0.78, 0.80]\n'
                                   'step = 0.02\nmoduli = true')
    code, out = run_json(tmp_path, capsys, text)
    assert code == 0
    for state in out["states"]:
        phi = state["gas_fraction"]
        assert state["moduli"]["K"] == pytest.approx(lattice_eos_bulk_modulus(phi), rel=1e-6)


MONOLAYER = ('kind = "periodic"\n[lattice]\ntype = "fcc"\ncells = [1, 1, 1]',
             'kind = "monolayer"\n[lattice]\ntype = "square"\ncells = [2, 2]\n[plates]\n'
             'gap = 2.0')
COMPRESS = ('kind = "moduli"\ngas_fraction = [0.80]',
            'kind = "compress"\ngas_fraction = [0.70, 0.72]\nmoduli = true')


@pytest.mark.parametrize("changes, named", [
    ([MONOLAYER], "[protocol] kind = 'moduli': needs a box periodic along x, y and z"),
    ([MONOLAYER, COMPRESS], "[protocol] moduli = True: needs a box periodic along x, y and z"),
    ([("gas_fraction = [0.80]", "gas_fraction = [0.80]\nmoduli_strain = 0.0")],
     "[protocol] moduli_strain = 0.0"),
    ([("gas_fraction = [0.80]", "gas_fraction = [0.80, 0.82]")],
     "[protocol] gas_fraction = [0.8, 0.82]: kind = 'moduli' measures one gas fraction"),
    ([('kind = "moduli"\ngas_fraction = [0.80]',
       'kind = "jamming"\ngas_fraction = [0.80, 0.70]\nmoduli = true')],
     "[protocol] moduli = True: is only used by kind = 'compress' or 'decompress'"),
])
def test_bad_moduli_input_exits_2_naming_table_key_value(tmp_path, capsys, changes, named):
    text = MODULI_SCENARIO
    for change in changes:
        text = text.replace(*change)
    code, err = run_json(tmp_path, capsys, text)
    assert code == 2
    assert named in err


# -- near jamming (the seed average: tests/test_moduli_scaling.py) --------------------

@pytest.mark.slow
def test_shear_modulus_vanishes_faster_than_bulk_modulus_near_jamming():
    # O'Hern et al., PRE 68, 011306 (2003), harmonic: G ∝ Δφ^(1/2), K ∝ Δφ^0. One small
    # packing (N = 64) from Δφ = 1e-3 to 1e-1: a qualitative check that G falls toward
    # φ_J far faster than K (its exponents, 0.42 and 0.15, carry the finite-size and
    # path scatter of one packing); the exponents of the seed average are
    # tests/test_moduli_scaling.py's
    from mwsim.protocols import jamming
    from mwsim.protocols.scaling import above_jamming, power_law_exponent

    scene = random_packing(64, 0.66, mixture=([1.0, 1.4], [0.5, 0.5]), seed=2)
    run = jamming(scene, "harmonic", gas_fraction=(0.66, 0.60), step=0.01, width=1e-5)
    excess = np.logspace(-3, -1, 5)
    states = above_jamming(run, "harmonic", excess).states
    G, K = np.transpose([(m.G_isotropic, m.K) for m in
                         (elastic_constants(s.result, s.result.law) for s in states)])
    assert np.all(G > 0)
    a_G, a_K = power_law_exponent(excess, G), power_law_exponent(excess, K)
    assert a_G > a_K + 0.2
    assert abs(a_K) < 0.25


def test_a_contact_opening_within_the_strain_shrinks_it_or_is_flagged():
    """fcc just above touching: a strain of 1e-3 opens the contacts it stretches, so σ(+ε)
    and σ(−ε) leave σ₀ with different slopes. At mean overlap ξ ≈ 1.8e-5 the fourth ε
    (1e-3/4³ = 1.6e-5, a contact stretch of about ε/2) opens none: the retried columns
    are linear and give the automatic ε's C. At ξ ≈ 1e-6 even that ε opens contacts, and
    the stretch columns are flagged nonlinear."""
    near, _ = moduli(periodic_lattice("fcc", (1, 1, 1), 0.74052), "harmonic", strain=1e-3)
    auto, _ = moduli(periodic_lattice("fcc", (1, 1, 1), 0.74052), "harmonic")
    assert near.relaxations > 12 and near.nonlinear == ()
    assert auto.relaxations == 12 and auto.to_dict()["nonlinear"] == []
    np.testing.assert_allclose(near.C, auto.C, atol=1e-3 * np.abs(auto.C).max())
    touching, _ = moduli(periodic_lattice("fcc", (1, 1, 1), 0.740482), "harmonic",
                         strain=1e-3)
    assert {1, 2, 3} <= set(touching.nonlinear)
    # a flagged column was measured at all STRAIN_RETRIES + 1 strains, two relaxations each
    assert touching.relaxations >= 8 * len(touching.nonlinear) + 2 * (6 - len(touching.nonlinear))
