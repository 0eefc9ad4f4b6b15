"""Regenerates docs/shear/mw_vs_pairwise.png and mw_vs_pairwise.json: AQS shear of one
disordered packing under Morse-Witten, two-body and harmonic contacts.

One polydisperse packing (polydispersity 0.1, the soft-sphere start of
mwsim.scenes.builders.random_packing at φ = PHI) is sheared by x += γ y from γ = 0 to 1
in steps of STEP under each law, as ``mwsim compare --models
morse-witten,two-body,harmonic`` runs the scenario below (mwsim.compare.compare_protocol:
the same packing for every law, the states matched by strain). The figure is the one
``mwsim compare --plot`` draws: σ_xy(γ) with the plastic events and the yield stress,
Π(γ) and z'(γ). The JSON holds, per law, the curve (strain, σ_xy, Π, z without
rattlers), the summary of mwsim.compare.shear_comparison_summary (yield stress, peak,
events, swaps, stress drops), the mean Π over the yield window 0.5 ≤ γ ≤ 1 and the
ratio μ = yield stress / that Π (the laws give different Π at one φ, μ compares them at
equal pressure), the swaps per event, the shear modulus G = C66 and the isotropic G of
the unstrained state (mwsim.protocols.moduli.elastic_constants) and G/Π₀, and where the
run stopped.
Usage: python docs/shear/mw_vs_pairwise.py [N] [seed]  (default 1000, seed 1).
"""

import json
import sys
from pathlib import Path

import numpy as np

from mwsim.compare import compare_protocol, shear_comparison_figure
from mwsim.protocols.moduli import elastic_constants
from mwsim.protocols.shear import YIELD_WINDOW
from mwsim.scenes.schema import loads

MODELS = ("morse-witten", "two-body", "harmonic")
#: the gas fraction: straight from the soft-sphere start Morse-Witten has no solution at
#: φ = 0.78 for N = 512 and 1000 (seed 1: one bubble's ∇²Φ_b is not definite), at 0.77 it has
PHI = 0.77
STEP = 0.01
HERE = Path(__file__).parent


def scenario_text(n, seed):
    return f"""
[scene]
kind = "periodic"
[bubbles]
count = {n}
polydispersity = 0.1
[packing]
seed = {seed}
[protocol]
kind = "shear"
gas_fraction = [{PHI}]
strain = [0.0, 1.0]
step = {STEP}
"""


def start_moduli(state):
    """G = C66, the isotropic G and G/Π of the unstrained relaxed ``state`` (γ/R0)."""
    m = elastic_constants(state.result, state.result.law)
    return {"G": m.G, "G_isotropic": m.G_isotropic, "K": m.K,
            "G_over_pressure": m.G / state.pressure}


def law_record(protocol, summary):
    """The JSON record of one law's run (module docstring)."""
    st = protocol.states
    if not st:
        return {"summary": summary, "stopped": protocol.stopped.to_dict()}
    gamma = np.array([s.strain for s in st])
    sxy = np.array([float(s.stress[0, 1]) for s in st])
    pressure = np.array([s.pressure for s in st])
    window = (np.abs(gamma) >= YIELD_WINDOW[0] - 1e-12) & (np.abs(gamma) <= YIELD_WINDOW[1] + 1e-12)
    p_window = float(pressure[window].mean()) if window.any() else None
    tau = summary["yield_stress"]
    return {"strain": gamma.tolist(), "stress_xy": sxy.tolist(), "pressure": pressure.tolist(),
            "z_nonrattler": [s.z_nonrattler for s in st],
            "summary": summary, "events": protocol.shear["events"],
            "pressure_yield_window": p_window,
            "friction": None if tau is None or p_window is None else tau / p_window,
            "swaps_per_event": (summary["swap_count"] / summary["event_count"]
                                if summary["event_count"] else None),
            **start_moduli(st[0]),
            "stopped": protocol.stopped.to_dict()}


def main(argv):
    n = int(argv[0]) if argv else 1000
    seed = int(argv[1]) if len(argv) > 1 else 1
    text = scenario_text(n, seed)
    pc = compare_protocol(loads(text, source="mw_vs_pairwise"), MODELS)
    summaries = pc.shear_summaries()
    out = {"N": n, "seed": seed, "phi": PHI, "step": STEP, "scenario": text,
           "stiffness": pc.stiffness,
           "laws": {m: law_record(pc.protocols[m], summaries[m]) for m in MODELS}}
    (HERE / "mw_vs_pairwise.json").write_text(json.dumps(out, indent=1))
    shear_comparison_figure(pc, str(HERE / "mw_vs_pairwise.png"))
    for m, r in out["laws"].items():
        s = r["summary"]
        if "G" not in r:
            print(f"{m}: {r['stopped']['message']}")
            continue
        print(f"{m}: yield stress {s['yield_stress']}, μ {r['friction']}, peak "
              f"{s['peak_stress']} at {s['peak_strain']}, {s['event_count']} events, "
              f"{s['swap_count']} swaps, G {r['G']:.4g}; "
              f"{r['stopped']['message']}")


if __name__ == "__main__":
    main(sys.argv[1:])
