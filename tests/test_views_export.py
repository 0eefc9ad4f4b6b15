"""Export for ParaView/OVITO: files reopen with pyvista and carry the trajectory's data."""

import math
import xml.etree.ElementTree as ET

import numpy as np
import pytest

pv = pytest.importorskip("pyvista")

from mwsim.cli import main  # noqa: E402
from mwsim.io.h5md import read_frame, read_static  # noqa: E402
from mwsim.views import examples  # noqa: E402
from mwsim.views.export import export_frames  # noqa: E402
from mwsim.views.scene import load_frame  # noqa: E402


@pytest.fixture(scope="module")
def train(tmp_path_factory):
    path = tmp_path_factory.mktemp("export") / "train.h5"
    examples.write_capillary_train(path, n_bubbles=3, confinement=0.91, bond=0.04, frames=2)
    return path


def test_vtp_series_reopens_with_the_same_forces_and_radii(train, tmp_path):
    out = export_frames(train, tmp_path / "vtk", shapes=True, level=2, xyz=True)
    static = read_static(train)
    assert len(out["bubbles"]) == len(out["contacts"]) == len(out["shapes"]) == 2
    for t in range(2):
        fr = read_frame(train, t)
        bub = pv.read(out["bubbles"][t])
        np.testing.assert_array_equal(bub.points, fr.positions)
        np.testing.assert_array_equal(bub.point_data["radius"], static["radii"])
        con = pv.read(out["contacts"][t])
        assert con.n_cells == len(fr.contacts["force"])
        for name in ("force", "a", "b", "wall", "x_a", "x_b", "gap"):
            np.testing.assert_array_equal(con.cell_data[name], fr.contacts[name])
        # each contact line starts at bubble a's centroid and ends at b's (or at the wall)
        v = load_frame(train, t)
        for c in range(con.n_cells):
            line = con.get_cell(c).points
            np.testing.assert_allclose(line[0], fr.positions[fr.contacts["a"][c]], atol=1e-12)
            if fr.contacts["b"][c] >= 0:
                np.testing.assert_allclose(line[-1], fr.positions[fr.contacts["b"][c]], atol=1e-12)
            else:
                np.testing.assert_allclose(line[-1], v.point_a[c], atol=1e-12)
        np.testing.assert_allclose(bub.point_data["max_force"], v.max_force, rtol=0)
        shp = pv.read(out["shapes"][t])
        assert shp.n_points == 3 * 162 and shp.volume == pytest.approx(3 * 4 * math.pi / 3, rel=0.04)
    # the .pvd collection lists every file with its frame time, and ParaView's reader opens it
    root = ET.parse(out["pvd"]).getroot()
    files = [d.attrib["file"] for d in root.iter("DataSet")]
    assert len(files) == 6 and all((tmp_path / "vtk" / f).exists() for f in files)
    assert pv.read(out["pvd"]).n_blocks == 3


def test_extended_xyz_carries_positions_and_radii(train, tmp_path):
    out = export_frames(train, tmp_path / "x", frames=[-1], xyz=True)
    lines = open(out["xyz"]).read().splitlines()
    n = int(lines[0])
    assert "Radius:R:1" in lines[1]
    data = np.array([[float(v) for v in ln.split()] for ln in lines[2:2 + n]])
    fr = read_frame(train, -1)
    np.testing.assert_allclose(data[:, :3], fr.positions, rtol=1e-9)
    np.testing.assert_allclose(data[:, 3], read_static(train)["radii"])


def test_periodic_cell_export_and_command(tmp_path):
    path = tmp_path / "cell.h5"
    f = examples.write_capillary_cell(path, confinement=0.91, length=1.9)
    assert main(["export", str(path), "-o", str(tmp_path / "o"), "--xyz"]) == 0
    con = pv.read(tmp_path / "o" / "cell_contacts_00000.vtp")
    np.testing.assert_array_equal(con.cell_data["force"], f[:5])
    # the self contact through the periodic image ends on the image, one box edge up
    line = con.get_cell(4).points
    np.testing.assert_allclose(line[-1] - line[0], [0, 0, 1.9], atol=1e-12)
    assert 'pbc="F F T"' in open(tmp_path / "o" / "cell.xyz").read()
    assert main(["export", str(path), "-o", str(tmp_path / "o"), "--frames", "3"]) == 2
