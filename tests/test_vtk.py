"""ParaView output read back by a VTK reader (meshio) with the same arrays."""
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from taichi_mps.apps.runner import run_case

from helpers import case_file

meshio = pytest.importorskip("meshio")


def test_vtu_series_reads_back_with_the_snapshot_arrays(tmp_path):
    case = case_file("dam_break_2d", **{"domain.l0": 0.02, "output.vtk": True, "output.frames_every": 0.01})
    run_case(case, tmp_path / "r", end_time=0.03, render=False, log=lambda *a: None)
    vtk = tmp_path / "r" / "vtk"
    pvd = ET.parse(vtk / "particles.pvd").getroot()
    sets = pvd.find("Collection").findall("DataSet")
    assert [d.get("file") for d in sets] == ["000000.vtu", "000001.vtu", "000002.vtu", "000003.vtu"]
    assert [float(d.get("timestep")) for d in sets] == pytest.approx([0.0, 0.01, 0.02, 0.03])
    for k, d in enumerate(sets):
        m = meshio.read(vtk / d.get("file"))
        z = np.load(tmp_path / "r" / "snapshots" / f"{k:06d}.npz")
        act = z["active"]
        assert m.points.shape == (act.sum(), 3)
        np.testing.assert_array_equal(m.points[:, :2], z["x"][act])
        np.testing.assert_array_equal(m.point_data["velocity"][:, :2], z["v"][act])
        np.testing.assert_array_equal(m.point_data["pressure"], z["p"][act])
        np.testing.assert_array_equal(m.point_data["kind"], z["kind"][act])
        assert {"number_density", "surface"} <= set(m.point_data)
        assert m.cells[0].type == "vertex" and len(m.cells[0].data) == act.sum()
