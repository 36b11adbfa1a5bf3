"""The square lattice on two aligned DMDAs: pores (cells) and nodes (particles, edge data).

A rank owns the pores whose lower-left node it owns, so the pore DMDA's ownership ranges are
the node DMDA's with the last range one shorter. Edge (spring = throat) data live with their
lower/left node: x-edge ``(i, j)`` (nodes ``(i,j)-(i+1,j)``) is component 0 of node
``(i, j)``, y-edge ``(i, j)`` (nodes ``(i,j)-(i,j+1)``) component 1.

Local work happens on *frames*: numpy views of the owned block with a one-cell border of
ghost values (or a fill value where the border is outside the network), so that neighbour
access is plain slicing.
"""

import numpy as np
from petsc4py import PETSc

from ..model.physics import uniform_from_index

# Directions of a pore's four throats, in the order used by every (4, nx, ny) array.
WEST, EAST, SOUTH, NORTH = 0, 1, 2, 3


def grid_view(arr, dof, nx, ny):
    """View a DMDA vector's raw array as ``[d, i, j]`` (or ``[i, j]`` for ``dof == 1``)."""
    if dof == 1:
        return arr.reshape((nx, ny), order="F")
    return arr.reshape((dof, nx, ny), order="F")


class Lattice:
    """Pore and node DMDAs of an ``Nx x Ny`` network, and the index maps of this rank.

    Parameters
    ----------
    Nx, Ny : int
        Pores along x and y (even).
    comm : PETSc.Comm or mpi4py communicator
        The communicator the network is distributed over.
    """

    def __init__(self, Nx, Ny, comm):
        self.Nx, self.Ny = Nx, Ny
        star = PETSc.DMDA.StencilType.STAR
        self.pore_da = PETSc.DMDA().create(
            dim=2, dof=1, sizes=(Nx, Ny), stencil_type=star, stencil_width=1, comm=comm
        )
        lx, ly = (np.array(r, dtype=PETSc.IntType) for r in self.pore_da.getOwnershipRanges())
        nlx, nly = lx.copy(), ly.copy()
        nlx[-1] += 1
        nly[-1] += 1
        self.node_da = PETSc.DMDA().create(
            dim=2,
            dof=2,
            sizes=(Nx + 1, Ny + 1),
            proc_sizes=self.pore_da.getProcSizes(),
            ownership_ranges=(nlx, nly),
            stencil_type=star,
            stencil_width=1,
            comm=comm,
        )
        # Pore pressures pushing on a node come from its four diagonal neighbours.
        self.pore_box_da = self.pore_da.duplicate(stencil_type=PETSc.DMDA.StencilType.BOX)
        self.comm = self.pore_da.getComm()
        self.mpi = self.comm.tompi4py()

        (xs, xe), (ys, ye) = self.pore_da.getRanges()
        (gxs, gxe), (gys, gye) = self.pore_da.getGhostRanges()
        self.xs, self.xe, self.ys, self.ye = xs, xe, ys, ye
        self.nx, self.ny = xe - xs, ye - ys
        self._pore_ghost = (gxs, gxe, gys, gye)
        (nxs, nxe), (nys, nye) = self.node_da.getRanges()
        (ngxs, ngxe), (ngys, ngye) = self.node_da.getGhostRanges()
        self.node_ranges = (nxs, nxe, nys, nye)
        self.nnx, self.nny = nxe - nxs, nye - nys
        self._node_ghost = (ngxs, ngxe, ngys, ngye)
        bgx, bgy = self.pore_box_da.getGhostRanges()
        self._box_ghost = (bgx[0], bgx[1], bgy[0], bgy[1])

        self.I, self.J = np.meshgrid(
            np.arange(xs, xe), np.arange(ys, ye), indexing="ij"
        )
        self.on_ring = (self.I == 0) | (self.I == Nx - 1) | (self.J == 0) | (self.J == Ny - 1)
        # Does the neighbouring pore exist (else the throat goes to the outlet)?
        self.has_nb = np.stack(
            [self.I > 0, self.I < Nx - 1, self.J > 0, self.J < Ny - 1]
        )
        self.NI, self.NJ = np.meshgrid(
            np.arange(nxs, nxe), np.arange(nys, nye), indexing="ij"
        )

        # Ghosted local pore numbering of every owned pore and its four neighbours (-1: none).
        gnx = gxe - gxs
        local = np.arange((gxe - gxs) * (gye - gys), dtype=PETSc.IntType)
        frame = self.pore_frame(grid_view(local, 1, gnx, gye - gys), fill=-1)
        self.local_rows = self.center(frame).ravel(order="F").astype(PETSc.IntType)
        cols = np.concatenate([self.center(frame)[None], self.neighbours(frame)])
        self.local_cols = cols.reshape(5, -1, order="F").T.astype(PETSc.IntType).copy()

        self._pore_local = self.pore_da.createLocalVec()
        self._box_local = self.pore_box_da.createLocalVec()
        self._node_local = self.node_da.createLocalVec()

    # ------------------------------------------------------------------ frames
    def pore_frame(self, ghosted, fill):
        """Owned pores with a one-cell border, from a ghosted local ``[i, j]`` array."""
        gxs, gxe, gys, gye = self._pore_ghost
        return self._frame(ghosted, fill, gxs, gxe, gys, gye, self.nx + 2, self.ny + 2)

    def box_frame(self, ghosted, fill):
        """Like :meth:`pore_frame`, for the box-stencil pore DMDA (corners included)."""
        gxs, gxe, gys, gye = self._box_ghost
        return self._frame(ghosted, fill, gxs, gxe, gys, gye, self.nx + 2, self.ny + 2)

    def _frame(self, ghosted, fill, gxs, gxe, gys, gye, fx, fy):
        out = np.full((fx, fy), fill, dtype=ghosted.dtype)
        ox, oy = gxs - self.xs + 1, gys - self.ys + 1
        out[ox : ox + (gxe - gxs), oy : oy + (gye - gys)] = ghosted
        return out

    def node_corners(self, ghosted):
        """Node data ``[d, k, l]`` of nodes ``(xs+k, ys+l)``, ``0 <= k <= nx, 0 <= l <= ny``.

        These are the corner nodes of the owned pores; the far ones are ghosts.
        """
        ngxs, _, ngys, _ = self._node_ghost
        ox, oy = self.xs - ngxs, self.ys - ngys
        return ghosted[:, ox : ox + self.nx + 1, oy : oy + self.ny + 1]

    @staticmethod
    def center(frame):
        """The owned part of a frame."""
        return frame[1:-1, 1:-1]

    @staticmethod
    def neighbours(frame):
        """West, east, south, north neighbours of every owned cell, shape ``(4, nx, ny)``."""
        return np.stack(
            [frame[:-2, 1:-1], frame[2:, 1:-1], frame[1:-1, :-2], frame[1:-1, 2:]]
        )

    @staticmethod
    def pore_throats(corners):
        """The four throats of every owned pore from node corner data ``(2, nx+1, ny+1)``."""
        return np.stack(
            [
                corners[1, :-1, :-1],  # west: y-edge (i, j)
                corners[1, 1:, :-1],  # east: y-edge (i+1, j)
                corners[0, :-1, :-1],  # south: x-edge (i, j)
                corners[0, :-1, 1:],  # north: x-edge (i, j+1)
            ]
        )

    # ------------------------------------------------------------------ ghost exchange
    def pore_ghosts(self, vec, fill=0.0):
        """Frame of a pore global vector, with ghosts from the neighbouring ranks."""
        self.pore_da.globalToLocal(vec, self._pore_local)
        gxs, gxe, gys, gye = self._pore_ghost
        g = grid_view(self._pore_local.getArray(readonly=True), 1, gxe - gxs, gye - gys)
        return self.pore_frame(g, fill)

    def pore_values_ghosts(self, values, fill=0.0, box=False):
        """Frame of owned pore values (a ``(nx, ny)`` array), exchanging ghosts."""
        da = self.pore_box_da if box else self.pore_da
        vec = da.getGlobalVec()
        try:
            grid_view(vec.getArray(), 1, self.nx, self.ny)[...] = values
            loc = self._box_local if box else self._pore_local
            da.globalToLocal(vec, loc)
        finally:
            da.restoreGlobalVec(vec)
        gxs, gxe, gys, gye = self._box_ghost if box else self._pore_ghost
        g = grid_view(loc.getArray(readonly=True), 1, gxe - gxs, gye - gys)
        return (self.box_frame if box else self.pore_frame)(g, fill)

    def node_ghosts(self, vec):
        """Ghosted local ``[d, i, j]`` array of a node global vector (a copy)."""
        self.node_da.globalToLocal(vec, self._node_local)
        ngxs, ngxe, ngys, ngye = self._node_ghost
        return grid_view(
            self._node_local.getArray(readonly=True), 2, ngxe - ngxs, ngye - ngys
        ).copy()

    def node_local_shape(self):
        """``(gnx, gny)`` of the ghosted node block and its offset to the owned block."""
        ngxs, ngxe, ngys, ngye = self._node_ghost
        nxs, _, nys, _ = self.node_ranges
        return (ngxe - ngxs, ngye - ngys), (nxs - ngxs, nys - ngys)

    # ------------------------------------------------------------------ gathering at write time
    def gather(self, da, vec, root=0):
        """Whole field in global ``[i, j(, d)]`` order on ``root`` (``None`` elsewhere).

        For output only: the time loop never calls it.
        """
        nat = da.createNaturalVec()
        da.globalToNatural(vec, nat)
        scatter, seq = PETSc.Scatter.toZero(nat)
        scatter.scatter(nat, seq, False, PETSc.Scatter.Mode.FORWARD)
        out = None
        if self.mpi.rank == root:
            mx, my = da.getSizes()
            dof = da.getDof()
            out = seq.getArray().reshape((my, mx, dof)).transpose(1, 0, 2).copy()
            if dof == 1:
                out = out[:, :, 0]
        scatter.destroy()
        seq.destroy()
        nat.destroy()
        return out

    def gather_pores(self, values, root=0):
        """Owned ``(nx, ny)`` pore values gathered to ``[i, j]`` on ``root``."""
        vec = self.pore_da.createGlobalVec()
        grid_view(vec.getArray(), 1, self.nx, self.ny)[...] = values
        out = self.gather(self.pore_da, vec, root)
        vec.destroy()
        return out

    def gather_nodes(self, values, root=0):
        """Owned ``(2, nnx, nny)`` node values gathered to ``[i, j, d]`` on ``root``."""
        vec = self.node_da.createGlobalVec()
        grid_view(vec.getArray(), 2, self.nnx, self.nny)[...] = values
        out = self.gather(self.node_da, vec, root)
        vec.destroy()
        return out

    def destroy(self):
        """Free the PETSc objects."""
        for obj in (self._pore_local, self._box_local, self._node_local,
                    self.pore_box_da, self.node_da, self.pore_da):
            obj.destroy()


def initial_radii(lattice, seed, lam, rbar):
    """Initial throat radii of this rank's edges, ``(2, nnx, nny)`` on the owned nodes.

    Radii are uniform on ``[(1-lam) rbar, (1+lam) rbar]`` and drawn by global edge index
    (x-edges ``i + Nx j``, then y-edges ``Nx (Ny+1) + i + (Nx+1) j``), so a realization is the
    same on any number of ranks. Entries of edges that do not exist (x-edge at ``i = Nx``,
    y-edge at ``j = Ny``) hold ``rbar``.
    """
    Nx, Ny = lattice.Nx, lattice.Ny
    I, J = lattice.NI, lattice.NJ
    r = np.full((2, lattice.nnx, lattice.nny), float(rbar))
    for d, valid, index in (
        (0, I < Nx, I + Nx * J),
        (1, J < Ny, Nx * (Ny + 1) + I + (Nx + 1) * J),
    ):
        u = uniform_from_index(seed, index[valid])
        r[d][valid] = rbar * (1.0 + lam * (2.0 * u - 1.0))
    return r
