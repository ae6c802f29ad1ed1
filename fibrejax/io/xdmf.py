"""XDMF 3 sidecar of results.h5, for ParaView / VisIt (docs/output.md, "ParaView").

The XML only describes the heavy data; every array stays in results.h5 and is
referenced by a path relative to the .xdmf file ("results.h5:/particles/00000/position").

The physical frame
------------------
XDMF (and VTK behind it) lists the Dimensions of a structured mesh slowest axis
first and calls the FASTEST axis of the stored array X: a 3DCoRectMesh with
Dimensions "d0 d1 d2" has its Origin and Spacing DataItems in the same order
(XDMF's "Z Y X" order) and places value a[i0, i1, i2] at the viewer point
(X, Y, Z) = (O2 + i2 S2, O1 + i1 S1, O0 + i0 S0).

results.h5 stores the gas arrays x fastest, [nz, ny, nx] (fibrejax.io.results.
gas_file_layout, attribute ``axes`` = "z y x"), so the mesh is Dimensions "nz ny nx",
Origin "oz oy ox", Spacing "dz dy dx", and the viewer's (X, Y, Z) is the physical
(x, y, z): particle positions and every vector are referenced as they are stored.

Fibres
------
A particle snapshot is one cell per fibre: a Polyline through its n spheres in chain
order (sphere s = fibre_id * n + element), so that ParaView's Tube filter draws the
fibres and Glyph draws the spheres; a bed of single spheres (n = 1) is a Polyvertex.
The connectivity [F, n] is written once per (F, n) under the Domain and referenced by
every snapshot grid.
"""
from __future__ import annotations

import os
import xml.etree.ElementTree as ET

import h5py
import numpy as np

from .atomic import atomic_path
from .results import GAS_FILE_AXES

PARTICLE_VECTORS = ("velocity", "angular_velocity", "gas_force")
PARTICLE_SCALARS = ("radius", "fibre_id", "element", "mass")
GAS_VECTORS = ("velocity",)
GAS_SCALARS = ("porosity", "pressure")


def number_type(dtype) -> tuple:
    """XDMF (NumberType, Precision) of a numpy dtype."""
    dtype = np.dtype(dtype)
    kinds = {"f": "Float", "i": "Int", "u": "UInt", "b": "UChar"}
    if dtype.kind not in kinds:
        raise ValueError(f"no XDMF number type for dtype {dtype}")
    if dtype.kind == "i" and dtype.itemsize == 1:
        return "Char", "1"
    if dtype.kind == "u" and dtype.itemsize == 1:
        return "UChar", "1"
    return kinds[dtype.kind], str(dtype.itemsize)


def _view_time(g: h5py.Group) -> float:
    """The snapshot's monotone ``run_time`` (ResultsRecorder), else its ``time``."""
    return float(g.attrs["run_time"] if "run_time" in g.attrs else g.attrs["time"])


def _dims(shape) -> str:
    return " ".join(str(int(n)) for n in shape)


def _hdf_item(parent, ref: str, ds: h5py.Dataset):
    nt, prec = number_type(ds.dtype)
    item = ET.SubElement(parent, "DataItem", Dimensions=_dims(ds.shape), NumberType=nt,
                         Precision=prec, Format="HDF")
    item.text = ref
    return item


def _attribute(grid, name: str, kind: str, ref: str, ds: h5py.Dataset):
    attr = ET.SubElement(grid, "Attribute", Name=name, AttributeType=kind, Center="Node")
    _hdf_item(attr, ref, ds)


def chain_length(g: h5py.Group) -> int:
    """Spheres per fibre n of a particle snapshot, from its ``element`` dataset (sphere
    s = fibre_id * n + element); 1 where the snapshot has no such chain layout."""
    if "element" not in g or "fibre_id" not in g:
        return 1
    element, fibre = g["element"][()], g["fibre_id"][()]
    n = int(element.max()) + 1 if element.size else 1
    N = element.size
    s = np.arange(N)
    if N % n or np.any(element != s % n) or np.any(fibre != s // n):
        return 1
    return n


def _connectivity(domain, cache: dict, F: int, n: int) -> str:
    """The XPath of the [F, n] connectivity DataItem (sphere indices, fibre by fibre),
    written under the Domain the first time (F, n) is asked for."""
    name = f"fibres_{F}x{n}"
    if name not in cache:
        item = ET.Element("DataItem", Name=name, Dimensions=f"{F} {n}", NumberType="Int",
                          Precision="4" if F * n < 2**31 else "8", Format="XML")
        item.text = " ".join(str(v) for v in range(F * n))
        domain.insert(len(cache), item)          # before the grids, in order of first use
        cache[name] = item
    return f'/Xdmf/Domain/DataItem[@Name="{name}"]'


def _particle_grid(coll, name: str, g: h5py.Group, href: str, domain, cache: dict):
    pos = g["position"]
    if pos.ndim != 2 or pos.shape[1] != 3:
        raise ValueError(f"{g.name}/position must be [N, 3], got {pos.shape}")
    grid = ET.SubElement(coll, "Grid", Name=f"particles_{name}", GridType="Uniform")
    ET.SubElement(grid, "Time", Value=repr(_view_time(g)))
    N, n = pos.shape[0], chain_length(g)
    if n > 1:
        topo = ET.SubElement(grid, "Topology", TopologyType="Polyline",
                             NumberOfElements=str(N // n), NodesPerElement=str(n))
        ref = ET.SubElement(topo, "DataItem", Reference="XML")
        ref.text = _connectivity(domain, cache, N // n, n)
    else:
        ET.SubElement(grid, "Topology", TopologyType="Polyvertex",
                      NumberOfElements=str(N), NodesPerElement="1")
    geo = ET.SubElement(grid, "Geometry", GeometryType="XYZ")
    _hdf_item(geo, f"{href}:{pos.name}", pos)
    for key in PARTICLE_VECTORS:
        if key in g:
            _attribute(grid, key, "Vector", f"{href}:{g[key].name}", g[key])
    for key in PARTICLE_SCALARS:
        if key in g:
            _attribute(grid, key, "Scalar", f"{href}:{g[key].name}", g[key])


def _gas_grid(coll, name: str, g: h5py.Group, href: str, domain=None, cache=None):
    if g.attrs.get("axes") != GAS_FILE_AXES:
        raise ValueError(f"{g.name}: gas arrays not stored x fastest (attribute axes = "
                         f"{GAS_FILE_AXES!r}); a file written before that layout has no sidecar")
    shape = g["porosity"].shape                 # (nz, ny, nx)
    if len(shape) != 3:
        raise ValueError(f"{g.name}/porosity must be [nz, ny, nx], got {shape}")
    grid = ET.SubElement(coll, "Grid", Name=f"gas_{name}", GridType="Uniform")
    ET.SubElement(grid, "Time", Value=repr(_view_time(g)))
    # Dimensions, Origin and Spacing all in array-axis order = XDMF's Z Y X (module doc)
    ET.SubElement(grid, "Topology", TopologyType="3DCoRectMesh", Dimensions=_dims(shape))
    geo = ET.SubElement(grid, "Geometry", GeometryType="ORIGIN_DXDYDZ")
    for label in ("origin", "spacing"):
        vals = np.asarray(g.attrs[label], dtype=float)      # physical (x, y, z)
        if vals.shape != (3,):
            raise ValueError(f"{g.name} attribute {label} must have shape (3,), got {vals.shape}")
        item = ET.SubElement(geo, "DataItem", Name=label.capitalize(), Dimensions="3",
                             NumberType="Float", Precision="8", Format="XML")
        item.text = " ".join(repr(float(v)) for v in vals[::-1])
    for key in GAS_SCALARS:
        if key in g:
            if g[key].shape != shape:
                raise ValueError(f"{g[key].name} must have shape {shape}, got {g[key].shape}")
            _attribute(grid, key, "Scalar", f"{href}:{g[key].name}", g[key])
    for key in GAS_VECTORS:
        if key in g:
            if g[key].shape != shape + (3,):
                raise ValueError(f"{g[key].name} must have shape {shape + (3,)}, got {g[key].shape}")
            _attribute(grid, key, "Vector", f"{href}:{g[key].name}", g[key])


def xdmf_text(h5_path: str, xdmf_path: str) -> str:
    """The XDMF document (text) describing ``h5_path`` as seen from ``xdmf_path``."""
    href = os.path.relpath(os.path.abspath(h5_path),
                           os.path.dirname(os.path.abspath(xdmf_path))).replace(os.sep, "/")
    root = ET.Element("Xdmf", Version="3.0")
    domain = ET.SubElement(root, "Domain")
    cache: dict = {}
    with h5py.File(h5_path, "r") as f:
        # a run's snapshots at the root; an ensemble's in each member's group
        roots = [("", f)] + [(f"member_{k}_", f["members"][k]) for k in sorted(f.get("members", {}))]
        for prefix, top in roots:
            for gname, build in (("particles", _particle_grid), ("gas", _gas_grid)):
                snaps = top.get(gname)
                if snaps is None or len(snaps) == 0:
                    continue
                coll = ET.SubElement(domain, "Grid", Name=prefix + gname, GridType="Collection",
                                     CollectionType="Temporal")
                for name in sorted(snaps):
                    build(coll, name, snaps[name], href, domain, cache)
    ET.indent(root, space="  ")
    return '<?xml version="1.0" ?>\n' + ET.tostring(root, encoding="unicode") + "\n"


def write_xdmf(h5_path: str, xdmf_path: str | None = None) -> str:
    """Write the XDMF 3 sidecar of a results.h5 atomically; returns its path.

    Args:
      h5_path: the results file (layout of docs/output.md).
      xdmf_path: where to write; default ``h5_path`` with the suffix ``.xdmf``.
    Contents, in the physical frame (X is x): a temporal collection "particles" of
    grids with one Polyline cell per fibre (Polyvertex for single spheres; Attributes
    velocity, angular_velocity, gas_force as Vector; radius, fibre_id, element, mass as
    Scalar) and a temporal collection "gas" of 3DCoRectMesh grids of the cell centres
    (porosity, pressure Scalar; velocity Vector), all Node-centred.
    A collection without snapshots is left out. An ensemble's file gets the two
    collections of every member, named ``member_NNNNN_particles`` and ``member_NNNNN_gas``. Each grid's Time is the snapshot's
    ``run_time`` attribute (monotone across the job's clock restarts, shared by a
    particle and a gas snapshot of the same state), or ``time`` where absent.
    """
    if xdmf_path is None:
        xdmf_path = os.path.splitext(h5_path)[0] + ".xdmf"
    text = xdmf_text(h5_path, xdmf_path)
    with atomic_path(xdmf_path) as tmp:
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write(text)
    return xdmf_path
