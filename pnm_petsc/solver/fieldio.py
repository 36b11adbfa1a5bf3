"""Lattice fields in HDF5: each rank reads or writes its own DMDA block of a global
dataset (collectively with an MPI-enabled h5py, else gathered to rank 0 at write time).

Used by the run file writer (:mod:`pnm_petsc.running.output`) and by the restart
(:meth:`pnm_petsc.solver.simulation.Simulation.restore`); all datasets are in global
``[i, j]`` order whatever the number of ranks.

Storage (bench/RESULTS.md, "Run file size and write time"): datasets are chunked in
square tiles of ``CHUNK`` x ``CHUNK`` entries (whole along the last, component axis of
node arrays) and compressed with HDF5's built-in shuffle and deflate (gzip) filters at
``GZIP_LEVEL``, which every HDF5 reader has. The tiles do not depend on the number of
ranks, so a file has the same layout whoever wrote it; on power-of-two networks they also
fall inside one rank's block, so that in a collective write each chunk is compressed by
the rank that owns its data (HDF5 1.10 gives a chunk written by several ranks to one of
them). Compression is lossless: values read back are those written, in the dtype asked
for (the snapshot precision is the writer's choice, the checkpoint stays float64).
"""

import os

import numpy as np

#: Deflate level: at 1024^2, level 6 saves 2.5 % more at 1.4-1.7x the time and level 9 3 %
#: at 10x (bench/RESULTS.md).
GZIP_LEVEL = 1
#: Side of the square chunk tiles (entries): 64k entries, 256 KiB of float32, per chunk.
CHUNK = 256
#: Fields with fewer entries stay contiguous and unfiltered: a chunked dataset's index (a
#: version-1 B-tree, readable by every HDF5 since 1.8) costs about 2.6 KB, more than
#: compression saves on a few kilobytes.
MIN_ENTRIES = 4096


def h5py_parallel(mpi):
    """Whether h5py can write collectively on this communicator."""
    import h5py

    if os.environ.get("PNM_PETSC_H5_PARALLEL", "1") == "0" or mpi.size == 1:
        return False
    return bool(h5py.get_config().mpi)


def dataset_options(shape, dtype, compress=True, level=None, chunk=None):
    """``h5py`` ``create_dataset`` keywords for a field of ``shape`` and ``dtype``.

    Parameters
    ----------
    shape : tuple of int
        Global shape, ``(n, m)`` or ``(n, m, 2)``.
    dtype : numpy dtype
    compress : bool
        False: contiguous and unfiltered (the layout of run files before compression).
    level : int, optional
        Deflate level 1-9 (default :data:`GZIP_LEVEL`).
    chunk : int or (int, int), optional
        Chunk extent along the first two axes, clipped to ``shape`` (default
        :data:`CHUNK` along both).

    Returns
    -------
    dict
        ``chunks``, ``compression``, ``compression_opts`` and ``shuffle``; empty (the
        contiguous layout) if not ``compress`` or for fewer than :data:`MIN_ENTRIES`
        entries.
    """
    if not compress or int(np.prod(shape)) < MIN_ENTRIES:
        return {}
    chunk = CHUNK if chunk is None else chunk
    sides = (chunk, chunk) if np.ndim(chunk) == 0 else tuple(chunk)
    chunks = tuple(max(1, min(n, int(c))) for n, c in zip(shape[:2], sides, strict=True))
    chunks += tuple(shape[2:])
    # Shuffle regroups the bytes of multi-byte numbers (sign and exponent bytes are nearly
    # constant); on 1-byte flags it does nothing.
    return dict(chunks=chunks, compression="gzip",
                compression_opts=GZIP_LEVEL if level is None else int(level),
                shuffle=np.dtype(dtype).itemsize > 1)


def _write_nothing(ds):
    """Take part in a collective write to ``ds`` with an empty selection."""
    from h5py import h5s

    file_space = ds.id.get_space()
    file_space.select_none()
    mem_space = h5s.create_simple((1,))
    mem_space.select_none()
    ds.id.write(mem_space, file_space, np.zeros(1, ds.dtype), dxpl=ds._dxpl)


class FieldIO:
    """Writes owned blocks of lattice fields as global datasets (collective).

    Parameters
    ----------
    lattice : Lattice
    parallel : bool
        Every rank writes its block collectively (MPI-enabled h5py, file opened with the
        ``mpio`` driver on every rank); else the blocks are gathered to rank 0, which
        writes.
    compress : bool
        Chunked and compressed datasets (:func:`dataset_options`); False gives the
        contiguous, unfiltered layout of older run files.
    level, chunk : optional
        Deflate level and chunk extent for :func:`dataset_options` (benchmarks).
    """

    def __init__(self, lattice, parallel, compress=True, level=None, chunk=None):
        self.lat, self.parallel, self.compress = lattice, parallel, compress
        self.level, self.chunk = level, chunk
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
        """Write one field; ``h5`` is the open file (``None`` on ranks that do not write).

        Values are rounded to ``dtype`` (``astype``, round to nearest) the same way on
        both paths, so the collective and the gathered write store identical datasets.
        """
        shape, slab, cut = self.kinds[kind]
        options = dataset_options(shape, dtype, self.compress, self.level, self.chunk)
        if self.parallel:
            # Creation is collective (same arguments on every rank).
            ds = h5[group].create_dataset(name, shape=shape, dtype=dtype, **options)
            block = np.ascontiguousarray(cut(values), dtype=dtype)
            if options:
                # HDF5 1.10 writes filtered (compressed) datasets collectively only: every
                # rank writes, with an empty selection if its block is empty.
                with ds.collective:
                    if block.size:
                        ds[slab] = block
                    else:
                        _write_nothing(ds)
            elif block.size:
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
            h5[group].create_dataset(name, data=np.ascontiguousarray(full, dtype=dtype),
                                     **options)

    def read(self, h5, path, kind):
        """This rank's block of a field stored by :meth:`write` (in the owned layout).

        Any stored dtype and layout (contiguous or chunked and compressed) reads the same
        way; a float32 field comes back as float32.
        """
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


__all__ = ["CHUNK", "FieldIO", "GZIP_LEVEL", "MIN_ENTRIES", "dataset_options", "h5py_parallel"]
