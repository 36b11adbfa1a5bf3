"""The HDF5 run file, written collectively or gathered to rank 0 at write time only.

While a run goes, snapshots are appended to ``<out>.partial``. A checkpoint copies that
file, adds the results so far and the solver state (``/checkpoint``) to the copy, and
renames the copy onto ``<out>``: so ``<out>`` is always either the last good checkpoint
(``/summary`` status ``checkpoint``) or the complete run (status ``complete`` or
``failed``), and a kill at any moment loses at most the writes since the last checkpoint.

With an MPI-enabled h5py (Debian's ``python3-h5py-mpi`` under ``mpiexec``) every rank
writes its own DMDA block of each field collectively; otherwise rank 0 writes fields
gathered at write time. Both give the same file (``PNM_PETSC_H5_PARALLEL=0`` forces the
gathered path). Layout (all arrays in global ``[i, j]`` order): see README, "The run file".

Every lattice field is chunked and compressed (shuffle + gzip, lossless; see
:mod:`pnm_petsc.solver.fieldio`). Snapshot fields ``s p u r_x r_y`` are stored in the
run's ``snapshot_precision`` (float32 by default: bench/RESULTS.md, "Run file size and
write time"); flags are int8; the network, ``/pores/t_invaded`` and the checkpoint stay
float64, so a restart continues from exactly the state it saved.
"""

import os
import resource
import shutil
import time
from functools import wraps

import numpy as np

from ..model.version import __version__
from ..solver.fieldio import FieldIO, h5py_parallel

RESULT_GROUPS = ("timeseries", "haines", "pores", "summary", "checkpoint")
_INT_SERIES = {"n_invaded", "n_trapped", "n_open", "n_active", "coupling_its", "ksp_its",
               "snes_its"}


def _fsync(path):
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _timed(method):
    """Add the wall time of a writer method to ``self.seconds`` (reported as ``write_s``)."""

    @wraps(method)
    def wrapper(self, *args, **kw):
        t0 = time.perf_counter()
        try:
            return method(self, *args, **kw)
        finally:
            self.seconds += time.perf_counter() - t0

    return wrapper


class RunWriter:
    """Writes one run file; every method is collective over the run's ranks.

    Parameters
    ----------
    path : str
        Final path of the run file.
    sim : Simulation
        The run (its configuration, lattice and network).
    provenance : dict, optional
        Attributes for ``/provenance``.
    resume_from : str, optional
        Checkpointed run file to continue: its snapshots are kept, its results replaced.
    compress : bool
        Chunked, compressed datasets (the default); False writes the contiguous,
        uncompressed layout of older run files (with ``snapshot_precision = "float64"``,
        their exact layout: for tests and benchmarks).
    level, chunk : optional
        Deflate level and chunk extent (:func:`pnm_petsc.solver.fieldio.dataset_options`;
        benchmarks).
    """

    def __init__(self, path, sim, provenance=None, resume_from=None, *, compress=True,
                 level=None, chunk=None):
        self.path, self.partial = path, path + ".partial"
        self.ckpt_tmp = path + ".ckpt"
        self.mpi = sim.lat.mpi
        self.rank = self.mpi.rank
        self.parallel = h5py_parallel(self.mpi)
        self.io = FieldIO(sim.lat, self.parallel, compress=compress, level=level, chunk=chunk)
        self.snapshot_dtype = np.dtype(sim.cfg.snapshot_precision)
        self.provenance = dict(provenance or {})
        self.h5 = None
        self.seconds = 0.0
        err = None
        if self.rank == 0:
            try:
                os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
                if resume_from is not None:
                    shutil.copyfile(resume_from, self.partial)
                else:
                    import h5py

                    h5py.File(self.partial, "w").close()
            except OSError as exc:
                err = f"cannot write the run file {path!r}: {exc}"
        err = self.mpi.bcast(err)
        if err:
            raise OSError(err)
        self._open()
        if resume_from is not None:
            self.count = self._attrs_count()
            for g in RESULT_GROUPS:
                if self.h5 is not None and g in self.h5:
                    del self.h5[g]
            prev = self.h5["provenance"].attrs.get("restarts", 0) if self.h5 else 0
            n = int(self.mpi.bcast(prev)) + 1
            self._attrs("provenance", {"restarts": n, **{
                f"restart{n}_{k}": v for k, v in self.provenance.items()}})
        else:
            self.count = 0
            self._new_file(sim)

    # ------------------------------------------------------------------ file handling
    def _open(self, target=None):
        import h5py

        target = target or self.partial
        if self.parallel:
            self.h5 = h5py.File(target, "r+", driver="mpio", comm=self.mpi)
        elif self.rank == 0:
            self.h5 = h5py.File(target, "r+")

    def _close(self):
        if self.h5 is not None:
            self.h5.close()
            self.h5 = None

    def _group(self, name):
        # Collective in parallel mode: every rank creates the same groups.
        if self.h5 is not None:
            return self.h5.require_group(name)
        return None

    def _attrs(self, group, values):
        g = self._group(group)
        if g is not None:
            for k, v in values.items():
                g.attrs[k] = v

    def _attrs_count(self):
        n = len(self.h5["snapshots"]) if self.h5 is not None else 0
        return self.mpi.bcast(n)

    def _new_file(self, sim):
        self._attrs("config", sim.cfg.to_attrs())
        self._attrs("provenance", self.provenance)
        self._group("network")
        self._group("snapshots")
        self.io.write(self.h5, "network", "r0_x", "xedge", sim.radii.r0)
        self.io.write(self.h5, "network", "r0_y", "yedge", sim.radii.r0)
        self.io.write(self.h5, "network", "inlet", "pore", sim.state.inlet, np.int8)
        self._flush()

    def _flush(self):
        if self.h5 is not None:
            self.h5.flush()

    # ------------------------------------------------------------------ content
    @_timed
    def snapshot(self, sim, label):
        """Write the current fields as the next snapshot."""
        name = f"snapshots/{self.count:04d}"
        self.count += 1
        self._group(name)
        self._attrs(name, dict(t=sim.t, PV=sim.pv, step=sim.step, label=label))
        pores, nodes = sim.fields()
        io, real = self.io, self.snapshot_dtype
        io.write(self.h5, name, "s", "pore", pores["s"], real)
        io.write(self.h5, name, "p", "pore", pores["p"], real)
        io.write(self.h5, name, "trapped", "pore", pores["trapped"], np.int8)
        if "V" in pores:  # deformed pores' volumes (model note 18)
            io.write(self.h5, name, "V", "pore", pores["V"], real)
        io.write(self.h5, name, "u", "node", nodes["u"], real)
        if real.itemsize < 8:
            # float32 snapshots store no radii: they follow from u and r0 by MODEL.md's
            # Eq. 6 (RunFile derives them on reading, more precisely than float32 would
            # hold them), and a third of a float32 snapshot would be incompressible r0
            # disorder stored again. float64 snapshots keep r_x r_y, bit for bit.
            self._attrs(name, dict(derived="r_x r_y"))
        else:
            io.write(self.h5, name, "r_x", "xedge", nodes["r"], real)
            io.write(self.h5, name, "r_y", "yedge", nodes["r"], real)
        io.write(self.h5, name, "open_x", "xedge", nodes["open"], np.int8)
        io.write(self.h5, name, "open_y", "yedge", nodes["open"], np.int8)
        self._flush()

    def _results(self, driver, summary, status, error):
        """Series, per-pore record, summary and the state to continue from."""
        sim = driver.sim
        series = sim.record.series
        ts = self._group("timeseries")
        for k, v in series.items():
            dtype = np.int64 if k in _INT_SERIES else np.float64
            if self.parallel or self.h5 is not None:
                ts.create_dataset(k, data=np.asarray(v, dtype=dtype))
        hj = np.asarray(sim.record.haines, dtype=float).reshape(-1, 5)
        hg = self._group("haines")
        for n, name in enumerate(("step", "t", "P_before", "P_after", "drop")):
            col = hj[:, n].astype(np.int64) if name == "step" else hj[:, n]
            if hg is not None:
                hg.create_dataset(name, data=col)
        self._group("pores")
        self.io.write(self.h5, "pores", "t_invaded", "pore", sim.state.t_invaded)
        write_s = self.mpi.bcast(self.seconds)
        self._attrs("summary", {**summary, "version": __version__, "status": status,
                                "error": error, "write_s": write_s,
                                "rss_max_mb": peak_memory_mb(self.mpi)})
        state, fields = driver.checkpoint_state()
        self._group("checkpoint")
        self._attrs("checkpoint", state)
        for name, (kind, values, dtype) in fields.items():
            self.io.write(self.h5, "checkpoint", name, kind, values, dtype)

    @_timed
    def checkpoint(self, driver):
        """Publish the run so far as ``<out>``, intact whatever happens next (the state
        of ``driver``'s simulation and schedule)."""
        self._close()
        if self.rank == 0:
            shutil.copyfile(self.partial, self.ckpt_tmp)
        self.mpi.Barrier()
        self._open(self.ckpt_tmp)
        self._results(driver, driver.sim.summary(final=False), "checkpoint", "")
        self._close()
        if self.rank == 0:
            _fsync(self.ckpt_tmp)
            os.replace(self.ckpt_tmp, self.path)
        self.mpi.Barrier()
        self._open()

    def finish(self, driver, summary, status="complete", error=""):
        """Write the results (of ``driver``'s run) and publish the file as ``<out>``."""
        self._results(driver, summary, status, error)
        self._attrs("provenance", {"end": self.mpi.bcast(_now())})
        self._close()
        if self.rank == 0:
            _fsync(self.partial)
            os.replace(self.partial, self.path)
        self.mpi.Barrier()

    def abandon(self, remove=False):
        """Close without publishing; ``remove`` the ``.partial`` file (after a checkpoint it
        holds nothing the published file lacks), else it stays for inspection."""
        self._close()
        if remove and self.rank == 0 and os.path.exists(self.partial):
            os.remove(self.partial)
        self.mpi.Barrier()


def peak_memory_mb(mpi):
    """Peak resident memory of the largest rank of this process group, in MB (what a
    job script's memory request must cover; after a restart, since the restart)."""
    from mpi4py import MPI

    # ru_maxrss is in KiB on Linux
    own = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    return float(mpi.allreduce(own, op=MPI.MAX))


def _now():
    import datetime

    return datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")
