"""The margin to the loss of definiteness of ∇²Φ_b (Morse-Witten) on every result, and the
message of a scene that has no solution.

References: the equal-force fcc lattice's closed form (mwsim.theory.lattices: x(f) =
s(f) − f ΣG, turning at f_t = Λ exp(4π ΣG − 1), where dx/df = 0), under which the
definiteness margin of each bubble is 1 − f/f_t; and, for an unsymmetric bubble, a
Cholesky test of negative definiteness (mwsim.models.morse_witten.is_negative_definite)
on either side of the predicted edge.
"""

import warnings

import numpy as np
import pytest

import mwsim
from mwsim.engine.validity import (DEFINITE_MARGIN_WARN, definiteness_margin,
                                   edge_of_definiteness)
from mwsim.errors import ModelValidityError, ValidityWarning
from mwsim.models.morse_witten import green_matrix, is_negative_definite
from mwsim.theory import lattices

F_T = lattices.turning_force("fcc")


def _fcc_at_force(f):
    """The 1×1×1 fcc cell whose equal contact force is f (closed form x(f) → φ)."""
    phi = lattices.gas_fraction(lattices.displacement(f, "fcc"), "fcc")
    return mwsim.periodic_lattice("fcc", (1, 1, 1), phi)


def _relax(scene, model="morse-witten"):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = mwsim.relax(scene, model=model)
    return res, [w for w in caught if issubclass(w.category, ValidityWarning)]


def test_closed_form_turning_point_is_the_edge_of_definiteness():
    """For fcc the uniform mode is G's lowest: the turning force is also where ∇²Φ loses
    definiteness, and the scaled-edge formula lands on it from any equal force."""
    assert lattices.validity_limit("fcc") == pytest.approx(F_T, rel=1e-12)
    dx_df = (lattices.displacement(F_T * (1 + 1e-6), "fcc")
             - lattices.displacement(F_T * (1 - 1e-6), "fcc")) / (2e-6 * F_T)
    assert abs(dx_df) < 1e-6
    n = lattices.neighbour_directions("fcc")
    for f in (0.01, 0.3, 0.95 * F_T, 200.0):
        assert definiteness_margin(np.full(12, f), n) == pytest.approx(1 - f / F_T, abs=1e-10)
        assert edge_of_definiteness(np.full(12, f), n) == pytest.approx(F_T, rel=1e-10)


def test_edge_of_an_unsymmetric_bubble_matches_cholesky():
    """Scaling the forces of a bubble to the predicted edge: negative definite just below,
    not just above (an independent Cholesky test)."""
    rng = np.random.default_rng(7)
    n = np.array([[1, 0, 0], [-1, 0.1, 0], [0, 1, 0.2], [0.1, -1, 0], [0, 0, 1], [0.3, 0.2, -1]])
    n = n / np.linalg.norm(n, axis=1)[:, None]
    f = rng.uniform(0.05, 0.4, n.shape[0])
    edge = edge_of_definiteness(f, n)
    tau = edge[0] / f[0]
    assert np.allclose(edge / f, tau)
    Gm = green_matrix(n)
    assert is_negative_definite(f * tau * (1 - 1e-6), Gm)
    assert not is_negative_definite(f * tau * (1 + 1e-6), Gm)
    assert definiteness_margin(f, n) == pytest.approx(1 - 1 / tau, rel=1e-10)


def test_fcc_close_to_the_turning_point_warns_with_the_closed_form_margin():
    res, warned = _relax(_fcc_at_force(0.95 * F_T))
    assert res.contacts.f_a == pytest.approx(0.95 * F_T, rel=1e-6)
    assert res.validity.ok                      # f < 1: the force bound alone says nothing
    margin = res.validity.definite_margin
    assert margin == pytest.approx(0.05, abs=1e-5)          # 1 − f/f_t
    assert margin < DEFINITE_MARGIN_WARN
    msg = [str(w.message) for w in warned if "definiteness" in str(w.message)]
    assert msg and f"bubble {res.validity.definite_bubble}" in msg[0]
    assert "contacts (" in msg[0] and "margin 0.05" in msg[0]
    d = res.validity.to_dict()
    assert {"max_force", "contacts_above_1", "bound", "margin"} <= d.keys()
    assert d["definiteness_margin"] == pytest.approx(0.05, abs=1e-5)
    assert len(d["definiteness_contacts"]) == 12


def test_fcc_at_small_force_does_not_warn():
    res, warned = _relax(_fcc_at_force(0.1))
    assert warned == []
    assert res.validity.definite_margin == pytest.approx(1 - 0.1 / F_T, abs=1e-5)
    assert not res.validity.near_loss_of_definiteness


def test_pairwise_law_has_no_definiteness_margin():
    res, _ = _relax(mwsim.periodic_lattice("fcc", (1, 1, 1), 0.8), model="harmonic")
    d = res.validity.to_dict()
    assert d["definiteness_margin"] is None and d["definiteness_bubble"] is None


def test_fcc_past_the_turning_point_reports_the_last_solvable_forces():
    """φ = 0.85 > φ(f_t) ≈ 0.849: no solution; the message gives f at the edge (= f_t by
    the closed form), not the runaway iterate's f ≈ 225."""
    assert lattices.gas_fraction(lattices.displacement(F_T, "fcc"), "fcc") < 0.85
    with pytest.raises(ModelValidityError) as info:
        mwsim.relax(mwsim.periodic_lattice("fcc", (1, 1, 1), 0.85), model="morse-witten")
    err = info.value
    assert err.bubble is not None and len(err.contacts) == 12
    assert np.asarray(err.last_solvable) == pytest.approx(F_T, rel=1e-8)
    text = str(err)
    assert "no solution" in text and f"{F_T:.4f}" in text and "225" not in text
    shown = [float(v) for v in text.split("f = [")[1].split("]")[0].split()]
    assert max(shown) <= round(F_T, 4) + 1e-12


def test_run_json_carries_the_definiteness_margin():
    """`mwsim run --json`'s `validity` keeps its keys and adds the margin (1 − f/f_t)."""
    import pathlib

    from mwsim.runner import outcome_json, run_scenario
    from mwsim.scenes.scenario import apply_overrides

    path = pathlib.Path(__file__).parents[1] / "scenarios" / "fcc_crystal.toml"
    phi = lattices.gas_fraction(lattices.displacement(0.95 * F_T, "fcc"), "fcc")
    sc = apply_overrides(path.read_text(), {"lattice.gas_fraction": phi,
                                            "lattice.cells": [1, 1, 1]}, str(path),
                         str(path.parent))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        out = run_scenario(sc, trajectory="")
    v = outcome_json(out)["validity"]
    assert {"max_force", "contacts_above_1", "bound", "margin"} <= v.keys()
    assert v["definiteness_margin"] == pytest.approx(0.05, abs=1e-5)
    assert 0 <= v["definiteness_bubble"] < 4 and len(v["definiteness_contacts"]) == 12
