"""The same scene under several models (``mwsim compare``): per-contact and per-bubble differences.

``compare_models(scenario, models)`` relaxes the scenario's scene under each model (the first
is the reference) and returns a :class:`Comparison` with, per model,

* per bubble: position (scene length unit), axial length L_B (capillary scenes), the largest
  and the total contact force on the bubble (f = F/γR_b), and its displacement |Δr| from the
  reference's position;
* per contact, over the union of every model's loaded contacts matched by identity
  (a, b, wall, periodic shift): the force F in γR0 (0 where a model leaves it open);
* the pressure (γ/R0) where the scene defines one (see mwsim.runner);
* its validity report (mwsim.engine.validity): a model whose contacts lie outside its own
  range (f > 1, or for a pairwise law an overlap past ξ₁ ≈ 0.19, docs/models.md
  "Validity") is compared outside the regime the comparison means, which the table and
  the JSON say.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from mwsim.errors import InputError


@dataclass
class Comparison:
    """One scenario relaxed under several laws: per-law results, pressures (γ/R0),
    convergence, and the contact-by-contact differences against the first law."""

    models: list
    reference: str
    per_bubble: dict          # model -> {quantity: (N,) array}
    contact_keys: list        # union of contact identities, in table order
    per_contact: dict         # model -> (M,) forces γR0
    pressure: dict            # model -> float | None
    converged: dict           # model -> bool
    reasons: dict = field(default_factory=dict)
    validity: dict = field(default_factory=dict)   # model -> ValidityReport

    def differences(self) -> dict:
        """model -> {quantity: max |model − reference|} (and contact force)."""
        out = {}
        ref = self.per_bubble[self.reference]
        for m in self.models:
            if m == self.reference:
                continue
            d = {}
            for q, v in self.per_bubble[m].items():
                if q in ref and v is not None and ref[q] is not None and q != "displacement":
                    d[q] = float(np.max(np.abs(np.asarray(v) - np.asarray(ref[q])))) if len(v) else 0.0
            d["displacement"] = float(np.max(self.per_bubble[m]["displacement"], initial=0.0))
            fc = self.per_contact[m] - self.per_contact[self.reference]
            d["contact_force"] = float(np.max(np.abs(fc), initial=0.0))
            pr, pm = self.pressure[self.reference], self.pressure[m]
            d["pressure"] = None if pr is None or pm is None else abs(pm - pr)
            out[m] = d
        return out


def _key(table, c):
    return (int(table.a[c]), int(table.b[c]), int(table.wall[c]), tuple(int(s) for s in table.shift[c]))


def compare_models(scenario, models) -> Comparison:
    """Relax ``scenario`` under each of ``models`` (names or aliases); see the module doc."""
    from mwsim.models import canonical_model_name
    from mwsim.runner import _ContactView, run_scenario, scene_pressure

    models = [canonical_model_name(m) for m in models]
    if len(models) < 2 or len(set(models)) != len(models):
        raise InputError(f"--models: give two or more different models, got {','.join(models)}")
    results, per_bubble, pressure, conv, reasons, validity = {}, {}, {}, {}, {}, {}
    for m in models:
        out = run_scenario(scenario, model=m, trajectory="")
        if out.result is None:
            raise InputError(f"model {m}: no solution for this scene: {out.error}")
        results[m] = out.result
        pressure[m] = scene_pressure(out.scene, _ContactView(out.result.contacts),
                                     out.result.contacts.force)
        conv[m] = bool(out.result.converged)
        reasons[m] = out.result.reason
        validity[m] = out.result.validity
    scale = scenario.R0
    ref = models[0]
    n = results[ref].positions.shape[0]
    keys = []
    seen = set()
    for m in models:
        t = results[m].contacts
        for c in range(len(t)):
            k = _key(t, c)
            if k not in seen:
                seen.add(k)
                keys.append(k)
    index = {k: i for i, k in enumerate(keys)}
    per_contact = {}
    for m in models:
        r = results[m]
        t = r.contacts
        F = np.zeros(len(keys))
        fmax = np.zeros(n)
        ftot = np.zeros(n)
        for c in range(len(t)):
            F[index[_key(t, c)]] = t.force[c]
            for bub, f in ((int(t.a[c]), t.f_a[c]), (int(t.b[c]), t.f_b[c])):
                if bub >= 0:
                    fmax[bub] = max(fmax[bub], f)
                    ftot[bub] += f
        per_contact[m] = F
        d = r.positions - results[ref].positions
        if r.scene is not None and r.scene.box.any_periodic:
            d = r.scene.box.minimum_image(d)
        q = {"max_force": fmax, "total_force": ftot,
             "displacement": np.linalg.norm(d, axis=1) * scale}
        if r.axial_length is not None:
            q["axial_length"] = np.asarray(r.axial_length) * scale
        per_bubble[m] = q
    return Comparison(models, ref, per_bubble, keys, per_contact, pressure, conv, reasons,
                      validity)


def comparison_json(cmp: Comparison) -> dict:
    """The ``mwsim compare --json`` object of ``cmp`` (lengths in the scene's unit, forces γR of each bubble)."""
    def arr(v):
        return [float(x) for x in np.asarray(v)]

    return {"models": cmp.models, "reference": cmp.reference, "converged": cmp.converged,
            "pressure": cmp.pressure,
            "bubbles": {m: {q: arr(v) for q, v in cmp.per_bubble[m].items()} for m in cmp.models},
            "contacts": [{"a": k[0], "b": k[1], "wall": k[2], "shift": list(k[3]),
                          "force": {m: float(cmp.per_contact[m][i]) for m in cmp.models}}
                         for i, k in enumerate(cmp.contact_keys)],
            "max_differences": cmp.differences(),
            "validity": {m: cmp.validity[m].to_dict() for m in cmp.models if m in cmp.validity}}


def comparison_table(cmp: Comparison, max_rows: int = 40) -> str:
    """Per-bubble table and the largest differences, as text."""
    ms = cmp.models
    qs = [q for q in ("axial_length", "max_force", "total_force") if q in cmp.per_bubble[cmp.reference]]
    head = ["id"] + [f"{q}[{m}]" for q in qs for m in ms] + [f"|Δr|[{m}]" for m in ms[1:]]
    rows = [head]
    n = len(cmp.per_bubble[cmp.reference]["max_force"])
    for i in range(min(n, max_rows)):
        row = [str(i)]
        row += [f"{cmp.per_bubble[m][q][i]:.6g}" for q in qs for m in ms]
        row += [f"{cmp.per_bubble[m]['displacement'][i]:.3g}" for m in ms[1:]]
        rows.append(row)
    widths = [max(len(r[k]) for r in rows) for k in range(len(head))]
    lines = ["  ".join(c.rjust(w) for c, w in zip(r, widths)) for r in rows]
    if n > max_rows:
        lines.append(f"... ({n - max_rows} more bubbles; --json for all)")
    lines.append("")
    lines.append("pressure (γ/R0): " + ", ".join(
        f"{m} {'n/a' if cmp.pressure[m] is None else format(cmp.pressure[m], '.6g')}" for m in ms))
    for m, d in cmp.differences().items():
        parts = ", ".join(f"{q} {v:.3g}" for q, v in d.items() if v is not None)
        lines.append(f"max |{m} − {cmp.reference}|: {parts}")
    for m in ms:
        if not cmp.converged[m]:
            lines.append(f"warning: {m} did not converge ({cmp.reasons[m]})")
    lines.extend(validity_lines(cmp))
    return "\n".join(lines)


def validity_lines(cmp: Comparison) -> list[str]:
    """One warning line per model whose result lies outside its own range."""
    from mwsim.models import get_law

    lines = []
    for m in cmp.models:
        v = cmp.validity.get(m)
        if v is not None and not v.ok:
            lines.append(f"warning: {m} is outside its range, so is the comparison: {v}; "
                         f"{get_law(m).validity_meaning()}")
    return lines


def comparison_figure(cmp: Comparison, path: str) -> str:
    """Per-bubble quantities of every model, and each against the reference (PNG)."""
    from mwsim.views.figures import compare_figure

    table = {m: {q: v for q, v in cmp.per_bubble[m].items() if q != "displacement"}
             for m in cmp.models}
    compare_figure(table, path, reference=cmp.reference,
                   title=f"per-bubble quantities under {', '.join(cmp.models)}")
    return path


# ---------------------------------------------------------------------------------------
# a [protocol] scene: the protocol run under each model


@dataclass
class ProtocolComparison:
    """One ``[protocol]`` scenario run under several laws: ``protocols`` (model ->
    :class:`mwsim.protocols.ProtocolResult`), the first model the reference, and
    ``stiffness`` (model -> the sentence saying which pairwise stiffness it uses and why;
    empty for many-body laws)."""

    models: list
    reference: str
    protocols: dict
    stiffness: dict

    @property
    def kind(self) -> str:
        """The protocol kind ("compress", "shear", ...) of the reference's run."""
        return self.protocols[self.reference].kind

    def rows(self) -> list[dict]:
        """One row per state reached by the reference, matched across models by gas
        fraction (by strain for the shear kind: :meth:`strain_rows`): φ, and per model
        Π (γ/R0), z, z_nonrattler (None where that model stopped before), and
        ΔΠ = Π − Π_reference."""
        if self.kind == "shear":
            return self.strain_rows()
        states = {m: {round(s.gas_fraction, 9): s for s in self.protocols[m].states}
                  for m in self.models}
        out = []
        for s_ref in self.protocols[self.reference].states:
            key = round(s_ref.gas_fraction, 9)
            row = {"gas_fraction": s_ref.gas_fraction}
            for m in self.models:
                s = states[m].get(key)
                row[m] = None if s is None else {
                    "pressure": s.pressure, "z": s.z, "z_nonrattler": s.z_nonrattler,
                    "pressure_difference": s.pressure - s_ref.pressure}
            out.append(row)
        return out

    def strain_rows(self) -> list[dict]:
        """Shear kind: one row per strain γ reached by any model (every model walks the
        same strains from the same packing, so states match by γ; a model that stopped
        early leaves the rest to the others): γ, φ, and per model σ_xy, Π (γ/R0), z,
        z_nonrattler, ΔΠ and Δσ_xy = σ_xy − σ_xy,reference (None where that model, or
        for the differences the reference, stopped before γ)."""
        states = {m: {round(s.strain, 9): s for s in self.protocols[m].states}
                  for m in self.models}
        longest = max(self.models, key=lambda m: len(self.protocols[m].states))
        out = []
        for s_long in self.protocols[longest].states:
            key = round(s_long.strain, 9)
            s_ref = states[self.reference].get(key)
            row = {"strain": s_long.strain, "gas_fraction": s_long.gas_fraction}
            for m in self.models:
                s = states[m].get(key)
                row[m] = None if s is None else {
                    "stress_xy": float(s.stress[0, 1]), "pressure": s.pressure, "z": s.z,
                    "z_nonrattler": s.z_nonrattler,
                    "pressure_difference": None if s_ref is None
                    else s.pressure - s_ref.pressure,
                    "stress_difference": None if s_ref is None
                    else float(s.stress[0, 1] - s_ref.stress[0, 1])}
            out.append(row)
        return out

    def shear_summaries(self) -> dict:
        """Shear kind: model -> :func:`shear_comparison_summary` of its run."""
        return {m: shear_comparison_summary(self.protocols[m]) for m in self.models}


def shear_comparison_summary(protocol) -> dict:
    """The side-by-side summary of one law's shear run (mwsim.protocols.shear, stresses
    in γ/R0): ``yield_stress`` (mean σ_xy over strain 0.5–1, None where not reached),
    ``peak_stress`` and ``peak_strain``, ``event_count`` (the plastic events: stress drops
    above ``drop_tol``), ``swap_count`` (contact swaps summed over the events),
    ``mean_stress_drop`` and ``largest_stress_drop`` over the events (None without one),
    ``drop_tol``, and ``final_strain``, the last strain the law reached."""
    summary = getattr(protocol, "shear", None) or {}
    events = summary.get("events", [])
    drops = [e["stress_drop"] for e in events]
    return {"yield_stress": summary.get("yield_stress"),
            "peak_stress": summary.get("peak_stress"),
            "peak_strain": summary.get("peak_strain"),
            "event_count": len(events),
            "swap_count": int(sum(e["swaps"] for e in events)),
            "mean_stress_drop": float(np.mean(drops)) if drops else None,
            "largest_stress_drop": float(np.max(drops)) if drops else None,
            "drop_tol": summary.get("drop_tol"),
            "final_strain": None if protocol.last is None else protocol.last.strain}


def pairwise_stiffness(law) -> str:
    """Which stiffness a pairwise law uses and why: each parameter's value, units and the
    reason its default has (the parameter's own description); "" for a many-body law."""
    from mwsim.models.pairwise_law import PairwiseContactLaw

    if not isinstance(law, PairwiseContactLaw):
        return ""
    parts = []
    for p in law.parameters:
        value = getattr(law, p.name, None)
        unit = f" {p.units}" if getattr(p, "units", None) else ""
        parts.append(f"{p.name} = {value:.6g}{unit}: {p.doc}"
                     if isinstance(value, float) else f"{p.name} = {value}: {p.doc}")
    return f"{law.name}: " + "; ".join(parts)


def compare_protocol(scenario, models) -> ProtocolComparison:
    """Run the ``[protocol]`` of ``scenario`` under each of ``models`` (the first is the
    reference), no trajectory written. Every model starts from the same packing: the
    scenario's scene, built from its lattice or its seeded packing (no law enters the
    build), so a shear run compares the laws' stress–strain curves of one packing."""
    from mwsim.models import canonical_model_name
    from mwsim.protocols.run import run_protocol
    from mwsim.scenes.scenario import build_scene, scenario_law

    models = [canonical_model_name(m) for m in models]
    if len(models) < 2 or len(set(models)) != len(models):
        raise InputError(f"--models: give two or more different models, got {','.join(models)}")
    scene = build_scene(scenario)
    protocols, stiffness = {}, {}
    for m in models:
        protocols[m] = run_protocol(scenario, "", None, model=m).protocol
        stiffness[m] = pairwise_stiffness(scenario_law(scenario, m).for_scene(scene))
    return ProtocolComparison(models, models[0], protocols, stiffness)


def protocol_comparison_json(pc: ProtocolComparison) -> dict:
    """The ``mwsim compare --json`` object of a protocol scene: per model its protocol's
    JSON (states, stopped), the stiffness sentences and the rows of :meth:`rows`; for
    the shear kind also ``"shear"``, model -> :func:`shear_comparison_summary`."""
    from mwsim.protocols.run import protocol_json

    out = {"models": pc.models, "reference": pc.reference, "stiffness": pc.stiffness,
           "protocols": {m: protocol_json(pc.protocols[m]) for m in pc.models},
           "rows": pc.rows()}
    if pc.kind == "shear":
        out["shear"] = pc.shear_summaries()
    return out


def protocol_comparison_table(pc: ProtocolComparison) -> str:
    """Π and z of each model per gas fraction, ΔΠ against the reference, where each
    protocol stopped and the pairwise stiffness used, as text (the shear kind:
    :func:`shear_comparison_table`)."""
    if pc.kind == "shear":
        return shear_comparison_table(pc)
    ms = pc.models
    head = ["phi"] + [f"Pi[{m}]" for m in ms] + [f"z'[{m}]" for m in ms] + \
        [f"dPi[{m}]" for m in ms[1:]]
    lines = [head]
    for row in pc.rows():
        cells = [f"{row['gas_fraction']:.6g}"]
        for q in ("pressure", "z_nonrattler"):
            cells += ["—" if row[m] is None else f"{row[m][q]:.6g}" for m in ms]
        cells += ["—" if row[m] is None else f"{row[m]['pressure_difference']:.3g}"
                  for m in ms[1:]]
        lines.append(cells)
    return "\n".join(_aligned(lines) + [""] + _stops_and_stiffness(pc))


#: the most strain rows the shear table prints (every k-th state beyond; --json has all)
SHEAR_TABLE_ROWS = 50


def shear_comparison_table(pc: ProtocolComparison) -> str:
    """σ_xy, Π and z' of each model per strain (at most SHEAR_TABLE_ROWS rows, evenly
    spaced, the last state always), Δσ_xy against the reference, then each model's yield
    stress, peak, events and swaps, where it stopped and the pairwise stiffness."""
    ms = pc.models
    rows = pc.rows()
    every = max(1, -(-len(rows) // SHEAR_TABLE_ROWS))
    shown = rows[::every] + ([rows[-1]] if rows and (len(rows) - 1) % every else [])
    head = ["gamma"] + [f"sxy[{m}]" for m in ms] + [f"Pi[{m}]" for m in ms] + \
        [f"z'[{m}]" for m in ms] + [f"dsxy[{m}]" for m in ms[1:]]
    lines = [head]
    for row in shown:
        cells = [f"{row['strain']:.6g}"]
        for q in ("stress_xy", "pressure", "z_nonrattler"):
            cells += ["—" if row[m] is None else f"{row[m][q]:.6g}" for m in ms]
        cells += ["—" if row[m] is None or row[m]["stress_difference"] is None
                  else f"{row[m]['stress_difference']:.3g}" for m in ms[1:]]
        lines.append(cells)
    text = _aligned(lines)
    if every > 1:
        text.append(f"(one row in {every} of {len(rows)} strains; --json has all)")
    text.append("")
    for m, s in pc.shear_summaries().items():
        text.append(f"{m}: {_shear_summary_line(s)}")
    return "\n".join(text + _stops_and_stiffness(pc))


def _shear_summary_line(s: dict) -> str:
    """One law's :func:`shear_comparison_summary` in words (stresses γ/R0)."""
    def num(v):
        return "n/a" if v is None else f"{v:.4g}"

    return (f"yield stress {num(s['yield_stress'])} (mean σ_xy over strain 0.5–1), peak "
            f"{num(s['peak_stress'])} at strain {num(s['peak_strain'])}, "
            f"{s['event_count']} events (stress drops > {num(s['drop_tol'])}, mean "
            f"{num(s['mean_stress_drop'])}, largest {num(s['largest_stress_drop'])}), "
            f"{s['swap_count']} contact swaps in them")


def _aligned(lines: list) -> list[str]:
    """Rows of cells as right-aligned text columns."""
    widths = [max(len(r[k]) for r in lines) for k in range(len(lines[0]))]
    return ["  ".join(c.rjust(w) for c, w in zip(r, widths)) for r in lines]


def _stops_and_stiffness(pc: ProtocolComparison) -> list[str]:
    """Where each model's protocol stopped, then the pairwise stiffness sentences."""
    text = [f"{m}: {pc.protocols[m].stopped.message}" for m in pc.models]
    text += [f"stiffness: {pc.stiffness[m]}" for m in pc.models if pc.stiffness[m]]
    return text


def protocol_comparison_figure(pc: ProtocolComparison, path: str) -> str:
    """Π(φ), z(φ) (without rattlers) and P(F/⟨F⟩) of the last state of every model, side
    by side (PNG; the shear kind: :func:`shear_comparison_figure`)."""
    if pc.kind == "shear":
        return shear_comparison_figure(pc, path)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_p, ax_z, ax_f) = plt.subplots(1, 3, figsize=(12, 3.6))
    for m in pc.models:
        st = pc.protocols[m].states
        phi = [s.gas_fraction for s in st]
        ax_p.plot(phi, [s.pressure for s in st], "o-", ms=3, label=m)
        ax_z.plot(phi, [s.z_nonrattler for s in st], "o-", ms=3, label=m)
        if st:
            h = st[-1].force_histogram
            edges, counts = np.asarray(h["edges"]), np.asarray(h["counts"], float)
            width = np.diff(edges)
            density = counts / max(counts.sum(), 1.0) / width
            ax_f.step(edges[:-1], density, where="post",
                      label=f"{m} (φ = {st[-1].gas_fraction:.4g})")
    ax_p.set(xlabel="φ", ylabel="Π (γ/R0)", title="osmotic pressure")
    ax_z.set(xlabel="φ", ylabel="z without rattlers", title="coordination")
    ax_f.set(xlabel="F/⟨F⟩", ylabel="P(F/⟨F⟩)", title="contact forces, last state")
    for ax in (ax_p, ax_z, ax_f):
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def shear_comparison_figure(pc: ProtocolComparison, path: str) -> str:
    """σ_xy(γ) of every model with its plastic events marked and its yield stress drawn
    over strain 0.5–1, Π(γ), and z'(γ) (without rattlers), side by side (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from mwsim.protocols.shear import YIELD_WINDOW

    fig, (ax_s, ax_p, ax_z) = plt.subplots(1, 3, figsize=(12, 3.6))
    summaries = pc.shear_summaries()
    for k, m in enumerate(pc.models):
        colour = f"C{k}"
        st = pc.protocols[m].states
        gamma = [s.strain for s in st]
        ax_s.plot(gamma, [s.stress[0, 1] for s in st], "-", lw=1, color=colour, label=m)
        events = pc.protocols[m].shear["events"] if pc.protocols[m].shear else []
        at = {round(s.strain, 9): s.stress[0, 1] for s in st}
        ax_s.plot([e["strain"] for e in events],
                  [at[round(e["strain"], 9)] for e in events], "v", ms=3, color=colour)
        tau = summaries[m]["yield_stress"]
        if tau is not None:
            sign = 1.0 if gamma[-1] >= gamma[0] else -1.0
            ax_s.plot([sign * YIELD_WINDOW[0], sign * YIELD_WINDOW[1]], [tau, tau], "--",
                      lw=1, color=colour)
        ax_p.plot(gamma, [s.pressure for s in st], "-", lw=1, color=colour, label=m)
        ax_z.plot(gamma, [s.z_nonrattler for s in st], "-", lw=1, color=colour, label=m)
    ax_s.set(xlabel="γ", ylabel="σ_xy (γ/R0)",
             title="shear stress (▼ events, -- yield stress)")
    ax_p.set(xlabel="γ", ylabel="Π (γ/R0)", title="pressure")
    ax_z.set(xlabel="γ", ylabel="z without rattlers", title="coordination")
    for ax in (ax_s, ax_p, ax_z):
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
