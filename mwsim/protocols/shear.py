r"""Athermal quasi-static (AQS) simple shear of a periodic 3D packing.

The strain is simple shear x += γ y along the box axes, the convention of G = dσ_xy/dγ
(docs/moduli.md). The scene is mapped affinely to the first strain ``strain[0]`` and
relaxed; each further step maps the last relaxed state (box and centres) by
F = I + Δγ e_x e_yᵀ (:func:`mwsim.geometry.box.deform`) and relaxes it from there, the
law's iterative solve warm-started from the last state's contact forces. The box tilt is
xy = γ L_y re-wrapped into [−L_x/2, L_x/2) (:meth:`mwsim.geometry.box.Box.rewrapped`,
docs/box.md); where a step re-wraps it, the warm-start contacts are remapped to the new
lattice basis (:func:`mwsim.geometry.contact_table.remap_contacts`), so the warm start
survives the flip. One :class:`mwsim.protocols.state.State` per strain, with ``strain``
set; a law with no solution at the next strain, or a relaxation that does not converge,
ends the protocol there (``stopped`` "no_solution" / "not_converged"), every state
reached kept.

Summary (:func:`shear_summary`, stresses in γ/R0, σ the virial Cauchy stress, tension
positive):

* ``yield_stress``: the mean σ_xy over the states with YIELD_WINDOW[0] ≤ |γ| ≤
  YIELD_WINDOW[1] (strain 0.5–1), None where the run reaches none of them;
* ``peak_stress``, ``peak_strain``: the state of the largest s σ_xy, s = ±1 the
  direction of the strain (start → stop);
* ``events``: plastic events, the steps k → k+1 where s σ_xy falls by more than
  ``drop_tol`` (default DROP_FRACTION × Π₀, Π₀ the pressure of the first state: far above
  the stress noise force_tol-relaxation leaves, far below the drop of a rearrangement),
  each with ``strain`` (of state k+1), ``stress_drop`` (> 0) and ``swaps``: the loaded
  bubble–bubble contacts gained plus those lost between the two states. Contacts are
  compared by bubble pair and periodic image, the image shift written in the basis of the
  unsheared box (so a tilt re-wrap is no swap).

docs/shear.md.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np

from mwsim.errors import ContactGeometryError, InputError, ModelValidityError
from mwsim.geometry.box import deform
from mwsim.geometry.contact_table import remap_contacts
from mwsim.geometry.contacts import ContactSet
from mwsim.models import get_law
from mwsim.protocols.packing import gas_fraction, is_periodic_3d
from mwsim.protocols.quasistatic import protocol_options, relax_warm
from mwsim.protocols.result import ProtocolResult, Stopped
from mwsim.protocols.state import observe

#: the strain window of the yield stress, |γ| (docs/shear.md "Yield stress")
YIELD_WINDOW = (0.5, 1.0)
#: default event threshold as a fraction of the first state's pressure Π₀
DROP_FRACTION = 1e-3


def check_shear_scene(scene) -> None:
    """InputError unless ``scene``'s box is periodic along x, y and z."""
    if not is_periodic_3d(scene):
        raise InputError(f"shear: needs a box periodic along x, y and z; got {scene.box!r}")


def strain_steps(strain, step) -> np.ndarray:
    """The strains start, start ± step, …, stop (the last is stop itself; the sign from
    start → stop, ``step`` its magnitude). InputError for a step that is not finite and
    > 0 or strains that are not two finite numbers."""
    try:
        start, stop = (float(v) for v in strain)
    except (TypeError, ValueError):
        raise InputError(f"shear: strain must be [start, stop], got {strain!r}") from None
    if not (math.isfinite(start) and math.isfinite(stop)):
        raise InputError(f"shear: strain = {strain!r} must be finite")
    step = float(step)
    if not (math.isfinite(step) and step > 0):
        raise InputError(f"shear: step = {step!r} must be > 0 (a magnitude: its sign comes "
                         f"from strain = [start, stop])")
    sign = 1.0 if stop >= start else -1.0
    n = int(math.ceil(abs(stop - start) / step - 1e-9))
    values = start + sign * step * np.arange(n + 1)
    values[-1] = stop
    return values


def shear_gradient(gamma: float) -> np.ndarray:
    """F = I + γ e_x e_yᵀ: simple shear x += γ y."""
    F = np.eye(3)
    F[0, 1] = float(gamma)
    return F


def sheared(scene, previous, gamma: float):
    """(scene, warm start): ``scene`` mapped by x += γ y (box and centres), its tilt
    re-wrapped, and the contacts of ``previous`` (a RelaxResult or None) with their image
    shifts in the re-wrapped basis, in the form :func:`relax_warm` takes."""
    out = deform(scene, shear_gradient(gamma), rewrap=False)
    box, M = out.box.rewrapped()
    if box is out.box:
        return out, previous
    out = dataclasses.replace(out, box=box)
    if previous is None:
        return out, None
    t = previous.contacts
    cs = remap_contacts(_contact_set(t), M)
    warm = SimpleNamespace(contacts=SimpleNamespace(a=t.a, b=t.b, wall=t.wall, shift=cs.shift,
                                                    force=t.force))
    return out, warm


def _contact_set(t) -> ContactSet:
    """The ContactSet of contact table ``t`` (a, b, wall, shift; normal and distance where
    it has them, else zero: a warm start read from a trajectory frame carries none, and
    the re-wrap of the shifts does not use them)."""
    n = len(t.a)
    normal = getattr(t, "normal", None)
    distance = getattr(t, "distance", None)
    return ContactSet(np.asarray(t.a, np.int64), np.asarray(t.b, np.int64),
                      np.asarray(t.wall, np.int64), np.asarray(t.shift, np.int64).reshape(-1, 3),
                      np.zeros((n, 3)) if normal is None else
                      np.asarray(normal, np.float64).reshape(-1, 3),
                      np.zeros(n) if distance is None else np.asarray(distance, np.float64),
                      np.zeros(n))


def reference_shifts(table, box, reference_edges, gamma: float) -> np.ndarray:
    """(n, 3) int: the image shifts of ``table`` (in ``box``'s basis, at strain γ) in the
    basis of the unsheared box ``reference_edges`` (rows a, b, c): the sheared reference
    basis is U = reference_edges · Fᵀ, ``box.edges`` = M U with M integer, s_ref = s · M."""
    U = np.asarray(reference_edges, np.float64) @ shear_gradient(gamma).T
    M = np.rint(np.asarray(box.edges) @ np.linalg.inv(U)).astype(np.int64)
    return np.asarray(table.shift, np.int64).reshape(-1, 3) @ M


def contact_keys(table, box, reference_edges, gamma: float) -> set:
    """The loaded bubble–bubble contacts of ``table`` as {(a, b, s_x, s_y, s_z)}, the shift
    in the unsheared basis (:func:`reference_shifts`), a ≤ b, a bubble's contact with its
    own image oriented with the first non-zero shift component > 0."""
    s = reference_shifts(table, box, reference_edges, gamma)
    a, b = np.asarray(table.a), np.asarray(table.b)
    keep = (b >= 0) & (np.asarray(table.force) > 0)
    keys = set()
    for i in np.flatnonzero(keep):
        ai, bi, si = int(a[i]), int(b[i]), s[i]
        if ai > bi:
            ai, bi, si = bi, ai, -si
        elif ai == bi:
            nz = si[np.flatnonzero(si)]
            if nz.size and nz[0] < 0:
                si = -si
        keys.add((ai, bi, int(si[0]), int(si[1]), int(si[2])))
    return keys


def shear_summary(strains, stresses, pressure0, keys, *, drop_tol: float | None = None
                  ) -> dict:
    """{"yield_stress", "peak_stress", "peak_strain", "events", "drop_tol"} of a stress–
    strain curve (module docstring): ``strains`` (n,), ``stresses`` σ_xy (n,) in γ/R0,
    ``pressure0`` Π of the first state, ``keys`` the :func:`contact_keys` of each state."""
    g = np.asarray(strains, np.float64)
    s = np.asarray(stresses, np.float64)
    if g.size == 0:
        return {"yield_stress": None, "peak_stress": None, "peak_strain": None,
                "events": [], "drop_tol": drop_tol}
    sign = 1.0 if g[-1] >= g[0] else -1.0
    tol = DROP_FRACTION * abs(float(pressure0)) if drop_tol is None else float(drop_tol)
    window = (np.abs(g) >= YIELD_WINDOW[0] - 1e-12) & (np.abs(g) <= YIELD_WINDOW[1] + 1e-12)
    k = int(np.argmax(sign * s))
    events = []
    for i in range(g.size - 1):
        drop = sign * (s[i] - s[i + 1])
        if drop > tol:
            events.append({"strain": float(g[i + 1]), "stress_drop": float(drop),
                           "swaps": len(keys[i] ^ keys[i + 1])})
    return {"yield_stress": float(s[window].mean()) if window.any() else None,
            "peak_stress": float(s[k]), "peak_strain": float(g[k]), "events": events,
            "drop_tol": tol}


@dataclass
class ShearResult(ProtocolResult):
    """A :class:`ProtocolResult` of kind "shear" with its ``shear`` summary
    (:func:`shear_summary`)."""

    shear: dict | None = None

    def to_dict(self) -> dict:
        """ProtocolResult's form and "shear"."""
        out = super().to_dict()
        out["shear"] = self.shear
        return out


@dataclass
class ShearResume:
    """Where a resumed shear walk goes on (``mwsim run --resume``, mwsim.protocols.run):
    ``states`` the States reached before (``strain`` set, in order from the first),
    ``keys`` their :func:`contact_keys`, ``scene`` the last one's packing (positions and
    tilted box as its trajectory frame stores them) and ``previous`` its warm start (the
    frame's contacts: a, b, wall, shift, force in γR0)."""

    states: list
    keys: list
    scene: object
    previous: object


def _stopped(reason, phi, last, message, bubble=None, contacts=()) -> Stopped:
    """A Stopped at gas fraction ``phi`` (shear keeps it), ``last`` the last State."""
    return Stopped(reason, float(phi), bubble,
                   tuple(contacts), None if last is None else last.validity.get("margin"),
                   message)


def shear_walk(scene, law, targets, options, *, observer=None, previous=None,
               drop_tol: float | None = None, resume: ShearResume | None = None
               ) -> ShearResult:
    """Relax ``scene`` sheared to each strain of ``targets`` in turn (module docstring; the
    scene's own box is strain 0), warm-started from ``previous`` for the first one.
    ``resume``: the states already reached (the first ``len(resume.states)`` of
    ``targets``); the walk goes on from the last of them and its summary covers all."""
    out = ShearResult("shear", law.name)
    reference_edges = np.array(scene.box.edges)
    current, gamma, keys = scene, 0.0, []
    phi = gas_fraction(scene)
    if resume is not None and resume.states:
        out.states.extend(resume.states)
        keys = list(resume.keys)
        current, previous, gamma = resume.scene, resume.previous, float(out.last.strain)
    for target in targets[len(out.states):]:
        trial, warm = sheared(current, previous, float(target) - gamma)
        try:
            res = relax_warm(trial, law, options, warm)
        except (ModelValidityError, ContactGeometryError) as exc:
            out.stopped = _stopped("no_solution", phi, out.last,
                                   f"the {law.name} law has no solution at strain "
                                   f"{float(target):.6g}: {' '.join(str(exc).split())}",
                                   getattr(exc, "bubble", None), getattr(exc, "contacts", ()))
            break
        if not res.converged:
            out.stopped = _stopped("not_converged", phi, out.last,
                                   f"the relaxation at strain {float(target):.6g} did not "
                                   f"converge: {res.reason}")
            break
        state = observe(res, res.scene, options.force_tol)
        state.strain = float(target)
        out.states.append(state)
        keys.append(contact_keys(res.contacts, res.scene.box, reference_edges, float(target)))
        if observer is not None:
            observer(state)
        previous, current, gamma = res, res.scene, float(target)
    else:
        out.stopped = _stopped("end", phi, out.last,
                               f"reached the stop value strain {float(targets[-1]):.6g}")
    out.shear = shear_summary([st.strain for st in out.states],
                              [st.stress[0, 1] for st in out.states],
                              out.states[0].pressure if out.states else 0.0, keys,
                              drop_tol=drop_tol)
    return out


def shear(scene, model="morse-witten", strain=(0.0, 1.0), step=1e-3, *, options=None,
          observer=None, previous=None, drop_tol: float | None = None) -> ShearResult:
    """AQS simple shear x += γ y of ``scene`` (periodic along x, y and z; its box is strain
    0) from ``strain[0]`` to ``strain[1]`` in steps of magnitude ``step`` (module
    docstring).

    ``model``: a law name or object; ``options``: RelaxOptions of each relaxation (default
    the protocols' DEFAULT_OPTIONS); ``observer(state)`` after each state; ``previous``: a
    RelaxResult of ``scene`` whose contact forces warm-start the first relaxation;
    ``drop_tol``: the stress drop (γ/R0) that makes a plastic event (default DROP_FRACTION
    Π₀). Returns a :class:`ShearResult`; ends early, cleanly, where the law has no
    solution.
    """
    check_shear_scene(scene)
    targets = strain_steps(strain, step)
    law = get_law(model).for_scene(scene)
    return shear_walk(scene, law, targets, protocol_options(options), observer=observer,
                      previous=previous, drop_tol=drop_tol)
