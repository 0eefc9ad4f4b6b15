r"""Quasi-static compression and decompression of a periodic packing.

Each step maps the last relaxed state affinely to the next gas fraction
(:func:`mwsim.protocols.packing.rescaled`: box and centres, in 3D by (φ/φ')^(1/3), in a
monolayer x and y by (φ₂/φ₂')^(1/2)) and relaxes it from there, the law's iterative solve
warm-started from the last state's contact forces (matched by contact identity: the
affine map keeps every contact's periodic image). One :class:`State` per step, from
``gas_fraction[0]`` to ``gas_fraction[1]`` in steps of ``step``; where the law has no
solution at the next gas fraction (ModelValidityError, ContactGeometryError) or the
relaxation does not converge, the protocol ends there, keeps every state reached and says
where and why in ``stopped`` (:class:`mwsim.protocols.result.Stopped`). With ``moduli``
each state also gets its elastic constants (:mod:`mwsim.protocols.moduli`: 12 more
relaxations per state, warm-started from it).
"""

from __future__ import annotations

import math

import numpy as np

from mwsim.engine.forcefield import ForceField
from mwsim.engine.relax import RelaxOptions, relax
from mwsim.errors import ContactGeometryError, InputError, ModelValidityError
from mwsim.models import get_law
from mwsim.protocols.packing import check_protocol_scene, rescaled
from mwsim.protocols.result import ProtocolResult, Stopped
from mwsim.protocols.state import observe

#: relax settings of a protocol unless ``options`` says otherwise (L-BFGS, the fastest
#: method for MW packings; validity is reported per state instead of warned about)
DEFAULT_OPTIONS = {"method": "lbfgs", "force_tol": 1e-10, "warn": False}
#: directions of the gas-fraction protocols
DIRECTIONS = {"compress": 1.0, "decompress": -1.0}


def protocol_options(options: RelaxOptions | None = None, **changes) -> RelaxOptions:
    """The relax options of a protocol: ``options`` (default DEFAULT_OPTIONS) with
    ``changes``."""
    base = RelaxOptions(**DEFAULT_OPTIONS) if options is None else options
    return base.replace(**changes) if changes else base


def gas_fraction_steps(kind: str, gas_fraction, step) -> np.ndarray:
    """The gas fractions start, start ± step, …, stop of a ``kind`` protocol (the last one
    is stop itself). InputError for a step ≤ 0, a value outside (0, 1) or a stop on the
    wrong side of the start for ``kind``."""
    if kind not in DIRECTIONS:
        raise InputError(f"kind {kind!r} not a gas-fraction protocol; allowed: "
                         f"{', '.join(DIRECTIONS)}")
    try:
        start, stop = (float(v) for v in gas_fraction)
    except (TypeError, ValueError):
        raise InputError(f"{kind}: gas_fraction must be [start, stop], got "
                         f"{gas_fraction!r}") from None
    for name, v in (("start", start), ("stop", stop)):
        if not 0 < v < 1:
            raise InputError(f"{kind}: gas_fraction {name} = {v!r} must lie in (0, 1)")
    step = float(step)
    if not (math.isfinite(step) and step > 0):
        raise InputError(f"{kind}: step = {step!r} must be > 0 (its direction comes from "
                         f"kind)")
    sign = DIRECTIONS[kind]
    if sign * (stop - start) < 0:
        raise InputError(f"{kind}: gas_fraction = [{start}, {stop}]: the stop must be "
                         f"{'above' if sign > 0 else 'below'} the start")
    n = int(math.ceil(abs(stop - start) / step - 1e-9))
    values = start + sign * step * np.arange(n + 1)
    values[-1] = stop
    return values


def relax_warm(scene, law, options: RelaxOptions, previous=None):
    """``relax(scene, law, options)``, an iterative law's solve warm-started from the
    contact forces of ``previous`` (a RelaxResult of the state before, or None)."""
    ff = None
    if previous is not None and law.warm_start:
        ff = ForceField(scene, law, neighbours=options.neighbours,
                        inner_tol=options.inner_tol, adaptive_inner=True)
        t = previous.contacts
        ff.seed_warm_start(t.a, t.b, t.wall, t.shift, t.force)
    return relax(scene, law, options.replace(force_field=ff))


def _no_solution(exc, phi, last, law) -> Stopped:
    """The Stopped of a law with no solution at gas fraction ``phi`` (``exc`` its
    ModelValidityError or ContactGeometryError; ``last`` the last State, or None)."""
    where = ("" if getattr(exc, "bubble", None) is None else
             f" at bubble {exc.bubble}" + (f", contacts {list(exc.contacts)}"
                                           if exc.contacts else ""))
    reached = ("no state reached" if last is None else
               f"last state at gas fraction {last.gas_fraction:.6g} "
               f"(validity margin {last.validity['margin']:.4g})")
    return Stopped("no_solution", phi, getattr(exc, "bubble", None),
                   tuple(getattr(exc, "contacts", ())),
                   None if last is None else last.validity["margin"],
                   f"the {law.name} law has no solution at gas fraction {phi:.6g}{where}: "
                   f"{' '.join(str(exc).split())}; {reached}")


def _not_converged(res, phi, last) -> Stopped:
    """The Stopped of a relaxation ``res`` that did not converge at gas fraction ``phi``."""
    mag = np.linalg.norm(res.residual_forces, axis=1) if res.residual_forces.size else None
    bubble = None if mag is None else int(np.argmax(mag))
    return Stopped("not_converged", phi, bubble, (),
                   None if last is None else last.validity["margin"],
                   f"the relaxation at gas fraction {phi:.6g} did not converge: {res.reason}")


def measured_moduli(result, law, options: RelaxOptions, strain=None) -> dict:
    """The elastic constants of a relaxed state as its ``moduli`` entry
    (:func:`mwsim.protocols.moduli.elastic_constants`; ``strain`` ε or None: automatic),
    or {"G": None, "K": None, "C": None, "error": why} where a strained relaxation has no
    solution or does not converge."""
    from mwsim.protocols.moduli import elastic_constants

    try:
        return elastic_constants(result, law, options, strain=strain).to_dict()
    except (ModelValidityError, ContactGeometryError, InputError) as exc:
        return {"G": None, "K": None, "C": None, "error": " ".join(str(exc).split())}


def walk(scene, law, targets, options: RelaxOptions, *, kind: str, previous=None,
         observer=None, result: ProtocolResult | None = None,
         stop: float | None = None, moduli: bool = False,
         moduli_strain: float | None = None) -> ProtocolResult:
    """Relax ``scene`` mapped to each gas fraction of ``targets`` in turn (module
    docstring), warm-started from ``previous`` (a RelaxResult) for the first one.
    ``observer(state)`` is called after each state; ``result`` is extended if given;
    ``stop``: the protocol's stop value (default the last of ``targets``); ``moduli``:
    measure each state's elastic constants too (:func:`measured_moduli`, strain
    ``moduli_strain``)."""
    out = result if result is not None else ProtocolResult(kind, law.name)
    current = scene
    for phi in targets:
        trial = rescaled(current, phi)
        try:
            res = relax_warm(trial, law, options, previous)
        except (ModelValidityError, ContactGeometryError) as exc:
            out.stopped = _no_solution(exc, float(phi), out.last, law)
            return out
        if not res.converged:
            out.stopped = _not_converged(res, float(phi), out.last)
            return out
        state = observe(res, res.scene, options.force_tol)
        if moduli:
            state.moduli = measured_moduli(res, law, options, moduli_strain)
        out.states.append(state)
        if observer is not None:
            observer(state)
        previous, current = res, res.scene
    last = out.last
    stop = float(targets[-1] if stop is None else stop)
    out.stopped = Stopped("end", stop, None, (),
                          None if last is None else last.validity["margin"],
                          f"reached the stop value gas fraction {stop:.6g}")
    return out


def _gas_fraction_protocol(kind, scene, model, gas_fraction, step, options, observer,
                           previous, moduli, moduli_strain):
    check_protocol_scene(scene)
    targets = gas_fraction_steps(kind, gas_fraction, step)
    law = get_law(model).for_scene(scene)
    if moduli:
        from mwsim.protocols.moduli import check_moduli_scene, check_strain

        check_moduli_scene(scene)
        check_strain(moduli_strain)
    return walk(scene, law, targets, protocol_options(options), kind=kind,
                previous=previous, observer=observer, moduli=moduli,
                moduli_strain=moduli_strain)


def compress(scene, model="morse-witten", gas_fraction=(0.7, 0.9), step=0.005, *,
             options: RelaxOptions | None = None, observer=None, previous=None,
             moduli: bool = False, moduli_strain: float | None = None) -> ProtocolResult:
    """Quasi-static compression of ``scene`` (3D periodic or a monolayer between plates)
    from ``gas_fraction[0]`` up to ``gas_fraction[1]`` in steps of ``step`` (module
    docstring; monolayers step φ₂).

    ``model``: a law name or object; ``options``: RelaxOptions of each relaxation
    (default DEFAULT_OPTIONS: L-BFGS to force_tol 1e-10 γR0); ``observer(state)`` after
    each state; ``previous``: a RelaxResult whose contact forces warm-start the first
    relaxation (a resumed protocol); ``moduli``: each state's elastic constants too (3D
    periodic scenes; 12 more relaxations per state, strain ``moduli_strain`` or
    automatic). Returns a ProtocolResult with ``states`` and ``stopped``; ends early,
    cleanly, where the law has no solution.
    """
    return _gas_fraction_protocol("compress", scene, model, gas_fraction, step, options,
                                  observer, previous, moduli, moduli_strain)


def decompress(scene, model="morse-witten", gas_fraction=(0.9, 0.7), step=0.005, *,
               options: RelaxOptions | None = None, observer=None, previous=None,
               moduli: bool = False, moduli_strain: float | None = None) -> ProtocolResult:
    """Quasi-static decompression from ``gas_fraction[0]`` down to ``gas_fraction[1]``
    (see :func:`compress`)."""
    return _gas_fraction_protocol("decompress", scene, model, gas_fraction, step, options,
                                  observer, previous, moduli, moduli_strain)
