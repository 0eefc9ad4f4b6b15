"""The margin to the loss of definiteness under the extended Morse-Witten law, and the
message of a scene past it.

References: between two plates (θ = π) the 2×2 Hessian of a bubble with equal forces has
λ_max = ∂x₁/∂f₁ + |∂x₁/∂f₂|, here by central differences of the law's displacements
x = ∇Φ (docs/mw-extended.md, "The law"), its zero found by brentq: the edge f_e, and x(f)
turns there (the symmetric mode is the one that softens); for an unsymmetric bubble, the
one-bubble test of negative definiteness (mwsim.models.mw_extended.is_negative_definite)
on either side of the predicted edge.
"""

import warnings

import numpy as np
import pytest
from scipy.optimize import brentq

from mwsim.engine.relax import relax
from mwsim.engine.validity import DEFINITE_MARGIN_WARN
from mwsim.errors import ModelValidityError, ValidityWarning
from mwsim.models import mw_extended as ext
from mwsim.scenes.builders import single_bubble

PLATES = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, -1.0]])


def _plates_lambda_max(f, h=1e-6):
    """λ_max of the plates' 2×2 ∇²Φ at equal forces f, by central differences of x."""
    def x1(f1, f2):
        return float(ext.displacements(PLATES, [f1, f2])[0])
    a = (x1(f + h, f) - x1(f - h, f)) / (2 * h)
    b = (x1(f, f + h) - x1(f, f - h)) / (2 * h)
    return a + abs(b)


F_EDGE = brentq(_plates_lambda_max, 2.0, 5.0, xtol=1e-12)


def _plates_x(f):
    return float(ext.displacements(PLATES, [f, f])[0])


def test_plates_edge_is_the_zero_of_the_two_by_two_eigenvalue():
    assert 3.0 < F_EDGE < 4.0                       # docs/mw-extended.md: f ≈ 3.4
    for f in (0.05, 0.5, 2.0, 3.3):
        edge = ext.edge_forces(np.full(2, f), PLATES)
        assert edge == pytest.approx(F_EDGE, rel=1e-7)
        margin = ext.definiteness_margins(np.full((1, 2), f), PLATES[None])[0]
        assert margin == pytest.approx(1 - f / F_EDGE, abs=1e-7)
    # the symmetric mode softens: x(f) turns at the edge
    dx = (_plates_x(F_EDGE * (1 + 1e-5)) - _plates_x(F_EDGE * (1 - 1e-5))) / (2e-5 * F_EDGE)
    assert abs(dx) < 1e-6


def test_edge_of_an_unsymmetric_bubble_matches_the_one_bubble_test():
    rng = np.random.default_rng(11)
    n = np.array([[1, 0, 0], [-1, 0.1, 0], [0, 1, 0.2], [0.1, -1, 0], [0, 0, 1], [0.3, 0.2, -1]])
    n = n / np.linalg.norm(n, axis=1)[:, None]
    f = rng.uniform(0.1, 0.6, n.shape[0])
    edge = ext.edge_forces(f, n)
    tau = edge[0] / f[0]
    assert np.allclose(edge / f, tau) and 1.5 < tau < 20
    assert ext.is_negative_definite(n, f * tau * (1 - 1e-7))
    assert not ext.is_negative_definite(n, f * tau * (1 + 1e-7))
    assert ext.definiteness_margins(f[None], n[None])[0] == pytest.approx(1 - 1 / tau, rel=1e-9)


def _relax_plates(f, method="lbfgs"):
    """A bubble between plates at the gap the law gives for equal forces f."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = relax(single_bubble("plates", (3, 3, 1 + _plates_x(f))), "mw-extended",
                    method=method)
    return res, [str(w.message) for w in caught if issubclass(w.category, ValidityWarning)]


def test_plates_close_to_the_edge_warn_with_the_margin():
    res, warned = _relax_plates(0.97 * F_EDGE)
    assert res.converged and res.contacts.force == pytest.approx(0.97 * F_EDGE, rel=1e-6)
    v = res.validity.to_dict()
    assert v["definiteness_margin"] == pytest.approx(0.03, abs=1e-6)        # 1 − f/f_e
    assert v["definiteness_bubble"] == 0 and sorted(v["definiteness_contacts"]) == [0, 1]
    assert res.validity.definite_margin < DEFINITE_MARGIN_WARN
    msg = [w for w in warned if "definiteness" in w]
    assert msg and "bubble 0" in msg[0] and "extended Morse-Witten law" in msg[0]


def test_plates_in_the_law_range_do_not_warn_of_definiteness():
    res, warned = _relax_plates(0.5)
    assert res.validity.definite_margin == pytest.approx(1 - 0.5 / F_EDGE, abs=1e-6)
    assert not [w for w in warned if "definiteness" in w]


@pytest.mark.parametrize("method", ["lbfgs", "newton"])
def test_plates_past_the_edge_report_the_last_solvable_forces(method):
    """A gap narrower than the turning point's: no solution, and the message gives the
    forces at the edge, not the iterate's."""
    with pytest.raises(ModelValidityError) as info:
        _relax_plates_gap(_plates_x(F_EDGE) - 0.01, method)
    err = info.value
    assert err.bubble == 0 and sorted(err.contacts) == [0, 1]
    assert np.asarray(err.last_solvable) == pytest.approx(F_EDGE, rel=1e-7)
    assert f"{F_EDGE:.4f}" in str(err) and "extended Morse-Witten" in str(err)


def _relax_plates_gap(x, method):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ValidityWarning)
        return relax(single_bubble("plates", (3, 3, 1 + x)), "mw-extended", method=method)
