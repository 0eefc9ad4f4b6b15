"""Peak memory of the Morse-Witten relaxation the benchmark times, and the definiteness
margin computed batch by batch.

References: the benchmark's own memory probe (mwsim.bench.peers.memory_peak: the
tracemalloc peak of ``mwsim run``'s two-body stage and preconditioned L-BFGS on the
yardstick start, in a fresh interpreter); for the margin, each bubble's ∇²Φ_b =
diag(s'(f_i)) − G(θ_ij) (eq. green, s'(f) = [ln(f/Λ) + 1]/(4π)) built here from the result's
contact table bubble by bubble and diagonalised on its own.
"""

import math
import warnings

import numpy as np
import pytest

import mwsim.engine.validity as validity
from mwsim.bench.peers import memory_peak, write_scenarios
from mwsim.models.morse_witten import LAMBDA

#: N = 1000 holds ~1.5 KB per bubble of arrays (contacts, CSR, Green blocks, L-BFGS pairs,
#: the result's table) plus ~0.4 MB of fixed work buffers; the layout before this bound
#: peaked at 3.4 KB per bubble (a dict of per-bubble arrays in the definiteness margin)
PEAK_BOUND_N1000 = 2600.0


def _green(c):
    """G(θ) of eq. green for c = cos θ < 1."""
    return -(0.5 + 4.0 * c / 3.0 + c * np.log(0.5 * (1.0 - c))) / (4.0 * math.pi)


def _margins_bubble_by_bubble(table):
    """{bubble: (margin, sorted loaded rows)} from the table, one bubble at a time."""
    out = {}
    force, a, b = np.asarray(table.force), np.asarray(table.a), np.asarray(table.b)
    for bubble in np.unique(np.concatenate([a[force > 0], b[(force > 0) & (b >= 0)]])):
        f, n, rows = [], [], []
        for c in np.flatnonzero(force > 0):
            if a[c] == bubble:
                f.append(table.f_a[c]), n.append(table.normal[c]), rows.append(int(c))
            if b[c] == bubble:
                f.append(table.f_b[c]), n.append(-np.asarray(table.normal[c])), rows.append(int(c))
        f, n = np.array(f), np.array(n)
        cos = np.clip(n @ n.T, -1.0, 1.0)
        H = -_green(np.where(np.eye(len(f), dtype=bool), 0.0, cos))
        H[np.diag_indices(len(f))] = (np.log(f / LAMBDA) + 1.0) / (4.0 * math.pi)
        out[int(bubble)] = (-math.expm1(4.0 * math.pi * np.linalg.eigvalsh(H)[-1]),
                            sorted(set(rows)))
    return out


@pytest.fixture(scope="module")
def relaxed_table(tmp_path_factory):
    """The contact table of the MW benchmark scenario relaxed at N = 64."""
    from mwsim.runner import run_scenario
    from mwsim.scenes.schema import load

    toml = write_scenarios(tmp_path_factory.mktemp("mw64"), 64, 1, ("morse-witten",))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = run_scenario(load(toml["morse-witten"]), trajectory="").result
    assert res.converged
    return res.contacts


@pytest.mark.parametrize("batch", [1, 50, validity.DEFINITE_BATCH])
def test_definiteness_margin_in_batches_is_the_worst_bubbles_own(relaxed_table, batch,
                                                                 monkeypatch):
    """Whatever the batch size, the reported margin, bubble and contacts are those of the
    bubble whose own ∇²Φ_b has the smallest margin (the lowest-numbered one on a tie)."""
    monkeypatch.setattr(validity, "DEFINITE_BATCH", batch)
    ref = _margins_bubble_by_bubble(relaxed_table)
    worst = min(m for m, _ in ref.values())
    bubble = min(b for b, (m, _) in ref.items() if m <= worst * (1 + 1e-12))
    rep = validity.with_definiteness(validity.ValidityReport(0, 0.0, -1), relaxed_table,
                                     warn=False)
    assert rep.definite_margin == pytest.approx(worst, rel=1e-10)
    assert rep.definite_bubble == bubble
    assert sorted(rep.definite_contacts) == ref[bubble][1]
    assert 0.0 < worst < 1.0


def test_bubble_entries_are_each_bubbles_loaded_sides(relaxed_table):
    """bubble_entries: every bubble's loaded contacts with its own f and outward normal."""
    t = relaxed_table
    entries = validity.bubble_entries(t)
    ref = _margins_bubble_by_bubble(t)
    assert sorted(entries) == sorted(ref)
    for bubble, (rows, f, n) in entries.items():
        assert sorted(set(rows.tolist())) == ref[bubble][1]
        for r, fe, ne in zip(rows, f, n):
            side_a = t.a[r] == bubble and np.array_equal(ne, t.normal[r])
            assert (side_a and fe == t.f_a[r]) or (t.b[r] == bubble and fe == t.f_b[r]
                                                   and np.array_equal(ne, -t.normal[r]))


def test_mw_relaxation_peak_memory_per_bubble(tmp_path):
    """The benchmark's memory probe on its N = 1000 MW scenario (two-body stage, then
    preconditioned L-BFGS to 1e-10): the tracemalloc peak per bubble stays under
    PEAK_BOUND_N1000 (a count of allocations, the same on every run and machine load)."""
    warm = write_scenarios(tmp_path / "warm", 64, 1, ("morse-witten",))["morse-witten"]
    toml = write_scenarios(tmp_path / "n1000", 1000, 0, ("morse-witten",))["morse-witten"]
    m = memory_peak(warm, toml, timeout=900)
    assert m["N"] == 1000 and m["converged"]
    assert m["traced_bytes_per_bubble"] < PEAK_BOUND_N1000
