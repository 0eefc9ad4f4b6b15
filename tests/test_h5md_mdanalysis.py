"""mwsim's H5MD trajectories open in MDAnalysis's H5MD reader.

Lengths are in R0, which no H5MD unit string names, so the files carry no ``unit``
attributes and MDAnalysis reads them with ``convert_units=False``. MDAnalysis knows only
fully periodic and open boxes: for a periodic scene the box is compared too, for capillary
and monolayer scenes (partly periodic) the positions only.
"""

import pathlib
import warnings

import h5py
import numpy as np
import pytest

from mwsim.io.h5md import read_frame, read_static
from mwsim.runner import run_scenario
from mwsim.scenes.scenario import apply_overrides
from mwsim.scenes.schema import load

mda = pytest.importorskip("MDAnalysis", reason="MDAnalysis is in the test extra: "
                          "pip install -e '.[test]'")
from MDAnalysis.coordinates.H5MD import H5MDReader  # noqa: E402

SCEN = pathlib.Path(__file__).parents[1] / "scenarios"


def write_trajectory(name, tmp_path, **overrides):
    path = SCEN / name
    sc = load(path)
    overrides = {"output.every": 1, **overrides}
    sc = apply_overrides(sc.text, overrides, str(path), str(SCEN))
    out_path = tmp_path / (name.replace(".toml", ".h5"))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        out = run_scenario(sc, trajectory=str(out_path), max_steps=30)
    assert out.frames >= 2
    return out_path


def mdanalysis_frames(path):
    reader = H5MDReader(str(path), convert_units=False)
    try:
        return [(ts.positions.astype(float).copy(), ts.dimensions, ts.data["step"])
                for ts in reader]
    finally:
        reader.close()


def assert_positions_match(path, frames):
    n = read_static(path)["frames"]
    assert len(frames) == n
    for i, (pos, _, step) in enumerate(frames):
        mine = read_frame(path, i)
        np.testing.assert_allclose(pos, mine.positions, rtol=1e-6, atol=1e-6)  # float32 in MDA
        assert step == mine.step


def test_periodic_packing_opens_with_positions_and_box(tmp_path):
    path = write_trajectory("fcc_crystal.toml", tmp_path, **{"solver.method": "fire"})
    frames = mdanalysis_frames(path)
    assert_positions_match(path, frames)
    edges = read_static(path)["box_edges"]
    assert np.all(edges > 0)
    for _, dims, _ in frames:
        np.testing.assert_allclose(dims, [*edges, 90, 90, 90], rtol=1e-6)


@pytest.mark.parametrize("name", ["capillary_unit_cell.toml", "monolayer_square.toml"])
def test_partly_periodic_scenes_open_with_their_positions(tmp_path, name):
    path = write_trajectory(name, tmp_path, **{"solver.method": "fire"})
    assert_positions_match(path, mdanalysis_frames(path))


def test_no_unit_attribute_that_is_not_true(tmp_path):
    """R0 and γR0 are no H5MD units: no dataset claims one."""
    path = write_trajectory("capillary_unit_cell.toml", tmp_path, **{"solver.method": "fire"})
    with h5py.File(path, "r") as f:
        units = []
        f.visititems(lambda name, obj: units.append(name) if "unit" in obj.attrs else None)
    assert units == []


def test_box_is_a_time_series_of_matrices(tmp_path):
    path = write_trajectory("fcc_crystal.toml", tmp_path, **{"solver.method": "fire"})
    with h5py.File(path, "r") as f:
        box = f["particles/bubbles/box"]
        n = f["particles/bubbles/position/value"].shape[0]
        assert box["edges/value"].shape == (n, 3, 3)
        np.testing.assert_array_equal(box["edges/step"][()], f["particles/bubbles/position/step"][()])
        np.testing.assert_array_equal(box["edges/time"][()], f["particles/bubbles/position/time"][()])
    np.testing.assert_allclose(read_frame(path, -1).box, np.diag(read_static(path)["box_edges"]))
