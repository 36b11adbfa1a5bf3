"""Matrices with a fixed stencil whose values are rewritten at every assembly.

Both physics assemble the same sparsity pattern thousands of times with new values. On one
rank the values go straight into the CSR array PETSc computes with (a ``SeqAIJ`` sharing
numpy's memory: one vectorised ``take``, 10-20x faster than ``MatSetValues``); in parallel
they go through ``setValuesLocalRCV`` on the matrix the caller made (petsc4py 3.18 has no
COO assembly and copies the arrays of an ``MPIAIJ``).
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
        if in_place and comm.getSize() == 1:
            self.mat = self._shared_csr(comm, block_size)
        else:
            self.mat = make_parallel()

    def _shared_csr(self, comm, block_size):
        n, m = self.cols.shape
        r = np.broadcast_to(self.rows, (n, m)).ravel()
        c = self.cols.ravel()
        keep = np.flatnonzero(c >= 0)
        order = keep[np.lexsort((c[keep], r[keep]))]  # by row, then column (AIJ needs it)
        counts = np.bincount(r[order], minlength=n)
        indptr = np.zeros(n + 1, dtype=PETSc.IntType)
        np.cumsum(counts, out=indptr[1:])
        self.indptr = indptr
        self.indices = np.ascontiguousarray(c[order], dtype=PETSc.IntType)
        self.data = np.zeros(order.size, dtype=PETSc.ScalarType)
        # perm maps the row-major value table onto the CSR values.
        self.perm = order
        mat = PETSc.Mat().createAIJWithArrays(
            size=((n, n), (n, n)), csr=(self.indptr, self.indices, self.data),
            bsize=block_size, comm=comm)
        return mat

    def set_values(self, vals):
        """Replace every entry by ``vals`` (``(n, m)``, same layout as ``cols``); assembles."""
        if self.data is not None:
            np.take(np.ravel(vals), self.perm, out=self.data)
        else:
            self.mat.setValuesLocalRCV(self.rows, self.cols, np.ascontiguousarray(vals))
        # Assembly bumps the object state, so that a KSP that does not reuse its
        # preconditioner sees the new values.
        self.mat.assemble()

    @property
    def shares_values(self):
        """Whether the values are written in place."""
        return self.data is not None


__all__ = ["StencilMatrix"]
