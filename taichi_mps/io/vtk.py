"""ParaView output: one VTU file per snapshot and a ``.pvd`` time series.

The VTU files are written by meshio (a maintained reader/writer of VTK formats, so the files
follow the format exactly and the tests read them back with the same library); meshio has no
``.pvd`` writer, and a PVD collection is a few lines of XML, written here.
"""
import os
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np

POINT_ARRAYS = ("velocity", "pressure", "kind", "number_density", "surface")


def write_vtu(path: Path, snap: dict) -> None:
    """Particles as VTK vertices with velocity, pressure, kind, number density and surface flag
    (inactive particles are left out). Written to a temporary file, then renamed."""
    import meshio
    act = snap["active"]
    x = np.asarray(snap["x"], float)[act]
    if x.shape[1] == 2:
        x = np.column_stack([x, np.zeros(len(x))])
    v = np.asarray(snap["v"], float)[act]
    if v.shape[1] == 2:
        v = np.column_stack([v, np.zeros(len(v))])
    data = {"velocity": v, "pressure": np.asarray(snap["p"], float)[act],
            "kind": np.asarray(snap["kind"], np.int32)[act],
            "number_density": np.asarray(snap["nd"], float)[act],
            "surface": np.asarray(snap["surf"], np.int32)[act]}
    cells = [("vertex", np.arange(len(x), dtype=np.int64).reshape(-1, 1))]
    path = Path(path)
    tmp = path.with_name(path.stem + ".tmp.vtu")
    meshio.write(tmp, meshio.Mesh(x, cells, point_data=data), file_format="vtu", binary=True)
    os.replace(tmp, path)


def write_pvd(path: Path, entries) -> None:
    """entries: [(time, relative file name)]. Atomic like every output."""
    lines = ['<?xml version="1.0"?>',
             '<VTKFile type="Collection" version="0.1" byte_order="LittleEndian">', "  <Collection>"]
    for t, name in entries:
        lines.append(f'    <DataSet timestep="{t:.9g}" group="" part="0" file={quoteattr(str(name))}/>')
    lines += ["  </Collection>", "</VTKFile>", ""]
    from taichi_mps.io.files import atomic_write_text
    atomic_write_text(Path(path), "\n".join(lines))
