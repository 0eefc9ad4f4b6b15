"""A space-filling-curve order of the bubbles (for memory locality, not for physics).

The engine's kernels gather per-bubble data by neighbour: the contact table by the
candidates' bubbles, the inner solve's contact gradient by each contact's two bubbles,
the preconditioner's mat-vec by each entry's partner. With bubbles numbered at random in
space (a packing grown from a uniform random start) those gathers miss the caches once
the per-bubble arrays outgrow them; numbered along a Morton (Z-order) curve, neighbours
are near in memory too. :func:`mwsim.engine.relax.relax` renumbers large scenes this way
for the run and hands its results back in the scene's own order (LAMMPS sorts its atoms
spatially for the same reason, ``atom_modify sort``).
"""

from __future__ import annotations

import numpy as np

#: bits per axis of the Morton key at most (3 × 10 = 30 bits: 2^30 cells)
MAX_BITS = 10


def _spread_bits(v: np.ndarray) -> np.ndarray:
    """Each bit k of v (< 2^MAX_BITS) moved to bit 3k."""
    out = np.zeros_like(v)
    for k in range(MAX_BITS):
        out |= ((v >> k) & 1) << (3 * k)
    return out


def morton_keys(positions, box, bits: int) -> np.ndarray:
    """(N,) int64 Morton key of each position on a grid of 2^bits cells per axis.

    Periodic axes of ``box`` are wrapped into [0, L), open axes span the positions' own
    range.
    """
    pos = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    n_cells = 1 << bits
    cells = np.zeros(pos.shape, dtype=np.int64)
    for k in range(3):
        x = pos[:, k]
        if box.periodic[k]:
            L = float(box.lengths[k])
            u = np.mod(x, L) / L
        else:
            lo, hi = (float(x.min()), float(x.max())) if x.size else (0.0, 0.0)
            u = (x - lo) / (hi - lo) if hi > lo else np.zeros_like(x)
        cells[:, k] = np.clip((u * n_cells).astype(np.int64), 0, n_cells - 1)
    return (_spread_bits(cells[:, 0]) | (_spread_bits(cells[:, 1]) << 1)
            | (_spread_bits(cells[:, 2]) << 2))


def spatial_order(positions, box) -> np.ndarray:
    """Bubble indices along a Morton curve: ``order[i]`` is the bubble to number i.

    The grid has about one bubble per cell (2^bits cells per axis, 2^(3 bits) ≥ N, at most
    2^MAX_BITS); bubbles in one cell keep their relative order (a stable sort), so the
    order is a deterministic function of the positions."""
    pos = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    n = pos.shape[0]
    bits = 1
    while bits < MAX_BITS and (1 << (3 * bits)) < n:
        bits += 1
    return np.argsort(morton_keys(pos, box, bits), kind="stable").astype(np.int64)
