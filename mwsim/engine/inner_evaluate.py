r"""Evaluation of the inner problem's objective Π* and its gradient at given forces.

Π*(F) = Σ_b R_b² Φ_b(F/R_b) − Σ_c F_c δ_c (docs/engine.md, "The inner problem"); one pass
per bubble gives x of its entries (eq. interactionlaw, units of that bubble's radius),
R_b² Φ_b (γR0²) and the Hessian diagonal s'(f_e), from one logarithm per entry taken in
the vectorised passes of :mod:`mwsim.engine.vector_log`; then g_c = Σ_{e∈c} R_b x_e − δ_c
(a length, R0) is gathered per contact. Forces F in γR0, f = F/R_b.

Per-bubble loops run in parallel over bubbles and write only their bubble's entries; sums
over contacts are serial gathers through ``c_ent``: the results do not depend on the
thread count.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from mwsim.engine.green_blocks import FAST, _max_block, _packed_symv
from mwsim.engine.vector_log import GREEN_BLOCK, block_log, log_input, log_over_lambda
from mwsim.models.morse_witten import LAMBDA, s_terms_of_log


@njit(cache=True)
def _log_forces(offsets, entry_contact, radii, F, b0, b1, hd, xf, kf):
    """hd[e] ← L_e = ln(f_e/Λ), f_e = F_c/R_b, for the entries of bubbles b0..b1−1 (contiguous)
    in the vectorised passes of the Green function; 0 where f_e/Λ is not a normal number
    (unloaded entries, which do not use it; a loaded one below 2.2e-308 takes libm's log in
    :func:`_terms_of_bubble`). ``xf``, ``kf``: scratch of GREEN_BLOCK values."""
    for b in range(b0, b1):
        R = radii[b]
        for e in range(offsets[b], offsets[b + 1]):
            hd[e] = log_input((F[entry_contact[e]] / R) / LAMBDA)
    e1 = offsets[b1]
    for lo in range(offsets[b0], e1, GREEN_BLOCK):
        n = min(GREEN_BLOCK, e1 - lo)
        for j in range(n):
            xf[j] = hd[lo + j]
        block_log(xf, kf, hd[lo:lo + n], n)


@njit(cache=True, inline="always")
def _contact_gradient(c_ent, entry_bubble, radii, xe, gaps, c):
    """g_c = Σ_{e∈c} R_b x_e − δ_c from the entries' x (one or two entries per contact)."""
    e0 = c_ent[c, 0]
    acc = -gaps[c] + radii[entry_bubble[e0]] * xe[e0]
    e1 = c_ent[c, 1]
    if e1 >= 0:
        acc += radii[entry_bubble[e1]] * xe[e1]
    return acc


@njit(parallel=True)  # not cached (docs/numba-cache.md)
def _gather_gradient(c_ent, entry_bubble, radii, xe, gaps, g):
    """g = ∇Π* for every contact (:func:`_contact_gradient`)."""
    for c in prange(g.shape[0]):
        g[c] = _contact_gradient(c_ent, entry_bubble, radii, xe, gaps, c)


@njit(cache=True, inline="always", fastmath=FAST)
def _terms_of_bubble(b, offsets, entry_contact, G, gofs, radii, F, xe, pot, hd, acc, fl):
    """x_e, hd_e of bubble b's entries and pot[b] = R_b² Φ_b (:func:`_bubble_terms`), hd
    holding ln(f_e/Λ) on entry (:func:`_log_forces`); ``acc``, ``fl``: work buffers of
    length ≥ k_b."""
    lo = offsets[b]
    k = offsets[b + 1] - lo
    R = radii[b]
    base = gofs[b]
    for j in range(k):
        fl[j] = F[entry_contact[lo + j]]
        acc[j] = 0.0
    _packed_symv(G, base, k, fl, 0, acc)
    tot = 0.0
    for i in range(k):
        fi = fl[i] / R
        a = acc[i] / R
        if fi > 0.0:
            L = log_over_lambda(fi, hd[lo + i])             # hd: ln(f/Λ) from _log_forces
            si, dsi, phii = s_terms_of_log(fi, L)
            xe[lo + i] = si - a
            hd[lo + i] = dsi
            tot += phii - 0.5 * fi * a
        else:
            xe[lo + i] = -a
            hd[lo + i] = -1e300
    pot[b] = R * R * tot


@njit(parallel=True, fastmath=FAST)  # not cached (docs/numba-cache.md)
def _bubble_terms(offsets, entry_contact, G, gofs, radii, F, xe, pot, hd):
    """One pass per bubble: x_e = s(f_e) − Σ_e' G_ee' f_e' (eq. interactionlaw),
    R_b² Φ_b = R_b² [Σ_e φ(f_e) − ½ Σ_e f_e Σ_e' G_ee' f_e'] (γR0²; the potential whose
    gradient is x) and the Hessian diagonal hd_e = s'(f_e) (−1e300 at f = 0, as
    :func:`mwsim.engine.inner_hessian._hessian_diagonal`), s, s' and φ from one logarithm
    per entry (:func:`mwsim.models.morse_witten.s_terms_of_log`), the logarithms of each
    chunk's entries taken first in one vectorised pass (:func:`_log_forces`). G·F in
    column order into a local buffer, as
    :func:`mwsim.engine.inner_hessian._neg_hess_entries`."""
    nb = offsets.shape[0] - 1
    kmax = _max_block(offsets)
    nchunk = min(nb, 16)
    for t in prange(nchunk):
        acc = np.empty(kmax)
        fl = np.empty(kmax)
        xf = np.empty(GREEN_BLOCK)
        kf = np.empty(GREEN_BLOCK)
        b0 = t * nb // nchunk
        b1 = (t + 1) * nb // nchunk
        _log_forces(offsets, entry_contact, radii, F, b0, b1, hd, xf, kf)
        for b in range(b0, b1):
            _terms_of_bubble(b, offsets, entry_contact, G, gofs, radii, F, xe, pot, hd, acc,
                             fl)


@njit(cache=True, fastmath=FAST)
def _terms_of_bubbles(offsets, entry_contact, G, gofs, radii, F, xe, pot, hd, bubbles, nsel):
    """:func:`_terms_of_bubble` for bubbles[:nsel], in turn (compiled as :func:`_bubble_terms`
    is, so each bubble's terms have the same bits)."""
    kmax = _max_block(offsets)
    acc = np.empty(kmax)
    fl = np.empty(kmax)
    xf = np.empty(GREEN_BLOCK)
    kf = np.empty(GREEN_BLOCK)
    for q in range(nsel):
        b = bubbles[q]
        _log_forces(offsets, entry_contact, radii, F, b, b + 1, hd, xf, kf)
        _terms_of_bubble(b, offsets, entry_contact, G, gofs, radii, F, xe, pot, hd,
                         acc, fl)


@njit(cache=True)
def _evaluate_bubbles(offsets, entry_contact, c_ent, entry_bubble, G, gofs, radii, F, gaps,
                      xe, g, pot, hd, bubbles, nsel):
    """:func:`_evaluate` after F changed only on contacts of ``bubbles[:nsel]``: x, hd and
    R_b² Φ_b of those bubbles, g of their contacts, and Π* (x_e depends only on the forces
    of its own bubble's entries, so no other term can have changed; the result has the
    bits of a full evaluation)."""
    _terms_of_bubbles(offsets, entry_contact, G, gofs, radii, F, xe, pot, hd, bubbles, nsel)
    for q in range(nsel):
        b = bubbles[q]
        for e in range(offsets[b], offsets[b + 1]):
            c = entry_contact[e]
            g[c] = _contact_gradient(c_ent, entry_bubble, radii, xe, gaps, c)
    return _energy_sum(F, gaps, pot)


@njit(cache=True)
def _energy_sum(F, gaps, pot):
    """Π* = Σ_b R_b² Φ_b − Σ_c F_c δ_c (in index order)."""
    tot = 0.0
    for b in range(pot.shape[0]):
        tot += pot[b]
    for c in range(F.shape[0]):
        tot -= F[c] * gaps[c]
    return tot


@njit(cache=True)
def _evaluate(offsets, entry_contact, c_ent, entry_bubble, G, gofs, radii, F, gaps, xe, g,
              pot, hd):
    """Π*(F) = Σ_b R_b² Φ_b − Σ_c F_c δ_c, filling x per entry, g = ∇Π*, R_b² Φ_b and the
    Hessian diagonal hd."""
    _bubble_terms(offsets, entry_contact, G, gofs, radii, F, xe, pot, hd)
    _gather_gradient(c_ent, entry_bubble, radii, xe, gaps, g)
    return _energy_sum(F, gaps, pot)


@njit(cache=True)
def _bubble_energies(offsets, entry_contact, radii, F, xe, pot):
    """R_b² E_b = R_b² Φ_b − Σ_e F_e R_b x_e per bubble (γR0²; the Legendre transform
    E = Φ − f·x of eq. interactionlaw's potential)."""
    nb = offsets.shape[0] - 1
    be = np.empty(nb)
    for b in range(nb):
        fx = 0.0
        for e in range(offsets[b], offsets[b + 1]):
            fx += F[entry_contact[e]] * xe[e]
        be[b] = pot[b] - radii[b] * fx
    return be

