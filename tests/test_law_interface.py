"""The contact-law interface: a new many-body law plugs in with one file and one registry
entry (tests/toy_law.py), and every method, the schema, its errors and the docs serve it.

References independent of the code under test: axial statics of a vertical train (the film
above bubble n carries (n + 1)(4π/3) Bo whatever the law, docs/appendix-a.md), energy
conservation F_c = −∂U/∂d_c and J = ∂r/∂X by central finite differences.
"""

from __future__ import annotations

import math
import pathlib
import sys
import warnings

import numpy as np
import pytest

import mwsim.models as models
from mwsim.engine.forcefield import ForceField
from mwsim.engine.newton import dense_jacobian
from mwsim.engine.relax import RelaxOptions, relax
from mwsim.errors import InputError
from mwsim.scenes.builders import capillary_train

sys.path.insert(0, str(pathlib.Path(__file__).parent))
from toy_law import ToyVolumeLaw  # noqa: E402

ROOT = pathlib.Path(__file__).parents[1]


@pytest.fixture
def toy():
    """ToyVolumeLaw registered for one test, removed afterwards."""
    models.register(ToyVolumeLaw)
    yield ToyVolumeLaw
    models.LAWS.pop(ToyVolumeLaw.name, None)
    for alias in ToyVolumeLaw.aliases:
        models.MODEL_ALIASES.pop(alias, None)
    models.MODEL_NAMES = tuple(models.LAWS)


def _compressed_packing(n, box_length, seed):
    """n bubbles (radii 0.9–1.1) at uniform random positions in a periodic cube of side
    ``box_length``: overlaps of all sizes, none at the edge of contact (for differences)."""
    from mwsim.engine.state import Scene
    from mwsim.geometry import Box

    rng = np.random.default_rng(seed)
    return Scene(rng.uniform(0, box_length, (n, 3)), rng.uniform(0.9, 1.1, n),
                 box=Box.from_lengths([box_length] * 3))


def _film_forces(res, count):
    """Force (γR0) on the film above bubble n of a vertical train, n = 0 .. count − 1."""
    t = res.contacts
    out = []
    for n in range(count):
        top = [c for c in t.of_bubble(n)
               if (t.wall_name[c] == "cap") or (not t.wall_name[c] and max(t.a[c], t.b[c]) > n
                                                and min(t.a[c], t.b[c]) == n)]
        out.append(float(sum(t.force[c] for c in top)))
    return np.array(out)


@pytest.mark.parametrize("method", ["fire", "lbfgs", "newton"])
def test_toy_law_relaxes_a_vertical_train_to_its_statics(toy, method):
    """Every method through the same call: the film above bubble n carries (n + 1) times
    one bubble's buoyancy (4π/3) Bo, exactly (force balance along the axis)."""
    count, bond = 4, 0.05
    scene = capillary_train(count, 0.99, tilt_deg=90.0, bond=bond)
    res = relax(scene, "toy-volume", method=method, force_tol=1e-10)
    assert res.converged, res.reason
    assert res.model == "toy-volume" and res.law == ToyVolumeLaw()
    unit = 4.0 * math.pi / 3.0 * bond
    np.testing.assert_allclose(_film_forces(res, count), unit * np.arange(1, count + 1),
                               rtol=1e-8)
    # many-body: a bubble's side-wall force grows with its axial load (λ S_b), where a
    # pairwise law (λ = 0) gives every bubble the same side force
    assert np.all(np.diff(_side_forces(res, count)) > 1e-6)
    flat = relax(scene, ToyVolumeLaw(coupling=0.0), method=method, force_tol=1e-10)
    np.testing.assert_allclose(np.diff(_side_forces(flat, count)), 0.0, atol=1e-9)


def _side_forces(res, count):
    """Force (γR0) of wall '+x' on each bubble."""
    t = res.contacts
    names = np.array(t.wall_name, dtype=object)
    return np.array([float(t.force[(t.a == n) & (names == "+x")].sum()) for n in range(count)])


def test_toy_law_is_many_body_and_energy_consistent(toy):
    """F_c = −∂U/∂d_c by finite differences, and one contact's force changes when only
    another contact of the same bubble is loaded harder (the coupling λ)."""
    sc = _compressed_packing(30, 6.0, seed=3)
    law = ToyVolumeLaw(k=1.5, coupling=30.0)
    ff = ForceField(sc, law)
    x0 = sc.positions.copy()
    ev = ff.evaluate(x0)
    # −∂U/∂X = r − F_buoy: the residual is minus the energy gradient (no buoyancy here)
    rng = np.random.default_rng(0)
    for _ in range(3):
        v = rng.normal(size=x0.shape)
        h = 1e-6
        dU = (ff.evaluate(x0 + h * v).energy - ff.evaluate(x0 - h * v).energy) / (2 * h)
        assert -dU == pytest.approx(float(np.sum(ev.net * v)), rel=1e-6, abs=1e-10)
    pair = ToyVolumeLaw(k=1.5, coupling=0.0)
    F_pair = ForceField(sc, pair).evaluate(x0).forces
    assert not np.allclose(ev.forces, F_pair)        # λ couples the contacts


@pytest.mark.parametrize("coupling", [0.0, 30.0])
def test_toy_law_jacobian_is_the_derivative_of_the_residual(toy, coupling):
    """The interface's default Newton linearisation (contact_coupling → J) against
    central finite differences of the residual."""
    sc = _compressed_packing(12, 4.5, seed=1)
    ff = ForceField(sc, ToyVolumeLaw(coupling=coupling))
    x0 = sc.positions.copy()
    J = dense_jacobian(ff.evaluate(x0), sc.n_bubbles)
    h = 1e-7
    num = np.empty_like(J)
    for j in range(J.shape[1]):
        dx = np.zeros(x0.size)
        dx[j] = h
        rp = ff.evaluate(x0 + dx.reshape(x0.shape)).net.ravel()
        rm = ff.evaluate(x0 - dx.reshape(x0.shape)).net.ravel()
        num[:, j] = (rp - rm) / (2 * h)
    np.testing.assert_allclose(J, num, atol=1e-6 * max(1.0, np.abs(num).max()))


def test_law_objects_and_names_are_one_door(toy):
    """relax takes a name with the registry's aliases or a law object; parameters are
    checked against the declaration; RelaxOptions holds every keyword."""
    scene = capillary_train(3, 0.99, tilt_deg=90.0, bond=0.05)
    opts = RelaxOptions(method="lbfgs", force_tol=1e-9)
    by_alias = relax(scene, "toy", opts)
    by_object = relax(scene, models.get_law("toy-volume", coupling=200.0), opts)
    np.testing.assert_array_equal(by_alias.positions, by_object.positions)
    with pytest.raises(InputError, match="coupling = -1.*allowed: a finite number ≥ 0"):
        models.get_law("toy-volume", coupling=-1)
    with pytest.raises(InputError, match="unknown parameter.*z.*takes: k, coupling"):
        ToyVolumeLaw(z=6)
    with pytest.raises(InputError, match="unknown keyword.*forse_tol"):
        relax(scene, "toy", forse_tol=1e-9)
    with pytest.raises(InputError, match="taken by"):
        class Clash(ToyVolumeLaw):
            name = "harmonic"
        models.register(Clash)


def _scenario(extra: str) -> str:
    return ("[scene]\nkind = \"capillary_train\"\n[bubbles]\ncount = 3\n"
            "[capillary]\nconfinement = 0.99\ntilt_deg = 90\n[gravity]\nbond = 0.05\n"
            f"[model]\nname = \"toy-volume\"\n{extra}\n[solver]\nmethod = \"lbfgs\"\n")


def test_schema_errors_and_docs_take_the_parameter_from_the_declaration(toy):
    """The [model] table accepts the toy's own parameter, rejects a bad value naming
    table, key, value and what is allowed, rejects another law's parameter, and the
    generated docs section lists it."""
    from mwsim.runner import run_scenario
    from mwsim.scenes.schema import ScenarioError, loads, model_docs

    sc = loads(_scenario("coupling = 0.25"))
    assert sc.config["model"]["coupling"] == 0.25
    with pytest.raises(ScenarioError, match=r"\[model\] coupling = -2.*≥ 0"):
        loads(_scenario("coupling = -2"))
    with pytest.raises(ScenarioError, match=r"\[model\] z = 6.*only used by name = 'two-body'"):
        loads(_scenario("z = 6"))
    assert "| `coupling` | toy-volume | float |" in model_docs()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        out = run_scenario(sc, trajectory="")
    assert out.result.converged and out.result.law == ToyVolumeLaw(coupling=0.25)


def test_docs_model_section_is_the_generated_one():
    """docs/scenarios.md's [model] table is what the registry declares (regenerate with
    mwsim.scenes.schema.write_model_docs)."""
    from mwsim.scenes.schema import MODEL_DOCS_BEGIN, MODEL_DOCS_END, model_docs

    text = (ROOT / "docs" / "scenarios.md").read_text()
    i, j = text.index(MODEL_DOCS_BEGIN), text.index(MODEL_DOCS_END)
    assert text[i:j + len(MODEL_DOCS_END)] == model_docs()


def test_engine_never_asks_which_law_it_is():
    """No model-name test or Morse-Witten flag in the engine, solvers, preconditioner,
    Newton or validity code: they call the law's methods (a default argument naming the
    default law is allowed)."""
    import re

    tests = [re.compile(p) for p in (
        r"==\s*['\"](morse-witten|mw|two-body|harmonic|hertz)['\"]",
        r"['\"](morse-witten|mw|two-body|harmonic|hertz)['\"]\s*(==|!=|\bin\b)",
        r"\bmodel_is_mw\b", r"\.mw\b", r"\bproblem is None\b", r"canonical_model_name",
        r"isinstance\([^)]*(MorseWittenLaw|PairwiseContactLaw|TwoBodyLaw|HarmonicLaw|HertzLaw)")]
    for path in sorted((ROOT / "mwsim" / "engine").glob("*.py")):
        for number, line in enumerate(path.read_text().splitlines(), 1):
            for t in tests:
                assert not t.search(line), f"{path.name}:{number}: {line.strip()}"


def test_every_keyword_relax_took_still_works():
    """relax's keywords are the fields of RelaxOptions; passing each explicitly (with its
    former default) gives the result of the defaults, bit for bit."""
    import dataclasses

    former = dict(method="fire", force_tol=1e-10, max_steps=100_000, fire=None, observer=None,
                  every=1, log_every=500, neighbours="auto", inner_tol=None,
                  newton_start=1e-3, max_newton=60, warn=True, force_field=None,
                  fire_state=None, frame_observer=None, lbfgs=None, prerelax=None,
                  reorder=None)
    assert set(former) <= {f.name for f in dataclasses.fields(RelaxOptions)}
    scene = capillary_train(3, 0.91, tilt_deg=90.0, bond=0.05)
    plain = relax(scene, "mw")
    explicit = relax(scene, "mw", **former)
    via_options = relax(scene, "mw", RelaxOptions(**former))
    for r in (explicit, via_options):
        np.testing.assert_array_equal(r.positions, plain.positions)
        assert r.iterations == plain.iterations
