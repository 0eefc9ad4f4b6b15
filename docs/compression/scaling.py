"""Regenerates docs/compression/scaling.png: Π and z − z_iso against φ − φ_J.

Harmonic bidisperse packings (radii 1 : 1.4, 50:50) from uniform random starts quenched
at φ = 0.66, each decompressed to its own jamming point (bracket 1e-5) and compressed to
φ_J + Δφ (mwsim.protocols.scaling), as O'Hern, Silbert, Liu and Nagel, PRE 68, 011306
(2003). Usage: python docs/compression/scaling.py [N] [seed ...]  (default 256, seeds 2-5).
"""

import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from mwsim.protocols import jamming  # noqa: E402
from mwsim.protocols.scaling import (above_jamming, coordination_fit,  # noqa: E402
                                     excess_coordination, power_law_exponent)
from mwsim.scenes.builders import random_packing  # noqa: E402

EXCESS = np.logspace(-4.5, -1.5, 13)


def one_packing(n, seed):
    """(φ_J, Δφ, Π, z' − z_iso, β of z' = z_c + z0 Δφ^β) of one packing."""
    scene = random_packing(n, 0.66, mixture=([1.0, 1.4], [0.5, 0.5]), seed=seed)
    run = jamming(scene, "harmonic", gas_fraction=(0.66, 0.60), step=0.01, width=1e-5)
    phi_j = run.jamming["gas_fraction"]
    states = above_jamming(run, "harmonic", EXCESS).states
    dphi = np.array([s.gas_fraction for s in states]) - phi_j
    z = np.array([s.z_nonrattler for s in states])
    return (phi_j, dphi, np.array([s.pressure for s in states]),
            np.array([excess_coordination(s, n) for s in states]), coordination_fit(dphi, z)[2])


def main(argv):
    n = int(argv[0]) if argv else 256
    seeds = [int(s) for s in argv[1:]] or [2, 3, 4, 5]
    runs = [one_packing(n, s) for s in seeds]
    fit = EXCESS >= 1e-4
    fig, (ax_p, ax_z) = plt.subplots(1, 2, figsize=(9, 3.8))
    for seed, (phi_j, dphi, p, dz, _) in zip(seeds, runs):
        ax_p.loglog(dphi, p, "o-", ms=3, label=f"seed {seed}: φ_J = {phi_j:.4f}")
        ok = dz > 0
        ax_z.loglog(dphi[ok], dz[ok], "o", ms=3)
    mean_dz = np.mean([r[3] for r in runs], axis=0)
    a = np.mean([power_law_exponent(r[1], r[2]) for r in runs])
    beta = np.mean([r[4] for r in runs])
    b = power_law_exponent(EXCESS[fit], mean_dz[fit])
    ax_z.loglog(EXCESS, mean_dz, "k-", label=f"mean over seeds (two-parameter slope {b:.2f})")
    ax_p.loglog(EXCESS, 0.25 * EXCESS, "k--", label="∝ Δφ")
    ax_z.loglog(EXCESS, 7 * EXCESS ** 0.5, "k--", label="∝ Δφ^½")
    ax_p.set(xlabel="φ − φ_J", ylabel="Π (γ/R0)",
             title=f"Π: mean exponent {a:.2f} (N = {n})")
    ax_z.set(xlabel="φ − φ_J", ylabel="z' − z_iso(N')",
             title=f"excess contacts: mean β = {beta:.2f} (z_c fitted)")
    ax_p.legend(fontsize=7)
    ax_z.legend(fontsize=7)
    fig.tight_layout()
    out = Path(__file__).with_name("scaling.png")
    fig.savefig(out, dpi=110)
    print(f"Π exponent {a:.3f}; β {beta:.3f} (z_c fitted), two-parameter slope of the mean "
          f"z − z_iso {b:.3f} (Δφ ≥ 1e-4); wrote {out}")


if __name__ == "__main__":
    main(sys.argv[1:])
