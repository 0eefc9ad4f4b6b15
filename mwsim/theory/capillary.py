r"""Bubble train in a square capillary, Bo → 0: the closed forms of paper section 2.2.

Equation labels are those of Ginot et al., "Juggling bubbles in square capillaries"; the
derivation is in docs/theory.md.

Units and names
---------------
* ``confinement`` c = W_C/2R0 (capillary side over bubble diameter); x_C = c − 1 (eq. XC).
* ``f_B`` bubble–bubble force, ``f_C`` bubble–wall force, both in units of γR0.
* lengths named ``..._over_2R0`` are in units of 2R0; x_B = L_B/2R0 − 1 (eq. XB).
* Bond number Bo = Δρ g R0²/γ; tilt β in degrees (β = 0 horizontal, 90 vertical).

Closed form (each bubble: 4 wall contacts f_C, 2 neighbour contacts f_B)::

    x_B = (f_B/4π) ln(f_B/8π) + f_C/(2π)                        (eq. XBF2)
    x_C = (f_C/4π) ln(e f_C/8π) + f_B/(4π)                      (eq. XCf2)
    f_C = a / W₋₁(a e/8π),   a = 4π x_C − f_B                     (eq. XCf3)
    L_B/2R0 = 1 + x_B                                            (eq. XBF4)

Domain: the walls carry no force while a ≥ 0 (f_C = 0: the lateral free surface does
not reach the walls); W₋₁ is real for a e/8π ≥ −1/e, i.e. f_B ≤ 4π x_C + 8π/e².
Before that end, the six-contact ∇²Φ stops being negative definite at f_B*
(:func:`validity_limit`), which is also where L_B(f_B) turns back: f_B* ≈ 1.331 for
c = 0.91 and ≈ 0.664 for c = 0.83 (1.499 for 0.93). Points past f_B* are outside
the model: :func:`validity` says so, :func:`axial_length` warns.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np

from mwsim.errors import InputError, ModelValidityError, ValidityWarning

PI = math.pi
E = math.e
#: Green's function at right angles and opposite, G(π/2) = −1/8π (eq. Gpi2).
G_HALF_PI = -1.0 / (8.0 * PI)
#: G(π) = 5/24π (eq. Gpi).
G_PI = 5.0 / (24.0 * PI)
#: Λ = 8π e^(−5/6) (Appendix A): s(f) = (f/4π) ln(f/Λ).
from mwsim.models.morse_witten import LAMBDA  # noqa: E402  (8π e^(−5/6), the MW core's)
#: Largest wall force on the W₋₁ branch: f_C = 8π/e² where a e/8π = −1/e.
F_C_BRANCH = 8.0 * PI / E**2
#: Smallest confinement with a real isolated-bubble solution: 1 − 2/e² ≈ 0.7293.
CONFINEMENT_MIN = 1.0 - 2.0 / E**2
#: Nominal validity bound of the MW law on any force (paper: f < 1).
F_VALID = 1.0
#: Why no Morse-Witten capillary solution exists below CONFINEMENT_MIN (for messages).
BELOW_CONFINEMENT_MIN = (
    f"below a confinement W_C/2R0 = 1 − 2/e² ≈ {CONFINEMENT_MIN:.4f} the Morse-Witten "
    f"isolated-bubble solution does not exist: W₋₁(x_C e/2) in eq. aspectratio needs x_C e/2 ≥ −1/e, and "
    f"eq. XCf3 then has no real wall force for any f_B ≥ 0 (a real bubble still fits, by "
    f"elongating beyond the model's small deformations)")
#: Coefficients of the paper's cubic fit λ(c) (eq. IsolatedBubbles), highest power first.
ASPECT_FIT_COEFFS = (-19.6, 60.0, -62.6, 23.2)
#: Confinement range over which we accept the cubic fit without a warning. The paper
#: gives no range; on [0.80, 1.0] the fit is within 1.1 % of eq. aspectratio (see docs).
ASPECT_FIT_RANGE = (0.80, 1.0)

_BRANCH_SERIES = (-1.0, 1.0, -1.0 / 3.0, 11.0 / 72.0, -43.0 / 540.0, 769.0 / 17280.0,
                  -221.0 / 8505.0, 680863.0 / 43545600.0)


# ---------------------------------------------------------------------------
# input checks
# ---------------------------------------------------------------------------

def _as_float_array(value, name: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be a number or an array of numbers, got {value!r}") from None
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{name} must be finite, got {value!r}")
    return arr


def check_confinement(confinement) -> np.ndarray:
    """``confinement`` = W_C/2R0 as a float array; InputError unless every value is > 0."""
    c = _as_float_array(confinement, "confinement")
    if np.any(c <= 0.0):
        raise InputError(f"confinement W_C/2R0 must be > 0, got {confinement!r}")
    return c


def check_forces(f, name: str = "f_B") -> np.ndarray:
    """Forces as a float array; InputError unless every value is finite and ≥ 0."""
    arr = _as_float_array(f, name)
    if np.any(arr < 0.0):
        raise InputError(f"{name} must be ≥ 0 (forces in units of γR0), got {f!r}")
    return arr


def _out(arr):
    """0-d arrays come back as Python floats."""
    return float(arr) if np.ndim(arr) == 0 else arr


# ---------------------------------------------------------------------------
# Lambert W₋₁ on [−1/e, 0), from q = 1 + e z (accurate at the branch point)
# ---------------------------------------------------------------------------

def lambert_wm1(z, q=None):
    """W₋₁(z) for real z ∈ [−1/e, 0): the lower real branch, W ≤ −1 (W₋₁(0⁻) = −∞).

    ``q`` = 1 + e z may be given as well, formed by the caller without cancellation.
    Near z = −1/e scipy's ``lambertw`` loses digits (at exactly −1/e it returns NaN),
    so: for q < 1e-4 the branch-point series W = −1 + p − p²/3 +
    11p³/72 − …, p = −√(2q) (Corless et al. 1996, 8 terms); for |z| < 1e-280 the
    asymptotic series ln(−z) − ln(−ln(−z)) + … polished by Newton on
    w + ln(−w) = ln(−z); elsewhere scipy's ``lambertw(z, k=-1)`` (real part, after
    checking that the imaginary part vanishes) with one Halley step. For q < 0.25 the
    result is then polished by Newton on log1p(t) − t = log1p(−q), t = −1 − W, which
    stays well conditioned at the branch point: W to a few ulps everywhere. Values
    outside [−1/e, 0] (q < 0) are outside the real domain: the caller rejects them.
    """

    z = np.asarray(z, dtype=np.float64)
    q = 1.0 + E * z if q is None else np.asarray(q, dtype=np.float64)
    z, q = np.broadcast_arrays(z, q)
    w = np.empty(z.shape)
    near = q < 1e-4
    if np.any(near):
        p = -np.sqrt(2.0 * np.maximum(q[near], 0.0))
        acc = np.zeros_like(p)
        for c in reversed(_BRANCH_SERIES):
            acc = acc * p + c
        w[near] = acc
    zero = ~near & (z >= 0.0)
    w[zero] = -np.inf
    tiny = ~near & ~zero & (z > -1e-280)
    if np.any(tiny):
        L1 = np.log(-z[tiny])
        L2 = np.log(-L1)
        wt = L1 - L2 + L2 / L1 + L2 * (L2 - 2.0) / (2.0 * L1 * L1)
        for _ in range(3):              # Newton on w + ln(−w) = ln(−z) (no underflow)
            wt = wt - (wt + np.log(-wt) - L1) / (1.0 + 1.0 / wt)
        w[tiny] = wt
    mid = ~near & ~zero & ~tiny
    if np.any(mid):
        _fill_scipy(w, z, mid)
    # near the branch point the z-form is ill conditioned: polish t = −1 − W by Newton on
    # log1p(t) − t = log1p(−q), accurate to round-off in t
    close = q < 0.25
    if np.any(close):
        t = -1.0 - w[close]
        rhs = np.log1p(-np.maximum(q[close], 0.0))
        for _ in range(2):
            dh = -t / (1.0 + t)
            with np.errstate(divide="ignore", invalid="ignore"):
                step = np.where(t > 0.0, (_log1p_minus_t(t) - rhs) / dh, 0.0)
            t = t - step
        w[close] = -1.0 - np.maximum(t, 0.0)
    return w


def _log1p_minus_t(t):
    """log1p(t) − t without cancellation for small t (series below 0.1)."""
    t = np.asarray(t, dtype=np.float64)
    out = np.log1p(t) - t
    small = np.abs(t) < 0.1
    if np.any(small):
        ts = t[small]
        acc = np.zeros_like(ts)
        for k in range(40, 1, -1):
            acc = acc * ts + (-1.0) ** (k + 1) / k
        out[small] = acc * ts * ts
    return out


def _fill_scipy(w, z, mid):
    """W₋₁ from scipy on the mask ``mid`` (real part after a check), Halley-polished."""
    from scipy.special import lambertw
    zm = z[mid]
    wc = lambertw(zm, k=-1)
    if np.any(np.abs(wc.imag) > 1e-12 * np.abs(wc.real)) or not np.all(np.isfinite(wc.real)):
        raise ModelValidityError("Lambert W₋₁ gave no real value inside its real domain")
    wr = wc.real
    ew = np.exp(wr)
    fw = wr * ew - zm
    wp1 = wr + 1.0
    step = fw / (ew * wp1 - (wr + 2.0) * fw / (2.0 * wp1))   # Halley; |wp1| > 0.01 here
    w[mid] = wr - step


# ---------------------------------------------------------------------------
# the closed form, eqs. XCf3, XBF2–XBF4, aspectratio
# ---------------------------------------------------------------------------

def _wall_force_unchecked(f_B, x_C):
    """(f_C, in_domain) of eq. XCf3 for arrays f_B ≥ 0, x_C = c − 1; f_C = 0 off-domain."""
    a = 4.0 * PI * x_C - f_B
    z = a * E / (8.0 * PI)
    # q = 1 + e z = 1 + e² a/8π, formed directly so the branch point is exact
    q = 1.0 + a * E * E / (8.0 * PI)
    q = np.where((q < 0.0) & (q > -1e-14), 0.0, q)       # rounding at exactly −1/e
    in_domain = q >= 0.0
    loaded = in_domain & (a < 0.0)
    f_C = np.zeros(np.broadcast(f_B, x_C).shape)
    if np.any(loaded):
        a_l = np.broadcast_to(a, f_C.shape)[loaded]
        z_l = np.broadcast_to(z, f_C.shape)[loaded]
        q_l = np.broadcast_to(q, f_C.shape)[loaded]
        f_C[loaded] = a_l / lambert_wm1(z_l, q_l)
    return f_C, np.broadcast_to(in_domain, f_C.shape)


def max_force_real(confinement):
    """Largest f_B (γR0) for which W₋₁ in eq. XCf3 is real: 4π x_C + 8π/e² (may be < 0)."""
    c = check_confinement(confinement)
    return _out(4.0 * PI * (c - 1.0) + F_C_BRANCH)


def _raise_out_of_domain(f_B, c, in_domain):
    bad = np.flatnonzero(~np.broadcast_to(in_domain, np.broadcast(f_B, c).shape).ravel())
    fb = float(np.broadcast_to(f_B, in_domain.shape).ravel()[bad[0]])
    cc = float(np.broadcast_to(c, in_domain.shape).ravel()[bad[0]])
    fmax = 4.0 * PI * (cc - 1.0) + F_C_BRANCH
    if fmax < 0:
        why = f"W_C/2R0 = {cc:g}: {BELOW_CONFINEMENT_MIN}"
    else:
        why = f"at W_C/2R0 = {cc:g} it has one only for f_B ≤ 4π x_C + 8π/e² = {fmax:.6g}"
    raise ModelValidityError(
        f"f_B = {fb:g}: the argument of W₋₁ in eq. XCf3 is below −1/e, so the Morse-Witten "
        f"capillary model has no real wall force there; {why} ({bad.size} point(s))")


def wall_force(f_B, confinement):
    r"""Wall force f_C (γR0) from f_B (γR0) and W_C/2R0, eq. XCf3::

        f_C = (4π x_C − f_B) / W₋₁((4π x_C − f_B) e / 8π),   x_C = W_C/2R0 − 1.

    W₋₁ is the lower real branch of Lambert W (scipy.special.lambertw, k=−1, real part
    after checking the argument lies in [−1/e, 0); branch point handled by its series).
    The walls unload, f_C = 0, while 4π x_C ≥ f_B. Continuous at f_B → 0 and at the
    argument −1/e (f_C = 8π/e² there). Raises ModelValidityError past the real domain
    of W₋₁ (f_B > 4π x_C + 8π/e²). Arrays broadcast.
    """
    fb = check_forces(f_B, "f_B")
    c = check_confinement(confinement)
    f_C, ok = _wall_force_unchecked(fb, c - 1.0)
    if not np.all(ok):
        _raise_out_of_domain(fb, c, ok)
    return _out(f_C)


def _self_two_plates(f):
    """(f/4π) ln(f/8π), zero at f = 0 (the first term of eq. XBF2)."""
    from scipy.special import xlogy
    return xlogy(f, f / (8.0 * PI)) / (4.0 * PI)


def _axial_length_unchecked(f_B, c):
    f_C, ok = _wall_force_unchecked(f_B, c - 1.0)
    return 1.0 + _self_two_plates(f_B) + f_C / (2.0 * PI), f_C, ok


def axial_length(f_B, confinement, *, warn: bool = True):
    r"""L_B/2R0 of a bubble in a periodic train, Bo → 0, eq. XBF4 (from eqs. XBF2–XBF3)::

        L_B/2R0 = 1 + (f_B/4π) ln(f_B/8π) + f_C/(2π),   f_C from eq. XCf3.

    ``f_B`` in γR0 (≥ 0), ``confinement`` = W_C/2R0. Raises ModelValidityError past the
    real domain of W₋₁; warns (ValidityWarning) where a force exceeds 1 or where the
    six-contact ∇²Φ is not negative definite (past :func:`validity_limit`: L_B(f_B) has
    turned back, the model has no stable solution there).
    """
    fb = check_forces(f_B, "f_B")
    c = check_confinement(confinement)
    L, f_C, ok = _axial_length_unchecked(fb, c)
    if not np.all(ok):
        _raise_out_of_domain(fb, c, ok)
    if warn:
        _warn_validity(fb, f_C, c)
    return _out(L)


def _warn_validity(fb, f_C, c):
    fmax = np.maximum(np.broadcast_to(fb, f_C.shape), f_C)
    if np.any(fmax > F_VALID):
        warnings.warn(f"capillary closed form: a contact force reaches {fmax.max():.4g} > "
                      f"{F_VALID} (Morse-Witten validity f < 1; {int((fmax > F_VALID).sum())} "
                      f"point(s))", ValidityWarning, stacklevel=3)
    definite = _negative_definite_many(np.broadcast_to(fb, f_C.shape), f_C)
    if not np.all(definite):
        warnings.warn(f"capillary closed form: ∇²Φ of the six-contact bubble is not negative "
                      f"definite at {int((~definite).sum())} point(s) (f_B past the validity "
                      f"limit f_B*, see capillary.validity_limit): no stable solution there",
                      ValidityWarning, stacklevel=3)


def isolated_length(confinement):
    r"""L_B/2R0 of an isolated bubble (no neighbours, f_B = 0), eq. aspectratio::

        L_B/2R0 = 1 + 2 x_C / W₋₁(x_C e/2),   x_C = W_C/2R0 − 1

    (eq. deformatop: x_B = 2x_C/W₋₁(x_C e/2)). For W_C/2R0 ≥ 1 the bubble does not touch
    the walls and stays a sphere (1). ModelValidityError below W_C/2R0 = 1 − 2/e².
    """
    c = check_confinement(confinement)
    x_C = c - 1.0
    q = 1.0 + x_C * E * E / 2.0
    q = np.where((q < 0.0) & (q > -1e-14), 0.0, q)
    if np.any(q < 0.0):
        raise ModelValidityError(BELOW_CONFINEMENT_MIN)
    out = np.ones(np.shape(c))
    touching = x_C < 0.0
    if np.any(touching):
        out[touching] = 1.0 + 2.0 * x_C[touching] / lambert_wm1(x_C[touching] * E / 2.0,
                                                                 q[touching])
    return _out(out)


def aspect_ratio_exact(confinement):
    """λ = L_B/W_C of an isolated bubble from eq. aspectratio: isolated_length / c."""
    c = check_confinement(confinement)
    return _out(np.asarray(isolated_length(c)) / c)


def aspect_ratio_fit(confinement, *, warn: bool = True):
    r"""λ = L_B/W_C of an isolated bubble by the paper's cubic fit, eq. IsolatedBubbles::

        λ ≈ −19.6 c³ + 60 c² − 62.6 c + 23.2,   c = W_C/2R0.

    The paper fits it to eq. aspectratio and Surface Evolver over its investigated range
    without stating the range; we warn outside ``ASPECT_FIT_RANGE`` (0.80–1.0), where it
    lies within 1.1 % of eq. aspectratio (3.4 % at 0.75).
    """
    c = check_confinement(confinement)
    lo, hi = ASPECT_FIT_RANGE
    if warn and np.any((c < lo - 1e-12) | (c > hi + 1e-12)):
        warnings.warn(f"aspect_ratio_fit: W_C/2R0 outside the cubic fit's range {lo}–{hi}",
                      ValidityWarning, stacklevel=2)
    return _out(np.polyval(ASPECT_FIT_COEFFS, c))


# ---------------------------------------------------------------------------
# inverse: f_B from L_B
# ---------------------------------------------------------------------------

def _negative_definite_many(f_B, f_C):
    """∇²Φ negative definite for the six-contact bubble (4 walls f_C, 2 neighbours f_B)."""
    from mwsim.models.morse_witten import green_matrix, is_negative_definite
    Gm = green_matrix(SIX_DIRECTIONS)
    fb = np.ravel(f_B)
    fc = np.ravel(f_C)
    out = np.empty(fb.shape[0], dtype=bool)
    for k in range(fb.shape[0]):
        f = np.array([fc[k], fc[k], fc[k], fc[k], fb[k], fb[k]])
        out[k] = bool(is_negative_definite(f, Gm))
    return out.reshape(np.shape(f_B))


#: Contact directions of one bubble in the train: walls ±x, ±y, neighbours ±z (axis).
SIX_DIRECTIONS = np.array([[1.0, 0, 0], [-1.0, 0, 0], [0, 1.0, 0], [0, -1.0, 0],
                           [0, 0, 1.0], [0, 0, -1.0]])


def validity(f_B, confinement):
    """Whether the six-contact bubble's ∇²Φ is negative definite (bool, broadcast).

    Uses mwsim.models.morse_witten.is_negative_definite with the Green's matrix of the
    directions ±x, ±y (walls, force f_C of eq. XCf3) and ±z (neighbours, f_B). False
    also where W₋₁ has no real value (no solution at all). Forces above 1 are not
    judged here (see :func:`point_status`).
    """
    fb = check_forces(f_B, "f_B")
    c = check_confinement(confinement)
    f_C, ok = _wall_force_unchecked(fb, c - 1.0)
    fb_b = np.broadcast_to(fb, f_C.shape)
    definite = np.zeros(f_C.shape, dtype=bool)
    if np.any(ok):
        definite[ok] = _negative_definite_many(fb_b[ok], f_C[ok])
    return definite if definite.ndim else bool(definite)


def _det_symmetric(f_B, c):
    """Determinant of the symmetric (f_C, f_B) block of ∇²Φ, up to a positive factor.

    With s'(f) = [ln(f/Λ) + 1]/4π: (s'(f_C) + 1/24π)(s'(f_B) − 5/24π) − 1/8π². Zero
    where dL_B/df_B = 0 (eqs. XBF2/XCf2 at fixed x_C).
    """
    f_C, _ = _wall_force_unchecked(np.asarray(f_B, float), np.asarray(c - 1.0, float))
    f_C = float(f_C)
    sp = lambda f: (math.log(f / LAMBDA) + 1.0) / (4.0 * PI)
    if f_C <= 0.0 or f_B <= 0.0:
        return math.inf
    return (sp(f_C) + 1.0 / (24.0 * PI)) * (sp(f_B) - 5.0 / (24.0 * PI)) - 1.0 / (8.0 * PI**2)


def validity_limit(confinement) -> float:
    """f_B* (γR0) where the six-contact ∇²Φ stops being negative definite (scalar confinement).

    Found by bisection on :func:`validity` between 0 and the end of W₋₁'s real domain
    (to 1e-13). ≈ 1.331 at W_C/2R0 = 0.91 and ≈ 0.664 at 0.83. Returns 0 where even
    f_B = 0 has no definite solution. At the limit L_B(f_B) is stationary (turns back).
    """
    c = float(check_confinement(confinement))
    if c < CONFINEMENT_MIN:
        return 0.0
    hi = 4.0 * PI * (c - 1.0) + F_C_BRANCH
    if not validity(0.0, c):
        return 0.0
    lo = 0.0
    if validity(hi, c):
        return hi
    while hi - lo > 1e-13 * max(1.0, hi):
        mid = 0.5 * (lo + hi)
        if validity(mid, c):
            lo = mid
        else:
            hi = mid
    return lo


def force_from_length(L_B_over_2R0, confinement):
    r"""f_B (γR0) from L_B/2R0 at W_C/2R0: the inverse of :func:`axial_length` (eq. XBF4).

    Solved by Brent's method on the stable branch 0 ≤ f_B ≤ f_B* (:func:`validity_limit`),
    where L_B decreases monotonically. A bubble at least as long as the isolated bubble
    (eq. aspectratio) has no neighbour force: 0. ModelValidityError for a length shorter
    than L_B(f_B*), the shortest the model reaches at this confinement.
    """
    from scipy.optimize import brentq

    L = _as_float_array(L_B_over_2R0, "L_B_over_2R0")
    c = check_confinement(confinement)
    if np.any(L <= 0.0):
        raise InputError(f"L_B_over_2R0 must be > 0, got {L_B_over_2R0!r}")
    Lb, cb = np.broadcast_arrays(L, c)
    out = np.empty(Lb.shape)
    limits: dict[float, float] = {}
    for idx in np.ndindex(Lb.shape):
        li, ci = float(Lb[idx]), float(cb[idx])
        if ci not in limits:
            limits[ci] = validity_limit(ci)
        fstar = limits[ci]
        L0 = float(isolated_length(ci))
        if li >= L0:
            out[idx] = 0.0
            continue
        Lmin = float(_axial_length_unchecked(np.float64(fstar), np.float64(ci))[0])
        if li < Lmin - 1e-13:
            raise ModelValidityError(
                f"L_B/2R0 = {li:.10g} at W_C/2R0 = {ci:g} is shorter than the shortest "
                f"stable Morse-Witten length {Lmin:.10g} (reached at f_B* = {fstar:.6g}, where "
                f"∇²Φ stops being negative definite): no solution")
        if li <= Lmin:
            out[idx] = fstar
            continue
        g = lambda fb: float(_axial_length_unchecked(np.float64(fb), np.float64(ci))[0]) - li
        out[idx] = brentq(g, 0.0, fstar, xtol=1e-15, rtol=1e-15, maxiter=500)
    return _out(out)


# ---------------------------------------------------------------------------
# R0 calibration from the length at zero tilt (section "Experimental set-up")
# ---------------------------------------------------------------------------

@dataclass(frozen=True)
class RadiusCalibration:
    """Both routes of :func:`radius_calibration` (R0 in the unit of the inputs)."""

    R0_exact: float
    R0_fit: float
    confinement_exact: float
    confinement_fit: float
    relative_difference: float   # (R0_fit − R0_exact)/R0_exact


def _confinement_from_aspect(lam: float, method: str) -> float:
    from scipy.optimize import brentq
    if lam <= 1.0:
        return 1.0 / lam            # no wall contact: a sphere, L_B = 2R0
    if method == "exact":
        lam_max = float(aspect_ratio_exact(CONFINEMENT_MIN))
        if lam > lam_max:
            raise ModelValidityError(
                f"aspect ratio L_B/W_C = {lam:.6g} exceeds {lam_max:.6g}, the largest an "
                f"isolated bubble reaches in the Morse-Witten model (eq. aspectratio, at "
                f"W_C/2R0 = 1 − 2/e²): no R0")
        return brentq(lambda c: float(aspect_ratio_exact(c)) - lam, CONFINEMENT_MIN, 1.0,
                      xtol=1e-15, rtol=1e-15)
    # cubic fit, monotone decreasing for all c (its derivative has no real root)
    c = brentq(lambda c: float(np.polyval(ASPECT_FIT_COEFFS, c)) - lam, 1e-9, 1.0,
               xtol=1e-15, rtol=1e-15) if lam < ASPECT_FIT_COEFFS[3] else None
    if c is None:
        raise ModelValidityError(f"aspect ratio L_B/W_C = {lam:.6g} is beyond the cubic fit")
    lo, hi = ASPECT_FIT_RANGE
    if c < lo:
        warnings.warn(f"radius_from_zero_tilt_length: W_C/2R0 = {c:.4g} from the cubic fit is "
                      f"outside its range {lo}–{hi}", ValidityWarning, stacklevel=3)
    return c


def radius_from_zero_tilt_length(L_B, W_C, method: str = "exact"):
    r"""Bubble radius R0 from its length L_B measured at zero tilt in a capillary of side W_C.

    Inverts the isolated-bubble relation for c = W_C/2R0, then R0 = W_C/(2c):

    * ``method="exact"``: λ = L_B/W_C = [1 + 2x_C/W₋₁(x_C e/2)]/c (eq. aspectratio);
    * ``method="fit"``: the paper's cubic λ(c) (eq. IsolatedBubbles), as the paper does.

    L_B ≤ W_C means no wall contact: R0 = L_B/2 by both routes. R0 has the unit of the
    inputs. Arrays broadcast.
    """
    if method not in ("exact", "fit"):
        raise InputError(f"method must be 'exact' or 'fit', got {method!r}")
    L = _as_float_array(L_B, "L_B")
    W = _as_float_array(W_C, "W_C")
    if np.any(L <= 0.0):
        raise InputError(f"L_B must be > 0, got {L_B!r}")
    if np.any(W <= 0.0):
        raise InputError(f"W_C must be > 0, got {W_C!r}")
    Lb, Wb = np.broadcast_arrays(L, W)
    out = np.empty(Lb.shape)
    for idx in np.ndindex(Lb.shape):
        c = _confinement_from_aspect(float(Lb[idx]) / float(Wb[idx]), method)
        out[idx] = float(Wb[idx]) / (2.0 * c)
    return _out(out)


def radius_calibration(L_B, W_C) -> RadiusCalibration:
    """R0 from L_B at zero tilt by both routes (exact eq. aspectratio, cubic fit) and their
    relative difference (R0_fit − R0_exact)/R0_exact. Scalars."""
    r_exact = float(radius_from_zero_tilt_length(float(L_B), float(W_C), "exact"))
    r_fit = float(radius_from_zero_tilt_length(float(L_B), float(W_C), "fit"))
    return RadiusCalibration(r_exact, r_fit, float(W_C) / (2 * r_exact), float(W_C) / (2 * r_fit),
                             (r_fit - r_exact) / r_exact)


# ---------------------------------------------------------------------------
# the experiment's force calculation (section "Force calculation")
# ---------------------------------------------------------------------------

@dataclass(frozen=True)
class ExperimentForces:
    """Forces on bubble n of a tilted train, dimensionless (γR0) unless stated.

    ``f_bottom`` = F_B(n)/γR0 (its lower contact), ``f_top`` = F_B(n+1)/γR0 (its upper
    contact), ``f`` = f(n) = F(n)/γR0, the mean of both. ``F_bottom``, ``F_top``, ``F``
    in newtons for :func:`experiment_forces_si` (None otherwise).
    """

    n: np.ndarray
    f_bottom: np.ndarray
    f_top: np.ndarray
    f: np.ndarray
    F_bottom: np.ndarray | None = None
    F_top: np.ndarray | None = None
    F: np.ndarray | None = None


def _check_tilt(tilt_deg) -> float:
    t = float(_as_float_array(tilt_deg, "tilt_deg"))
    if not (0.0 <= t <= 90.0):
        raise InputError(f"tilt_deg must lie in [0, 90] degrees (0: horizontal, 90: vertical), "
                         f"got {tilt_deg!r}")
    return t


def tilt_trig(tilt_deg) -> tuple[float, float]:
    """(sin β, cos β) with exact values at 0° and 90°."""
    t = _check_tilt(tilt_deg)
    if t == 0.0:
        return 0.0, 1.0
    if t == 90.0:
        return 1.0, 0.0
    b = math.radians(t)
    return math.sin(b), math.cos(b)


def _check_n(n) -> np.ndarray:
    arr = np.asarray(n)
    if arr.dtype.kind not in "iu" and not (arr.dtype.kind == "f" and np.all(arr == np.round(arr))):
        raise InputError(f"bubble index n must be an integer ≥ 1 (n = 1 at the bottom), got {n!r}")
    arr = arr.astype(np.int64)
    if np.any(arr < 1):
        raise InputError(f"bubble index n must be ≥ 1 (n = 1 at the bottom), got {n!r}")
    return arr


def _check_bond(bond) -> float:
    b = float(_as_float_array(bond, "bond"))
    if b < 0.0:
        raise InputError(f"bond number must be ≥ 0, got {bond!r}")
    return b


def experiment_forces(n, tilt_deg, bond) -> ExperimentForces:
    r"""The paper's force calculation (section "Force calculation"), dimensionless::

        F_B(n)/γR0 = (4π/3) Bo (n − 1) sin β,   F(n) = [F_B(n) + F_B(n+1)]/2,   f(n) = F(n)/γR0

    (from F_B(n) = sin β g ρ (n − 1)(4/3)π R0³ with Bo = Δρ g R0²/γ). n = 1 is the bottom
    bubble (arrays allowed), β = ``tilt_deg`` in [0°, 90°], Bo = ``bond`` ≥ 0.
    """
    nn = _check_n(n)
    Bo = _check_bond(bond)
    sb, _ = tilt_trig(tilt_deg)
    unit = 4.0 * PI / 3.0 * Bo * sb
    fb = unit * (nn - 1)
    ft = unit * nn
    return ExperimentForces(int(nn) if nn.ndim == 0 else nn, _out(fb * 1.0), _out(ft * 1.0),
                            _out(0.5 * (fb + ft)))


#: Standard gravity, m/s².
G_STANDARD = 9.80665


def experiment_forces_si(n, tilt_deg, R0, delta_rho, gamma, g: float = G_STANDARD) -> ExperimentForces:
    r"""Dimensional variant of :func:`experiment_forces` (SI units)::

        F_B(n) = sin β g Δρ (n − 1) (4/3) π R0³     [N]

    ``R0`` in m, ``delta_rho`` (liquid minus gas density; the paper writes ρ of water) in
    kg/m³, ``gamma`` in N/m, ``g`` in m/s² (default 9.80665). The dimensionless fields
    are F/(γR0), identical to experiment_forces(n, tilt_deg, Δρ g R0²/γ).
    """
    R0 = float(_as_float_array(R0, "R0"))
    drho = float(_as_float_array(delta_rho, "delta_rho"))
    gam = float(_as_float_array(gamma, "gamma"))
    gg = float(_as_float_array(g, "g"))
    for name, v in (("R0", R0), ("gamma", gam)):
        if v <= 0.0:
            raise InputError(f"{name} must be > 0, got {v!r}")
    for name, v in (("delta_rho", drho), ("g", gg)):
        if v < 0.0:
            raise InputError(f"{name} must be ≥ 0, got {v!r}")
    nn = _check_n(n)
    sb, _ = tilt_trig(tilt_deg)
    unit = sb * gg * drho * 4.0 / 3.0 * PI * R0**3
    Fb = unit * (nn - 1)
    Ft = unit * nn
    F = 0.5 * (Fb + Ft)
    scale = gam * R0
    return ExperimentForces(int(nn) if nn.ndim == 0 else nn, _out(Fb / scale), _out(Ft / scale), _out(F / scale),
                            _out(Fb * 1.0), _out(Ft * 1.0), _out(F))


def bond_number(R0, delta_rho, gamma, g: float = G_STANDARD) -> float:
    """Bo = Δρ g R0²/γ (SI inputs: m, kg/m³, N/m, m/s²)."""
    return float(delta_rho) * float(g) * float(R0) ** 2 / float(gamma)


# ---------------------------------------------------------------------------
# the effective two-body prediction for the same geometry (eq. masonlaw)
# ---------------------------------------------------------------------------

@dataclass(frozen=True)
class TwoBodyPrediction:
    """Two-body (Lacasse) prediction: ``L_B_over_2R0`` from f_B, ``f_C`` (γR0) from x_C."""

    L_B_over_2R0: np.ndarray | float
    f_C: np.ndarray | float


def two_body_prediction(f_B, confinement, z: int = 6) -> TwoBodyPrediction:
    r"""Effective two-body law (eq. masonlaw, κ(z), α(z) of Lacasse et al.) for the train.

    Returns a :class:`TwoBodyPrediction`: L_B/2R0 (dimensionless) and f_C (γR0).

    Each contact on its own, no coupling: the neighbour overlap x_B solves f(x_B) = f_B,
    L_B/2R0 = 1 + x_B; the wall force is f_C = f(x_C) with x_C = W_C/2R0 − 1 (the wall
    overlap x = d/σ − 1 with d = W_C/2, σ = R0). Uses
    mwsim.models.pairwise.two_body_overlap / two_body_force. ``z`` ∈ {6, 8, 12}
    (default 6: κ = 0.78, α = 2.2, as in the paper).
    """
    from mwsim.models.pairwise import LACASSE, two_body_force, two_body_overlap
    if z not in LACASSE:
        raise InputError(f"z must be one of {sorted(LACASSE)} (Lacasse's table), got {z!r}")
    fb = check_forces(f_B, "f_B")
    c = check_confinement(confinement)
    L = 1.0 + np.asarray(two_body_overlap(fb, z), dtype=np.float64)
    f_C = np.asarray(two_body_force(c - 1.0, z), dtype=np.float64)
    L, f_C = np.broadcast_arrays(L, f_C)
    return TwoBodyPrediction(_out(np.array(L)), _out(np.array(f_C)))


# ---------------------------------------------------------------------------
# one point, classified (used by the CLI)
# ---------------------------------------------------------------------------

#: Status strings of :func:`point_status` / the CLI's "status" key.
STATUS_OK = "ok"
STATUS_ABOVE_1 = "force-above-1"
STATUS_NOT_DEFINITE = "not-negative-definite"
STATUS_NO_SOLUTION = "no-solution"


def closed_form_point(f_B: float, confinement: float) -> dict:
    """One point of the Bo → 0 model as a dict (no exception, no NaN).

    Keys: f_B, L_B_over_2R0, f_C (None where W₋₁ has no real value), valid (bool),
    status (``ok``, ``force-above-1``, ``not-negative-definite``, ``no-solution``).
    """
    fb = float(check_forces(f_B, "f_B"))
    c = float(check_confinement(confinement))
    L, f_C, ok = _axial_length_unchecked(np.float64(fb), np.float64(c))
    if not bool(ok):
        return {"f_B": fb, "L_B_over_2R0": None, "f_C": None, "valid": False,
                "status": STATUS_NO_SOLUTION}
    f_C = float(f_C)
    if not validity(fb, c):
        status = STATUS_NOT_DEFINITE
    elif max(fb, f_C) > F_VALID:
        status = STATUS_ABOVE_1
    else:
        status = STATUS_OK
    return {"f_B": fb, "L_B_over_2R0": float(L), "f_C": f_C, "valid": status == STATUS_OK,
            "status": status}


@dataclass(frozen=True)
class TwoBodyGravity:
    """Two-body (Lacasse) train bubble with gravity: each contact on its own (forces in γR0)."""

    f_Bt: float
    f_Bb: float
    f_Ct: float
    f_Cb: float
    f_Cv: float
    L_B_over_2R0: float
    shift: float          # centroid shift u toward the top wall, in R0

    @property
    def f_C(self) -> float:
        """Mean wall force (f_Ct + f_Cb + 2 f_Cv)/4."""
        return 0.25 * (self.f_Ct + self.f_Cb + 2.0 * self.f_Cv)


def two_body_prediction_gravity(f_Bm, confinement, bond, tilt_deg, z: int = 6) -> TwoBodyGravity:
    r"""The two-body law (eq. masonlaw) for the Appendix A geometry, each contact on its own.

    Returns a :class:`TwoBodyGravity` (forces in γR0, L_B/2R0, shift u in R0).

    Neighbours: f_Bt,b = f_Bm ± (2π/3) Bo sin β (eq. constraint3), x_Bt,b their overlaps,
    L_B/2R0 = 1 + (x_Bt + x_Bb)/2 (eq. LB). Vertical walls: f_Cv = f(x_C). Tilted walls:
    the bubble shifts by u toward the top wall, x_Ct,b = x_C ∓ u, with
    f(x_C − u) − f(x_C + u) = (4π/3) Bo cos β (eq. constraint2); a wall with x ≥ 0 carries
    nothing. ModelValidityError when f_Bm < (2π/3) Bo sin β.
    """
    from scipy.optimize import brentq
    from mwsim.models.pairwise import LACASSE, two_body_force, two_body_overlap
    if z not in LACASSE:
        raise InputError(f"z must be one of {sorted(LACASSE)} (Lacasse's table), got {z!r}")
    fm = float(check_forces(f_Bm, "f_Bm"))
    c = float(check_confinement(confinement))
    Bo = _check_bond(bond)
    sb, cb = tilt_trig(tilt_deg)
    half = 2.0 * PI / 3.0 * Bo * sb
    if fm < half * (1.0 - 1e-14):
        raise ModelValidityError(f"f_Bm = {fm:.6g} is below (2π/3) Bo sin β = {half:.6g}: the "
                                 f"bottom neighbour would have to pull; no solution")
    f_Bt, f_Bb = fm + half, max(fm - half, 0.0)
    x_Bt, x_Bb = (float(v) for v in two_body_overlap(np.array([f_Bt, f_Bb]), z))
    x_C = c - 1.0
    f2b = lambda x: float(two_body_force(x, z))
    b = 4.0 * PI / 3.0 * Bo * cb
    u = 0.0
    if b > 0.0:
        h = lambda uu: f2b(x_C - uu) - f2b(x_C + uu) - b
        hi = 1.0 + x_C - 1e-12            # top wall at the centroid: overlap −1
        if h(hi) < 0.0:
            raise ModelValidityError("two-body law: the top wall cannot carry the buoyancy")
        u = brentq(h, 0.0, hi, xtol=1e-15, rtol=1e-15) if h(0.0) < 0.0 else 0.0
    return TwoBodyGravity(f_Bt, f_Bb, f2b(x_C - u), f2b(x_C + u), f2b(x_C),
                          1.0 + 0.5 * (x_Bt + x_Bb), u)
