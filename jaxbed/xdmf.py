"""XDMF 3 sidecar so ParaView can open the velocity snapshots of a run file.

The lattice is written as a node-centred ``3DCoRectMesh``: one node per lattice cell centre, so
node ``(k, j, i)`` sits at ``origin + dx * (i + 1/2, j + 1/2, k + 1/2)`` (x, y, z; metres). XDMF
orders dimensions slowest-first, so dimensions, origin and spacing are given as (z, y, x), matching
the ``(S, nz, ny, nx, 3)`` layout of ``/fields/velocity``.
"""

from __future__ import annotations

import os
import pathlib
import xml.etree.ElementTree as ET
from collections.abc import Sequence

__all__ = ["xdmf_text", "write_xdmf"]


def _item(parent, text, dims, number_type="Float", precision=8, fmt="XML"):
    el = ET.SubElement(
        parent, "DataItem", Dimensions=dims, NumberType=number_type,
        Precision=str(precision), Format=fmt,
    )
    el.text = text
    return el


def xdmf_text(
    h5_name: str, times: Sequence[float], field_shape: tuple[int, int, int],
    dx: float, origin: Sequence[float] = (0.0, 0.0, 0.0),
) -> str:
    """XDMF document for snapshots of ``<h5_name>:/fields/velocity``.

    h5_name: HDF5 file name as seen from the sidecar's folder. times: snapshot times (s), one Grid
    each. field_shape: (nz, ny, nx) lattice cells. dx: lattice spacing (m). origin: (x0, y0, z0) of
    the lattice's lower corner (m).
    """
    nz, ny, nx = (int(n) for n in field_shape)
    x0, y0, z0 = (float(o) + 0.5 * float(dx) for o in origin)
    n_snap = len(times)
    root = ET.Element("Xdmf", Version="3.0")
    domain = ET.SubElement(root, "Domain")
    series = ET.SubElement(
        domain, "Grid", Name="fields", GridType="Collection", CollectionType="Temporal"
    )
    for s, t in enumerate(times):
        grid = ET.SubElement(series, "Grid", Name=f"snapshot_{s}", GridType="Uniform")
        ET.SubElement(grid, "Time", Value=repr(float(t)))
        ET.SubElement(grid, "Topology", TopologyType="3DCoRectMesh", Dimensions=f"{nz} {ny} {nx}")
        geom = ET.SubElement(grid, "Geometry", GeometryType="ORIGIN_DXDYDZ")
        _item(geom, f"{z0!r} {y0!r} {x0!r}", "3")
        _item(geom, f"{float(dx)!r} {float(dx)!r} {float(dx)!r}", "3")
        attr = ET.SubElement(grid, "Attribute", Name="velocity", AttributeType="Vector", Center="Node")
        slab = ET.SubElement(
            attr, "DataItem", ItemType="HyperSlab", Type="HyperSlab",
            Dimensions=f"{nz} {ny} {nx} 3",
        )
        _item(slab, f"{s} 0 0 0 0  1 1 1 1 1  1 {nz} {ny} {nx} 3", "3 5",
              number_type="Int", precision=4)
        _item(slab, f"{h5_name}:/fields/velocity", f"{n_snap} {nz} {ny} {nx} 3",
              precision=4, fmt="HDF")
    ET.indent(root)
    return '<?xml version="1.0" ?>\n' + ET.tostring(root, encoding="unicode") + "\n"


def write_xdmf(
    path, h5_name: str, times: Sequence[float], field_shape: tuple[int, int, int],
    dx: float, origin: Sequence[float] = (0.0, 0.0, 0.0),
) -> pathlib.Path:
    """Write :func:`xdmf_text` to ``path`` atomically (temp file + ``os.replace``)."""
    path = pathlib.Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(xdmf_text(h5_name, times, field_shape, dx, origin), encoding="utf-8")
    os.replace(tmp, path)
    return path
