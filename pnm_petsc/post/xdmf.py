"""ParaView view of a run file: ``python -m pnm_petsc xdmf RUN.h5 [-o OUT.xdmf]``.

:func:`write_xdmf` writes ``RUN.xdmf`` (XDMF 3 XML) and a small sidecar ``RUN-mesh.hdf5`` next
to it. The XML is a temporal collection with one grid per snapshot (``<Time Value=t>``):
pores are quadrilateral cells over the *deformed* node mesh, with cell data ``s``, ``p``,
``trapped`` and point data ``u`` (2-vector). Field data are not copied: each data item
names a dataset of the run file by relative file name and HDF5 path
(``RUN.h5:/snapshots/0003/s``), whatever its dtype (float32 or float64) and layout
(contiguous, or chunked and compressed: the readers' HDF5 decompresses). The sidecar
holds what the run file does not: the quad connectivity ``/topology (Nx*Ny, 4)``, the
undeformed node coordinates ``/reference ((Nx+1)*(Ny+1), 2)`` and, with the default
``geometry="stored"``, the deformed ones of each snapshot, ``/geometry/<kkkk>`` (reference
``(2a i, 2a j)`` plus ``u``, in float32); all chunked and compressed (shuffle + gzip).

Ordering: run-file arrays are ``[i, j]`` in C order (``i`` along x), so pore ``(i, j)`` is
cell ``i*Ny + j`` and node ``(i, j)`` is point ``i*(Ny+1) + j``; cell ``(i, j)`` has the
corners ``(i,j) (i+1,j) (i+1,j+1) (i,j+1)`` (counter-clockwise).

Geometry. The deformed coordinates are the reference plus ``u``, which the run file has:
``geometry="function"`` lets the reader add them (an XDMF ``Function`` ``$0 + $1`` per
snapshot, declared once under ``<Domain>`` and referenced from the grid), so the sidecar
holds no per-snapshot array at all. ParaView's "XDMF Reader" (VTK's ``vtkXdmfReader``)
evaluates it without a message, but both Xdmf3 readers of ParaView 5.11 abort on it
(``Xdmf3ReaderS`` and ``Xdmf3ReaderT``: SIGSEGV for an inline function, an uncaught
``XdmfError`` for a referenced one; checked with ParaView 5.11's ``pvpython``). Since
ParaView offers all three readers for a ``.xdmf`` file, the default stores the
coordinates of each snapshot, in float32 (the precision ParaView renders in; ``u`` itself
is point data at its stored precision) and compressed: a fifth (1024^2) to a third (256^2)
of the old float64 arrays (bench/RESULTS.md). All three readers load it.

Snapshots at the same time as the one before (the ``end`` snapshot written at the step of
``percolation``, with the same fields) would give two grids at one time, which the readers
turn into a multi-block step; they are shown once, under the first snapshot's name.
"""

import os
import sys
import xml.etree.ElementTree as ET

import numpy as np

from ..model.errors import EXIT_BAD_INPUT
from .reader import RunFile, RunFileError, reference_node_xy
from .toolargs import HelpShown, ToolParser, UsageError

# numpy dtype kind + itemsize -> XDMF NumberType
_NUMBER_TYPES = {("f", 4): "Float", ("f", 8): "Float", ("i", 1): "Char", ("u", 1): "UChar",
                 ("i", 2): "Short", ("u", 2): "UShort", ("i", 4): "Int", ("u", 4): "UInt",
                 ("i", 8): "Int", ("u", 8): "UInt"}

CELL_FIELDS = ("s", "p", "trapped")
#: Cell fields shown where a run has them (``V``: deformed pores, model note 18).
OPTIONAL_CELL_FIELDS = ("V",)
POINT_FIELDS = ("u",)
#: How the deformed node coordinates reach the reader (module docstring).
GEOMETRIES = ("stored", "function")
#: Sidecar arrays with fewer entries are left contiguous (a chunk index costs more than
#: compression saves), as in the run file.
_MIN_ENTRIES = 4096
_GEOMETRY_DTYPE = np.float32


def default_xdmf_path(h5_path):
    """``RUN.xdmf`` for ``RUN.h5`` (and for ``RUN.h5.partial``)."""
    base = os.fspath(h5_path)
    if base.endswith(".partial"):
        base = base[: -len(".partial")]
    return os.path.splitext(base)[0] + ".xdmf"


def mesh_path(xdmf_path):
    """The sidecar of ``OUT.xdmf``: ``OUT-mesh.hdf5`` (not ``.h5``, so that ``runs/out/*.h5``
    globs match run files only)."""
    return os.path.splitext(os.fspath(xdmf_path))[0] + "-mesh.hdf5"


def quad_topology(Nx, Ny):
    """Connectivity ``(Nx*Ny, 4)`` of pore cells: row ``i*Ny + j`` lists the points of nodes
    ``(i,j) (i+1,j) (i+1,j+1) (i,j+1)``, point of node ``(i, j)`` being ``i*(Ny+1) + j``."""
    i, j = np.meshgrid(np.arange(Nx), np.arange(Ny), indexing="ij")

    def node(a, b):
        return a * (Ny + 1) + b

    quads = np.stack([node(i, j), node(i + 1, j), node(i + 1, j + 1), node(i, j + 1)], axis=-1)
    return quads.reshape(Nx * Ny, 4).astype(np.int64)


def _number_type(dtype):
    dtype = np.dtype(dtype)
    key = (dtype.kind, dtype.itemsize)
    if key not in _NUMBER_TYPES:
        raise RunFileError(f"cannot describe a {dtype} dataset in XDMF")
    return _NUMBER_TYPES[key], str(dtype.itemsize)


def _data_item(parent, ref, shape, dtype):
    number_type, precision = _number_type(dtype)
    item = ET.SubElement(parent, "DataItem", Dimensions=" ".join(str(n) for n in shape),
                         NumberType=number_type, Precision=precision, Format="HDF")
    item.text = ref
    return item


def write_xdmf(h5_path, xdmf_path=None, geometry="stored"):
    """Write the ParaView view of run file ``h5_path``; returns the path of the XDMF file.

    Parameters
    ----------
    h5_path : str or os.PathLike
        The run file (any layout: float32 or float64, compressed or not).
    xdmf_path : str or os.PathLike, optional
        Default ``RUN.xdmf`` next to ``RUN.h5``; the sidecar ``<xdmf>-mesh.hdf5`` goes next
        to the XDMF file.
    geometry : {"stored", "function"}
        ``"stored"``: the deformed coordinates of each snapshot in the sidecar (float32,
        compressed; every ParaView XDMF reader). ``"function"``: the reader adds ``u`` to
        the reference coordinates (no per-snapshot array; ParaView's "XDMF Reader" only,
        the Xdmf3 readers crash on it).

    Raises
    ------
    RunFileError
        A file that is not a run file or has no snapshots.
    OSError
        The outputs cannot be written.

    Both outputs are written to temporary names and renamed, so they are never half-written.
    """
    if geometry not in GEOMETRIES:
        raise ValueError(f"geometry must be one of {', '.join(GEOMETRIES)}, got {geometry!r}")
    h5_path = os.fspath(h5_path)
    xdmf_path = default_xdmf_path(h5_path) if xdmf_path is None else os.fspath(xdmf_path)
    xdmf_dir = os.path.dirname(os.path.abspath(xdmf_path))
    side = mesh_path(xdmf_path)
    run_rel = os.path.relpath(os.path.abspath(h5_path), xdmf_dir).replace(os.sep, "/")
    side_rel = os.path.basename(side)
    for rel in (run_rel, side_rel):
        if ":" in rel:
            raise RunFileError(f"{rel!r}: XDMF cannot refer to a file name with ':'")
    tmp_side, tmp_xdmf = side + ".tmp", xdmf_path + ".tmp"
    try:
        with RunFile(h5_path) as run:
            grids, name = _grids(run), str(run.config.get("name") or "run")
            os.makedirs(xdmf_dir, exist_ok=True)
            _write_sidecar(tmp_side, run, grids, run_rel, geometry)
        text = _xml(name, run.Nx, run.Ny, grids, run_rel, side_rel, geometry)
        with open(tmp_xdmf, "w", encoding="utf-8") as fh:
            fh.write(text)
        os.replace(tmp_side, side)
        os.replace(tmp_xdmf, xdmf_path)
    finally:
        for tmp in (tmp_side, tmp_xdmf):
            if os.path.exists(tmp):
                os.remove(tmp)
    return xdmf_path


def _grids(run):
    """``[(snapshot, labels, {field: (shape, dtype)})]``, one per distinct snapshot time."""
    Nx, Ny, a = run.Nx, run.Ny, run.config.get("a")
    if not (isinstance(Nx, int) and isinstance(Ny, int) and isinstance(a, (int, float))):
        raise RunFileError(f"{run.path!r}: /config lacks Nx, Ny or a")
    want = {k: (Nx, Ny) for k in CELL_FIELDS} | {k: (Nx + 1, Ny + 1, 2) for k in POINT_FIELDS}
    grids = []
    for snap in run.snapshots:
        if grids and snap.t == grids[-1][0].t:
            grids[-1][1].append(str(snap.label))
            continue
        meta = {}
        for k in OPTIONAL_CELL_FIELDS:
            if k in snap:
                want[k] = (Nx, Ny)
        for k, shape in want.items():
            if k not in snap:
                raise RunFileError(f"{run.path!r}: {snap.path} has no {k!r}")
            ds = run.h5[f"{snap.path}/{k}"]
            if ds.shape != shape:
                raise RunFileError(f"{run.path!r}: {snap.path}/{k} has shape {ds.shape}, "
                                   f"expected {shape}")
            _number_type(ds.dtype)
            meta[k] = (ds.shape, ds.dtype)
        grids.append((snap, [str(snap.label)], meta))
    if not grids:
        raise RunFileError(f"{run.path!r} has no snapshots to show (status {run.status})")
    return grids


def _compressed(shape):
    """Dataset keywords: row chunks of up to 64k rows, shuffle + gzip 1; none when small."""
    if int(np.prod(shape)) < _MIN_ENTRIES:
        return {}
    return dict(chunks=(min(shape[0], 1 << 16), *shape[1:]), compression="gzip",
                compression_opts=1, shuffle=True)


def _write_sidecar(path, run, grids, run_rel, geometry):
    import h5py

    Nx, Ny, a = run.Nx, run.Ny, run.config["a"]
    ref = reference_node_xy(Nx, Ny, a).reshape(-1, 2)
    with h5py.File(path, "w") as m:
        m.attrs.update(run_file=run_rel, Nx=Nx, Ny=Ny, a=a, geometry=geometry)
        topo = quad_topology(Nx, Ny)
        m.create_dataset("topology", data=topo, **_compressed(topo.shape))
        m.create_dataset("reference", data=ref, **_compressed(ref.shape))
        if geometry != "stored":
            return
        geo = m.create_group("geometry")
        for snap, _, _ in grids:
            xy = (ref + snap["u"].reshape(-1, 2)).astype(_GEOMETRY_DTYPE)
            geo.create_dataset(snap.name, data=xy, **_compressed(xy.shape))


def _xml(name, Nx, Ny, grids, run_rel, side_rel, geometry="stored"):
    n_points, n_cells = (Nx + 1) * (Ny + 1), Nx * Ny
    root = ET.Element("Xdmf", Version="3.0")
    domain = ET.SubElement(root, "Domain")
    if geometry == "function":
        # Declared once under <Domain> and referenced from each grid: vtkXdmfReader
        # evaluates an inline function too, but logs "Cannot find DataItem element in
        # geometry xml" for each step.
        for snap, _, meta in grids:
            fn = ET.SubElement(domain, "DataItem", Name=f"xy{snap.name}", ItemType="Function",
                               Function="$0 + $1", Dimensions=f"{n_points} 2")
            _data_item(fn, f"{side_rel}:/reference", (n_points, 2), np.float64)
            _data_item(fn, f"{run_rel}:{snap.path}/u", (n_points, 2), meta["u"][1])
    series = ET.SubElement(domain, "Grid", Name=name, GridType="Collection",
                           CollectionType="Temporal")
    for snap, labels, meta in grids:
        grid = ET.SubElement(series, "Grid", Name=f"{snap.name} {', '.join(labels)}",
                             GridType="Uniform")
        ET.SubElement(grid, "Time", Value=repr(float(snap.t)))
        topo = ET.SubElement(grid, "Topology", TopologyType="Quadrilateral",
                             NumberOfElements=str(n_cells), NodesPerElement="4")
        _data_item(topo, f"{side_rel}:/topology", (n_cells, 4), np.int64)
        geom = ET.SubElement(grid, "Geometry", GeometryType="XY")
        if geometry == "function":
            ref = ET.SubElement(geom, "DataItem", Reference="XML")
            ref.text = f'/Xdmf/Domain/DataItem[@Name="xy{snap.name}"]'
        else:
            _data_item(geom, f"{side_rel}:/geometry/{snap.name}", (n_points, 2),
                       _GEOMETRY_DTYPE)
        for field, (shape, dtype) in meta.items():
            cell = field in CELL_FIELDS + OPTIONAL_CELL_FIELDS
            att = ET.SubElement(grid, "Attribute", Name=field,
                                AttributeType="Scalar" if cell else "Vector",
                                Center="Cell" if cell else "Node")
            _data_item(att, f"{run_rel}:{snap.path}/{field}", shape, dtype)
    ET.indent(root)
    return ('<?xml version="1.0" ?>\n<!DOCTYPE Xdmf SYSTEM "Xdmf.dtd" []>\n'
            + ET.tostring(root, encoding="unicode") + "\n")


def build_parser():
    """The argument parser of ``python -m pnm_petsc xdmf``."""
    p = ToolParser(
        prog="python -m pnm_petsc xdmf",
        description="Write RUN.xdmf (and its sidecar RUN-mesh.hdf5) to open a run file in "
                    "ParaView: pores as quads over the deformed node mesh, one time step per "
                    "snapshot, cell data s, p, trapped and point data u.")
    p.add_argument("run_file", help="the run file RUN.h5")
    p.add_argument("-o", "--out", default=None, metavar="OUT.xdmf",
                   help="XDMF file to write (default: RUN.xdmf next to RUN.h5)")
    p.add_argument("--geometry", choices=GEOMETRIES, default="stored",
                   help="stored (default): deformed coordinates of each snapshot in the "
                        "sidecar, float32, for every ParaView XDMF reader; function: the "
                        "reader adds u to the reference mesh (smallest sidecar; ParaView's "
                        "'XDMF Reader' only)")
    return p


def xdmf_main(argv=None):
    """``python -m pnm_petsc xdmf RUN.h5 [-o OUT.xdmf]``; returns the exit status."""
    argv = sys.argv[1:] if argv is None else list(argv)
    try:
        args = build_parser().parse_args(argv)
    except HelpShown as exc:
        return exc.code
    except UsageError as exc:
        print(f"error: {exc} (usage: python -m pnm_petsc xdmf RUN.h5 [-o OUT.xdmf] "
              "[--geometry stored|function])",
              file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        out = write_xdmf(args.run_file, args.out, geometry=args.geometry)
    except RunFileError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except OSError as exc:
        print(f"error: cannot write the XDMF view of {args.run_file!r}: {exc}",
              file=sys.stderr)
        return EXIT_BAD_INPUT
    print(f"wrote {out} and {mesh_path(out)}: open {os.path.basename(out)} in ParaView")
    return 0


if __name__ == "__main__":
    sys.exit(xdmf_main())
