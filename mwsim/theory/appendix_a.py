r"""Paper Appendix A: one bubble of a tilted capillary train with gravity (five contacts).

Equation labels are those of Ginot et al., "Juggling bubbles in square capillaries"; the
reduction is derived in docs/theory.md. Units: forces in γR0,
lengths in R0 (x) or 2R0 (``L_B_over_2R0``), Bo = Δρ g R0²/γ, tilt β in degrees
(0: horizontal, 90: vertical).

Contacts: neighbours top/bottom (f_Bt, f_Bb, given), tilted walls top/bottom
(f_Ct, f_Cb), the two vertical walls (f_Cv each). With s(f) = (f/4π) ln(f/Λ),
Λ = 8π e^(−5/6), G(π/2) = −1/8π, G(π) = 5/24π, eqs. Bt–xCb read::

    x_Bt = s(f_Bt) − G(π/2)(2f_Cv + f_Ct + f_Cb) − G(π) f_Bb                 (eq. Bt)
    x_Bb = s(f_Bb) − G(π/2)(2f_Cv + f_Ct + f_Cb) − G(π) f_Bt                 (eq. Bb)
    x_Cv = s(f_Cv) − G(π/2)(f_Ct + f_Cb + f_Bt + f_Bb) − G(π) f_Cv           (eq. xCv)
    x_Ct = s(f_Ct) − G(π/2)(2f_Cv + f_Bt + f_Bb) − G(π) f_Cb                 (eq. xCT)
    x_Cb = s(f_Cb) − G(π/2)(2f_Cv + f_Bt + f_Bb) − G(π) f_Ct                 (eq. xCb)

with the constraints x_Cv = x_C, x_Ct + x_Cb = 2x_C (eq. constraint1),
f_Ct − f_Cb = (4π/3) Bo cos β ≡ b (eq. constraint2), f_Bt − f_Bb = (4π/3) Bo sin β
(eq. constraint3), and L_B/2R0 = 1 + (x_Bt + x_Bb)/2 (eq. LB).

Reduced system. With f_Ct = f_Cb + b the wall forces (f_Cv, f_Cb) are the stationary
point of the concave function (the per-bubble Ψ restricted to the constraints)::

    ψ(f_Cv, f_Cb) = Φ(f_Cv, f_Cv, f_Cb + b, f_Cb, f_Bt, f_Bb) − 2 x_C (f_Cv + f_Cb),
    ∂ψ/∂f_Cv = 2 (x_Cv − x_C),     ∂ψ/∂f_Cb = x_Ct + x_Cb − 2 x_C,

i.e. eq. xCv and the sum of eqs. xCT and xCb; x_Ct then follows from eq. xCT. Written
out (f_Bm = (f_Bt + f_Bb)/2) this is eq. nonlinear2, except that the last term of its
third line is (5/18) Bo cos β = 5b/24π, not 5/(18π) Bo cos β as printed.

Wall release. Maximising ψ over f ≥ 0 (KKT) releases a wall whose force would go
negative: f = 0 there and its x is the free-surface position (eq. xCb or xCv with
that force zero), which lies inside the wall: ∂ψ/∂f ≤ 0. At W_C/2R0 = 1, β = 0 the
bottom wall lifts off.

Two solvers: ``method="newton"`` (projected Newton on ψ with an Armijo search) and
``method="iteration"`` (the paper's self-consistent scheme, Figure
schematicautocoherent: logarithms frozen at the last estimate, the remaining linear
3×3 system in f_Cv, f_Cb, x_Ct solved, repeated to convergence).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np

from mwsim.errors import ConvergenceError, InputError, ModelValidityError, ValidityWarning
from mwsim.theory import capillary as _cap

PI = math.pi
LAMBDA = _cap.LAMBDA
G_HALF_PI = _cap.G_HALF_PI
G_PI = _cap.G_PI
#: Where the symmetric vertical-wall mode s'(f) − G(π) turns: 8π/e.
_F_TURN_V = 8.0 * PI / math.e
#: Forces beyond this mean the iterate ran away: no solution near the loading branch.
_F_RUNAWAY = 50.0
#: Names of the five contacts, in the order of :attr:`AppendixASolution.forces`.
CONTACTS = ("Bt", "Bb", "Ct", "Cb", "Cv")


# ---------------------------------------------------------------------------
# the interaction law of one train bubble (eqs. Bt–xCb)
# ---------------------------------------------------------------------------

# the self term s(f), its derivative and φ (φ' = s) are the Morse-Witten core's ufuncs
from mwsim.models.morse_witten import phi as _phi  # noqa: E402
from mwsim.models.morse_witten import s as _s  # noqa: E402
from mwsim.models.morse_witten import s_prime as _s_prime  # noqa: E402


@dataclass(frozen=True)
class _Params:
    x_C: float
    f_Bt: float
    f_Bb: float
    b: float            # f_Ct − f_Cb = (4π/3) Bo cos β

    @property
    def f_Bm(self) -> float:
        return 0.5 * (self.f_Bt + self.f_Bb)


def displacements(f_Bt, f_Bb, f_Ct, f_Cb, f_Cv):
    """(x_Bt, x_Bb, x_Ct, x_Cb, x_Cv) in R0 from the five forces (γR0), eqs. Bt, Bb, xCT, xCb, xCv.

    For a contact with zero force the value is the free-surface position there.
    """
    walls = 2.0 * f_Cv + f_Ct + f_Cb
    x_Bt = _s(f_Bt) - G_HALF_PI * walls - G_PI * f_Bb
    x_Bb = _s(f_Bb) - G_HALF_PI * walls - G_PI * f_Bt
    x_Cv = _s(f_Cv) - G_HALF_PI * (f_Ct + f_Cb + f_Bt + f_Bb) - G_PI * f_Cv
    x_Ct = _s(f_Ct) - G_HALF_PI * (2.0 * f_Cv + f_Bt + f_Bb) - G_PI * f_Cb
    x_Cb = _s(f_Cb) - G_HALF_PI * (2.0 * f_Cv + f_Bt + f_Bb) - G_PI * f_Ct
    return x_Bt, x_Bb, x_Ct, x_Cb, x_Cv


def _psi(P: _Params, fv: float, fb: float) -> float:
    """ψ(f_Cv, f_Cb) = Φ(six forces) − 2x_C(f_Cv + f_Cb) (constant terms dropped)."""
    ft = fb + P.b
    B = P.f_Bt + P.f_Bb
    phi_sum = 2.0 * _phi(fv) + _phi(ft) + _phi(fb) + _phi(P.f_Bt) + _phi(P.f_Bb)
    opposite = G_PI * (fv * fv + ft * fb + P.f_Bt * P.f_Bb)
    perpendicular = G_HALF_PI * (2.0 * fv * (ft + fb + B) + (ft + fb) * B)
    return phi_sum - opposite - perpendicular - 2.0 * P.x_C * (fv + fb)


def _grad(P: _Params, fv: float, fb: float) -> tuple[float, float]:
    """∇ψ = (2(x_Cv − x_C), x_Ct + x_Cb − 2x_C) — eq. xCv and the sum of eqs. xCT + xCb."""
    _, _, x_Ct, x_Cb, x_Cv = displacements(P.f_Bt, P.f_Bb, fb + P.b, fb, fv)
    return 2.0 * (x_Cv - P.x_C), x_Ct + x_Cb - 2.0 * P.x_C


def _hess(P: _Params, fv: float, fb: float) -> np.ndarray:
    """∇²ψ: [[2(s'(f_Cv) − G(π)), −4G(π/2)], [−4G(π/2), s'(f_Ct) + s'(f_Cb) − 2G(π)]]."""
    off = -4.0 * G_HALF_PI
    return np.array([[2.0 * (_s_prime(fv) - G_PI), off],
                     [off, _s_prime(fb + P.b) + _s_prime(fb) - 2.0 * G_PI]])


def _projected_norm(f, g) -> float:
    return max(abs(gi) if fi > 0.0 else max(gi, 0.0) for fi, gi in zip(f, g))


def _coordinate_max(P: _Params, f: list[float], i: int) -> float:
    """Exact 1-D maximiser of ψ along coordinate i (others fixed), on its loading branch."""
    from scipy.optimize import brentq

    def gi(v):
        trial = list(f)
        trial[i] = v
        return _grad(P, *trial)[i]

    if i == 0:
        turn = _F_TURN_V
    else:
        h = lambda v: _s_prime(v + P.b) + _s_prime(v) - 2.0 * G_PI
        turn = brentq(h, 1e-300, _F_TURN_V, xtol=1e-14, rtol=1e-15)
    if gi(turn) >= 0.0:
        return turn
    return brentq(gi, 0.0, turn, xtol=1e-300, rtol=1e-15, maxiter=500)


def _failure(P: _Params, f, message: str):
    """The error for a solver that stopped: ModelValidityError where ψ is not concave on
    the loaded walls at the last iterate (no stable solution nearby: the model has none
    there), ConvergenceError otherwise."""
    free = [i for i in (0, 1) if f[i] > 0.0]
    concave = True
    if free:
        H = _hess(P, *f)[np.ix_(free, free)]
        concave = bool(np.all(np.linalg.eigvalsh(H) < 0.0))
    if not concave or max(f) > _F_TURN_V:
        return ModelValidityError(
            f"Appendix A: no stable solution at W_C/2R0 = {P.x_C + 1.0:g}, f_Bt = {P.f_Bt:.6g}, "
            f"f_Bb = {P.f_Bb:.6g} ({message}; ∇²ψ is not negative definite at the last "
            f"iterate, forces {f[0]:.4g}, {f[1]:.4g}): past the Morse-Witten model's validity")
    return ConvergenceError(f"Appendix A: {message}")


# ---------------------------------------------------------------------------
# solver 1: projected Newton on ψ
# ---------------------------------------------------------------------------

def _solve_newton(P: _Params, f0, tol: float, maxiter: int):
    f = [max(float(v), 0.0) for v in f0]
    for it in range(maxiter):
        g = list(_grad(P, *f))
        started = False
        for i in (0, 1):
            if f[i] <= 0.0 and g[i] > 0.0:
                f[i] = _coordinate_max(P, f, i)
                started = True
        if started:
            g = list(_grad(P, *f))
        pg = _projected_norm(f, g)
        if pg < tol:
            return f, it
        free = [i for i in (0, 1) if f[i] > 0.0]
        H = _hess(P, *f)[np.ix_(free, free)]
        gF = np.array([g[i] for i in free])
        try:
            dF = np.linalg.solve(H, -gF)
        except np.linalg.LinAlgError:
            raise ModelValidityError("Appendix A: ∇²ψ is singular: the model has no solution "
                                     "here (past its validity)") from None
        concave = bool(np.all(np.linalg.eigvalsh(H) < 0.0))
        d = [0.0, 0.0]
        for a, i in enumerate(free):
            d[i] = float(dF[a])
        psi0 = _psi(P, *f)
        t = 1.0
        for _ls in range(40):
            ft = [max(f[i] + t * d[i], 0.0) for i in (0, 1)]
            # accept an Armijo ascent of ψ (concave case) or a drop of the projected
            # gradient: near the solution ψ is flat to round-off and only the latter
            # tells progress
            if _projected_norm(ft, _grad(P, *ft)) < (1.0 - 0.5 * t) * pg:
                break
            if concave:
                gain = sum(g[i] * (ft[i] - f[i]) for i in (0, 1))
                if gain > 1e-14 * (1.0 + abs(psi0)) and _psi(P, *ft) >= psi0 + 1e-4 * gain:
                    break
            t *= 0.5
        else:
            if pg < 1e3 * tol:
                return f, it
            raise _failure(P, f, f"Newton line search failed (projected gradient {pg:.3g})")
        f = ft
        if max(f) > _F_RUNAWAY:
            raise ModelValidityError("Appendix A: the wall forces run away; the Morse-Witten "
                                     "model has no solution for these parameters")
    raise _failure(P, f, f"Newton did not converge in {maxiter} iterations")


# ---------------------------------------------------------------------------
# solver 2: the paper's self-consistent iteration (Figure schematicautocoherent)
# ---------------------------------------------------------------------------

def _frozen_log_step(P: _Params, fv_old: float, fb_old: float, load_v: bool, load_b: bool):
    """One linear solve of eq. nonlinear2 with the logarithms frozen at the old forces.

    Unknowns (f_Cv, f_Cb, x_Ct), restricted to the loaded walls. Lines (with ln's L)::

        (L_v/4π − 5/24π) f_Cv + f_Cb/4π           = x_C − b/8π − f_Bm/4π        (xCv)
        −x_Ct + f_Cv/4π + (L_t/4π − 5/24π) f_Cb   = −L_t b/4π − f_Bm/4π         (xCT)
        x_Ct + f_Cv/4π + (L_b/4π − 5/24π) f_Cb    = 2x_C − f_Bm/4π + 5b/24π     (xCb)

    L_v = ln(f_Cv/Λ), L_t = ln((f_Cb + b)/Λ), L_b = ln(f_Cb/Λ) at the old estimate
    (b/8π = Bo cos β/6, b/4π = Bo cos β/3, 5b/24π = (5/18) Bo cos β).
    Returns the new (f_Cv, f_Cb); released walls stay at 0.
    """
    fm = P.f_Bm
    c5 = 5.0 / (24.0 * PI)
    q = 1.0 / (4.0 * PI)
    rows, rhs = [], []
    cols = []                           # unknown order: [fv?, fb?, xt]
    if load_v:
        cols.append("v")
    if load_b:
        cols.append("b")
    cols.append("t")
    idx = {name: k for k, name in enumerate(cols)}

    def row(coeffs):
        r = [0.0] * len(cols)
        for name, v in coeffs.items():
            if name in idx:
                r[idx[name]] = v
        return r

    if load_v:
        Lv = math.log(fv_old / LAMBDA)
        rows.append(row({"v": Lv * q - c5, "b": q}))
        rhs.append(P.x_C - P.b / (8.0 * PI) - fm * q)
    if load_b:
        Lt = math.log((fb_old + P.b) / LAMBDA)
        Lb = math.log(fb_old / LAMBDA)
        rows.append(row({"t": -1.0, "v": q, "b": Lt * q - c5}))
        rhs.append(-Lt * P.b * q - fm * q)
        rows.append(row({"t": 1.0, "v": q, "b": Lb * q - c5}))
        rhs.append(2.0 * P.x_C - fm * q + 5.0 * P.b / (24.0 * PI))
    if not rows:
        return 0.0, 0.0
    A = np.array(rows)
    if "t" in idx and not load_b:
        A = A[:, :-1]                   # x_Ct does not enter line xCv alone
    sol = np.linalg.solve(A, np.array(rhs))
    fv = float(sol[idx["v"]]) if load_v else 0.0
    fb = float(sol[idx["b"]]) if load_b else 0.0
    return fv, fb


def _solve_iteration(P: _Params, f0, tol: float, maxiter: int):
    fv, fb = (max(float(v), 0.0) for v in f0)
    seed = max(fv, fb, 1e-3)
    changes = 0
    for it in range(maxiter):
        # a released wall whose free surface would cross the wall is loaded again
        g = _grad(P, fv, fb)
        if fv <= 0.0 and g[0] > tol:
            fv, changes = seed, changes + 1
        if fb <= 0.0 and g[1] > tol:
            fb, changes = seed, changes + 1
        if changes > 50:
            raise _failure(P, [fv, fb], "the self-consistent iteration keeps changing the set "
                                        "of loaded walls")
        fv_new, fb_new = _frozen_log_step(P, fv, fb, fv > 0.0, fb > 0.0)
        fv_new, fb_new = max(fv_new, 0.0), max(fb_new, 0.0)   # release what would pull
        delta = max(abs(fv_new - fv), abs(fb_new - fb))
        fv, fb = fv_new, fb_new
        if max(fv, fb) > _F_RUNAWAY:
            raise ModelValidityError("Appendix A: the self-consistent iteration runs away; the "
                                     "Morse-Witten model has no solution for these parameters")
        if delta <= tol * max(1.0, fv, fb):
            if _projected_norm((fv, fb), _grad(P, fv, fb)) < 1e3 * tol:
                return [fv, fb], it + 1
    raise _failure(P, [fv, fb], f"the self-consistent iteration did not converge in {maxiter} "
                                f"iterations (it converges linearly, at about the rate −1/W₋₁ "
                                f"of eq. XCf3, slower near the validity limit)")


# ---------------------------------------------------------------------------
# public API
# ---------------------------------------------------------------------------

@dataclass(frozen=True)
class AppendixASolution:
    """One train bubble with gravity (Appendix A). Forces in γR0, x in R0.

    ``x_Ct`` is the top tilted wall's position (the free surface when released, then
    ``x_Ct_wall`` = x_C is the wall's and ``gap_Ct`` their difference);
    ``x_Cb`` is the bottom wall's position 2x_C − x_Ct when loaded, the free-surface
    position (eq. xCb with f_Cb = 0) when released; ``gap_Cb`` = wall − free surface
    (≥ 0; 0 when loaded). Likewise ``x_Cv``/``gap_Cv``. ``released`` names the walls at
    zero force. ``negative_definite``: the six-contact ∇²Φ at the solution;
    ``valid`` = negative_definite and every force ≤ 1.
    """

    f_Bt: float
    f_Bb: float
    f_Ct: float
    f_Cb: float
    f_Cv: float
    x_Bt: float
    x_Bb: float
    x_Ct: float
    x_Cb: float
    x_Cv: float
    L_B_over_2R0: float
    x_Ct_wall: float
    gap_Ct: float
    gap_Cb: float
    gap_Cv: float
    released: tuple[str, ...]
    negative_definite: bool
    confinement: float
    bond: float
    tilt_deg: float
    method: str
    iterations: int

    @property
    def f_Bm(self) -> float:
        """Mean neighbour force (f_Bt + f_Bb)/2 (the paper's f_Bm)."""
        return 0.5 * (self.f_Bt + self.f_Bb)

    @property
    def f_C(self) -> float:
        """Mean wall force (f_Ct + f_Cb + 2 f_Cv)/4."""
        return 0.25 * (self.f_Ct + self.f_Cb + 2.0 * self.f_Cv)

    @property
    def max_force(self) -> float:
        """Largest of the five contact forces, γR0."""
        return max(self.f_Bt, self.f_Bb, self.f_Ct, self.f_Cb, self.f_Cv)

    @property
    def valid(self) -> bool:
        """∇²Φ negative definite and every force ≤ 1 (the model's stated validity)."""
        return self.negative_definite and self.max_force <= _cap.F_VALID

    @property
    def forces6(self) -> np.ndarray:
        """Forces in the order of capillary.SIX_DIRECTIONS: (Cv, Cv, Ct, Cb, Bt, Bb)
        for directions ±x (vertical walls), +y/−y (top/bottom tilted wall), +z/−z
        (top/bottom neighbour)."""
        return np.array([self.f_Cv, self.f_Cv, self.f_Ct, self.f_Cb, self.f_Bt, self.f_Bb])

    @property
    def targets6(self) -> np.ndarray:
        """Contact-plane positions x of the six obstacles in the order of :attr:`forces6`:
        the walls where they are (x_C, x_C, x_Ct, 2x_C − x_Ct), neighbours at x_Bt, x_Bb.
        Given to morse_witten.solve_bubble they must give back :attr:`forces6`."""
        x_C = self.confinement - 1.0
        return np.array([x_C, x_C, self.x_Ct_wall, 2.0 * x_C - self.x_Ct_wall,
                         self.x_Bt, self.x_Bb])


def _negative_definite(forces6) -> bool:
    from mwsim.models.morse_witten import green_matrix, is_negative_definite
    return bool(is_negative_definite(np.asarray(forces6, dtype=np.float64),
                                     green_matrix(_cap.SIX_DIRECTIONS)))


def solve(f_Bt, f_Bb, confinement, bond, tilt_deg, method: str = "newton", *,
          tol: float = 1e-14, maxiter: int | None = None, strict: bool = True,
          warn: bool = True, balance_tol: float = 1e-9) -> AppendixASolution:
    r"""Solve Appendix A for one bubble: given neighbour forces, confinement, Bo and tilt.

    Parameters
    ----------
    f_Bt, f_Bb : float
        Top and bottom neighbour forces (γR0, ≥ 0). They must satisfy eq. constraint3,
        f_Bt − f_Bb = (4π/3) Bo sin β, to ``balance_tol`` (use :func:`solve_mean` or
        :func:`solve_train_bubble` to have them set for you).
    confinement : float
        W_C/2R0 (> 0).
    bond : float
        Bo = Δρ g R0²/γ (≥ 0).
    tilt_deg : float
        β in degrees, 0 (horizontal) to 90 (vertical).
    method : "newton" or "iteration"
        Projected Newton on ψ, or the paper's self-consistent iteration.
    tol : float
        Tolerance on the residuals of eqs. xCv, xCT + xCb (units of x), Newton; on the
        force change per sweep, iteration (default 1e-14).
    strict : bool
        Raise ModelValidityError when ∇²Φ of the six contacts is not negative definite at
        the solution (default); otherwise return it with ``negative_definite=False``.
    warn : bool
        Warn (ValidityWarning) when a force exceeds 1.

    Notes
    -----
    Returns an :class:`AppendixASolution`. Raises InputError for bad arguments,
    ModelValidityError where the model has no solution, ConvergenceError.
    """
    if method not in ("newton", "iteration"):
        raise InputError(f"method must be 'newton' or 'iteration', got {method!r}")
    fbt = float(_cap.check_forces(f_Bt, "f_Bt"))
    fbb = float(_cap.check_forces(f_Bb, "f_Bb"))
    c = float(_cap.check_confinement(confinement))
    Bo = _cap._check_bond(bond)
    sb, cb = _cap.tilt_trig(tilt_deg)
    d = 4.0 * PI / 3.0 * Bo * sb
    if abs((fbt - fbb) - d) > balance_tol * max(1.0, fbt):
        raise InputError(f"f_Bt − f_Bb = {fbt - fbb:.6g} must equal (4π/3) Bo sin β = {d:.6g} "
                         f"(eq. constraint3, axial force balance); use appendix_a.solve_mean")
    P = _Params(c - 1.0, fbt, fbb, 4.0 * PI / 3.0 * Bo * cb)
    # start: every wall at the Bo → 0 force of eq. XCf2 for f_Bm (as the paper does)
    f_start, ok = _cap._wall_force_unchecked(np.float64(P.f_Bm), np.float64(P.x_C))
    f_start = float(f_start) if bool(ok) else _cap.F_C_BRANCH
    f0 = (f_start, max(f_start - 0.5 * P.b, 0.0))
    if method == "newton":
        f, its = _solve_newton(P, f0, tol, maxiter or 200)
    else:
        f, its = _solve_iteration(P, f0, tol, maxiter or 100000)
    fv, fcb = f
    fct = fcb + P.b
    x_Bt, x_Bb, x_Ct, x_Cb_free, x_Cv_free = displacements(fbt, fbb, fct, fcb, fv)
    # the top wall sits at x_Ct when it is loaded; both tilted walls free (only for
    # b = 0): the bubble is centred, walls at x_C
    x_Ct_wall = x_Ct if fct > 0.0 else P.x_C
    x_Cb_wall = 2.0 * P.x_C - x_Ct_wall
    released = tuple(n for n, v in (("Ct", fct), ("Cb", fcb), ("Cv", fv)) if v <= 0.0)
    x_Cb = x_Cb_free if fcb <= 0.0 else x_Cb_wall
    x_Cv = x_Cv_free if fv <= 0.0 else P.x_C
    forces6 = np.array([fv, fv, fct, fcb, fbt, fbb])
    definite = _negative_definite(forces6)
    sol = AppendixASolution(
        f_Bt=fbt, f_Bb=fbb, f_Ct=fct, f_Cb=fcb, f_Cv=fv,
        x_Bt=x_Bt, x_Bb=x_Bb, x_Ct=x_Ct, x_Cb=x_Cb, x_Cv=x_Cv,
        L_B_over_2R0=1.0 + 0.5 * (x_Bt + x_Bb), x_Ct_wall=x_Ct_wall,
        gap_Ct=(x_Ct_wall - x_Ct) if fct <= 0.0 else 0.0,
        gap_Cb=(x_Cb_wall - x_Cb_free) if fcb <= 0.0 else 0.0,
        gap_Cv=(P.x_C - x_Cv_free) if fv <= 0.0 else 0.0,
        released=released, negative_definite=definite, confinement=c, bond=Bo,
        tilt_deg=float(tilt_deg), method=method, iterations=int(its))
    if not definite and strict:
        raise ModelValidityError(
            f"Appendix A: ∇²Φ of the six contacts is not negative definite at f_Bt = {fbt:.6g}, "
            f"f_Bb = {fbb:.6g}, W_C/2R0 = {c:g} (forces {np.array2string(forces6, precision=4)}): "
            f"past the Morse-Witten model's validity, no stable solution",
            contacts=tuple(range(6)))
    if warn and sol.max_force > _cap.F_VALID:
        warnings.warn(f"Appendix A: a contact force reaches {sol.max_force:.4g} > 1 (Morse-Witten "
                      f"validity f < 1)", ValidityWarning, stacklevel=2)
    return sol


def minimum_mean_force(bond, tilt_deg) -> float:
    """Smallest mean neighbour force f_Bm (γR0) with f_Bb ≥ 0: (2π/3) Bo sin β (bottom bubble)."""
    sb, _ = _cap.tilt_trig(tilt_deg)
    return 2.0 * PI / 3.0 * _cap._check_bond(bond) * sb


def solve_mean(f_Bm, confinement, bond, tilt_deg, method: str = "newton", **kw) -> AppendixASolution:
    """:func:`solve` for a given mean neighbour force f_Bm = (f_Bt + f_Bb)/2 (γR0).

    f_Bt = f_Bm + (2π/3) Bo sin β, f_Bb = f_Bm − (2π/3) Bo sin β (eq. constraint3).
    ModelValidityError when f_Bm is below :func:`minimum_mean_force` (f_Bb would be < 0).
    """
    fm = float(_cap.check_forces(f_Bm, "f_Bm"))
    half = minimum_mean_force(bond, tilt_deg)
    if fm < half * (1.0 - 1e-14):
        raise ModelValidityError(
            f"f_Bm = {fm:.6g} is below (2π/3) Bo sin β = {half:.6g}: the bottom neighbour would "
            f"have to pull (f_Bb < 0); no solution")
    return solve(fm + half, max(fm - half, 0.0), confinement, bond, tilt_deg, method, **kw)


def solve_train_bubble(n, confinement, bond, tilt_deg, method: str = "newton", **kw) -> AppendixASolution:
    """:func:`solve` for bubble n of a train (n = 1 at the bottom), with the forces of the
    paper's force calculation: f_Bb = (4π/3) Bo (n − 1) sin β, f_Bt = (4π/3) Bo n sin β."""
    ef = _cap.experiment_forces(n, tilt_deg, bond)
    return solve(float(ef.f_top), float(ef.f_bottom), confinement, bond, tilt_deg, method, **kw)


def solution_point(sol: AppendixASolution) -> dict:
    """JSON-ready dict of a solution (the CLI's point with gravity; forces γR0, L_B/2R0)."""
    if not sol.negative_definite:
        status = _cap.STATUS_NOT_DEFINITE
    elif sol.max_force > _cap.F_VALID:
        status = _cap.STATUS_ABOVE_1
    else:
        status = _cap.STATUS_OK
    return {"f_B": sol.f_Bm, "L_B_over_2R0": sol.L_B_over_2R0, "f_C": sol.f_C,
            "f_Bt": sol.f_Bt, "f_Bb": sol.f_Bb, "f_Ct": sol.f_Ct, "f_Cb": sol.f_Cb,
            "f_Cv": sol.f_Cv, "released": list(sol.released), "valid": status == _cap.STATUS_OK,
            "status": status}
