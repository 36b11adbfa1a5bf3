"""Run-file size, write and read time: the uncompressed float64 layout against the chunked,
compressed one (issue #18). Not part of ``make test``.

::

    python bench/runfile_bench.py                      # 256^2 and 1024^2, 1 and 2 ranks (~10 min)
    python bench/runfile_bench.py --sizes 128 --snapshots 4 --no-sweeps --no-results  # smoke
    python bench/runfile_bench.py --calibrate REAL.h5  # also: synthetic fields against a real run
    python bench/runfile_bench.py --from-json bench/runfile_results.json   # the section again

What is written is a real run file, through the real writer (``RunWriter`` and ``FieldIO``, a
real DMDA lattice on 1 or 2 ranks, ``mpiexec``), but the fields are synthetic: a run to
percolation at 1024^2 takes hours. They have the structure of a real run of case A
(``--calibrate`` compares their compression with a real run file's, field by field): the
real disorder ``r0`` (``initial_radii``) plus a small smooth ``dr``, an invaded region that
grows from the centre over the snapshots with a rough boundary, a front of partly filled
pores and blobs of trapped pores inside, a log-decaying pressure in the invaded region over a
small one outside with disorder noise, a smooth radial displacement that vanishes on the
fixed boundary, and a checkpoint built the same way. Noise is drawn by global index, so any
number of ranks writes the same values.

Layouts: ``today`` (contiguous, unfiltered, float64 snapshots: the layout before issue #18;
the same code with ``compress=False``), ``f64`` (chunked and compressed, float64 snapshots)
and ``f32`` (chunked and compressed, float32 snapshots: the default). On 2 ranks ``f32`` is
also written gathered (``PNM_PETSC_H5_PARALLEL=0``) and compared with the collective file.
Sweeps at the largest size: the gzip level (1 rank) and the chunk shape (2 ranks).

Rank 0 of each worker writes a JSON file; the driver writes ``OUT/runfile_results.json`` and
a section of ``bench/RESULTS.md`` between ``<!-- runfile-bench:start -->`` and
``<!-- runfile-bench:end -->`` (replaced if present, else appended; ``bench/bench.py``
rewrites RESULTS.md, so ``make bench`` runs this script after it).
"""

import argparse
import json
import math
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
MARK_START, MARK_END = "<!-- runfile-bench:start -->", "<!-- runfile-bench:end -->"
LAYOUTS = {"today": (False, "float64"), "f64": (True, "float64"), "f32": (True, "float32")}
MPI_ENV = {"OMPI_ALLOW_RUN_AS_ROOT": "1", "OMPI_ALLOW_RUN_AS_ROOT_CONFIRM": "1",
           "OMPI_MCA_rmaps_base_oversubscribe": "1", "OMPI_MCA_mpi_yield_when_idle": "1",
           "OMP_NUM_THREADS": "1"}
SNAPSHOT_FIELDS = ("s", "p", "trapped", "u", "r_x", "r_y", "open_x", "open_y")


# ---------------------------------------------------------------------------- synthetic run
class SyntheticRun:
    """What :class:`~pnm_petsc.running.output.RunWriter` reads of a Simulation, with
    synthetic fields of a real run's structure on this rank's block (module docstring).

    Parameters
    ----------
    cfg : Config
    lat : Lattice
    n_snapshots : int
        Snapshots from PV 0.05 to percolation (saturation ``S_END``).
    """

    S_END, P_END, U_MAX, STEPS = 0.65, 1950.0, 1.9e-4, 600
    #: Roughness of the invaded region's boundary (relative, per pore), the level above
    #: which the (noisy) blob field traps pores, its noise, and the width of the front of
    #: partly filled pores (pores): set so that s and trapped compress like those of a real
    #: run of case A at 128^2 (the calibration table of RESULTS.md).
    ROUGH, TRAP, TRAP_NOISE, FRONT = 1.0, 0.4, 1.6, 2.0

    def __init__(self, cfg, lat, n_snapshots):
        from pnm_petsc.model.physics import uniform_from_index
        from pnm_petsc.solver.lattice import initial_radii
        from pnm_petsc.solver.simulation import SERIES

        self.cfg, self.lat, self.K = cfg, lat, n_snapshots
        self._u01 = uniform_from_index
        N = cfg.Nx
        self.r0 = initial_radii(lat, cfg.seed, cfg.lam, cfg.rbar)
        c = N / 2
        self.inlet = (np.abs(lat.I - c + 0.5) < 1) & (np.abs(lat.J - c + 0.5) < 1)
        # pore and node coordinates about the centre, in pore spacings
        self.px, self.py = lat.I + 0.5 - c, lat.J + 0.5 - c
        self.nx_, self.ny_ = lat.NI - c, lat.NJ - c
        self.pid = lat.I * N + lat.J
        self.nid = lat.NI * (N + 1) + lat.NJ
        rng = np.random.default_rng(1)
        steps = self.STEPS
        series = {k: rng.random(steps).tolist() for k in SERIES}
        for k in ("n_invaded", "n_trapped", "n_open", "n_active", "coupling_its", "ksp_its",
                  "snes_its"):
            series[k] = rng.integers(0, 1000, steps).tolist()
        self.record = SimpleNamespace(series=series, haines=[
            (int(s), float(s), 2.0, 1.0, 0.5) for s in range(10, steps, 60)])
        self.set_snapshot(0)

    def noise(self, which, ids):
        """Uniform [0, 1) by global id, one stream per ``which``."""
        return self._u01(self.cfg.seed + 1000 + which, ids)

    def _front(self, S):
        """Invaded and front masks, radius field: the region of saturation ``S``."""
        N = self.cfg.Nx
        R = N * math.sqrt(S / math.pi)
        th = np.arctan2(self.py, self.px)
        Rt = R * (1 + 0.18 * np.sin(3 * th + 1) + 0.12 * np.sin(7 * th + 2)
                  + 0.08 * np.sin(13 * th + 0.5))
        rho = np.hypot(self.px, self.py)
        edge = Rt * (1 + self.ROUGH * (self.noise(1, self.pid) - 0.5))
        return rho < edge, (rho >= edge) & (rho < edge + self.FRONT), rho, R

    def set_snapshot(self, k):
        """Fields of snapshot ``k`` (0-based; the last is at percolation)."""
        N = self.cfg.Nx
        L = N / 2
        S = self.S_END * (k + 1) / self.K
        self.t, self.pv, self.step = 40.0 * (k + 1) / self.K, S, int(self.STEPS * (k + 1)
                                                                     / self.K)
        inv, front, rho, R = self._front(S)
        blob = (np.sin(self.px / 3.1 + 1) * np.sin(self.py / 4.3 + 2)
                + 0.5 * np.sin((self.px + self.py) / 2.3)
                + self.TRAP_NOISE * (self.noise(12, self.pid) - 0.5))
        trapped = inv & (blob > self.TRAP) & (rho < 0.9 * R) & ~self.inlet
        inv = inv & ~trapped
        s = np.where(inv, 1.0, 0.0)
        s = np.where(front, self.noise(2, self.pid), s)
        w = self.noise(3, self.pid)
        Pinj = self.P_END * (0.8 + 0.2 * (k + 1) / self.K)
        lo = np.log(max(1.1 * R, 2.0))
        p_inv = Pinj * np.clip(np.log(1.1 * R / np.maximum(rho, 1.0)) / lo, 0.002, 1)
        p_def = 92.0 * np.clip(1 - rho / L, 0, 1) ** 2 + 0.003
        p = np.where(inv, p_inv * (1 + 0.02 * (w - 0.5)), p_def * (1 + 0.1 * (w - 0.5)))
        self.p_trapped = np.where(trapped, 50.0 + 10.0 * np.sin(self.px / 7), 0.0)
        p = np.where(trapped, self.p_trapped, p)
        self.s, self.p, self.trapped = s, p, trapped
        self.kind = np.where(self.inlet, 2, np.where(trapped, 4, np.where(inv, 1, 0)))
        self.kind = self.kind.astype(np.int8)
        t_end = self.t
        self.t_invaded = np.where(
            inv, np.round(t_end * np.clip(rho / R, 0, 1) ** 2 * self.STEPS) / self.STEPS,
            np.inf)
        self.t_invaded[self.inlet] = 0.0
        # nodes: radial displacement, zero on the fixed boundary, with disorder noise
        nrho = np.hypot(self.nx_, self.ny_)
        ur = self.U_MAX * np.sqrt(np.clip(np.sin(np.pi * np.minimum(nrho / L, 1.0)), 0, 1))
        safe = np.maximum(nrho, 1e-9)
        u = np.stack([ur * self.nx_ / safe * (1 + 0.01 * (self.noise(4, self.nid) - 0.5)),
                      ur * self.ny_ / safe * (1 + 0.01 * (self.noise(5, self.nid) - 0.5))])
        ring = ((self.lat.NI == 0) | (self.lat.NI == N) | (self.lat.NJ == 0)
                | (self.lat.NJ == N))
        u[:, ring] = 0.0
        self.u = u
        dr = 1e-6 * (0.6 + 0.5 * np.sin(np.pi * np.minimum(nrho / L, 1.0)))
        dr = dr * (1 + 0.2 * (np.stack([self.noise(6, self.nid), self.noise(7, self.nid)])
                              - 0.5))
        self.r = self.r0 + dr
        self.open = (np.stack([self.noise(8, self.nid), self.noise(9, self.nid)]) < 1e-3)
        self.phi = np.clip(1 - rho / L, 0, 1) * (1 + 0.01 * (w - 0.5))
        self.psi = p * (1 + 0.001 * (self.noise(10, self.pid) - 0.5))
        self.active = [(front & (self.noise(11 + d, self.pid) < 0.3)).astype(np.int8)
                       for d in range(4)]

    def fields(self):
        pores = dict(s=self.s, p=self.p, trapped=self.trapped.astype(np.int8))
        nodes = dict(r=self.r, open=self.open.astype(np.int8), u=self.u)
        return pores, nodes

    def checkpoint_state(self):
        f = dict(kind=("pore", self.kind, np.int8), s=("pore", self.s, np.float64),
                 p=("pore", self.p, np.float64), p_trapped=("pore", self.p_trapped, np.float64),
                 t_invaded=("pore", self.t_invaded, np.float64),
                 r=("node", self.r, np.float64), phi=("pore", self.phi, np.float64),
                 psi=("pore", self.psi, np.float64), u=("node", self.u, np.float64))
        for d, name in enumerate("WESN"):
            f[f"active_{name}"] = ("pore", self.active[d], np.int8)
        return dict(t=self.t, step=self.step), f

    def summary(self):
        return dict(S_p=self.S_END, steps=self.STEPS, percolated=True, wall_s=1.0,
                    ranks=self.lat.mpi.size)


# ---------------------------------------------------------------------------- worker
def _config(n, precision):
    from pnm_petsc.model.config import DT_MAX_UNCAPPED, Config

    return Config.from_case("A", Nx=n, Ny=n, fill_batch=max(1, n * n // 1024),
                            dt_max=DT_MAX_UNCAPPED, snapshot_precision=precision)


def _bytes_of(group):
    """Stored bytes of the datasets under an HDF5 group (recursively)."""
    import h5py

    total = 0

    def visit(_, obj):
        nonlocal total
        if isinstance(obj, h5py.Dataset):
            total += obj.id.get_storage_size()

    group.visititems(visit)
    return total


def _file_report(path, n_snap):
    """Sizes of a written run file, by part and by snapshot field."""
    import h5py

    with h5py.File(path, "r") as f:
        snaps = sorted(f["snapshots"])
        per = [_bytes_of(f["snapshots"][k]) for k in snaps]
        last = f["snapshots"][snaps[-1]]
        fields = {k: dict(stored=last[k].id.get_storage_size(), dtype=last[k].dtype.name,
                          raw64=int(np.prod(last[k].shape)) * (1 if last[k].dtype.itemsize == 1
                                                               else 8),
                          chunks=last[k].chunks)
                  for k in SNAPSHOT_FIELDS if k in last}  # float32: r_x r_y derived
        parts = {g: _bytes_of(f[g]) for g in ("network", "checkpoint", "pores", "timeseries")
                 if g in f}
    return dict(file_bytes=os.path.getsize(path), snapshot_bytes=statistics.mean(per),
                snapshot_bytes_first=per[0], snapshot_bytes_last=per[-1], parts=parts,
                fields=fields, n_snapshots=n_snap)


def _read_times(path, repeat=3):
    """Wall seconds to read every field of the middle snapshot with RunFile (page cache)."""
    from pnm_petsc.post.reader import RunFile

    out = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        with RunFile(path) as run:
            snap = run.snapshots[len(run.snapshots) // 2]
            snap.fields()
            snap.node_xy()
        out.append(time.perf_counter() - t0)
    return out


def _old_sidecar_bytes(path, tmp):
    """Size of the sidecar as it was: float64 coordinates of every snapshot, uncompressed."""
    import h5py

    from pnm_petsc.post.reader import RunFile, reference_node_xy
    from pnm_petsc.post.xdmf import quad_topology

    with RunFile(path) as run, h5py.File(tmp, "w") as m:
        ref = reference_node_xy(run.Nx, run.Ny, run.config["a"]).reshape(-1, 2)
        m["topology"] = quad_topology(run.Nx, run.Ny)
        m["reference"] = ref
        geo = m.create_group("geometry")
        for snap in run.snapshots:
            geo[snap.name] = ref + snap["u"].reshape(-1, 2)
    size = os.path.getsize(tmp)
    os.remove(tmp)
    return size


def _write_run(path, n, layout, n_snap, mpi, lat, level=None, chunk=None):
    """Write a synthetic run of ``n_snap`` snapshots; timings on rank 0 (max over ranks)."""
    from pnm_petsc.running.output import RunWriter

    compress, precision = LAYOUTS[layout]
    sim = SyntheticRun(_config(n, precision), lat, n_snap)
    mpi.Barrier()
    t0 = time.perf_counter()
    writer = RunWriter(path, sim, provenance={"bench": "runfile"}, compress=compress,
                       level=level, chunk=chunk)
    mpi.Barrier()
    create = time.perf_counter() - t0
    snap_s = []
    for k in range(n_snap):
        sim.set_snapshot(k)
        mpi.Barrier()
        t0 = time.perf_counter()
        writer.snapshot(sim, "percolation" if k == n_snap - 1 else f"pv{sim.pv:.3g}")
        mpi.Barrier()
        snap_s.append(time.perf_counter() - t0)
    mpi.Barrier()
    t0 = time.perf_counter()
    writer.finish(sim, sim.summary())
    mpi.Barrier()
    finish = time.perf_counter() - t0
    return dict(create_s=create, snapshot_s=snap_s, finish_s=finish,
                parallel=bool(writer.parallel))


def _same_datasets(a, b):
    """Whether two run files hold the same datasets (values, dtype, filters, chunks)."""
    import h5py

    diffs = []
    with h5py.File(a, "r") as fa, h5py.File(b, "r") as fb:
        def visit(name, obj):
            if not isinstance(obj, h5py.Dataset) or name.startswith("timeseries"):
                return
            other = fb.get(name)
            if other is None:
                diffs.append(f"{name}: missing")
                return
            same = (obj.dtype == other.dtype and obj.chunks == other.chunks
                    and obj.compression == other.compression
                    and np.array_equal(obj[()], other[()], equal_nan=obj.dtype.kind == "f"))
            if not same:
                diffs.append(name)

        fa.visititems(visit)
    return diffs


def worker(args):
    """One ``mpiexec`` job: the runs of ``args.worker`` at size ``args.n``."""
    import petsc4py

    petsc4py.init([sys.argv[0]])
    from petsc4py import PETSc

    from pnm_petsc.solver.lattice import Lattice

    comm = PETSc.COMM_WORLD
    lat = Lattice(args.n, args.n, comm)
    mpi = lat.mpi
    root = mpi.rank == 0
    d = Path(args.dir)
    res = dict(n=args.n, ranks=mpi.size, runs=[])

    gathered = os.environ.get("PNM_PETSC_H5_PARALLEL") == "0"

    def run(tag, layout, keep=False, **kw):
        path = str(d / f"{tag}{'-gathered' if gathered else ''}.h5")
        r = _write_run(path, args.n, layout, args.snapshots, mpi, lat, **kw)
        r.update(tag=tag, layout=layout, gathered=gathered,
                 **{k: v for k, v in kw.items() if v is not None})
        if root:
            r.update(_file_report(path, args.snapshots))
            if args.worker == "layouts" and mpi.size == 1:
                r["sidecar"] = _sidecars(path, d, tag)
        mpi.Barrier()
        res["runs"].append(r)
        if keep:
            r["path"] = path  # the driver times reading it (alone: no rank waits)
        elif root:
            os.remove(path)
        return path

    if args.worker == "layouts":
        for layout in args.layouts.split(","):
            run(layout, layout, keep=True)
    elif args.worker == "levels":
        for level in (1, 2, 4, 6, 9):
            run(f"level{level}", "f32", level=level)
    elif args.worker == "chunks":
        half = args.n // 2
        for chunk in (128, 256, 512, (64, args.n), (args.n, half)):
            run(f"chunk{chunk}", "f32", chunk=chunk)
    if root:
        Path(args.json).write_text(json.dumps(res, indent=1, default=_json_default))
    lat.destroy()


def _json_default(x):
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, tuple):
        return list(x)
    raise TypeError(type(x))


def _sidecars(path, d, tag):
    """Sizes and times of the ParaView sidecars of run file ``path``: old and new."""
    from pnm_petsc.post.xdmf import mesh_path, write_xdmf

    out = {"old_bytes": _old_sidecar_bytes(path, str(d / f"{tag}-old-mesh.hdf5"))}
    for geometry in ("stored", "function"):
        x = str(d / f"{tag}-{geometry}.xdmf")
        t0 = time.perf_counter()
        write_xdmf(path, x, geometry=geometry)
        out[f"{geometry}_s"] = time.perf_counter() - t0
        out[f"{geometry}_bytes"] = os.path.getsize(mesh_path(x))
        os.remove(mesh_path(x))
        os.remove(x)
    return out


# ---------------------------------------------------------------------------- calibration
def calibrate(real_path, tmp):
    """Per-field stored/raw ratio of a real run file re-encoded like the new layout, and of
    a synthetic run of the same size (1 rank, in this process)."""
    import h5py
    import petsc4py

    petsc4py.init([sys.argv[0]])
    from petsc4py import PETSc

    from pnm_petsc.solver.fieldio import dataset_options
    from pnm_petsc.solver.lattice import Lattice

    def ratios(snapshot_arrays):
        out = {}
        with h5py.File(tmp, "w") as f:
            for k, a in snapshot_arrays.items():
                dtype = np.float32 if a.dtype.kind == "f" else a.dtype
                ds = f.create_dataset(k, data=a.astype(dtype), **dataset_options(a.shape, dtype))
                out[k] = ds.id.get_storage_size() / (a.size * (8 if a.dtype.kind == "f" else 1))
        os.remove(tmp)
        return out

    with h5py.File(real_path, "r") as f:
        names = sorted(f["snapshots"], key=int)
        cfg = f["config"].attrs
        n = int(cfg["Nx"])
        desc = (f"case {cfg['name']}, {n}x{n}, fill_batch {cfg['fill_batch']}, "
                f"stop {cfg['stop']}, {len(names)} snapshots")
        picks = {"mid": names[len(names) // 2], "last": names[-1]}
        real = {w: ratios({k: f["snapshots"][nm][k][()] for k in SNAPSHOT_FIELDS})
                for w, nm in picks.items()}
        n_snap = len(names)
    lat = Lattice(n, n, PETSc.COMM_WORLD)
    sim = SyntheticRun(_config(n, "float32"), lat, n_snap)
    synth = {}
    for w, k in (("mid", n_snap // 2), ("last", n_snap - 1)):
        sim.set_snapshot(k)
        pores, nodes = sim.fields()
        arrays = dict(s=pores["s"], p=pores["p"], trapped=pores["trapped"],
                      u=np.moveaxis(nodes["u"], 0, -1), r_x=nodes["r"][0, :-1, :],
                      r_y=nodes["r"][1, :, :-1], open_x=nodes["open"][0, :-1, :],
                      open_y=nodes["open"][1, :, :-1])
        synth[w] = ratios(arrays)
    lat.destroy()
    return dict(path=str(real_path), desc=desc, n=n, real=real, synthetic=synth)


# ---------------------------------------------------------------------------- driver
def _spawn(args, kind, n, ranks, tmp, env_extra=None, layouts=None):
    out = Path(tmp) / f"{kind}-{n}-{ranks}{'-g' if env_extra else ''}.json"
    cmd = [shutil.which(args.mpiexec) or args.mpiexec, "-n", str(ranks), sys.executable,
           str(Path(__file__).resolve()), "--worker", kind, "--n", str(n), "--snapshots",
           str(args.snapshots if kind == "layouts" else args.sweep_snapshots), "--dir", tmp,
           "--json", str(out), "--layouts", layouts or ",".join(LAYOUTS)]
    env = dict(os.environ, **MPI_ENV, **(env_extra or {}))
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, cwd=ROOT)
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed:\n{proc.stdout}\n{proc.stderr}")
    print(f"  {kind} {n}^2 on {ranks} rank(s){' gathered' if env_extra else ''}: "
          f"{time.perf_counter() - t0:.0f} s", flush=True)
    return json.loads(out.read_text())


def _run_wall_s(n, ranks):
    """Time to percolation of case A at ``n``^2 on ``ranks`` ranks from bench/results.json
    (``bench/bench.py``: measured, or extrapolated for capped cases): ``(seconds, what)``."""
    path = HERE / "results.json"
    try:
        per_case = json.loads(path.read_text())["analysis"]["per_case"]
        perc = per_case[f"{n}x{n}-np{ranks}"]["percolation"]
    except (OSError, KeyError, ValueError):
        return None, None
    for key in ("T_p_corrected", "T_p"):
        if isinstance(perc.get(key), (int, float)):
            how = "extrapolated" if perc.get("extrapolated") else "measured"
            return float(perc[key]), f"{key}, {how}"
    return None, None


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sizes", default="256,1024", help="network sides, comma-separated")
    p.add_argument("--ranks", default="1,2", help="rank counts, comma-separated")
    p.add_argument("--snapshots", type=int, default=15, help="snapshots a run writes")
    p.add_argument("--sweep-snapshots", type=int, default=3,
                   help="snapshots per level / chunk variant")
    p.add_argument("--no-sweeps", action="store_true", help="skip the level and chunk sweeps")
    p.add_argument("--calibrate", metavar="REAL.h5", default=None,
                   help="compare the synthetic fields' compression with this real run file")
    p.add_argument("--run-wall-s", type=float, default=None,
                   help="wall time of a run at the largest size on 2 ranks, for the write "
                        "share (default: from bench/results.json)")
    p.add_argument("--out", default=str(HERE), help="directory of runfile_results.json")
    p.add_argument("--results", default=str(HERE / "RESULTS.md"),
                   help="Markdown file that gets the section")
    p.add_argument("--no-results", action="store_true", help="do not touch RESULTS.md")
    p.add_argument("--tmp", default=None, help="scratch directory for the run files")
    p.add_argument("--from-json", metavar="JSON", default=None,
                   help="only write the section again from a runfile_results.json")
    p.add_argument("--mpiexec", default="mpiexec")
    # worker mode (internal)
    p.add_argument("--worker", choices=("layouts", "levels", "chunks"), help=argparse.SUPPRESS)
    p.add_argument("--n", type=int, help=argparse.SUPPRESS)
    p.add_argument("--dir", help=argparse.SUPPRESS)
    p.add_argument("--json", help=argparse.SUPPRESS)
    p.add_argument("--layouts", default=",".join(LAYOUTS), help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.worker:
        return worker(args)
    if args.from_json:
        text = markdown(json.loads(Path(args.from_json).read_text()))
        print(text)
        if not args.no_results:
            _update_results(Path(args.results), text)
        return 0
    sizes = [int(x) for x in args.sizes.split(",")]
    ranks = [int(x) for x in args.ranks.split(",")]
    tmp = args.tmp or tempfile.mkdtemp(prefix="runfile-bench-")
    os.makedirs(tmp, exist_ok=True)
    t_start = time.time()
    res = dict(started=time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime()),
               load_before=os.getloadavg()[0], snapshots=args.snapshots, layouts=[],
               sweeps={}, host=os.uname().nodename, cpus=os.cpu_count())
    from pnm_petsc.solver.fieldio import CHUNK, GZIP_LEVEL

    res["defaults"] = dict(level=GZIP_LEVEL, chunk=CHUNK)
    def read_and_drop(job, keep=()):
        for r in job["runs"]:
            path = r.pop("path", None)
            if path:
                r["read_s"] = _read_times(path)
                if r["layout"] not in keep:
                    os.remove(path)

    try:
        for n in sizes:
            for r in ranks:
                collective, gathered = Path(tmp) / "f32.h5", Path(tmp) / "f32-gathered.h5"
                job = _spawn(args, "layouts", n, r, tmp)
                read_and_drop(job, keep=("f32",) if r > 1 else ())
                res["layouts"].append(job)
                if r > 1:
                    job = _spawn(args, "layouts", n, r, tmp, {"PNM_PETSC_H5_PARALLEL": "0"},
                                 "f32")
                    read_and_drop(job, keep=("f32",))
                    res["layouts"].append(job)
                    res.setdefault("identical", {})[f"{n}-{r}"] = _same_datasets(
                        collective, gathered)
                for f in (collective, gathered):
                    if f.exists():
                        os.remove(f)
        if not args.no_sweeps:
            n = max(sizes)
            res["sweeps"]["levels"] = _spawn(args, "levels", n, 1, tmp)
            if max(ranks) > 1:
                res["sweeps"]["chunks"] = _spawn(args, "chunks", n, max(ranks), tmp)
        if args.calibrate:
            res["calibration"] = calibrate(args.calibrate, str(Path(tmp) / "calib.h5"))
    finally:
        if args.tmp is None:
            shutil.rmtree(tmp, ignore_errors=True)
    res["wall_s"] = time.time() - t_start
    res["load_after"] = os.getloadavg()[0]
    if args.run_wall_s:
        res["run_wall"] = (args.run_wall_s, "--run-wall-s")
    else:
        res["run_wall"] = _run_wall_s(max(sizes), 2)
    Path(args.out).mkdir(parents=True, exist_ok=True)
    (Path(args.out) / "runfile_results.json").write_text(
        json.dumps(res, indent=1, default=_json_default))
    text = markdown(res)
    print(text)
    if not args.no_results:
        _update_results(Path(args.results), text)
    return 0


# ---------------------------------------------------------------------------- report
def _mb(b):
    return f"{b / 1e6:.3g}"


def _ms(s):
    return f"{s * 1e3:.3g}"


def _median(x):
    return statistics.median(x) if x else float("nan")


def markdown(res):
    """The RESULTS.md section (between the markers)."""
    L = [MARK_START, "## Run file size and write time (issue #18)", ""]
    L.append(f"`python bench/runfile_bench.py` on {res['host']} ({res['cpus']} CPUs), started "
             f"{res['started']}, {res['wall_s']:.0f} s wall; load average "
             f"{res['load_before']:.2f} before, {res['load_after']:.2f} after (other processes "
             "share the machine: times are upper bounds). Real writer (`RunWriter`, "
             "`FieldIO`, a DMDA lattice on 1 or 2 ranks), synthetic fields with a real run's "
             "structure (docstring of `bench/runfile_bench.py`; the calibration table "
             f"compares them with a real run). {res['snapshots']} snapshots a run. Layouts: "
             "**today** = contiguous, uncompressed, float64 snapshots (the layout before); "
             "**f64** = chunked, shuffle + gzip, float64 snapshots; **f32** = chunked, "
             f"shuffle + gzip, float32 snapshots (the default). Defaults: gzip level "
             f"{res['defaults']['level']}, chunks {res['defaults']['chunk']} x "
             f"{res['defaults']['chunk']}. Read: every field of one snapshot plus `node_xy()` "
             "with `RunFile` in one process (no MPI), a fresh `RunFile` each time, file in the "
             "page cache (median of 3).")
    L.append("")
    L += ["### File size", "",
          "| size | layout | MB a snapshot (first - last) | network + results + checkpoint MB "
          "| run file MB | vs today | sidecar MB: old / stored / function |",
          "|---|---|---|---|---|---|---|"]
    by = {}
    for job in res["layouts"]:
        for r in job["runs"]:
            by[(job["n"], job["ranks"], r["layout"], r["gathered"])] = r
    sizes = sorted({k[0] for k in by})
    for n in sizes:
        today = by.get((n, 1, "today", False))
        for layout in LAYOUTS:
            r = by.get((n, 1, layout, False))
            if r is None:
                continue
            rest = sum(r["parts"].values())
            ratio = r["file_bytes"] / today["file_bytes"] if today else float("nan")
            side = r.get("sidecar")
            side_txt = "-"
            if side and layout in ("today", "f32"):
                side_txt = (f"{_mb(side['old_bytes'])} / {_mb(side['stored_bytes'])} / "
                            f"{_mb(side['function_bytes'])}")
            L.append(f"| {n}x{n} | {layout} | {_mb(r['snapshot_bytes'])} "
                     f"({_mb(r['snapshot_bytes_first'])} - {_mb(r['snapshot_bytes_last'])}) | "
                     f"{_mb(rest)} | {_mb(r['file_bytes'])} | {ratio:.3f} | {side_txt} |")
    L += ["", "Sidecar (`RUN-mesh.hdf5`, whole run): old = float64 coordinates of every "
          "snapshot, uncompressed; stored = the new default, float32 coordinates of every "
          "snapshot, compressed; function = no per-snapshot array (ParaView's XDMF Reader "
          "only; docs/runfile.md).", ""]
    L += ["### Write and read time", "",
          "| size | layout | ranks | path | write ms a snapshot (median, max) | create + "
          "finish s | read ms a snapshot |", "|---|---|---|---|---|---|---|"]
    for n in sizes:
        for layout in LAYOUTS:
            for (nn, ranks, lay, gathered), r in sorted(by.items()):
                if nn != n or lay != layout:
                    continue
                path = "gathered" if gathered or not r["parallel"] else "mpio"
                if ranks == 1:
                    path = "serial"
                L.append(f"| {n}x{n} | {layout} | {ranks} | {path} | "
                         f"{_ms(_median(r['snapshot_s']))} ({_ms(max(r['snapshot_s']))}) | "
                         f"{r['create_s'] + r['finish_s']:.3g} | "
                         f"{_ms(_median(r.get('read_s', [])))} |")
    L.append("")
    for key, diffs in res.get("identical", {}).items():
        n, r = key.split("-")
        L.append(f"Collective and gathered f32 files at {n}x{n} on {r} ranks: "
                 + ("identical datasets (values, dtype, chunks, filters)." if not diffs
                    else f"**differ** in {', '.join(diffs[:5])}."))
    L.append("")
    big = max(sizes)
    r32 = by.get((big, 1, "f32", False))
    if r32:
        L += [f"### Per field at {big}x{big} (f32, last snapshot)", "",
              "| field | dtype | float64 MB | stored MB | stored / float64 |",
              "|---|---|---|---|---|"]
        for k, v in r32["fields"].items():
            L.append(f"| {k} | {v['dtype']} | {_mb(v['raw64'])} | {_mb(v['stored'])} | "
                     f"{v['stored'] / v['raw64']:.3f} |")
        L.append("")
        f = r32["fields"]
        real_names = [k for k in ("p", "u", "r_x", "r_y") if k in f]
        real = sum(f[k]["stored"] for k in real_names)
        total = sum(v["stored"] for v in f.values())
        raw = sum(f[k]["raw64"] for k in real_names)
        L.append(f"`{' '.join(real_names)}` are {100 * real / total:.0f} % of an f32 snapshot: "
                 f"float32 halves them, shuffle + gzip then takes them to {real / raw:.2f} of "
                 "their float64 size and no further (the low mantissa bits of disordered "
                 "values are noise; level 9 gains 3 %). `s` and the flags, mostly 0 or 1, cost "
                 f"{100 * (total - real) / total:.0f} % of a snapshot. float32 snapshots store "
                 "no `r_x r_y`: RunFile derives them from `u` and `r0` (Eq. 6).")
        L.append("")
    sw = res.get("sweeps", {})
    if "levels" in sw:
        L += [f"### gzip level ({sw['levels']['n']}^2, f32, 1 rank, "
              f"{len(sw['levels']['runs'][0]['snapshot_s'])} snapshots)", "",
              "| level | MB a snapshot | write ms a snapshot (median) |", "|---|---|---|"]
        for r in sw["levels"]["runs"]:
            L.append(f"| {r['level']} | {_mb(r['snapshot_bytes'])} | "
                     f"{_ms(_median(r['snapshot_s']))} |")
        L.append("")
    if "chunks" in sw:
        L += [f"### Chunk shape ({sw['chunks']['n']}^2, f32, {sw['chunks']['ranks']} ranks, "
              "collective)", "",
              "| chunks (i x j) | MB a snapshot | write ms a snapshot (median) |",
              "|---|---|---|"]
        for r in sw["chunks"]["runs"]:
            c = r["chunk"]
            shape = f"{c} x {c}" if np.ndim(c) == 0 else f"{c[0]} x {c[1]}"
            L.append(f"| {shape} | {_mb(r['snapshot_bytes'])} | "
                     f"{_ms(_median(r['snapshot_s']))} |")
        L.append("")
    wall, source = res.get("run_wall") or (None, None)
    r2 = by.get((big, 2, "f32", False))
    if r2:
        per = _median(r2["snapshot_s"])
        total = per * res["snapshots"] + r2["create_s"] + r2["finish_s"]
        L += ["### Share of a run's wall time", ""]
        if wall:
            L.append(f"At {big}x{big} on 2 ranks a run to percolation takes about {wall:.0f} s "
                     f"(bench/results.json, `{source}`); {res['snapshots']} snapshots at "
                     f"{_ms(per)} ms plus creating and finishing the file "
                     f"({r2['create_s'] + r2['finish_s']:.2f} s) cost {total:.1f} s, "
                     f"**{100 * total / wall:.2f} %** of it.")
        else:
            L.append(f"{res['snapshots']} snapshots at {big}x{big} on 2 ranks cost "
                     f"{total:.1f} s of writing (no run wall time known: pass --run-wall-s).")
        L.append("")
    cal = res.get("calibration")
    if cal:
        L += [f"### Calibration: synthetic against a real run ({cal.get('desc', cal['n'])})",
              "",
              "Stored / float64 bytes of each field written like the f32 layout, for the "
              "middle and the last snapshot of a real run file (`--calibrate`) and of the "
              "synthetic run of the same size.", "",
              "| field | real mid | synthetic mid | real last | synthetic last |",
              "|---|---|---|---|---|"]
        for k in SNAPSHOT_FIELDS:
            L.append(f"| {k} | {cal['real']['mid'][k]:.3f} | {cal['synthetic']['mid'][k]:.3f}"
                     f" | {cal['real']['last'][k]:.3f} | {cal['synthetic']['last'][k]:.3f} |")
        L.append("")
    L.append(MARK_END)
    return "\n".join(L) + "\n"


def _update_results(path, text):
    old = path.read_text() if path.exists() else ""
    if MARK_START in old and MARK_END in old:
        head, rest = old.split(MARK_START, 1)
        tail = rest.split(MARK_END, 1)[1].lstrip("\n")
        new = head + text + ("\n" + tail if tail else "")
    else:
        new = old.rstrip("\n") + ("\n\n" if old else "") + text
    path.write_text(new)


if __name__ == "__main__":
    sys.exit(main())
