"""The protocol states in the H5MD file (/observables/states): one row per state, read back
by read_observables, kept exact by --resume, and drawn by protocol_figure.

The fcc crystal's rows are checked against the equal-force lattice law
(mwsim.theory.lattices: Π(φ), f(φ), z = 12); the force histogram of each state against
the number of bubble–bubble contacts in that state's frame, counted from the contact table.
"""

import contextlib
import io
import json
import shutil

import numpy as np
import pytest

from mwsim.cli import main
from mwsim.io.h5md import (STATE_OBSERVABLES, TrajectoryWriter, read_frame, read_observables,
                           read_static, truncate_copy)
from mwsim.protocols.state import HISTOGRAM_EDGES
from mwsim.theory import lattices as lat
from mwsim.views.figures import protocol_figure
from protocol_scenes import bidisperse_harmonic, fcc_compress

FCC = fcc_compress(0.80, 0.86)


def run(directory, *extra):
    (directory / "s.toml").write_text(FCC)
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        code = main(["run", str(directory / "s.toml"), "-o", str(directory / "t.h5"),
                     "--json", "--quiet", *extra])
    return code, json.loads(buf.getvalue())


@pytest.fixture(scope="module")
def fcc_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("fcc")
    code, out = run(tmp)
    return tmp, code, out


def lattice_state(phi):
    """(Π in γ/R0, f) of the fcc crystal at gas fraction φ (equal-force lattice law)."""
    x = lat.x_from_gas_fraction(phi, "fcc")
    f = lat.force(x, "fcc")
    return lat.pressure(f, x, "fcc"), f


def loaded_pair_contacts(path, i):
    """Bubble–bubble contacts carrying a force in frame ``i``, from its contact table."""
    c = read_frame(path, i).contacts
    return int(np.count_nonzero((c["b"] >= 0) & (c["force"] > 0)))


def test_every_state_has_a_row_equal_to_the_lattice_closed_form(fcc_run):
    tmp, code, out = fcc_run
    assert code == 0
    obs = read_observables(str(tmp / "t.h5"))
    assert obs["step"].tolist() == [0, 1, 2]
    np.testing.assert_allclose(obs["gas_fraction"], [0.80, 0.82, 0.84], atol=1e-12)
    for row, phi in enumerate(obs["gas_fraction"]):
        pressure, f = lattice_state(phi)
        assert obs["pressure"][row] == pytest.approx(pressure, abs=1e-6)
        assert obs["max_force"][row] == pytest.approx(f, abs=1e-6)
    assert np.all(obs["z"] == 12) and np.all(obs["z_nonrattler"] == 12)
    assert np.all(obs["rattler_fraction"] == 0) and np.all(obs["converged"] == 1)
    # the margin shrinks towards the turning point, inside the law's bound
    assert np.all((obs["margin"] > 0) & (obs["margin"] < 1))
    assert np.all(np.diff(obs["margin"]) < 0)
    for row, state in enumerate(out["states"]):     # the --json states are the file's
        for name in STATE_OBSERVABLES:
            want = state["validity"]["margin"] if name == "margin" else float(state[name])
            assert obs[name][row] == pytest.approx(want, rel=1e-12)


def test_histogram_counts_every_contact_of_the_state(fcc_run):
    tmp, _, out = fcc_run
    path = str(tmp / "t.h5")
    obs = read_observables(path)
    hist = obs["force_histogram"]
    np.testing.assert_array_equal(hist["edges"], HISTOGRAM_EDGES)
    assert hist["counts"].shape == (3, HISTOGRAM_EDGES.size - 1)
    for row in range(3):
        assert hist["counts"][row].sum() == loaded_pair_contacts(path, row) == 24
        # equal forces: every f/<f> = 1 (to rounding), in the two bins that meet at 1
        at_one = np.flatnonzero(np.isclose(HISTOGRAM_EDGES, 1.0))[0]
        assert hist["counts"][row][at_one - 1:at_one + 1].sum() == 24
        assert hist["counts"][row].tolist() == out["states"][row]["force_histogram"]["counts"]


def test_every_counts_frames_but_every_state_has_a_row(tmp_path):
    code, _ = run(tmp_path, "--every", "2")
    path = str(tmp_path / "t.h5")
    assert code == 0 and read_static(path)["frames"] == 2
    obs = read_observables(path)
    assert obs["step"].tolist() == [0, 1, 2]
    for row, phi in enumerate(obs["gas_fraction"]):
        assert obs["pressure"][row] == pytest.approx(lattice_state(phi)[0], abs=1e-6)


def test_truncation_drops_the_rows_after_the_last_kept_frame(tmp_path):
    run(tmp_path, "--every", "2")
    path = str(tmp_path / "t.h5")
    truncate_copy(path, 1, lock=False).close()          # frames at states 0 and 2: keep 0
    obs = read_observables(path)
    assert read_static(path)["frames"] == 1 and obs["step"].tolist() == [0]


def test_resume_gives_the_rows_of_the_uninterrupted_run(fcc_run, tmp_path):
    tmp, _, _ = fcc_run
    full = read_observables(str(tmp / "t.h5"))
    (tmp_path / "s.toml").write_text(FCC)
    path = str(tmp_path / "t.h5")
    shutil.copy(tmp / "t.h5", path)
    # as if killed after state 1's row was written but before its frame completed
    w = truncate_copy(path, 1, lock=False)
    row = {name: full[name][1] for name in STATE_OBSERVABLES}
    w.append_state(1, row, full["force_histogram"]["counts"][1])
    w.close()
    assert read_observables(path)["step"].tolist() == [0, 1]
    code = main(["run", str(tmp_path / "s.toml"), "-o", path, "--quiet", "--resume"])
    assert code == 0
    again = read_observables(path)
    assert again["step"].tolist() == [0, 1, 2]
    for name in STATE_OBSERVABLES:
        np.testing.assert_allclose(again[name], full[name], rtol=0, atol=1e-10)
    np.testing.assert_array_equal(again["force_histogram"]["counts"],
                                  full["force_histogram"]["counts"])


def test_figure_draws_the_files_data(tmp_path):
    run(tmp_path)
    path = str(tmp_path / "t.h5")
    obs = read_observables(path)
    fig = protocol_figure(path, tmp_path / "p.png", states=[0, 2])
    assert (tmp_path / "p.png").stat().st_size > 0
    hist_ax, eos_ax, z_ax = fig.axes[:3]
    edges = obs["force_histogram"]["edges"]
    width = np.diff(edges)
    for line, row in zip(hist_ax.lines, (0, 2)):
        np.testing.assert_allclose(line.get_xdata(), 0.5 * (edges[1:] + edges[:-1]))
        p = np.asarray(line.get_ydata())
        assert np.sum(p * width) == pytest.approx(1.0, rel=1e-12)      # ∫P d(f/<f>) = 1
        counts = obs["force_histogram"]["counts"][row]
        np.testing.assert_allclose(p * width * loaded_pair_contacts(path, row), counts,
                                   atol=1e-9)
    (eos,) = eos_ax.lines
    np.testing.assert_array_equal(eos.get_xdata(), obs["gas_fraction"])
    np.testing.assert_allclose(eos.get_ydata(),
                               [lattice_state(phi)[0] for phi in obs["gas_fraction"]],
                               atol=1e-6)
    z, zn = z_ax.lines
    np.testing.assert_array_equal(z.get_ydata(), obs["z"])
    np.testing.assert_array_equal(zn.get_ydata(), obs["z_nonrattler"])


def test_figure_refuses_a_file_without_states_and_unknown_states(tmp_path, fcc_run):
    from mwsim.errors import InputError

    plain = tmp_path / "plain.h5"
    TrajectoryWriter(str(plain), np.ones(2), np.zeros(3), lock=False).close()
    assert read_observables(str(plain)) == {}
    with pytest.raises(InputError, match="no protocol state"):
        protocol_figure(str(plain))
    with pytest.raises(InputError, match=r"states \[7\]: not in the file"):
        protocol_figure(str(fcc_run[0] / "t.h5"), states=[7])


DISORDERED = bidisperse_harmonic("compress", 0.70, 0.76)


def test_disordered_histogram_and_z_follow_from_each_frames_contact_table(tmp_path):
    (tmp_path / "s.toml").write_text(DISORDERED)
    path = str(tmp_path / "t.h5")
    assert main(["run", str(tmp_path / "s.toml"), "-o", path, "--quiet"]) == 0
    obs = read_observables(path)
    assert obs["step"].tolist() == [0, 1, 2]
    edges = obs["force_histogram"]["edges"]
    for row in range(3):
        c = read_frame(path, row).contacts
        pair = (c["b"] >= 0) & (c["force"] > 0)
        F = c["force"][pair]
        counts = obs["force_histogram"]["counts"][row]
        assert counts.sum() == F.size > 0
        assert np.count_nonzero(counts) > 1              # a spread of forces, not a crystal
        ratio = np.minimum(F / F.mean(), edges[-1])
        np.testing.assert_array_equal(counts, np.histogram(ratio, edges)[0])
        assert obs["z"][row] == pytest.approx(2 * F.size / 32, rel=1e-12)
    assert np.all(np.diff(obs["pressure"]) > 0)          # compression raises Π


def test_mdanalysis_reads_a_protocol_file_with_its_state_rows(fcc_run):
    pytest.importorskip("MDAnalysis")
    from MDAnalysis.coordinates.H5MD import H5MDReader

    path = str(fcc_run[0] / "t.h5")
    obs = read_observables(path)
    reader = H5MDReader(path, convert_units=False)
    assert reader.n_frames == 3
    for i, ts in enumerate(reader):
        phi = obs["gas_fraction"][i]
        assert ts.data["states/gas_fraction"] == pytest.approx(phi, abs=1e-12)
        assert ts.data["states/pressure"] == pytest.approx(lattice_state(phi)[0], abs=1e-6)
        assert ts.data["states/force_histogram"].sum() == 24
