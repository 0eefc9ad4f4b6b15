"""The yardstick problem: the packing it defines, and a small relaxation (no timing asserted)."""

import numpy as np
import pytest

from mwsim.bench import yardstick as ys
from mwsim.bench.yardstick import format_table, relax_yardstick, run_yardstick, yardstick_packing
from mwsim.engine.fused_pairwise import pairwise_force_fn


def test_yardstick_packing_definition():
    pos, rad, box = yardstick_packing(200, seed=1)
    assert np.count_nonzero(rad == 0.5) == 100 and np.count_nonzero(rad == 0.7) == 100
    phi = np.sum(4 / 3 * np.pi * rad**3) / box.volume
    assert phi == pytest.approx(0.70, rel=1e-14)
    assert np.all((pos >= 0) & (pos < box.lengths))
    assert np.array_equal(pos, yardstick_packing(200, seed=1)[0])      # fixed seed


def test_relax_yardstick_returns_a_relaxed_wrapped_packing():
    out = relax_yardstick(160, seed=2)
    assert out.result.converged and out.result.residual < 1e-10
    assert np.all((out.positions >= 0) & (out.positions < out.box.lengths))
    # wrapping does not change the physics: forces still vanish, energy positive (jammed)
    F, U = pairwise_force_fn(out.radii, out.box, "harmonic", method="brute")(out.positions)
    assert np.max(np.linalg.norm(F, axis=1)) < 1e-10 and U > 0


def test_run_yardstick_row_and_memory():
    rows = run_yardstick(sizes=(160,), threads=(1,), repeats=2, seed=3)
    (row,) = rows
    assert row["N"] == 160 and row["steps"] > 0 and row["residual"] < 1e-10
    # the 2 KB per bubble the engine claims holds already at N = 160 (fixed arrays weigh
    # more per bubble at small N, so a larger N only lowers it)
    assert row["us_per_particle_step"] > 0 and row["bytes_per_bubble"] < 2048
    assert "| 160 | 1 |" in format_table(rows)


def test_tiled_yardstick_is_exactly_as_relaxed_with_every_force_copied():
    """t³ copies of a relaxed periodic packing in a box t times as wide: the same packing,
    so the forces vanish as in the original (force balance on every copy), the packing
    fraction and energy per bubble are the original's, and the contact count is t³ times."""
    base = ys.relaxed_yardstick(160, seed=2)
    assert ys.relaxed_yardstick(160, seed=2) is base            # computed once per process
    pos, rad, box = ys.tiled_yardstick(160, 2, seed=2)
    assert pos.shape == (8 * 160, 3) and rad.shape == (8 * 160,)
    assert np.allclose(box.lengths, 2 * base.box.lengths)
    assert np.all((pos >= 0) & (pos < box.lengths))
    F0, U0 = pairwise_force_fn(base.radii, base.box, "harmonic", method="brute")(base.positions)
    F, U = pairwise_force_fn(rad, box, "harmonic", method="cells")(pos)
    assert np.max(np.linalg.norm(F, axis=1)) < 1e-10
    assert U == pytest.approx(8 * U0, rel=1e-12)
    np.testing.assert_allclose(F.reshape(8, 160, 3), np.broadcast_to(F0, (8, 160, 3)),
                               atol=1e-12)
    phi = np.sum(4 / 3 * np.pi * rad**3) / box.volume
    assert phi == pytest.approx(0.70, rel=1e-13)
    with pytest.raises(ys.InputError, match="tiles"):
        ys.tiled_yardstick(160, 0, seed=2)
