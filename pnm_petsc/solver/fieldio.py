"""Lattice fields in HDF5: each rank reads or writes its own DMDA block of a global
dataset (collectively with an MPI-enabled h5py, else gathered to rank 0 at write time).

Used by the run file writer (:mod:`pnm_petsc.running.output`) and by the restart
(:meth:`pnm_petsc.solver.simulation.Simulation.restore`); all datasets are in global
``[i, j]`` order whatever the number of ranks.
"""

import os

import numpy as np


def h5py_parallel(mpi):
    """Whether h5py can write collectively on this communicator."""
    import h5py

    if os.environ.get("PNM_PETSC_H5_PARALLEL", "1") == "0" or mpi.size == 1:
        return False
    return bool(h5py.get_config().mpi)


class FieldIO:
    """Writes owned blocks of lattice fields as global datasets (collective)."""

    def __init__(self, lattice, parallel):
        self.lat, self.parallel = lattice, parallel
        Nx, Ny = lattice.Nx, lattice.Ny
        xs, xe, ys, ye = lattice.xs, lattice.xe, lattice.ys, lattice.ye
        nxs, nxe, nys, nye = lattice.node_ranges
        # kind: (global shape, slab of the global array, how to cut the owned block)
        self.kinds = {
            "pore": ((Nx, Ny), np.s_[xs:xe, ys:ye], lambda v: v),
            "node": ((Nx + 1, Ny + 1, 2), np.s_[nxs:nxe, nys:nye, :],
                     lambda v: np.moveaxis(v, 0, -1)),
            "xedge": ((Nx, Ny + 1), np.s_[nxs:min(nxe, Nx), nys:nye],
                      lambda v: v[0, : min(nxe, Nx) - nxs, :]),
            "yedge": ((Nx + 1, Ny), np.s_[nxs:nxe, nys:min(nye, Ny)],
                      lambda v: v[1, :, : min(nye, Ny) - nys]),
        }

    def write(self, h5, group, name, kind, values, dtype=np.float64):
        """Write one field; ``h5`` is the open file (``None`` on ranks that do not write)."""
        shape, slab, cut = self.kinds[kind]
        if self.parallel:
            ds = h5[group].create_dataset(name, shape=shape, dtype=dtype)
            block = np.ascontiguousarray(cut(values), dtype=dtype)
            if block.size:
                ds[slab] = block
            return
        lat = self.lat
        if kind == "pore":
            full = lat.gather_pores(np.asarray(values, dtype=float))
        else:
            full = lat.gather_nodes(np.asarray(values, dtype=float))
            if full is not None and kind != "node":
                full = full[:-1, :, 0] if kind == "xedge" else full[:, :-1, 1]
        if h5 is not None:
            h5[group].create_dataset(name, data=full.astype(dtype))

    def read(self, h5, path, kind):
        """This rank's block of a field stored by :meth:`write` (in the owned layout)."""
        shape, slab, _ = self.kinds[kind]
        ds = h5[path]
        if ds.shape != shape:
            raise ValueError(f"{path} has shape {ds.shape}, expected {shape}")
        if kind == "pore":
            return ds[slab]
        full = np.full((2, self.lat.nnx, self.lat.nny), np.nan)
        if kind == "node":
            return np.moveaxis(ds[slab], -1, 0)
        block = ds[slab]
        if kind == "xedge":
            full[0, : block.shape[0], :] = block
        else:
            full[1, :, : block.shape[1]] = block
        return full


__all__ = ["FieldIO", "h5py_parallel"]
