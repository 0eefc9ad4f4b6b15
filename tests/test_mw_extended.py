"""The extended Morse-Witten law ("mw-extended", docs/mw-extended.md).

References, each independent of the code under test: Morse-Witten's own law
(mwsim.models.morse_witten) for the limit f → 0; finite differences for x = ∇Φ, for the
Hessian and for the spherical Laplacian behind the disk coupling; the Young-Laplace
equation integrated along the meridian (scipy solve_ivp) for the exact plate solution; the
axial statics of a vertical train; Surface Evolver forces measured with the project's
harness (docs/evolver.md, "Measured").
"""

from __future__ import annotations

import itertools
import json
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from mwsim.engine.relax import relax
from mwsim.models import get_law, morse_witten as mw
from mwsim.models import mw_extended as ext
from mwsim.models.mw_extended_plates import plate_force, plate_solution
from mwsim.scenes.builders import capillary_train, periodic_lattice, single_bubble

PI = math.pi
PLATES = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, -1.0]])
CUBE = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float)
FCC = np.array([v for v in itertools.product([-1, 0, 1], repeat=3)
                if sum(abs(c) for c in v) == 2], float) / math.sqrt(2.0)
BCC = np.array(list(itertools.product([-1, 1], repeat=3)), float) / math.sqrt(3.0)


def _random_bubble(seed, k=5):
    """k contact directions at least 40° apart and positive weights (sum 1)."""
    rng = np.random.default_rng(seed)
    dirs = []
    while len(dirs) < k:
        v = rng.normal(size=3)
        v /= np.linalg.norm(v)
        if all(v @ u < math.cos(math.radians(40.0)) for u in dirs):
            dirs.append(v)
    w = rng.uniform(0.3, 1.0, k)
    return np.array(dirs), w / w.max()


GEOMETRIES = {"plates": (PLATES, np.ones(2)), "cube": (CUBE, np.ones(6)),
              "fcc": (FCC, np.ones(12)), "bcc": (BCC, np.ones(8)),
              "random": _random_bubble(3)}


# --- the law reduces to Morse-Witten --------------------------------------------------------

@pytest.mark.parametrize("name", list(GEOMETRIES))
def test_reduces_to_morse_witten_as_f_goes_to_zero(name):
    """|x_ext − x_MW| ≤ C f² |ln f| on 1e-4 ≤ f ≤ 0.1, and the difference is not zero: the
    ratio stays bounded and away from 0 on a log grid (the law really differs)."""
    n, w = GEOMETRIES[name]
    ratios = []
    for f in np.geomspace(1e-4, 0.1, 13):
        d = np.abs(ext.displacements(n, f * w) - mw.displacements(n, f * w)).max()
        ratios.append(d / (f * f * abs(math.log(f))))
    ratios = np.array(ratios)
    assert ratios.max() < 0.05
    assert ratios.min() > 1e-3


def test_potential_gradient_and_hessian_by_finite_differences():
    """x = ∇Φ and ∇²Φ = ∇x, central differences on a random bubble and on the fcc cell."""
    for n, w in (_random_bubble(7, 6), (FCC, np.linspace(0.5, 1.0, 12))):
        f = 0.4 * w
        h = 1e-6
        x = ext.displacements(n, f)
        H = ext.hessian(n, f)
        for i in range(f.size):
            e = np.zeros(f.size)
            e[i] = h
            dphi = (ext.potential(n, f + e) - ext.potential(n, f - e)) / (2 * h)
            assert dphi == pytest.approx(x[i], abs=1e-9)
            dx = (ext.displacements(n, f + e) - ext.displacements(n, f - e)) / (2 * h)
            np.testing.assert_allclose(dx, H[:, i], atol=1e-7)
        np.testing.assert_allclose(H, H.T, atol=1e-14)


def test_disk_coupling_is_the_spherical_laplacian_of_green():
    """D(θ) = Δ_S G(θ)/(16π): the mean of G over a disk of radius a is G + (a²/8) Δ_S G,
    with a² = f/2π; Δ_S = (1/sin θ) d/dθ (sin θ d/dθ) by finite differences."""
    h = 1e-4
    for th in np.linspace(0.4, 3.0, 9):
        def g(t):
            return float(mw.green(t))
        lap = ((math.sin(th + h / 2) * (g(th + h) - g(th)) - math.sin(th - h / 2) * (g(th) - g(th - h)))
               / (h * h * math.sin(th)))
        assert ext.disk_coupling_cos(math.cos(th)) == pytest.approx(lap / (16 * PI), abs=1e-7)
    # the disk mean itself: average G over a small disk around θ0 (quadrature), to O(a⁴)
    a, th0 = 0.05, 1.7
    r = np.linspace(0, a, 201)[1:] - a / 400
    phis = np.linspace(0, 2 * PI, 256, endpoint=False)
    rr, pp = np.meshgrid(r, phis)
    # points on the unit sphere at geodesic distance rr from n0 = (sin θ0, 0, cos θ0)
    n0 = np.array([math.sin(th0), 0.0, math.cos(th0)])
    e1 = np.array([math.cos(th0), 0.0, -math.sin(th0)])
    e2 = np.array([0.0, 1.0, 0.0])
    pts = (np.cos(rr)[..., None] * n0 + np.sin(rr)[..., None]
           * (np.cos(pp)[..., None] * e1 + np.sin(pp)[..., None] * e2))
    c = pts[..., 2]                               # cos of the angle to the pole (0, 0, 1)
    wts = np.sin(rr)
    mean = float((mw.green_cos(c) * wts).sum() / wts.sum())
    f = 2 * PI * a * a
    pred = float(mw.green_cos(math.cos(th0)) + f * ext.disk_coupling_cos(math.cos(th0)))
    assert abs(mean - pred) < 0.02 * abs(mean - float(mw.green(th0)))


@pytest.mark.parametrize("name", list(GEOMETRIES))
def test_hessian_is_negative_definite_in_the_validity_range(name):
    """∇²Φ negative definite on every geometry up to f = F_VALID_EXT, so that the forces
    are the unique maximiser of a concave potential."""
    n, w = GEOMETRIES[name]
    for f in np.linspace(0.01, ext.F_VALID_EXT, 12):
        assert np.linalg.eigvalsh(ext.hessian(n, f * w)).max() < 0.0, f


# --- the exact plate solution ---------------------------------------------------------------

def _young_laplace_profile(a, kappa):
    """(h, V) of the meridian with Δp = 2κ from the rim (r = a, horizontal) to the equator
    (vertical tangent): dφ/ds = Δp − sin φ / r, dr/ds = cos φ, dz/ds = −sin φ, dV/ds =
    π r² sin φ, for one half of the bubble."""
    def rhs(s, y):
        phi, r, z, v = y
        return [2 * kappa - math.sin(phi) / r, math.cos(phi), -math.sin(phi),
                PI * r * r * math.sin(phi)]

    def equator(s, y):
        return y[0] - PI / 2
    equator.terminal = True
    sol = solve_ivp(rhs, (0.0, 10.0), [0.0, a, 0.0, 0.0], events=equator, rtol=1e-12,
                    atol=1e-14, max_step=0.01)
    phi, r, z, v = sol.y_events[0][0]
    return -z, 2 * v


@pytest.mark.parametrize("a", [0.05, 0.2, 0.4])
def test_plate_solution_solves_young_laplace(a):
    """The closed-form plate profile (first integral, elliptic-type quadratures) against a
    direct integration of the Young-Laplace equation: volume 4π/3 and half-height 1 + x."""
    f, x = plate_solution(a)
    kappa = f / (2 * PI * a * a)                   # F = Δp π a², Δp = 2κ
    h, v = _young_laplace_profile(a, kappa)
    assert v == pytest.approx(4 * PI / 3, rel=1e-7)
    assert h == pytest.approx(1.0 + x, abs=1e-7)


def _x_ext_plates(f):
    return float(ext.displacements(PLATES, [f, f])[0])


def test_plates_agree_with_the_exact_solution_where_it_fixes_the_self_term():
    """The self-term is fixed by the expansion of the exact plate solution, so the law's
    plate error shrinks faster than MW's as f → 0: |x_ext − x_exact| / |x_MW − x_exact|
    → 0 (O(f² ln² f), the first order not matched)."""
    ratios = []
    for a in (0.01, 0.02, 0.04, 0.08):
        f, x = plate_solution(a)
        x_mw = f / (4 * PI) * math.log(f / (8 * PI))
        ratios.append(abs(_x_ext_plates(f) - x) / abs(x_mw - x))
    assert ratios[0] < 2e-3
    assert np.all(np.diff(ratios) > 0)


@pytest.mark.parametrize("x, ext_bound, mw_error", [(-0.1, 0.001, -0.059), (-0.2, 0.008, -0.141),
                                                   (-0.24, 0.013, -0.176)])
def test_plates_at_finite_force_are_a_prediction(x, ext_bound, mw_error):
    """Away from f → 0 the truncation predicts: at x = −0.1, −0.2, −0.24 (f ≈ 0.30, 0.82,
    1.1) the force at the exact plate gap is within 0.1 %, 0.8 %, 1.3 % of the exact one;
    Morse-Witten is low by 5.9 %, 14 %, 18 %."""
    f_exact = plate_force(x)
    f_ext = brentq(lambda f: _x_ext_plates(f) - x, 1e-6, 3.0)
    f_mw = brentq(lambda f: f / (4 * PI) * math.log(f / (8 * PI)) - x, 1e-6, 8 * PI / math.e)
    assert abs(f_ext / f_exact - 1) < ext_bound
    assert f_mw / f_exact - 1 == pytest.approx(mw_error, abs=0.002)


# Surface Evolver forces with the project's harness (docs/evolver.md, "Measured"): plates
# at level 4 (F_vw, mesh error ≈ 0.1 %), the monolayer cells extrapolated (F_∞).
SE_PLATES = [(-0.02, 0.03914), (-0.05, 0.12001), (-0.10, 0.29686)]


@pytest.mark.parametrize("x, f_se", SE_PLATES)
def test_plates_against_surface_evolver(x, f_se):
    """Between plates the law is within 0.2 % of SE where MW is low by 0.8–5.9 %."""
    f_ext = ext.solve_bubble(PLATES, [x, x])[0]
    f_mw = mw.solve_bubble(PLATES, [x, x], warn=False).forces[0]
    assert abs(f_ext / f_se - 1) < 0.002
    assert f_mw / f_se - 1 < -0.007


def test_square_monolayer_against_surface_evolver():
    """A square monolayer cell (gap 1.9, spacing 2.0): plate force within 0.5 % of SE
    (0.1298; MW −2.5 %), films within 2 % (0.0209; MW −0.7 %): the films are loaded by the
    coupling alone, and the disk coupling overshoots them (docs/mw-extended.md)."""
    n = np.vstack([PLATES, CUBE[:4]])
    x = [-0.05, -0.05, 0.0, 0.0, 0.0, 0.0]
    f = ext.solve_bubble(n, x)
    assert abs(f[0] / 0.1298 - 1) < 0.005
    assert abs(f[2] / 0.0209 - 1) < 0.02
    assert mw.solve_bubble(n, x, warn=False).forces[0] / 0.1298 - 1 < -0.02


# --- through the engine ---------------------------------------------------------------------

def test_registered_under_its_contract_name():
    law = get_law("mw-extended")
    assert law.name == "mw-extended" and get_law({"name": "mw_extended"}) == law
    from mwsim.scenes.schema import loads
    sc = loads('[scene]\nkind = "monolayer"\n[lattice]\ntype = "square"\ncells = [1, 1]\n'
               'spacing = 4.0\n[plates]\ngap = 1.8\n[model]\nname = "mw-extended"\n')
    assert sc.config["model"]["name"] == "mw-extended"


@pytest.mark.parametrize("method", ["fire", "lbfgs", "newton"])
def test_relax_between_plates_matches_the_exact_solution(method):
    """mwsim.relax under "mw-extended": the bubble centres between the plates and carries
    the exact plate force at gap 1.8 (x = −0.1) to 0.1 %."""
    sc = single_bubble("plates", (1, 1, 0.9), offset=(0.3, -0.2, 0.03))
    r = relax(sc, "mw-extended", method=method)
    assert r.converged and r.residual < 1e-10
    assert r.positions[0, 2] == pytest.approx(0.0, abs=1e-9)
    F = r.contacts.force
    assert F[0] == pytest.approx(F[1], rel=1e-9)
    assert F[0] == pytest.approx(plate_force(-0.1), rel=1e-3)


def _film_forces(res, count):
    """Force (γR0) on the film above each bubble of a vertical train (the cap above the
    top one)."""
    t = res.contacts
    names = np.array(t.wall_name, dtype=object)
    out = []
    for n in range(count):
        if n < count - 1:
            top = (np.minimum(t.a, t.b) == n) & (np.maximum(t.a, t.b) == n + 1) & (names == "")
        else:
            top = (t.a == n) & (names == "cap")
        out.append(float(t.force[top].sum()))
    return np.array(out)


@pytest.mark.parametrize("method", ["fire", "lbfgs", "newton"])
def test_relax_vertical_train_keeps_its_statics(method):
    """A vertical capillary train under the extended law: the film above bubble n carries
    (n + 1)(4π/3) Bo (force balance along the axis, whatever the law)."""
    count, bond = 3, 0.05
    scene = capillary_train(count, 0.95, tilt_deg=90.0, bond=bond)
    res = relax(scene, "mw-extended", method=method, force_tol=1e-10)
    assert res.converged, res.reason
    unit = 4.0 * PI / 3.0 * bond
    np.testing.assert_allclose(_film_forces(res, count), unit * np.arange(1, count + 1),
                               rtol=1e-7)


def test_relax_fcc_crystal_has_equal_forces_and_its_uniform_law():
    """A compressed fcc crystal (φ = 0.80): all 24 contacts equal by symmetry, on the
    uniform law x = s + s₂ + s₃ − f ΣG − 3 f² ΣD with x = d/2 − 1."""
    sc = periodic_lattice("fcc", (1, 1, 1), 0.80)
    r = relax(sc, "mw-extended", method="lbfgs")
    assert r.converged
    F = r.contacts.force
    assert F.size == 24 and np.ptp(F) < 1e-10
    d = float(np.min(r.contacts.distance))
    x = d / 2 - 1
    f = F[0]
    c = FCC[0] @ FCC[1:].T
    uniform = (mw.s(f) + ext.s2(f) + ext.s3(f) - f * mw.green_cos(c).sum()
               - 3 * f * f * ext.disk_coupling_cos(c).sum())
    assert uniform == pytest.approx(x, abs=1e-11)


def test_mwsim_run_json(tmp_path, capsys):
    """`mwsim run` with [model] name = "mw-extended" (the contract), --json."""
    from mwsim.cli import main

    path = tmp_path / "plates.toml"
    path.write_text('[scene]\nkind = "monolayer"\n[lattice]\ntype = "square"\ncells = [1, 1]\n'
                    'spacing = 4.0\n[plates]\ngap = 1.8\n[model]\nname = "mw-extended"\n'
                    '[solver]\nmethod = "newton"\n')
    rc = main(["run", str(path), "-o", "", "--json", "--quiet"])
    assert rc == 0
    js = json.loads(capsys.readouterr().out)
    assert js["converged"] is True
    forces = [c["force"] for c in js["bubbles"][0]["contacts"]]
    assert forces == pytest.approx([plate_force(-0.1)] * 2, rel=1e-3)
    # the margin to the loss of definiteness, 1 − f/f_e with f_e ≈ 3.43 between plates
    # (tests/test_mw_extended_validity.py derives the edge)
    assert 0.9 < js["validity"]["definiteness_margin"] < 1 - plate_force(-0.1) / 3.5


@pytest.mark.parametrize("phi, pi_se", [(0.79, 0.07), (0.81, 0.13), (0.83, 0.20), (0.85, 0.28)])
def test_fcc_osmotic_pressure_against_hoehler_cohen_addad(phi, pi_se):
    """The fcc crystal's virial pressure under mwsim.relax against Höhler and Cohen-Addad's
    Surface Evolver values (Soft Matter 13, 1371 (2017), Table 2), within 5 %: also at
    φ = 0.85, past Morse-Witten's turning point (φ ≈ 0.849), where MW has no solution."""
    sc = periodic_lattice("fcc", (1, 1, 1), phi)
    r = relax(sc, "mw-extended", method="lbfgs")
    assert r.converged
    assert abs(r.pressure / pi_se - 1) < 0.05


# SE forces of capillary unit cells (walls at ±W_C/2, films at ±L_B/2) from the project's
# harness, `mwsim evolver run` on a capillary_train unit cell (confinement, period = L_B),
# levels 0–3 extrapolated over the last two (docs/mw-extended.md, "Against the references").
SE_CAPILLARY = [(0.91, 0.89, 0.7550, 0.8362), (0.83, 1.08, 1.0877, 0.2358)]


@pytest.mark.parametrize("w, l, f_wall, f_film", SE_CAPILLARY)
def test_capillary_cells_against_surface_evolver(w, l, f_wall, f_film):
    """MW over-predicts these cells by 11–39 %; the extended law is within 10 % on the
    walls and 6.5 % on the films (the film of the longer cell within 1 %)."""
    n = CUBE
    x = [w - 1] * 4 + [l - 1] * 2
    fe = ext.solve_bubble(n, x)
    fm = mw.solve_bubble(n, x, warn=False).forces
    err_ext = np.abs(fe[[0, 4]] / [f_wall, f_film] - 1)
    err_mw = np.abs(fm[[0, 4]] / [f_wall, f_film] - 1)
    assert np.all(err_ext < err_mw)
    assert err_ext[0] < 0.10 and err_ext[1] < 0.065


def test_newton_linearisation_is_the_derivative_of_the_residual():
    """∂F/∂d = H_AA⁻¹ (the law's contact coupling) gives J = ∂r/∂X: against central
    differences of the residual of a bubble in a cuboid off its centre (wall normals fixed,
    so the directions do not turn); the preconditioner's stiffness is the flat-film one,
    1/(−∇²Φ_cc), the other forces held."""
    from mwsim.engine.forcefield import ForceField
    from mwsim.engine.newton import dense_jacobian

    sc = single_bubble("cube", (0.9, 0.93, 0.96), offset=(0.02, -0.01, 0.015))
    law = get_law("mw-extended")
    ff = ForceField(sc, law)
    x0 = sc.positions.copy()
    ev = ff.evaluate(x0)
    J = dense_jacobian(ev, sc.n_bubbles)
    h = 1e-6
    num = np.empty_like(J)
    for j in range(J.shape[1]):
        dx = np.zeros(x0.size)
        dx[j] = h
        rp = ff.evaluate(x0 + dx.reshape(x0.shape)).net.ravel()
        rm = ff.evaluate(x0 - dx.reshape(x0.shape)).net.ravel()
        num[:, j] = (rp - rm) / (2 * h)
    np.testing.assert_allclose(J, num, atol=1e-6 * np.abs(num).max())
    k = law.contact_stiffness(ev)
    H = ext.hessian(ev.entry_dir, ev.forces[ev.entry_contact])
    np.testing.assert_allclose(k, -1.0 / np.diag(H), rtol=1e-12)


def test_newton_direction_solves_its_system():
    """The inner solve's Newton direction d (conjugate gradients over the bubbles' blocks
    on the free contacts, never assembled) solves −(H − diag τ) d = g there, against
    scipy's sparse LU of the assembled H = Σ_b ∇²Φ_b shifted per bubble (the shifts those
    of ExtendedProblem.shifts); d is 0 off the free set and an ascent direction."""
    from scipy.sparse.linalg import spsolve

    from mwsim.engine.forcefield import ForceField
    from mwsim.scenes.builders import random_packing

    scene = random_packing(40, 0.80, 0.1, seed=2)
    start = relax(scene, "two-body", force_tol=1e-8)
    ev = ForceField(start.scene, "mw-extended").evaluate(start.positions)
    prob = ev.state
    use = prob.forces > 0.0
    use[np.flatnonzero(use)[::7]] = False           # a free set that is not the loaded one
    g = np.random.default_rng(0).standard_normal(prob.m)
    d, shifts = prob.newton_direction(use, g)
    np.testing.assert_array_equal(shifts, prob.shifts(use)[0])
    H, idx = prob.hessian(use, shifts)
    assert np.all(d[~use] == 0.0)
    np.testing.assert_allclose(d[idx], spsolve((-H).tocsc(), g[idx]), rtol=1e-9,
                               atol=1e-11 * np.abs(d).max())
    assert g[idx] @ d[idx] > 0


def test_newton_jacobian_carries_the_turning_directions():
    """Off symmetry the pair directions between a bubble's contacts turn with the centres,
    and G(θ_ij), D(θ_ij) with them: J = ∂r/∂X against central differences of the residual
    of a small packing under the law (every entry, to 1e-6 of the largest), where leaving
    those terms out is off by far more."""
    import scipy.sparse as sp

    from mwsim.engine.forcefield import ForceField
    from mwsim.engine.newton import _force_map, coupled_jacobian
    from mwsim.scenes.builders import random_packing

    scene = random_packing(12, 0.78, 0.1, seed=5)
    start = relax(scene, "two-body", force_tol=1e-9)
    law = get_law("mw-extended")
    ff = ForceField(start.scene, law)
    x0 = relax(start.scene, law, force_tol=1e-6, method="fire").positions
    ev = ff.evaluate(x0)
    J = law.dense_jacobian(ev, scene.n_bubbles)
    h = 1e-6
    num = np.empty_like(J)
    for j in range(J.shape[1]):
        dx = np.zeros(x0.size)
        dx[j] = h
        rp = ff.evaluate(x0 + dx.reshape(x0.shape))
        rm = ff.evaluate(x0 - dx.reshape(x0.shape))
        loaded = [int(np.count_nonzero(e.forces > 0)) for e in (rp, rm, ev)]
        assert loaded[0] == loaded[1] == loaded[2]           # the same loaded contacts
        num[:, j] = (rp.net.ravel() - rm.net.ravel()) / (2 * h)
    scale = np.abs(num).max()
    np.testing.assert_allclose(J, num, atol=1e-6 * scale)
    fixed = coupled_jacobian(ev, scene.n_bubbles, law.contact_coupling(ev)).toarray()
    assert np.abs(fixed - num).max() > 1e-3 * scale
    assert sp.issparse(law.gap_turning(ev, scene.n_bubbles))
    assert _force_map(ev, scene.n_bubbles).shape[1] == len(ev.contacts)


@pytest.mark.parametrize("scene_kind", ["packing", "self-image"])
def test_restart_is_the_exact_one_dimensional_maximiser(scene_kind):
    """The restart of an unloaded contact moves it to the root of g_c(t) along its own force
    (the other forces fixed), computed from each entry's couplings alone: against a
    root of g_c from full evaluations of every bubble (scipy's brentq), on a packing and on
    a bubble touching its own periodic image (both entries of the contact on one bubble,
    their own coupling included)."""
    import warnings

    from scipy.optimize import brentq

    from mwsim.engine.forcefield import ForceField
    from mwsim.errors import ValidityWarning
    from mwsim.models import mw_extended_inner as inner
    from mwsim.scenes.builders import capillary_train, random_packing

    if scene_kind == "packing":
        scene = relax(random_packing(24, 0.80, 0.1, seed=4), "two-body", force_tol=1e-8,
                      warn=False).scene
    else:
        scene = capillary_train(1, 0.91, period=1.8)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ValidityWarning)
        prob = ForceField(scene, "mw-extended").evaluate(scene.positions).state
    loaded = np.flatnonzero(prob.forces > 0.0)
    if scene_kind == "self-image":
        loaded = [c for c in loaded if prob.entry_bubble[prob.c_ent[c, 1]]
                  == prob.entry_bubble[prob.c_ent[c, 0]]]
        assert loaded, "no self-image contact in the cell"
    for c in loaded[:6]:
        F = prob.forces.copy()
        F[c] = 0.0

        def g_c(t):
            Ft = F.copy()
            Ft[c] = t
            return prob.evaluate(Ft)[1][c]

        assert g_c(0.0) > 0.0                      # unloaded, the contact asks for load
        t = inner._coordinate_max(c, prob.c_ent, prob.entry_bubble, prob.offsets,
                                 prob.entry_contact, prob.radii, prob.hoff, prob.GD, F,
                                 prob.gaps, float(prob.radii.min()))
        hi = 2.0 * prob.forces[c] + 1e-3
        while g_c(hi) > 0.0:
            hi *= 2.0
        ref = brentq(g_c, 0.0, hi, xtol=1e-15, rtol=1e-14)
        assert t == pytest.approx(ref, rel=1e-11)


def test_local_finish_climbs_to_the_newton_solution():
    """The local finish (exact coordinate ascent, gradients kept incrementally) from the
    inner solution with a few forces disturbed: Π* rises with every sweep, and it ends at
    the solution the full Newton solve found (the maximiser is unique), its incremental
    gradient equal to a fresh evaluation's."""
    import warnings

    from mwsim.engine.forcefield import ForceField
    from mwsim.errors import ValidityWarning
    from mwsim.models import mw_extended_inner as inner
    from mwsim.scenes.builders import random_packing

    scene = relax(random_packing(40, 0.80, 0.1, seed=2), "two-body", force_tol=1e-8,
                  warn=False).scene
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ValidityWarning)
        prob = ForceField(scene, "mw-extended").evaluate(scene.positions).state
    solution = prob.forces.copy()
    F = solution.copy()
    loaded = np.flatnonzero(F > 0.0)
    F[loaded[::9]] *= 1.05
    F[loaded[4::9]] *= 0.95
    psi0, g = prob.evaluate(F)
    psi_prev = psi0
    for sweep_target in (1e-6, 1e-9, 1e-13):
        n = inner.local_finish(prob.c_ent, prob.entry_bubble, prob.offsets, prob.entry_contact,
                               prob.radii, prob.hoff, prob.GD, F, prob.gaps, g,
                               float(prob.radii.min()), sweep_target, 100 * prob.m)
        assert n >= 0
        psi, g_fresh = prob.evaluate(F)
        assert psi >= psi_prev - 1e-14 * abs(psi)
        np.testing.assert_allclose(g, g_fresh, atol=1e-12)
        psi_prev, g = psi, g_fresh
    assert psi_prev > psi0
    np.testing.assert_allclose(F, solution, rtol=1e-9, atol=1e-12)
