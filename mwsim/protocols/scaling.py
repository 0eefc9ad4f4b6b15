r"""Scaling above jamming: the states of one packing at φ_J + Δφ and their excess contacts.

O'Hern, Silbert, Liu and Nagel (PRE 68, 011306 (2003)) measure, for each packing against
its own jamming point φ_J, Π ∝ (φ − φ_J)^(α−1) (α = 2 for harmonic contacts, so
exponent 1) and z − z_iso ∝ (φ − φ_J)^(1/2). The measurement needs:

* the same packing on both sides: :func:`above_jamming` compresses the last jammed state
  of a :func:`mwsim.protocols.targets.jamming` run (the one just above φ_J, after every
  rearrangement of the decompression) to φ_J + Δφ, warm-started state to state; the
  states of the decompression path itself belong to packings that later rearranged,
  each with another φ_J;
* φ_J known far better than the smallest Δφ: an error δ in φ_J bends log Π against
  log Δφ by δ/Δφ, so the jamming bracket must be narrow (``width`` ≪ min Δφ);
* contacts counted between non-rattlers against the isostatic count of the N' non-rattlers
  (:func:`isostatic_coordination`); in a finite packing Δz = z' − z_iso falls below
  z0 Δφ^(1/2) where Π N² ~ 1 (Goodrich, Liu and Nagel, PRL 109, 095704 (2012)), so the
  exponent is fitted as O'Hern et al. do, z' = z_c + z0 Δφ^β with z_c free
  (:func:`coordination_fit`), z_c then lying just below z_iso.

Gas fractions dimensionless, pressures γ/R0.
"""

from __future__ import annotations

import numpy as np

from mwsim.errors import InputError
from mwsim.models import get_law
from mwsim.protocols.quasistatic import protocol_options, walk
from mwsim.protocols.result import ProtocolResult
from mwsim.protocols.targets import JAMMED_PRESSURE


def isostatic_coordination(n_nonrattlers: int, d: int = 3) -> float:
    """z_iso = 2 N_iso / N' with N_iso = d (N' − 1) + 1, the fewest contacts that hold N'
    non-rattlers jammed in a periodic cell: d (N' − 1) degrees of freedom once the d
    global translations are removed, plus one for the pressure (Goodrich, Liu and Nagel,
    PRL 109, 095704 (2012)); z_iso = 2d − 2(d − 1)/N' → 2d as N' → ∞."""
    n = int(n_nonrattlers)
    if n < 1:
        raise InputError(f"isostatic_coordination: n_nonrattlers = {n} must be ≥ 1")
    return 2.0 * (d * (n - 1) + 1) / n


def excess_coordination(state, n_bubbles: int, d: int = 3) -> float:
    """z' − z_iso(N') of a State: ``z_nonrattler`` less the isostatic coordination of its
    N' = (1 − rattler_fraction) ``n_bubbles`` non-rattlers."""
    n = int(round((1.0 - state.rattler_fraction) * n_bubbles))
    return state.z_nonrattler - isostatic_coordination(n, d)


def last_jammed(run: ProtocolResult):
    """The jammed state (Π > JAMMED_PRESSURE) of a jamming run nearest its φ_J."""
    jammed = [s for s in run.states if s.pressure > JAMMED_PRESSURE]
    if run.jamming is None or run.jamming.get("gas_fraction") is None or not jammed:
        raise InputError("above_jamming: the run found no jamming point")
    return min(jammed, key=lambda s: s.gas_fraction)


def above_jamming(run: ProtocolResult, model="harmonic", excess=(1e-4, 1e-3, 1e-2), *,
                  options=None) -> ProtocolResult:
    """The packing of a jamming ``run`` compressed to φ_J + Δφ for each Δφ of ``excess``
    (> 0, in increasing order), from its last jammed state (module docstring); a
    ProtocolResult of kind "compress", one state per Δφ reached."""
    dphi = np.asarray(excess, dtype=np.float64)
    if dphi.size == 0 or np.any(dphi <= 0) or np.any(np.diff(dphi) <= 0):
        raise InputError(f"above_jamming: excess = {list(dphi)} must be > 0 and increasing")
    start = last_jammed(run)
    law = get_law(model).for_scene(start.scene)
    targets = run.jamming["gas_fraction"] + dphi
    return walk(start.scene, law, targets, protocol_options(options), kind="compress",
                previous=start.result)


def coordination_fit(dphi, z) -> tuple[float, float, float]:
    """(z_c, z0, β) of the least-squares fit z = z_c + z0 Δφ^β (O'Hern et al.'s form)
    to the non-rattler coordinations ``z`` at excesses ``dphi`` above φ_J."""
    from scipy.optimize import curve_fit

    x, y = np.asarray(dphi, float), np.asarray(z, float)
    (zc, z0, beta), _ = curve_fit(lambda t, c, a, b: c + a * t ** b, x, y,
                                  p0=(float(y[0]), 7.0, 0.5), maxfev=10_000)
    return float(zc), float(z0), float(beta)


def power_law_exponent(x, y) -> float:
    """The least-squares slope of log y against log x (x, y > 0)."""
    return float(np.polyfit(np.log(np.asarray(x, float)), np.log(np.asarray(y, float)), 1)[0])


#: the exponent of the next order, relative to the leading one, in
#: :func:`leading_exponent`: that of the excess coordination z − z_c ∝ Δφ^(1/2)
NEXT_ORDER = 0.5


def leading_exponent(x, y, next_order: float = NEXT_ORDER) -> tuple[float, float]:
    """(a, c) of the least-squares fit of log y to y = A x^a (1 + c x^b), b = ``next_order``
    (x, y > 0): the exponent of the leading order with the next one fitted beside it.

    Its use is the bulk modulus near jamming, whose leading order is Δφ^0 (O'Hern et al.,
    module docstring) and whose next one is of relative size Δφ^(1/2): K is mostly the
    affine response of the contacts, which grows with their number, z − z_c ∝ Δφ^(1/2).
    Over two decades of Δφ that next order alone bends log K by a slope of ~0.1, which
    :func:`power_law_exponent` would report as the exponent."""
    from scipy.optimize import curve_fit

    lx, ly = np.log(np.asarray(x, float)), np.log(np.asarray(y, float))
    if lx.size < 4:
        raise InputError(f"leading_exponent: {lx.size} points; it fits 3 constants and "
                         f"needs at least 4")
    a0 = float(np.polyfit(lx, ly, 1)[0])          # the plain exponent, the fit's start

    def model(t, log_amplitude, a, c):
        return log_amplitude + a * t + np.log1p(c * np.exp(next_order * t))

    (_, a, c), _ = curve_fit(model, lx, ly, p0=(float(ly[0] - a0 * lx[0]), a0, 0.0),
                             maxfev=10_000)
    return float(a), float(c)
