"""Quasi-static compression and decompression (mwsim.protocols) against closed forms.

* fcc crystal: every state equals the equal-force lattice law of mwsim.theory.lattices
  (x(f) = s(f) − f ΣG, Π = (n/a³) z F d/6), and the protocol stops where that law turns
  back (φ_t ≈ 0.849, f_t ≈ 0.561; docs/morse-witten.md "Crystals").
* Square monolayer between plates: every state equals the cuboid-cell law of
  docs/morse-witten.md ("Closed forms for one bubble"), x_k = (f_k/4π) ln(f_k/8π) +
  Σ_{l≠k} f_l/4π with f_1 = f_2 the lateral and f_3 the plate force, solved here by
  scipy without the engine.
"""

import math

import numpy as np
import pytest
from scipy.optimize import fsolve

from mwsim.engine.state import Scene
from mwsim.errors import InputError
from mwsim.geometry import Box
from mwsim.protocols import STATE_KEYS, compress, decompress
from mwsim.protocols.quasistatic import gas_fraction_steps
from mwsim.protocols.state import rattlers
from mwsim.scenes.builders import periodic_lattice, plates_lattice
from mwsim.theory import lattices as lat

TOL = 1e-6


def fcc_closed_form(phi):
    """(f, Π) of the fcc equal-force law at gas fraction φ (R = 1)."""
    x = lat.x_from_gas_fraction(phi, "fcc")
    f = lat.force(x, "fcc")
    return f, lat.pressure(f, x, "fcc")


@pytest.fixture(scope="module")
def fcc_run():
    scene = periodic_lattice("fcc", (1, 1, 1), 0.75)
    return compress(scene, "morse-witten", gas_fraction=(0.75, 0.86), step=0.005)


def test_fcc_compression_follows_lattice_law(fcc_run):
    assert len(fcc_run.states) == 20
    for s in fcc_run.states:
        f, pressure = fcc_closed_form(s.gas_fraction)
        assert s.converged
        assert s.max_force == pytest.approx(f, abs=TOL)
        assert s.pressure == pytest.approx(pressure, abs=TOL)
        # cubic symmetry: isotropic stress, Π = −tr σ/3
        np.testing.assert_allclose(s.stress, -pressure * np.eye(3), atol=TOL)
        assert s.z == 12 and s.z_nonrattler == 12 and s.rattler_fraction == 0
        assert s.validity["margin"] == pytest.approx(1.0 - f, abs=TOL)
        assert set(s.to_dict()) == set(STATE_KEYS)


def test_fcc_compression_stops_at_turning_point(fcc_run):
    phi_t = lat.gas_fraction(lat.displacement(lat.turning_force("fcc"), "fcc"), "fcc")
    assert phi_t == pytest.approx(0.849, abs=5e-4)
    stop = fcc_run.stopped
    assert stop.reason == "no_solution"
    last = fcc_run.states[-1].gas_fraction
    assert last < phi_t < stop.gas_fraction == pytest.approx(last + 0.005)
    assert fcc_run.states[-1].max_force < lat.turning_force("fcc") == pytest.approx(0.561,
                                                                                    abs=1e-3)
    assert stop.bubble is not None and len(stop.contacts) == 12
    assert stop.margin == pytest.approx(fcc_run.states[-1].validity["margin"])
    assert "no solution at gas fraction 0.85" in stop.message
    assert "last state at gas fraction 0.845" in stop.message


def test_fcc_decompression_follows_lattice_law():
    scene = periodic_lattice("fcc", (1, 1, 1), 0.84)
    run = decompress(scene, "morse-witten", gas_fraction=(0.84, 0.78), step=0.02)
    assert [round(s.gas_fraction, 12) for s in run.states] == [0.84, 0.82, 0.8, 0.78]
    assert run.stopped.reason == "end"
    for s in run.states:
        f, pressure = fcc_closed_form(s.gas_fraction)
        assert s.max_force == pytest.approx(f, abs=TOL)
        assert s.pressure == pytest.approx(pressure, abs=TOL)


def cuboid_forces(x_lateral, x_plate):
    """(f_L, f_P) of the cuboid-cell law with equal lateral pairs (docs/morse-witten.md)."""
    def eqs(v):
        fl, fp = np.exp(v)
        return [fl / (4 * math.pi) * math.log(fl / (8 * math.pi)) + (fl + fp) / (4 * math.pi)
                - x_lateral,
                fp / (4 * math.pi) * math.log(fp / (8 * math.pi)) + 2 * fl / (4 * math.pi)
                - x_plate]
    v, info, ok, _ = fsolve(eqs, [math.log(0.1), math.log(0.3)], full_output=True, xtol=1e-12)
    assert ok == 1 and max(abs(e) for e in eqs(v)) < 1e-14
    return np.exp(v)


def test_square_monolayer_follows_cuboid_law():
    gap = 1.8
    scene = plates_lattice((2, 2), math.sqrt(math.pi / 0.82), gap)
    run = compress(scene, "morse-witten", gas_fraction=(0.82, 0.88), step=0.02)
    assert run.stopped.reason == "end" and len(run.states) == 4
    for s in run.states:
        a = math.sqrt(math.pi / s.gas_fraction)          # φ₂ = πR²/a²
        fl, fp = cuboid_forces(a / 2 - 1, gap / 2 - 1)
        # in-plane virial F_L/(a h); the plates' load F_P/a²; 3D φ = (4π/3)/(a² h)
        assert s.pressure == pytest.approx(fl / (a * gap), abs=TOL)
        assert s.plate_pressure == pytest.approx(fp / a ** 2, abs=TOL)
        assert s.max_force == pytest.approx(max(fl, fp), abs=TOL)
        assert s.gas_fraction_3d == pytest.approx(4 * math.pi / 3 / (a * a * gap), rel=1e-12)
        assert s.z == 4 and s.z_nonrattler == 4          # in-plane contacts only, d = 2
        assert "plate_pressure" in s.to_dict()


@pytest.mark.parametrize("kind, fractions, step, words", [
    ("compress", (0.7, 0.8), 0.0, "step = 0.0 must be > 0"),
    ("compress", (0.7, 0.8), -0.01, "step = -0.01 must be > 0"),
    ("compress", (0.7, 1.2), 0.01, "stop = 1.2 must lie in (0, 1)"),
    ("compress", (0.8, 0.7), 0.01, "the stop must be above the start"),
    ("decompress", (0.7, 0.8), 0.01, "the stop must be below the start"),
])
def test_bad_steps_are_refused(kind, fractions, step, words):
    with pytest.raises(InputError, match=words.replace("(", r"\(").replace(")", r"\)")):
        gas_fraction_steps(kind, fractions, step)


def test_steps_end_at_stop():
    np.testing.assert_allclose(gas_fraction_steps("compress", (0.7, 0.725), 0.01),
                               [0.7, 0.71, 0.72, 0.725])


def test_protocol_needs_a_periodic_box():
    scene = Scene(np.zeros((1, 3)), 1.0, box=Box.open())
    with pytest.raises(InputError, match="needs a periodic box"):
        compress(scene, "harmonic", gas_fraction=(0.7, 0.8), step=0.01)


class _Table:
    def __init__(self, pairs, force):
        self.a = np.array([p[0] for p in pairs])
        self.b = np.array([p[1] for p in pairs])
        self.force = np.asarray(force, float)


def test_rattlers_removed_iteratively():
    # bubbles 0–3 a tetrahedron (3 contacts each, d + 1 = 4 not reached in 3D: all
    # rattlers); in 2D (d + 1 = 3) they hold, bubble 4 (one contact) and bubble 5 (held by
    # 4 and by a contact below the threshold) do not
    pairs = [(0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3), (3, 4), (4, 5), (2, 5)]
    force = [1, 1, 1, 1, 1, 1, 1, 1, 1e-12]
    assert rattlers(_Table(pairs, force), 6, 1e-9, 4).all()
    np.testing.assert_array_equal(rattlers(_Table(pairs, force), 6, 1e-9, 3),
                                  [False] * 4 + [True, True])
