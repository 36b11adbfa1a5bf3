"""Matrices with a fixed stencil whose values are rewritten at every assembly.

Both physics assemble the same sparsity pattern thousands of times with new values. The
values go straight into the CSR arrays PETSc computes with: on one rank a ``SeqAIJ`` sharing
numpy's memory, in parallel an ``MPIAIJ`` made from split arrays (its diagonal block with
local columns, its off-diagonal block with global ones, ``MatCreateMPIAIJWithSplitArrays``,
which uses them without a copy), so an assembly is one vectorised ``take`` per block,
10-20x faster than ``MatSetValues`` (petsc4py 3.18 has no COO assembly). ``in_place=False``
keeps the ``setValuesLocalRCV`` path on the caller's matrix, which the tests compare with.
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
    """

    def __init__(self, rows, cols, comm, make_parallel, block_size=1, in_place=True):
        self.rows = np.ascontiguousarray(rows, dtype=PETSc.IntType)
        self.cols = np.ascontiguousarray(cols, dtype=PETSc.IntType)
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
        n, m = self.cols.shape
        r = np.broadcast_to(self.rows, (n, m)).ravel()
        c = self.cols.ravel()
        keep = np.flatnonzero(c >= 0)
        grow = rmap.apply(r[keep]) - rstart
        gcol = cmap.apply(c[keep])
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
        n, m = self.cols.shape
        r = np.broadcast_to(self.rows, (n, m)).ravel()
        c = self.cols.ravel()
        keep = np.flatnonzero(c >= 0)
        # perm maps the row-major value table onto the CSR values.
        self.indptr, self.indices, self.data, self.perm = self._csr(r[keep], c[keep], keep, n)
        return PETSc.Mat().createAIJWithArrays(
            size=((n, n), (n, n)), csr=(self.indptr, self.indices, self.data),
            bsize=block_size, comm=comm)

    def set_values(self, vals):
        """Replace every entry by ``vals`` (``(n, m)``, same layout as ``cols``); assembles."""
        if self.data is not None:
            np.take(np.ravel(vals), self.perm, out=self.data)
        elif self._blocks is not None:
            flat = np.ravel(vals)
            for data, perm in self._blocks:
                np.take(flat, perm, out=data)
        else:
            self.mat.setValuesLocalRCV(self.rows, self.cols, np.ascontiguousarray(vals))
        # Assembly bumps the object state, so that a KSP that does not reuse its
        # preconditioner sees the new values.
        self.mat.assemble()

    @property
    def shares_values(self):
        """Whether the values are written in place."""
        return self.data is not None or self._blocks is not None


__all__ = ["StencilMatrix"]
