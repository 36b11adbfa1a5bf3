"""pnm_petsc.post.xdmf: the ParaView view of a run file, loaded back with VTK's XDMF reader."""

import os
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET

import h5py
import numpy as np
import pytest
from conftest import ROOT, run_cli

from pnm_petsc.post.reader import RunFileError
from pnm_petsc.post.xdmf import mesh_path, quad_topology, write_xdmf, xdmf_main

# Past percolation, stopping at PV 0.6: the 'end' snapshot repeats 'pv0.6' (same step).
CASE = ["run", "runs/cases/small.toml", "--set", "Nx=12", "--set", "Ny=10", "--set",
        "stop=pv:0.6", "--set", "fill_tol=0", "--progress", "0"]
Nx, Ny = 12, 10


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("xdmf") / "r.h5"
    run_cli([*CASE, "--out", str(out)])
    return out


@pytest.fixture(scope="module")
def xdmf(run):
    return write_xdmf(run)


def _snapshots(path):
    """``[(name, attrs, {field: array})]`` by h5py, with one entry per distinct time."""
    out = []
    with h5py.File(path, "r") as f:
        for name in sorted(f["snapshots"], key=int):
            g = f["snapshots"][name]
            if out and g.attrs["t"] == out[-1][1]["t"]:
                continue
            out.append((name, dict(g.attrs), {k: g[k][()] for k in ("s", "p", "trapped", "u")}))
        a = float(f["config"].attrs["a"])
    return out, a


def _reference(a):
    i, j = np.meshgrid(np.arange(Nx + 1), np.arange(Ny + 1), indexing="ij")
    return np.stack([2 * a * i, 2 * a * j], axis=-1)  # (Nx+1, Ny+1, 2)


def _coord_tol(xy):
    """The sidecar stores float32 coordinates: half an ulp of the largest, rounded up."""
    return float(np.spacing(np.float32(np.abs(xy).max())))


# ---------------------------------------------------------------------------- the files
def test_files_next_to_the_run_file_referencing_its_datasets(run, xdmf):
    assert xdmf == str(run.with_suffix(".xdmf")) and os.path.isfile(xdmf)
    side = mesh_path(xdmf)
    assert side == str(run.parent / "r-mesh.hdf5") and os.path.isfile(side)
    root = ET.parse(xdmf).getroot()
    assert root.tag == "Xdmf" and root.get("Version") == "3.0"
    (series,) = root.find("Domain").findall("Grid")
    assert series.get("GridType") == "Collection" and series.get("CollectionType") == "Temporal"
    snaps, _ = _snapshots(run)
    grids = series.findall("Grid")
    assert len(grids) == len(snaps)
    with h5py.File(run, "r") as f:
        n_snap = len(f["snapshots"])
    assert n_snap == len(snaps) + 1  # the duplicated 'end' is shown once
    assert grids[-1].get("Name").endswith("pv0.6, end")
    files = {"r.h5": h5py.File(run, "r"), "r-mesh.hdf5": h5py.File(side, "r")}
    try:
        for grid, (name, attrs, _) in zip(grids, snaps, strict=True):
            assert float(grid.find("Time").get("Value")) == attrs["t"]
            refs = {}
            for att in grid.findall("Attribute"):
                (item,) = att.findall("DataItem")
                refs[att.get("Name")] = item.text
                assert att.get("Center") == ("Node" if att.get("Name") == "u" else "Cell")
            assert refs == {k: f"r.h5:/snapshots/{name}/{k}" for k in ("s", "p", "trapped", "u")}
            for item in grid.iter("DataItem"):
                assert item.get("Format") == "HDF"  # no field data in the XML
                fname, h5path = item.text.split(":")
                ds = files[fname][h5path]
                dims = tuple(int(n) for n in item.get("Dimensions").split())
                assert ds.shape == dims, item.text
                assert int(item.get("Precision")) == ds.dtype.itemsize
    finally:
        for f in files.values():
            f.close()


def test_sidecar_topology_and_geometry(run, xdmf):
    snaps, a = _snapshots(run)
    with h5py.File(mesh_path(xdmf), "r") as m:
        topo, ref = m["topology"][()], m["reference"][()]
        geo = {k: m["geometry"][k][()] for k in m["geometry"]}
    np.testing.assert_array_equal(topo, quad_topology(Nx, Ny))
    ref_ij = _reference(a)
    np.testing.assert_allclose(ref, ref_ij.reshape(-1, 2), rtol=0, atol=1e-15)
    # Cell i*Ny + j is pore (i, j): corners (i,j) (i+1,j) (i+1,j+1) (i,j+1), counter-clockwise.
    for i, j in ((0, 0), (5, 3), (Nx - 1, Ny - 1), (Nx - 1, 0)):
        corners = ref[topo[i * Ny + j]]
        want = ref_ij[[i, i + 1, i + 1, i], [j, j, j + 1, j + 1]]
        np.testing.assert_allclose(corners, want, atol=1e-15)
    x, y = ref[topo][..., 0], ref[topo][..., 1]
    area = 0.5 * np.sum(x * np.roll(y, -1, axis=1) - np.roll(x, -1, axis=1) * y, axis=1)
    np.testing.assert_allclose(area, (2 * a) ** 2, rtol=1e-12)
    assert sorted(geo) == [name for name, _, _ in snaps]
    for name, _, fields in snaps:
        want = (ref_ij + fields["u"].astype(np.float64)).reshape(-1, 2)
        assert geo[name].dtype == np.float32
        np.testing.assert_array_equal(geo[name], want.astype(np.float32))
        np.testing.assert_allclose(geo[name], want, rtol=0, atol=_coord_tol(want))


# ---------------------------------------------------------------------------- VTK
def _reader_classes():
    # The IO modules alone: the full ``vtk`` package would want OpenGL libraries.
    vtk = pytest.importorskip("vtkmodules.vtkIOXdmf2")
    classes = {}
    try:
        from vtkmodules.vtkIOXdmf3 import vtkXdmf3Reader

        classes["xdmf3"] = vtkXdmf3Reader
    except ImportError:
        pass
    try:
        from vtkmodules.vtkIOXdmf2 import vtkXdmfReader

        classes["xdmf2"] = vtkXdmfReader
    except ImportError:
        pass
    return vtk, classes


@pytest.fixture(params=["xdmf3", "xdmf2"])
def reader_class(request):
    _, classes = _reader_classes()
    if request.param not in classes:
        pytest.skip(f"this VTK has no {request.param} reader (PyPI's vtk ships xdmf2 only)")
    return classes[request.param]


def _load_all(reader_class, path):
    """``[(time, vtkUnstructuredGrid)]`` of every time step of ``path``."""
    from vtkmodules.vtkCommonExecutionModel import vtkStreamingDemandDrivenPipeline

    r = reader_class()
    r.SetFileName(str(path))
    r.UpdateInformation()
    times = r.GetOutputInformation(0).Get(vtkStreamingDemandDrivenPipeline.TIME_STEPS())
    out = []
    for t in times or ():
        r.UpdateTimeStep(t)
        grid = r.GetOutputDataObject(0)
        if grid.IsA("vtkMultiBlockDataSet") and grid.GetNumberOfBlocks() == 1:
            grid = grid.GetBlock(0)
        copy = grid.NewInstance()
        copy.DeepCopy(grid)
        out.append((t, copy))
    return out


def _check_loaded(loaded, run):
    from vtkmodules.util.numpy_support import vtk_to_numpy

    snaps, a = _snapshots(run)
    assert len(loaded) == len(snaps) > 5
    ref = _reference(a)
    for (t, grid), (name, attrs, fields) in zip(loaded, snaps, strict=True):
        assert t == pytest.approx(attrs["t"], rel=1e-15), name
        assert grid.IsA("vtkUnstructuredGrid"), grid.GetClassName()
        assert grid.GetNumberOfCells() == Nx * Ny
        assert grid.GetNumberOfPoints() == (Nx + 1) * (Ny + 1)
        assert {grid.GetCellType(k) for k in range(Nx * Ny)} == {9}  # VTK_QUAD
        cd, pd = grid.GetCellData(), grid.GetPointData()
        for k in ("s", "p", "trapped"):
            arr = cd.GetArray(k)
            assert arr is not None, (name, k)
            # Pore (i, j) is cell i*Ny + j: the C-order ravel of the [i, j] array.
            np.testing.assert_array_equal(vtk_to_numpy(arr), fields[k].ravel(), err_msg=k)
        u = vtk_to_numpy(pd.GetArray("u"))
        assert u.shape[0] == (Nx + 1) * (Ny + 1) and u.shape[1] in (2, 3)
        np.testing.assert_array_equal(u[:, :2], fields["u"].reshape(-1, 2))
        assert not u[:, 2:].any()
        pts = vtk_to_numpy(grid.GetPoints().GetData())
        xy = ref + fields["u"].astype(np.float64)
        tol = _coord_tol(xy)
        np.testing.assert_allclose(pts[:, :2], xy.reshape(-1, 2), rtol=0, atol=tol)
        assert not pts[:, 2].any()
        # Cell (i, j)'s points are the corners of pore (i, j) of the deformed mesh.
        for i, j in ((0, 0), (4, 7), (Nx - 1, Ny - 1)):
            ids = grid.GetCell(i * Ny + j).GetPointIds()
            corners = pts[[ids.GetId(c) for c in range(4)], :2]
            want = xy[[i, i + 1, i + 1, i], [j, j, j + 1, j + 1]]
            np.testing.assert_allclose(corners, want, rtol=0, atol=tol)
        assert np.ptp(fields["p"]) > 0 and np.ptp(fields["s"]) > 0 and np.abs(fields["u"]).max() > 0


def test_vtk_reader_loads_every_time_step(reader_class, run, xdmf, capfd):
    _check_loaded(_load_all(reader_class, xdmf), run)
    err = capfd.readouterr().err
    assert "ERR|" not in err and "ERROR" not in err, err[-2000:]


def test_xdmf_elsewhere_refers_back_to_the_run_file(reader_class, run, tmp_path):
    out = tmp_path / "views" / "v.xdmf"
    assert write_xdmf(str(run), str(out)) == str(out)
    assert os.path.isfile(tmp_path / "views" / "v-mesh.hdf5")
    text = out.read_text()
    rel = os.path.relpath(run, out.parent)
    assert f"{rel}:/snapshots/0000/s" in text and str(tmp_path) not in text
    _check_loaded(_load_all(reader_class, out), run)


def test_function_geometry_refers_to_reference_and_u(run, tmp_path):
    out = write_xdmf(run, tmp_path / "f.xdmf", geometry="function")
    root = ET.parse(out).getroot()
    domain = root.find("Domain")
    functions = {d.get("Name"): d for d in domain.findall("DataItem")}
    (series,) = domain.findall("Grid")
    grids = series.findall("Grid")
    assert len(functions) == len(grids) > 5
    for grid in grids:
        (item,) = grid.find("Geometry").findall("DataItem")
        assert item.get("Reference") == "XML"
        name = item.text.split('"')[1]
        fn = functions[name]
        assert fn.get("ItemType") == "Function" and fn.get("Function") == "$0 + $1"
        ref, u = (d.text for d in fn.findall("DataItem"))
        assert ref == "f-mesh.hdf5:/reference"
        assert u == f"{os.path.relpath(run, tmp_path)}:/snapshots/{name[2:]}/u"
    with h5py.File(mesh_path(out), "r") as m:
        assert sorted(m) == ["reference", "topology"] and m.attrs["geometry"] == "function"
    with pytest.raises(ValueError, match="geometry"):
        write_xdmf(run, tmp_path / "g.xdmf", geometry="bogus")


# ---------------------------------------------------------------------------- errors, CLI
def test_bad_inputs(run, tmp_path):
    bad = tmp_path / "bad.h5"
    bad.write_bytes(b"junk" * 100)
    with pytest.raises(RunFileError, match="not an HDF5 file"):
        write_xdmf(bad)
    with pytest.raises(RunFileError, match="no such"):
        write_xdmf(tmp_path / "missing.h5")
    empty = tmp_path / "empty.h5"
    shutil.copy(run, empty)
    with h5py.File(empty, "r+") as f:
        for k in list(f["snapshots"]):
            del f["snapshots"][k]
    with pytest.raises(RunFileError, match="no snapshots"):
        write_xdmf(empty)
    assert sorted(os.listdir(tmp_path)) == ["bad.h5", "empty.h5"]  # nothing left behind


def test_xdmf_main(run, tmp_path, capsys):
    out = tmp_path / "m.xdmf"
    assert xdmf_main([str(run), "-o", str(out)]) == 0
    assert out.is_file() and (tmp_path / "m-mesh.hdf5").is_file()
    assert "m.xdmf" in capsys.readouterr().out
    assert xdmf_main([str(run), "-o", str(out), "--geometry", "function"]) == 0
    with h5py.File(tmp_path / "m-mesh.hdf5", "r") as m:
        assert "geometry" not in m
    capsys.readouterr()
    bad = tmp_path / "bad.h5"
    bad.write_text("nope")
    for argv in ([str(bad)], [str(tmp_path / "missing.h5")], [], [str(run), "--bogus"]):
        assert xdmf_main(argv) == 2, argv
        err = capsys.readouterr().err
        assert len(err.strip().splitlines()) == 1 and err.startswith("error:"), (argv, err)


def _cli(args, tmp_path):
    env = dict(os.environ, PYTHONPATH=ROOT)
    return subprocess.run([sys.executable, "-m", *args], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=60)


def test_module_command_line(run, tmp_path):
    target = tmp_path / "copy.h5"
    shutil.copy(run, target)
    proc = _cli(["pnm_petsc.post.xdmf", str(target)], tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "copy.xdmf").is_file() and (tmp_path / "copy-mesh.hdf5").is_file()
    proc = _cli(["pnm_petsc.post.xdmf", str(tmp_path / "missing.h5")], tmp_path)
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1


def test_pnm_petsc_xdmf_subcommand(run, tmp_path):
    target = tmp_path / "sub.h5"
    shutil.copy(run, target)
    proc = _cli(["pnm_petsc", "xdmf", str(target), "-o", str(tmp_path / "o.xdmf")], tmp_path)
    # cli.TOOLS wires the subcommand: an argparse rejection is a regression, not a skip
    assert "invalid choice: 'xdmf'" not in proc.stderr, proc.stderr
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "o.xdmf").is_file() and (tmp_path / "o-mesh.hdf5").is_file()
    proc = _cli(["pnm_petsc", "xdmf", str(tmp_path / "missing.h5")], tmp_path)
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1
