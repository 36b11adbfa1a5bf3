"""Matrices with a fixed stencil whose values are rewritten at every assembly.

Both physics assemble the same sparsity pattern thousands of times with new values. The
values go straight into the CSR arrays PETSc computes with: on one rank a ``SeqAIJ`` sharing
numpy's memory, in parallel an ``MPIAIJ`` made from split arrays (its diagonal block with
local columns, its off-diagonal block with global ones, ``MatCreateMPIAIJWithSplitArrays``,
which uses them without a copy), so an assembly is one vectorised ``take`` per block,
10-20x faster than ``MatSetValues`` (petsc4py 3.18 has no COO assembly). ``in_place=False``
keeps the ``setValuesLocalRCV`` path on the caller's matrix, which the tests compare with.
A few entries outside the stencil (the bordered inlet row, :mod:`.inlet`) can be added as
``extra`` entries in global numbering: they join the same CSR arrays.
"""

import numpy as np
from petsc4py import PETSc


class StencilMatrix:
    """A matrix of fixed pattern, filled from a dense ``(rows, entries per row)`` table.

    Parameters
    ----------
    rows : ndarray of int, shape (n, 1)
        Ghosted local index of each row.
    cols : ndarray of int, shape (n, m)
        Ghosted local column of each entry; ``-1`` drops the entry.
    comm : PETSc.Comm
        The communicator.
    make_parallel : callable
        ``make_parallel()`` returns the preallocated matrix (with its local-to-global map)
        used when the values cannot be shared, i.e. on more than one rank.
    block_size : int, optional
        Block size of the serial matrix.
    in_place : bool, optional
        Share the values on one rank (default); ``False`` forces the ``setValues`` path.
    extra : tuple of ndarray, optional
        ``(rows, cols)``: global row and column of entries outside the table (rows owned by
        this rank, none in the table's pattern, possibly none at all; given on every rank or
        on none); their values are :meth:`set_values`'s ``extra_vals``.
    """

    def __init__(self, rows, cols, comm, make_parallel, block_size=1, in_place=True,
                 extra=None):
        self.rows = np.ascontiguousarray(rows, dtype=PETSc.IntType)
        self.cols = np.ascontiguousarray(cols, dtype=PETSc.IntType)
        self.has_extra = extra is not None
        empty = np.zeros(0, dtype=PETSc.IntType)
        self.extra = tuple(np.ascontiguousarray(e, dtype=PETSc.IntType)
                           for e in (extra if extra is not None else (empty, empty)))
        self.data = None
        self._blocks = None  # parallel in place: (values, perm) of the two blocks
        if in_place and comm.getSize() == 1:
            self.mat = self._shared_csr(comm, block_size)
        elif in_place:
            ref = make_parallel()  # for its layout and local-to-global maps only
            try:
                self.mat = self._shared_split(ref, comm)
            finally:
                ref.destroy()
        else:
            self.mat = make_parallel()
            if self.has_extra:  # (collective)
                self.mat = self._with_room(self.mat, comm)

    def _with_room(self, ref, comm):
        """A matrix of ``ref``'s layout and maps, preallocated for the table and the
        extras (the DMDA's preallocation has no room outside its stencil); ``ref`` is
        destroyed."""
        try:
            lo = ref.getOwnershipRange()[0]
            nnz = (np.bincount(self.extra[0] - lo, minlength=self.rows.size)
                   + self.cols.shape[1]).astype(PETSc.IntType)
            mat = PETSc.Mat().createAIJ(ref.getSizes(), bsize=ref.getBlockSize(),
                                        nnz=(nnz, nnz), comm=comm)
            mat.setLGMap(*ref.getLGMap())
            return mat
        finally:
            ref.destroy()

    def _entries(self, maps=None):
        """Rows, columns and value-table positions of the kept entries, extras last (the
        values are ``concatenate([table.ravel(), extra_vals])``); ``maps``: the
        local-to-global maps of the table's rows and columns (none: one rank, where the
        ghosted local numbering is the global one)."""
        n, m = self.cols.shape
        r = np.broadcast_to(self.rows, (n, m)).ravel()
        c = self.cols.ravel()
        keep = np.flatnonzero(c >= 0)
        r, c = r[keep], c[keep]
        if maps is not None:
            r, c = maps[0].apply(r), maps[1].apply(c)
        er, ec = self.extra
        return (np.concatenate([r, er]), np.concatenate([c, ec]).astype(PETSc.IntType),
                np.concatenate([keep, self.cols.size + np.arange(er.size)]))

    @staticmethod
    def _csr(row, col, entry, n):
        """CSR arrays of the entries ``entry`` at ``(row, col)``, rows ``0..n-1``, sorted by
        row then column, and the permutation that puts value-table entries in that order."""
        order = np.lexsort((col, row))
        indptr = np.zeros(n + 1, dtype=PETSc.IntType)
        np.cumsum(np.bincount(row, minlength=n), out=indptr[1:])
        indices = np.ascontiguousarray(col[order], dtype=PETSc.IntType)
        return indptr, indices, np.zeros(order.size, dtype=PETSc.ScalarType), entry[order]

    def _shared_split(self, ref, comm):
        """An ``MPIAIJ`` of the caller's layout whose two blocks share numpy's memory."""
        rmap, cmap = ref.getLGMap()
        (rstart, rend), (cstart, cend) = ref.getOwnershipRange(), ref.getOwnershipRangeColumn()
        grow, gcol, keep = self._entries((rmap, cmap))
        grow = grow - rstart
        if grow.size and (grow.min() < 0 or grow.max() >= rend - rstart):
            raise ValueError("StencilMatrix: a row is not owned by this rank")
        diag = (gcol >= cstart) & (gcol < cend)
        nloc = rend - rstart
        d = self._csr(grow[diag], gcol[diag] - cstart, keep[diag], nloc)
        o = self._csr(grow[~diag], gcol[~diag], keep[~diag], nloc)
        self._blocks = ((d[2], d[3]), (o[2], o[3]))
        mat = PETSc.Mat().createAIJWithArrays(
            size=ref.getSizes(), csr=(d[:3], o[:3]), bsize=ref.getBlockSize(), comm=comm)
        mat.setLGMap(rmap, cmap)
        return mat

    def _shared_csr(self, comm, block_size):
        n = self.cols.shape[0]
        # perm maps the row-major value table (extras after it) onto the CSR values.
        self.indptr, self.indices, self.data, self.perm = self._csr(*self._entries(), n)
        return PETSc.Mat().createAIJWithArrays(
            size=((n, n), (n, n)), csr=(self.indptr, self.indices, self.data),
            bsize=block_size, comm=comm)

    def set_values(self, vals, extra_vals=None):
        """Replace every entry by ``vals`` (``(n, m)``, same layout as ``cols``) and the
        extra entries by ``extra_vals``; assembles."""
        flat = np.ravel(vals)
        if self.has_extra:
            flat = np.concatenate([flat, extra_vals])
        if self.data is not None:
            np.take(flat, self.perm, out=self.data)
        elif self._blocks is not None:
            for data, perm in self._blocks:
                np.take(flat, perm, out=data)
        else:
            self.mat.setValuesLocalRCV(self.rows, self.cols, np.ascontiguousarray(vals))
            if self.extra[0].size:
                self.mat.setValuesRCV(self.extra[0][:, None], self.extra[1][:, None],
                                      np.asarray(extra_vals, dtype=PETSc.ScalarType)[:, None])
        # Assembly bumps the object state, so that a KSP that does not reuse its
        # preconditioner sees the new values.
        self.mat.assemble()

    @property
    def shares_values(self):
        """Whether the values are written in place."""
        return self.data is not None or self._blocks is not None


__all__ = ["StencilMatrix"]
