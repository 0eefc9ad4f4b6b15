r"""Exact coordinate ascent on the inner problem's Π*: the restart and the local finish.

Along one contact's force F_c = t, the others fixed, the gradient of Π* is
h(t) = Σ_{e∈c} R_e s(t/R_e) + a t + h(0) (a: −G between the contact's own two entries for a
self-image contact, else 0), decreasing in t: its root is the exact 1-D maximiser
(:func:`restart_force`). Two uses (docs/engine.md, "The inner problem"):

* the restart of unloaded contacts that ask for load (g_c > 0 at F_c = 0, where
  s'(0) = −∞ stops a Newton step), all at once and damped so that Π* increases without a
  line search (:func:`_restart_damped`);
* the local finish of the few contacts a Newton step leaves above the tolerance,
  Gauss-Seidel with a work queue (:func:`_local_finish`).

Forces in γR0, radii and gradients (lengths) in R0.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from mwsim.engine.green_blocks import _pk
from mwsim.models.morse_witten import F_TURN, s, s_prime


# ---------------------------------------------------------------------------
# restart of unloaded contacts: exact 1-D maximisation along one coordinate
# ---------------------------------------------------------------------------

@njit(cache=True)
def _restart_h(F, rs, nr, a, c0):
    """h(F) = Σ_e R_e s(F/R_e) + a F + c0 and h'(F), the 1-D gradient along one contact."""
    h = a * F + c0
    dh = a
    for i in range(nr):
        h += rs[i] * s(F / rs[i])
        dh += s_prime(F / rs[i])
    return h, dh


@njit(cache=True)
def restart_force(rs, nr, a, c0):
    """Root F > 0 (γR0) of h(F) = Σ_i R_i s(F/R_i) + a F + c0 = 0 given h(0) = c0 > 0
    (a length, R0), h decreasing on (0, R_min Λ/e): the exact 1-D maximiser of Π* along
    one contact. ``rs[:nr]``: the radii (R0) of the contact's one or two entries'
    bubbles; ``a`` (R0/(γR0)): −G between a self-image contact's two entries, else 0.
    R_min F_TURN when h does not change sign below it."""
    rmin = rs[0]
    for i in range(nr):
        rmin = min(rmin, rs[i])
    hi = rmin * F_TURN
    hval, _ = _restart_h(hi, rs, nr, a, c0)
    if hval >= 0.0:
        return hi
    lo = 0.0
    # start: single-entry asymptotics f ≈ 4π t / ln(f/Λ) with t = −c0/(nr rmin)
    t = c0 / nr
    f = min(0.5 * hi, max(1e-300, 4.0 * math.pi * t / max(1.0, -math.log(4.0 * math.pi * t / rmin + 1e-300))))
    for _ in range(300):
        hval, dh = _restart_h(f, rs, nr, a, c0)
        if hval > 0.0:
            lo = f
        else:
            hi = f
        fn = f - hval / dh if dh < 0.0 else 0.5 * (lo + hi)
        if not (lo < fn < hi):
            fn = 0.5 * (lo + hi) if lo > 0.0 else 0.5 * hi
        if abs(fn - f) <= 1e-15 * f:
            return fn
        f = fn
    return f


@njit(cache=True, inline="always")
def _one_contact_terms(offsets, entry_contact, c_ent, entry_bubble, G, gofs, radii, c, rs):
    """(nr, a) of Π* along contact c alone: rs[:nr] the radii of its entries' bubbles (one
    or two) and a = −Σ G between its own two entries (a self-image contact, G(π); 0
    otherwise), so that its gradient along F_c = t is Σ_e R_e s(t/R_e) + a t + const."""
    nr = 0
    a = 0.0
    for q in range(2):
        e = c_ent[c, q]
        if e < 0:
            continue
        b = entry_bubble[e]
        rs[nr] = radii[b]
        nr += 1
        lo = offsets[b]
        k = offsets[b + 1] - lo
        i = e - lo
        for j in range(k):
            if j != i and entry_contact[lo + j] == c:
                a -= G[gofs[b] + _pk(i, j, k)]
    return nr, a


@njit(cache=True)
def _restart_damped(offsets, entry_contact, entry_bubble, G, gofs, radii, F, g, c_ent, Ft,
                    count):
    """Ft = F with every contact that asks for load (F_c = 0, g_c > 0) set to w_c times its
    exact 1-D maximiser Δ_c of Π*, w_c = 1 / max(n_a, n_b), n_b the number of such
    contacts on bubble b. Returns how many were started.

    Π* increases without a line search: Π* = Σ_b R_b² Φ_b − Σ F δ with Φ_b concave in the
    forces of b's contacts only, and on each bubble the step is a combination of the single
    moves Δ_c e_c with weights Σ_{c∈b} w_c ≤ 1, so by concavity ΔΠ* ≥ Σ_c w_c (gain of the
    single move c) > 0. A contact alone on its bubbles gets its full 1-D maximiser."""
    m = F.shape[0]
    for b in range(count.shape[0]):
        count[b] = 0
    asking = 0
    for c in range(m):
        if F[c] > 0.0 or not (g[c] > 0.0):
            continue
        asking += 1
        e0 = c_ent[c, 0]
        e1 = c_ent[c, 1]
        count[entry_bubble[e0]] += 1
        if e1 >= 0 and entry_bubble[e1] != entry_bubble[e0]:
            count[entry_bubble[e1]] += 1
    if asking == 0:
        return 0
    rs = np.empty(2)
    for c in range(m):
        Ft[c] = F[c]
        if F[c] > 0.0 or not (g[c] > 0.0):
            continue
        n_max = 1
        for q in range(2):
            if c_ent[c, q] >= 0:
                n_max = max(n_max, count[entry_bubble[c_ent[c, q]]])
        nr, a = _one_contact_terms(offsets, entry_contact, c_ent, entry_bubble, G, gofs,
                                   radii, c, rs)
        Ft[c] = restart_force(rs, nr, a, g[c]) / n_max
    return asking



# ---------------------------------------------------------------------------
# local finish: exact coordinate ascent on the few contacts a Newton step leaves
# ---------------------------------------------------------------------------

@njit(cache=True)
def _violation(F, g, c):
    """|P(g)_c| under F ≥ 0: |g_c| on a loaded contact, max(g_c, 0) at F_c = 0."""
    return abs(g[c]) if F[c] > 0.0 else max(g[c], 0.0)


@njit(cache=True)
def _coordinate_max(offsets, entry_contact, c_ent, entry_bubble, G, gofs, radii, F, g, c,
                    rs):
    """Maximiser of Π* along F_c alone, the other forces fixed, and ΔF to it.

    Along F_c = t the gradient is h(t) = Σ_{e∈c} R_e s(t/R_e) + a t + h(0), a = −Σ G between
    the contact's own two entries (a self-image contact; 0 otherwise), decreasing in t:
    the root when h(0) > 0 (:func:`restart_force`, the restart's exact 1-D maximisation),
    else the bound t = 0."""
    nr, a = _one_contact_terms(offsets, entry_contact, c_ent, entry_bubble, G, gofs, radii,
                               c, rs)
    own = 0.0
    for q in range(nr):
        own += rs[q] * s(F[c] / rs[q])
    h0 = g[c] - own - a * F[c]
    t = restart_force(rs, nr, a, h0) if h0 > 0.0 else 0.0
    return t - F[c]


@njit(cache=True)
def _counts_above(F, g, tol, target):
    """How many contacts have |P(g)_c| ≥ tol, and how many ≥ target, in one pass."""
    n_tol = 0
    n_target = 0
    for c in range(F.shape[0]):
        v = _violation(F, g, c)
        if not (v < tol):
            n_tol += 1
        if not (v < target):
            n_target += 1
    return n_tol, n_target


@njit(cache=True)
def _local_finish(offsets, entry_contact, c_ent, entry_bubble, G, gofs, radii, F, g, target,
                  max_updates, touched):
    """Drive every |P(g)_c| below ``target`` by exact coordinate ascent on Π*, starting
    from the contacts above it (Gauss-Seidel with a work queue). Returns (updates, n):
    updates = −1 when ``max_updates`` ran out first (F and g are still valid then: every
    update raises Π*, a concave function, so the global iteration can go on from there).

    Moving F_c by ΔF changes x of every other entry e' of its bubbles by −G_e'e ΔF/R_b
    (eq. interactionlaw), so g of their contacts by −G_e'e ΔF; those above ``target``
    join the queue. g is kept up to date incrementally. ``touched`` (N,) int32: on return
    touched[:n] lists the n bubbles whose forces changed (n is the second value returned),
    all the caller has to evaluate again
    (:func:`mwsim.engine.inner_evaluate._evaluate_bubbles`)."""
    m = F.shape[0]
    queue = np.empty(m, dtype=np.int32)
    queued = np.zeros(m, dtype=np.bool_)
    head = 0
    n = 0
    for c in range(m):
        if _violation(F, g, c) > target:
            queue[n] = c
            queued[c] = True
            n += 1
    rs = np.empty(2)
    updates = 0
    nt = 0
    seen = np.zeros(offsets.shape[0] - 1, dtype=np.bool_)
    while n > 0:
        c = queue[head]
        head = head + 1 if head + 1 < m else 0
        n -= 1
        queued[c] = False
        if not (_violation(F, g, c) > target):
            continue
        if updates >= max_updates:
            return -1, nt
        updates += 1
        dF = _coordinate_max(offsets, entry_contact, c_ent, entry_bubble, G, gofs, radii, F,
                             g, c, rs)
        Fold = F[c]
        Fnew = Fold + dF
        if Fnew < 0.0:
            Fnew = 0.0
        F[c] = Fnew
        dF = Fnew - Fold
        if dF == 0.0:
            continue
        for q in range(2):
            e = c_ent[c, q]
            if e < 0:
                continue
            b = entry_bubble[e]
            if not seen[b]:
                seen[b] = True
                touched[nt] = b
                nt += 1
            R = radii[b]
            g[c] += R * (s(Fnew / R) - s(Fold / R))
            lo = offsets[b]
            k = offsets[b + 1] - lo
            i = e - lo
            base = gofs[b]
            for j in range(k):
                if j == i:
                    continue
                c2 = entry_contact[lo + j]
                g[c2] -= G[base + _pk(i, j, k)] * dF
                if c2 != c and not queued[c2] and _violation(F, g, c2) > target:
                    tail = head + n
                    queue[tail if tail < m else tail - m] = c2
                    queued[c2] = True
                    n += 1
    return updates, nt

