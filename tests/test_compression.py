"""Compressed run files (issue #18): layout, precision, old files, parallel writes, restarts.

New files: chunked, shuffle + gzip, snapshot fields in ``snapshot_precision`` (float32 by
default), checkpoint and network float64. Every reader (``RunFile``, ``info``, the figures,
the study index for ``aggregate``, XDMF/VTK) reads them and files of the old layout
(contiguous, uncompressed float64) alike.
"""

import csv
import os
import subprocess
import sys

import h5py
import numpy as np
import pytest
from conftest import MPI_ENV, ROOT, run_cli

from pnm_petsc.post.info import print_info
from pnm_petsc.post.reader import RunFile
from pnm_petsc.solver.fieldio import GZIP_LEVEL, MIN_ENTRIES, dataset_options

# 64 x 64 = 4096 pores: every lattice field is above MIN_ENTRIES, so chunked and compressed.
N = 64
CASE = ["run", "runs/cases/small.toml", "--set", f"Nx={N}", "--set", f"Ny={N}", "--set",
        "fill_batch=4", "--set", "stop=pv:0.15", "--set", "snapshot_pv=0.05",
        "--set", "lam=0.4", "--set", "seed=3"]
REAL = ("s", "p", "u", "r_x", "r_y")
FLAGS = ("trapped", "open_x", "open_y")
VOLATILE = ("provenance", "wall_s", "wall_before", "write_s", "rss_max_mb", "@ranks")


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """The same run with float32 (default) and float64 snapshots, and the old layout."""
    d = tmp_path_factory.mktemp("compression")
    f32, f64, old = d / "f32.h5", d / "f64.h5", d / "old.h5"
    run_cli([*CASE, "--progress", "0", "--out", str(f32)])
    run_cli([*CASE, "--set", "snapshot_precision=float64", "--progress", "0",
             "--out", str(f64)])
    _to_old_layout(f64, old)
    return dict(f32=f32, f64=f64, old=old, dir=d)


def _to_old_layout(src, dst):
    """``dst``: ``src`` as the writer stored it before compression (contiguous, unfiltered,
    float64 snapshots), without the configuration key that did not exist then."""
    with h5py.File(src, "r") as a, h5py.File(dst, "w") as b:
        for k, v in a.attrs.items():
            b.attrs[k] = v

        def copy(name, obj):
            if isinstance(obj, h5py.Group):
                g = b.require_group(name)
                for k, v in obj.attrs.items():
                    g.attrs[k] = v
            else:
                b.create_dataset(name, data=obj[()])
                for k, v in obj.attrs.items():
                    b[name].attrs[k] = v

        a.visititems(copy)
        del b["config"].attrs["snapshot_precision"]


def _walk(path):
    out = {}
    with h5py.File(path, "r") as f:
        def visit(name, obj):
            if isinstance(obj, h5py.Dataset):
                out[name] = obj
        f.visititems(visit)
        return {k: dict(value=v[()], dtype=v.dtype, chunks=v.chunks, compression=v.compression,
                        opts=v.compression_opts, shuffle=v.shuffle) for k, v in out.items()}


def _snapshot_names(path):
    with h5py.File(path, "r") as f:
        return sorted(f["snapshots"], key=int)


# ---------------------------------------------------------------------------- layout
def test_new_files_are_chunked_and_compressed_float32_snapshots(runs):
    ds = _walk(runs["f32"])
    names = _snapshot_names(runs["f32"])
    assert len(names) >= 3
    for n in names:
        assert f"snapshots/{n}/r_x" not in ds and f"snapshots/{n}/r_y" not in ds
        for k in REAL + FLAGS:
            if k in ("r_x", "r_y"):
                continue  # derived from u on reading (test below)
            d = ds[f"snapshots/{n}/{k}"]
            assert d["dtype"] == (np.float32 if k in REAL else np.int8), k
            assert d["compression"] == "gzip" and d["opts"] == GZIP_LEVEL, k
            assert d["chunks"] is not None and d["shuffle"] == (k in REAL), k
    # The restart state and the network stay float64 (compressed losslessly).
    for k, d in ds.items():
        if k.startswith(("checkpoint/", "network/", "pores/")):
            assert d["dtype"] in (np.float64, np.int8), k
            assert d["compression"] == "gzip", k
    with h5py.File(runs["f32"], "r") as f:
        assert f["config"].attrs["snapshot_precision"] == "float32"


def test_float32_snapshots_are_the_float64_ones_rounded(runs):
    a, b = _walk(runs["f32"]), _walk(runs["f64"])
    radii = {k for k in b if k.startswith("snapshots/") and k.endswith(("/r_x", "/r_y"))}
    assert radii and set(a) == set(b) - radii  # float32 snapshots derive their radii
    for k in a:
        x, y = a[k]["value"], b[k]["value"]
        if k.startswith("snapshots/") and k.split("/")[-1] in REAL:
            assert b[k]["dtype"] == np.float64
            np.testing.assert_array_equal(x, y.astype(np.float32), err_msg=k)
        elif not k.startswith("timeseries/"):
            # Everything else (checkpoint, network, per-pore record) is the same float64.
            assert a[k]["dtype"] == b[k]["dtype"], k
            np.testing.assert_array_equal(x, y, err_msg=k)
    # the compressed file is much smaller (float32, and s and flags cost almost nothing)
    assert os.path.getsize(runs["f32"]) < 0.6 * os.path.getsize(runs["old"])


def test_derived_radii_equal_the_stored_float64_ones(runs):
    # The radii a float32 snapshot derives from u and r0 (Eq. 6) are the solver's radii to
    # far better than float32 would hold them (u is float32: 6e-8 of |u|, ~1e-12 m here).
    with RunFile(runs["f32"]) as r32, RunFile(runs["f64"]) as r64:
        rbar = r64.config["rbar"]
        for s32, s64 in zip(r32.snapshots, r64.snapshots, strict=True):
            assert s32.derived == ("r_x", "r_y") and s64.derived == ()
            assert {"r_x", "r_y"} <= set(s32.keys()) and "r_x" in s32
            for k in ("r_x", "r_y"):
                assert s32[k].shape == s64[k].shape and s32[k].dtype == np.float64
                assert np.max(np.abs(s32[k] - s64[k])) < 1e-7 * rbar, k
                assert np.max(np.abs(s64[k] - r64.network[f"r0_{k[-1]}"])) > 1e-4 * rbar
            assert set(s32.fields()) == set(s64.fields())


def test_dataset_options():
    assert dataset_options((N, N), np.float32) == dict(
        chunks=(N, N), compression="gzip", compression_opts=GZIP_LEVEL, shuffle=True)
    assert dataset_options((1025, 1025, 2), np.float32)["chunks"] == (256, 256, 2)
    assert dataset_options((600, 600), np.int8)["shuffle"] is False
    assert dataset_options((10, 10), np.float32) == {}  # below MIN_ENTRIES: contiguous
    assert 10 * 10 < MIN_ENTRIES <= N * N
    assert dataset_options((N, N), np.float64, compress=False) == {}
    assert dataset_options((100, 300), np.float64, level=6, chunk=(7, 500))["chunks"] == (7, 300)


# ---------------------------------------------------------------------------- readers
@pytest.mark.parametrize("which", ["f32", "f64", "old"])
def test_runfile_reads_every_layout_as_float64(runs, which):
    path = runs[which]
    stored = "float32" if which == "f32" else "float64"
    with RunFile(path) as run, h5py.File(path, "r") as f:
        assert run.status == "complete" and run.Nx == N
        for snap in run.snapshots:
            g = f[snap.path]
            for k in REAL:
                assert snap.dtype(k) == np.dtype(stored), k
                assert snap[k].dtype == np.float64, k
                if k in snap.derived:  # float32 snapshots: radii derived from u
                    assert which == "f32" and k not in g
                    continue
                np.testing.assert_array_equal(snap[k], g[k][()].astype(np.float64))
            for k in FLAGS:
                assert snap[k].dtype == np.int8 and snap.dtype(k) == np.int8
        st = run.storage()
        assert st["precision"] == stored
        assert st["compression"] == ("none" if which == "old" else f"gzip {GZIP_LEVEL} + shuffle")
        assert (st["chunks"] is None) == (which == "old")
        assert 0 < st["snapshot_bytes"] < st["file_bytes"] == os.path.getsize(path)
        assert run.network.dtype("r0_x") == np.float64
        np.testing.assert_array_equal(run.t_invaded, f["pores/t_invaded"][()])


def test_old_and_new_files_read_the_same_run(runs):
    with RunFile(runs["old"]) as old, RunFile(runs["f32"]) as new, RunFile(runs["f64"]) as f64:
        assert "snapshot_precision" not in old.config
        assert {k: v for k, v in new.config.items() if k != "snapshot_precision"} == old.config
        assert [(s.label, s.step, s.t) for s in old.snapshots] == \
            [(s.label, s.step, s.t) for s in new.snapshots]
        for so, sn, s64 in zip(old.snapshots, new.snapshots, f64.snapshots, strict=True):
            for k in REAL + FLAGS:
                np.testing.assert_array_equal(so[k], s64[k])  # the same file, re-laid out
                np.testing.assert_allclose(sn[k], so[k], rtol=2 ** -24, atol=0, err_msg=k)
            np.testing.assert_allclose(sn.node_xy(), so.node_xy(), rtol=1e-7, atol=0)
        for k in old.timeseries:
            np.testing.assert_array_equal(old.timeseries[k], new.timeseries[k])


def test_info_shows_the_storage_of_old_and_new_files(runs, capsys):
    for which, want in (("f32", f"float32, gzip {GZIP_LEVEL} + shuffle, chunks {N} x {N}"),
                        ("old", "float64, none, contiguous")):
        assert print_info(str(runs[which])) == 0
        out = capsys.readouterr().out
        storage = out.split("[storage]\n", 1)[1].split("[snapshots]", 1)[0]
        assert f"  snapshots = {want}, " in storage and " MB each" in storage, storage
        assert "  file = " in storage and "status complete" in out


def test_figures_from_old_and_new_files(runs, tmp_path):
    plotting = pytest.importorskip("pnm_petsc.post.plotting")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    for which in ("old", "f32"):
        figs = plotting.plot(str(runs[which]))
        assert set(figs) >= {"pattern", "displacement", "pressure"}, which
        for name, fig in figs.items():
            fig.savefig(tmp_path / f"{which}-{name}.png", dpi=40)
        plt.close("all")
    assert len(os.listdir(tmp_path)) >= 6


def test_aggregate_pools_old_and_new_files(runs, tmp_path):
    # The farm's index.csv holds every run's /summary (read with RunFile); aggregate reads it.
    from pnm_petsc.post.aggregate import aggregate_study

    cols = ["run_id", "point", "realization", "seed", "lam", "status", "error", "steps",
            "S_p", "P_p", "P_avg", "P_std", "u_max", "n_open_max", "Ca", "Fs_Fsk", "Fc_Fsk",
            "wall_s", "file"]
    rows = []
    for r, which in enumerate(("old", "f32")):
        with RunFile(runs[which]) as run:
            row = {c: run.summary.get(c, "") for c in cols}
            row.update(run_id=f"p000_r{r:02d}", point=0, realization=r, seed=3, lam=0.4,
                       status=run.status, error="", file=str(runs[which]))
        rows.append(row)
    with open(tmp_path / "index.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, cols)
        w.writeheader()
        for row in rows:
            w.writerow({k: (repr(v) if isinstance(v, float) else v) for k, v in row.items()})
    (g,) = aggregate_study(str(tmp_path), plots=False)["groups"]
    assert g["n_complete"] == 2 and g["P_avg_n"] == 2 and g["P_avg_std"] == 0.0


# ---------------------------------------------------------------------------- ParaView
def _vtk_load(path):
    pytest.importorskip("vtkmodules.vtkIOXdmf2")
    from vtkmodules.util.numpy_support import vtk_to_numpy
    from vtkmodules.vtkCommonExecutionModel import vtkStreamingDemandDrivenPipeline
    from vtkmodules.vtkIOXdmf2 import vtkXdmfReader

    r = vtkXdmfReader()
    r.SetFileName(str(path))
    r.UpdateInformation()
    times = r.GetOutputInformation(0).Get(vtkStreamingDemandDrivenPipeline.TIME_STEPS())
    out = []
    for t in times:
        r.UpdateTimeStep(t)
        grid = r.GetOutputDataObject(0)
        if grid.IsA("vtkMultiBlockDataSet"):
            grid = grid.GetBlock(0)
        out.append(dict(
            t=t, points=vtk_to_numpy(grid.GetPoints().GetData()).copy(),
            **{k: vtk_to_numpy(grid.GetCellData().GetArray(k)).copy() for k in
               ("s", "p", "trapped")},
            u=vtk_to_numpy(grid.GetPointData().GetArray("u")).copy()))
    return out


@pytest.mark.parametrize("which", ["old", "f32"])
@pytest.mark.parametrize("geometry", ["stored", "function"])
def test_vtk_reads_old_and_new_files_in_both_geometries(runs, which, geometry, tmp_path,
                                                        capfd):
    from pnm_petsc.post.reader import reference_node_xy
    from pnm_petsc.post.xdmf import mesh_path, write_xdmf

    xdmf = write_xdmf(runs[which], tmp_path / f"{which}.xdmf", geometry=geometry)
    loaded = _vtk_load(xdmf)
    err = capfd.readouterr().err
    assert "ERR|" not in err and "ERROR" not in err, err[-2000:]
    with RunFile(runs[which]) as run, h5py.File(mesh_path(xdmf), "r") as side:
        ref = reference_node_xy(N, N, run.config["a"])
        assert ("geometry" in side) == (geometry == "stored")
        assert side["topology"].compression == "gzip"
        snaps = [s for k, s in enumerate(run.snapshots)
                 if k == 0 or s.t != run.snapshots[k - 1].t]
        assert len(loaded) == len(snaps) >= 3
        for got, snap in zip(loaded, snaps, strict=True):
            assert got["t"] == pytest.approx(snap.t, rel=1e-15)
            for k in ("s", "p", "trapped"):
                # VTK gets the stored values, in the stored dtype
                assert got[k].dtype == snap.dtype(k), k
                np.testing.assert_array_equal(got[k], snap[k].ravel().astype(got[k].dtype))
            np.testing.assert_array_equal(got["u"][:, :2].astype(np.float64),
                                          snap["u"].reshape(-1, 2))
            want = (ref + snap["u"]).reshape(-1, 2)
            if geometry == "function":  # the reader adds them in float64: exact
                np.testing.assert_array_equal(got["points"][:, :2], want)
            else:  # float32 coordinates: within half an ulp of the largest coordinate
                tol = np.spacing(np.float32(np.abs(want).max()))
                np.testing.assert_allclose(got["points"][:, :2], want, rtol=0, atol=tol)


def test_sidecar_is_small(runs, tmp_path):
    from pnm_petsc.post.xdmf import mesh_path, write_xdmf

    sizes = {}
    for geometry in ("stored", "function"):
        sizes[geometry] = os.path.getsize(mesh_path(write_xdmf(
            runs["f32"], tmp_path / f"{geometry}.xdmf", geometry=geometry)))
    n_snap = len(_snapshot_names(runs["f32"]))
    old = n_snap * (N + 1) ** 2 * 2 * 8  # the float64 coordinates alone, uncompressed
    assert sizes["stored"] < 0.5 * old
    assert sizes["function"] < 0.5 * sizes["stored"]  # topology and reference only


# ---------------------------------------------------------------------------- 2 ranks
def _run_patched(args, out, np_, parallel, chunk):
    """``python -m pnm_petsc ARGS`` with ``fieldio.CHUNK = chunk`` (several chunks a field)."""
    code = ("import sys; import pnm_petsc.solver.fieldio as fio; "
            f"fio.CHUNK = {chunk}; from pnm_petsc.cli import main; sys.exit(main(sys.argv[1:]))")
    env = dict(os.environ, **MPI_ENV, PYTHONPATH=ROOT,
               PNM_PETSC_H5_PARALLEL="1" if parallel else "0")
    proc = subprocess.run(["mpiexec", "-n", str(np_), sys.executable, "-c", code, *args,
                           "--progress", "0", "--out", str(out)], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr


@pytest.mark.mpi
def test_collective_and_gathered_compressed_writes_give_identical_datasets(tmp_path):
    pytest.importorskip("mpi4py")
    if not h5py.get_config().mpi and not _mpi_h5py_under_mpiexec():
        pytest.skip("no MPI-enabled h5py: the collective path cannot run here")
    # Chunks of 24 x 24 on 2 ranks split at j = 32: some chunks have data of both ranks.
    a, b = tmp_path / "collective.h5", tmp_path / "gathered.h5"
    _run_patched(CASE, a, 2, True, 24)
    _run_patched(CASE, b, 2, False, 24)
    da, db = _walk(a), _walk(b)
    assert set(da) == set(db)
    assert da["snapshots/0000/p"]["chunks"] == (24, 24)
    assert da["snapshots/0000/u"]["chunks"] == (24, 24, 2)
    with h5py.File(a, "r") as f:
        assert f["provenance"].attrs["ranks"] == 2 and f["summary"].attrs["ranks"] == 2
    for k in da:
        if any(v in k for v in VOLATILE):
            continue
        x, y = da[k], db[k]
        assert (x["dtype"], x["chunks"], x["compression"], x["shuffle"]) == \
            (y["dtype"], y["chunks"], y["compression"], y["shuffle"]), k
        np.testing.assert_array_equal(x["value"], y["value"], err_msg=k)


def _mpi_h5py_under_mpiexec():
    env = dict(os.environ, **MPI_ENV)
    proc = subprocess.run(["mpiexec", "-n", "1", sys.executable, "-c",
                           "import h5py, mpi4py.MPI; print(h5py.get_config().mpi)"],
                          env=env, capture_output=True, text=True, timeout=60)
    return proc.stdout.strip() == "True"


@pytest.mark.mpi
def test_collective_write_of_an_empty_block(tmp_path):
    # A rank with nothing to write still takes part in the collective write.
    if not _mpi_h5py_under_mpiexec():
        pytest.skip("no MPI-enabled h5py under mpiexec")
    out = tmp_path / "e.h5"
    code = f"""
import h5py, numpy as np
from mpi4py import MPI
from pnm_petsc.solver.fieldio import _write_nothing, dataset_options
c = MPI.COMM_WORLD
full = np.arange(80 * 80, dtype=np.float32).reshape(80, 80)
with h5py.File({str(out)!r}, "w", driver="mpio", comm=c) as f:
    ds = f.create_dataset("a", shape=full.shape, dtype=np.float32,
                          **dataset_options(full.shape, np.float32, chunk=32))
    with ds.collective:
        if c.rank == 0:
            ds[:, :] = full
        else:
            _write_nothing(ds)
"""
    env = dict(os.environ, **MPI_ENV, PYTHONPATH=ROOT)
    proc = subprocess.run(["mpiexec", "-n", "2", sys.executable, "-c", code], env=env,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    with h5py.File(out, "r") as f:
        assert f["a"].compression == "gzip"
        np.testing.assert_array_equal(f["a"][()], np.arange(6400, dtype=np.float32).reshape(80,
                                                                                          80))


# ---------------------------------------------------------------------------- restart
@pytest.mark.mpi
def test_a_checkpoint_is_compressed_and_float64(tmp_path):
    # (that a restart from it is the uninterrupted run, bit for bit and with the same
    # storage, is test_checkpoint's)
    out = tmp_path / "cut.h5"
    proc = run_cli([*CASE, "--out", str(out), "--progress", "0"], check=False, signal_at=10)
    assert proc.returncode == 4, proc.stderr
    with h5py.File(out, "r") as f:
        assert f["summary"].attrs["status"] == "checkpoint"
        for name in ("p", "s", "u", "phi", "psi", "r"):
            ds = f[f"checkpoint/{name}"]
            assert ds.compression == "gzip" and ds.dtype == np.float64, name
