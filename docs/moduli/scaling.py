"""Regenerates docs/moduli/scaling.png: G and K against φ − φ_J near jamming.

Harmonic bidisperse packings (radii 1 : 1.4, 50:50) from uniform random starts quenched
at φ = 0.66, each decompressed to its own jamming point (bracket 1e-5) and compressed to
φ_J + Δφ (mwsim.protocols.scaling), the elastic constants of each state measured by ±ε
strains (mwsim.protocols.moduli): G the isotropic average, K the bulk modulus. The
reference is O'Hern, Silbert, Liu and Nagel, PRE 68, 011306 (2003): for harmonic contacts
G ∝ Δφ^(1/2) and K ∝ Δφ^0. G is fitted where Δφ N² ≥ G_FIT_SCALE only: below it a
finite packing's G is dominated by its finite-size part and one packing's G can even be
negative (Goodrich, Liu and Nagel, PRL 109, 095704 (2012); Dagois-Bohy et al., PRL 109,
095703 (2012)); K over every Δφ. The exponents are fitted to the seed averages of G and
K at each Δφ over the states whose response stayed linear (a rearrangement inside ±ε at
every strain tried: drawn as a cross, |G|, and left out); one packing's G scatters by a
factor of several at N = 256.

Each packing's numbers are stored in docs/moduli/scaling_N<N>.json (one entry per seed;
seeds already there are not recomputed; tests/test_moduli_scaling.py checks the
exponents of the stored seed averages and recomputes one N = 256 packing), so the figure
can be redrawn without recomputing (``--plot``). The packings run in parallel processes,
one numba thread each; one N = 1000 packing takes a few minutes of one core, N = 4096
about ten, N = 256 about 15 s. A packing whose jamming run stops unconverged has no φ_J:
the script reports it and stores nothing for it.

Usage: python docs/moduli/scaling.py [N] [seed ...]  (default N = 1000, seeds 2-7)
       python docs/moduli/scaling.py --plot [N]       (redraw from the JSON)
"""

import json
import os
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from mwsim.errors import InputError  # noqa: E402
from mwsim.protocols import jamming  # noqa: E402
from mwsim.protocols.moduli import elastic_constants  # noqa: E402
from mwsim.protocols.scaling import (above_jamming, leading_exponent,  # noqa: E402
                                     power_law_exponent)
from mwsim.scenes.builders import random_packing  # noqa: E402

EXCESS = np.logspace(-3.5, -1.5, 9)
#: from this size on, the states sit half a decade nearer jamming: the window Δφ N² ≥
#: G_FIT_SCALE reaches Δφ = 6e-6 at N = 4096, and G's next order in Δφ is smaller
#: there (Δφ = 1e-4 … 1e-2, Δφ N² ≥ 1700)
NEAR_FROM_N = 4096
EXCESS_NEAR = np.logspace(-4.0, -2.0, 9)


def excess(n):
    """The distances to jamming Δφ of the states of a packing of ``n`` bubbles."""
    return EXCESS_NEAR if n >= NEAR_FROM_N else EXCESS
#: G is fitted where Δφ N² ≥ this
G_FIT_SCALE = 100.0


def data_path(n):
    return Path(__file__).with_name(f"scaling_N{n}.json")


def one_packing(n, seed):
    """The stored numbers of one packing above its own φ_J: φ_J, Δφ, and per state G, K
    (γ/R0) and the Voigt columns that stayed nonlinear (mwsim.protocols.moduli); None
    when its jamming run found no φ_J."""
    import time

    import numba

    numba.set_num_threads(1)
    t0 = time.perf_counter()
    scene = random_packing(n, 0.66, mixture=([1.0, 1.4], [0.5, 0.5]), seed=seed)
    run = jamming(scene, "harmonic", gas_fraction=(0.66, 0.60), step=0.01, width=1e-5)
    try:
        states = above_jamming(run, "harmonic", excess(n)).states
    except InputError as exc:
        print(f"seed {seed}: not stored, {exc}: the run stopped ({run.stopped.reason} at "
              f"φ = {run.stopped.gas_fraction})", flush=True)
        return None
    phi_j = run.jamming["gas_fraction"]
    m = [elastic_constants(s.result, s.result.law) for s in states]
    dphi = np.array([s.gas_fraction for s in states]) - phi_j
    print(f"seed {seed}: φ_J = {phi_j:.5f}; Δφ, G, K: "
          + "; ".join(f"{d:.3g} {x.G_isotropic:.5g} {x.K:.5g}" for d, x in zip(dphi, m)),
          flush=True)
    return {"seed": seed, "n": n, "phi_j": phi_j, "dphi": dphi.tolist(),
            "G": [x.G_isotropic for x in m], "K": [x.K for x in m],
            "nonlinear": [list(x.nonlinear) for x in m],
            "seconds": time.perf_counter() - t0}


def load(n):
    path = data_path(n)
    return json.loads(path.read_text()) if path.exists() else []


def compute(n, seeds):
    """Adds the packings of ``seeds`` not yet stored to the JSON of size ``n``."""
    runs = load(n)
    todo = [s for s in seeds if s not in {r["seed"] for r in runs}]
    if todo:
        with ProcessPoolExecutor(min(len(todo), os.cpu_count() or 1)) as pool:
            for r in pool.map(one_packing, [n] * len(todo), todo):
                if r is None:
                    continue
                runs.append(r)
                runs.sort(key=lambda r: r["seed"])
                data_path(n).write_text(json.dumps(runs, indent=1) + "\n")
    return [r for r in runs if r["seed"] in seeds] if seeds else runs


def exponents(n, dphi, G, K):
    """(G exponent over Δφ N² ≥ G_FIT_SCALE, K exponent over every Δφ)."""
    sel = dphi * n * n >= G_FIT_SCALE
    return power_law_exponent(dphi[sel], G[sel]), power_law_exponent(dphi, K)


def linear_means(runs, name):
    """The seed average of ``name`` ("G" or "K") at each Δφ over the states whose
    response stayed linear (mwsim.protocols.moduli: a state with a rearrangement inside
    ±ε at every strain tried is named in ``nonlinear`` and left out)."""
    values = np.array([r[name] for r in runs])
    linear = np.array([[not cols for cols in r["nonlinear"]] for r in runs])
    return np.array([values[linear[:, i], i].mean() for i in range(values.shape[1])])


def figure(n, runs):
    """Draw and save the figure of the stored runs (scaling.png for N = 1000, the docs'
    figure; scaling_N<N>.png otherwise); returns (G exponent, K exponent) of the seed
    averages."""
    G_mean, K_mean = linear_means(runs, "G"), linear_means(runs, "K")
    dphi = excess(n)
    a_G, a_K = exponents(n, dphi, G_mean, K_mean)
    fig, ax = plt.subplots(figsize=(5.5, 4))
    for r in runs:
        dphi, G, K = np.array(r["dphi"]), np.array(r["G"]), np.array(r["K"])
        linear = np.array([not cols for cols in r["nonlinear"]])
        ok = (G > 0) & linear
        ax.loglog(dphi[ok], G[ok], "o", ms=3, color="C0", alpha=0.4)
        ax.loglog(dphi[~linear], np.abs(G[~linear]), "x", ms=5, color="C3")
        ax.loglog(dphi, K, "s", ms=3, color="C1", alpha=0.4)
    ax.loglog(dphi, G_mean, "-", color="C0", label=f"G (isotropic), mean: exponent {a_G:.2f}")
    a_K_lead, _ = leading_exponent(dphi, K_mean)
    ax.loglog(dphi, K_mean, "-", color="C1",
              label=f"K, mean: exponent {a_K:.2f} "
                    f"({round(a_K_lead, 2) + 0.0:.2f} with its next order)")
    ax.loglog(dphi, 0.2 * dphi ** 0.5, "k--", label="∝ Δφ^½")
    ax.axvspan(max(G_FIT_SCALE / n ** 2, dphi[0]), dphi[-1], color="0.92", zorder=0)
    ax.set(xlabel="φ − φ_J", ylabel="modulus (γ/R0)",
           title=f"harmonic, N = {n}, {len(runs)} packings")
    ax.legend(fontsize=8)
    fig.tight_layout()
    out = Path(__file__).with_name("scaling.png" if n == 1000 else f"scaling_N{n}.png")
    fig.savefig(out, dpi=110)
    print(f"G exponent {a_G:.3f} (Δφ ≥ {G_FIT_SCALE / n ** 2:.2g}), K exponent {a_K:.3f} "
          f"({a_K_lead:.3f} with its next order, mwsim.protocols.scaling.leading_exponent), "
          f"of the means over {len(runs)} seeds; wrote {out}")
    return a_G, a_K


def main(argv):
    if argv and argv[0] == "--plot":
        n = int(argv[1]) if len(argv) > 1 else 1000
        figure(n, load(n))
        return
    n = int(argv[0]) if argv else 1000
    seeds = [int(s) for s in argv[1:]] or [2, 3, 4, 5, 6, 7]
    figure(n, compute(n, seeds))


if __name__ == "__main__":
    main(sys.argv[1:])
