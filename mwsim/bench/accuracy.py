"""The accuracy sections of ``mwsim bench``: model error and Surface Evolver.

* :func:`model_error`: two-body and harmonic against Morse-Witten on capillary unit cells
  (closed forms and engine) and on a small random packing (forces, lengths, pressure).
* :func:`evolver_section`: Morse-Witten against Surface Evolver's virtual-work forces for
  the unit cell at a few lengths L_B (skipped with a note when Evolver is absent).

Each returns a JSON-ready dict. Units: lengths R0, forces γR0 (γ = 1), pressures γ/R0.
"""

from __future__ import annotations

import numpy as np

from mwsim.bench.measure import CONFINEMENT, PERIOD, _capillary_scene, load_average

def capillary_model_error(confinements=(0.83, 0.91, 0.97), points: int = 12) -> dict:
    """Closed forms: two-body (Lacasse, z = 6) against Morse-Witten on the unit cell, for f_B
    from 0.05 to 0.98 of the MW validity limit min(f_B*, 1): the largest error of L_B/2R0
    and the largest relative error of f_C (eqs. XBF4, XCf3 against eq. masonlaw)."""
    from mwsim.theory.capillary import (
        axial_length,
        two_body_prediction,
        validity_limit,
        wall_force,
    )

    curves = []
    for c in confinements:
        top = min(validity_limit(c), 1.0) * 0.98
        fb = np.linspace(0.05, top, points)
        L_mw = np.asarray(axial_length(fb, c, warn=False), dtype=float)
        fC_mw = np.asarray(wall_force(fb, c), dtype=float)
        tb = two_body_prediction(fb, c)
        L_tb = np.broadcast_to(np.asarray(tb.L_B_over_2R0, dtype=float), fb.shape)
        fC_tb = np.broadcast_to(np.asarray(tb.f_C, dtype=float), fb.shape)
        curves.append({"confinement": c, "f_B": fb.tolist(), "L_B_mw": L_mw.tolist(),
                       "L_B_two_body": L_tb.tolist(), "f_C_mw": fC_mw.tolist(),
                       "f_C_two_body": fC_tb.tolist(),
                       "max_f_C_mw": float(np.max(fC_mw)),
                       "max_err_L_B": float(np.max(np.abs(L_tb - L_mw))),
                       "max_rel_err_f_C": float(np.max(np.abs(fC_tb - fC_mw) / fC_mw))})
    return {"curves": curves}


def _contact_map(res) -> dict:
    """Contact force f (γR0) of a relaxation's contacts by identity (a, b, wall, shift)."""
    t = res.contacts
    return {(int(t.a[c]), int(t.b[c]), int(t.wall[c]), tuple(int(s) for s in t.shift[c])):
            float(t.force[c]) for c in range(len(t))}


def _force_errors(ref: dict, other: dict) -> dict:
    """Contact counts and force errors (γR0; a contact missing on one side counts as 0) of
    ``other`` against ``ref`` (both from :func:`_contact_map`)."""
    keys = sorted(set(ref) | set(other))
    fr = np.array([ref.get(k, 0.0) for k in keys])
    fo = np.array([other.get(k, 0.0) for k in keys])
    scale = float(np.mean(fr[fr > 0])) if np.any(fr > 0) else 1.0
    d = np.abs(fo - fr)
    return {"contacts_ref": len(ref), "contacts": len(other),
            "contacts_only_one": len(set(ref) ^ set(other)),
            "max_abs_force_err": float(d.max(initial=0.0)),
            "mean_abs_force_err": float(d.mean()) if d.size else 0.0,
            "mean_force_ref": scale,
            "rel_mean_force_err": float(d.mean() / scale) if d.size else 0.0}


def engine_model_error(models=("two-body", "harmonic"), *, confinement: float = CONFINEMENT,
                       period: float = PERIOD, train_count: int = 4,
                       packing_count: int = 32, seed: int = 0) -> dict:
    """Each pairwise model against Morse-Witten in the engine: the periodic capillary train
    (wall and neighbour forces, L_B) and a random packing at φ = 0.72 (contact forces matched
    by identity, virial pressure, positions)."""
    from mwsim.engine.relax import relax
    from mwsim.scenes.builders import random_packing

    scenes = {"capillary_train": _capillary_scene(train_count, confinement, period),
              "packing": random_packing(packing_count, 0.72, 0.1, seed=seed)}
    out = {}
    for name, sc in scenes.items():
        ref = relax(sc, "morse-witten", method="newton", force_tol=1e-10, warn=False)
        rm = _contact_map(ref)
        entry = {"N": int(sc.positions.shape[0]), "reference_converged": bool(ref.converged),
                 "models": {}}
        for m in models:
            r = relax(sc, m, method="newton", force_tol=1e-10, warn=False)
            e = _force_errors(rm, _contact_map(r))
            e["converged"] = bool(r.converged)
            d = r.positions - ref.positions
            if sc.box.any_periodic:
                d = sc.box.minimum_image(d)
            e["max_displacement"] = float(np.max(np.linalg.norm(d, axis=1)))
            if ref.pressure is not None and r.pressure is not None:
                e["pressure_ref"] = float(ref.pressure)
                e["pressure"] = float(r.pressure)
                e["rel_pressure_err"] = float(abs(r.pressure - ref.pressure) / abs(ref.pressure))
            if ref.axial_length is not None and r.axial_length is not None:
                e["max_err_L_B"] = float(np.max(np.abs(np.asarray(r.axial_length)
                                                       - np.asarray(ref.axial_length))))
            ref_wall = ref.contacts.force[ref.contacts.b < 0]
            wall = r.contacts.force[r.contacts.b < 0]
            if ref_wall.size and wall.size:
                e["mean_wall_force_ref"] = float(ref_wall.mean())
                e["mean_wall_force"] = float(wall.mean())
            entry["models"][m] = e
        out[name] = entry
    return out


def model_error(*, train_count=4, packing_count=32, progress=None) -> dict:
    """The model-error section: :func:`capillary_model_error` (closed forms) and
    :func:`engine_model_error` on a periodic train of ``train_count`` bubbles and a random
    packing of ``packing_count``; ``progress(label)`` is called once when done."""
    out = {"capillary_closed_form": capillary_model_error(),
           "engine": engine_model_error(train_count=train_count, packing_count=packing_count)}
    if progress:
        progress("model error")
    out["load_average"] = load_average()
    return out


# --------------------------------------------------------------------------- evolver

def evolver_section(lengths=(1.9, 1.8), level: int = 1, confinement: float = 0.95,
                    progress=None) -> dict:
    """Unit cell at W_C/2R0 = ``confinement`` and each L_B in ``lengths`` (R0): Surface
    Evolver's virtual-work forces at refinement ``level`` against Morse-Witten's
    (solve_bubble on the cell's planes). Skipped (with the reason) without Evolver."""
    from mwsim.evolver.datafile import cell_from_scenario
    from mwsim.evolver.run import EvolverNotFound, find_evolver, run_cell

    try:
        exe = find_evolver()
    except EvolverNotFound as exc:
        return {"skipped": True, "note": f"Surface Evolver not found: {exc}", "rows": []}
    rows = []
    for L in lengths:
        cell = cell_from_scenario({"scene": {"kind": "capillary_train", "name": f"L_B={L}"},
                                   "bubbles": {"count": 1, "radius": 1.0},
                                   "capillary": {"confinement": confinement, "period": L}})
        res = run_cell(cell, levels=level, evolver=exe, timeout=600)
        fin = res.final
        per_group = {}
        for p in fin.planes:
            g = per_group.setdefault(p.group, {"force_vw": [], "force_mw": p.force_mw,
                                               "force_pA": []})
            g["force_vw"].append(p.force_vw)
            g["force_pA"].append(p.force_pA)
        groups = {}
        for g, v in per_group.items():
            fvw = float(np.mean(v["force_vw"]))
            fmw = v["force_mw"]
            groups[g] = {"force_vw": fvw, "force_pA": float(np.mean(v["force_pA"])),
                         "force_mw": fmw,
                         "rel_err_mw": None if fmw is None or fvw == 0 else (fmw - fvw) / fvw}
        rows.append({"L_B": L, "confinement": confinement, "level": level,
                     "facets_full": fin.facets_full, "seconds": fin.wall_time,
                     "groups": groups, "mw_note": res.mw_note})
        if progress:
            progress(f"evolver L_B={L}")
    return {"skipped": False, "evolver": exe, "rows": rows, "load_average": load_average()}
