"""Block-spring solid (MODEL.md section 6): node displacements by SNES, prefix ``mech_``."""

import numpy as np
from mpi4py import MPI
from petsc4py import PETSc

from ..model.errors import ConvergenceError, PhysicsError
from ..model.physics import (
    hertz_force,
    hertz_force_stiffness,
    hertz_stiffness,
    radius_from_contraction,
)
from .assembly import StencilMatrix
from .lattice import grid_view
from .solver_defaults import DIRECT_MAX_PORES, with_defaults


class MechanicsProblem:
    """Equilibrium of the node lattice under Hertz springs and pore-pressure forces.

    Unknowns are ``u = (ux, uy)`` on the node DMDA. Outer nodes are fixed: their residual is
    ``K0 u`` (scaled like the interior rows) and their columns are eliminated, so the
    Jacobian stays symmetric positive definite.

    Parameters
    ----------
    lattice : Lattice
        The distributed lattice.
    cfg : Config
        Resolved configuration (``a``, ``D``, ``h0``, ``E_star``, ``k_stab``).
    """

    def __init__(self, lattice, cfg):
        self.lat, self.cfg = lattice, cfg
        da = lattice.node_da
        self.u = da.createGlobalVec()
        self.u.set(0.0)
        self._F = da.createGlobalVec()
        self._trial = da.createGlobalVec()
        self._uloc = da.createLocalVec()
        self.K0 = float(hertz_stiffness(cfg.h0, cfg.E_star, cfg.a))
        self.F0 = float(hertz_force(cfg.h0, cfg.E_star, cfg.a))
        self.force = np.zeros((2, lattice.nnx, lattice.nny))
        self._cache_u = self._cache = None
        self._jac_vals = np.zeros((2, 3, lattice.nnx, lattice.nny))

        Nx, Ny = lattice.Nx, lattice.Ny
        I, J = lattice.NI, lattice.NJ
        self.fixed = (I == 0) | (I == Nx) | (J == 0) | (J == Ny)
        (gnx, gny), (ox, oy) = lattice.node_local_shape()
        self._gshape, self._off = (gnx, gny), (ox, oy)
        ngxs, ngys = I[0, 0] - ox if I.size else 0, J[0, 0] - oy if J.size else 0
        gI, gJ = np.meshgrid(np.arange(ngxs, ngxs + gnx), np.arange(ngys, ngys + gny),
                             indexing="ij")
        self._pad = np.full((2, gnx + 2, gny + 2), np.nan)
        self._gfixed = (gI == 0) | (gI == Nx) | (gJ == 0) | (gJ == Ny)
        # Ghosted local numbering for Jacobian rows and the columns of the axial neighbours.
        gi = I - I[0, 0] + ox if I.size else I
        gj = J - J[0, 0] + oy if J.size else J
        node = gi + gnx * gj
        rows, cols = [], []
        for d, (di, dj) in ((0, (1, 0)), (1, (0, 1))):
            lo = (gi - di) + gnx * (gj - dj)
            hi = (gi + di) + gnx * (gj + dj)
            # A fixed neighbour's column is eliminated (-1 drops the entry).
            lo_fixed = (I - di <= 0) | (J - dj <= 0) | (I - di >= Nx) | (J - dj >= Ny)
            hi_fixed = (I + di >= Nx) | (J + dj >= Ny) | (I + di <= 0) | (J + dj <= 0)
            c = np.stack([2 * node + d, np.where(lo_fixed, -1, 2 * lo + d),
                          np.where(hi_fixed, -1, 2 * hi + d)])
            c[1:, self.fixed] = -1
            rows.append((2 * node + d).ravel(order="F"))
            cols.append(c.reshape(3, -1, order="F").T)
        n_own = 2 * lattice.nnx * lattice.nny

        # Axial springs couple a dof only to the same dof of its two axis neighbours: 3 entries
        # a row (da.createMatrix would store 10, mostly zeros, and factor them all).
        def make_parallel():
            J = PETSc.Mat().createAIJ(size=((n_own, None), (n_own, None)), nnz=(3, 2),
                                      bsize=2, comm=lattice.comm)
            J.setLGMap(da.getLGMap(), da.getLGMap())
            return J

        self._stencil = StencilMatrix(np.concatenate(rows)[:, None], np.concatenate(cols),
                                      lattice.comm, make_parallel, block_size=2)
        self.J = self._stencil.mat
        self.J.setOption(PETSc.Mat.Option.NEW_NONZERO_ALLOCATION_ERR, True)
        self.J.setOption(PETSc.Mat.Option.SYMMETRIC, True)

        self.snes = PETSc.SNES().create(comm=lattice.comm)
        self.snes.setOptionsPrefix("mech_")
        self.snes.setType(PETSc.SNES.Type.NEWTONLS)
        self.snes.setFunction(self._residual, self._F)
        self.snes.setJacobian(self._jacobian, self.J, self.J)
        # Force balance to well below what changes a radius by couple_rtol.
        self.snes.setTolerances(rtol=1e-10, atol=1e-10 * self.F0, max_it=100)
        ksp = self.snes.getKSP()
        ksp.setType(PETSc.KSP.Type.CG)
        # atol is a force: test the true residual, not the preconditioned one (whose units
        # are displacements, tiny on a stiff solid: with E* = 1e12 CG "converged" at once).
        ksp.setNormType(PETSc.KSP.NormType.UNPRECONDITIONED)
        ksp.setTolerances(rtol=1e-12, atol=1e-14 * self.F0)
        if lattice.mpi.size > 1 and lattice.Nx * lattice.Ny <= DIRECT_MAX_PORES:
            ksp.getPC().setType(PETSc.PC.Type.REDUNDANT)
            with_defaults(self.snes, "mech_", {"redundant_pc_type": "icc"})
        else:
            self.snes.setFromOptions()
        self.its_total = 0

    # ------------------------------------------------------------------ springs
    def _contractions(self, U):
        """x- and y-spring contractions at the owned nodes from ghosted ``U`` (2, gnx, gny).

        Returns ``(hx, hy)`` of shape ``(nnx, nny)``: spring to the east / north of each node
        (``nan`` where there is none) and ``(hxw, hys)``: spring to the west / south.
        """
        ox, oy = self._off
        nx, ny = self.lat.nnx, self.lat.nny
        h0 = self.cfg.h0
        # Ghosts beyond the network are nan, so springs that do not exist come out nan.
        pad = self._pad
        pad[:, 1:-1, 1:-1] = U
        ux, uy = pad[0], pad[1]
        cx, cy = ox + 1, oy + 1
        c_ux = ux[cx : cx + nx, cy : cy + ny]
        c_uy = uy[cx : cx + nx, cy : cy + ny]
        east = h0 - (ux[cx + 1 : cx + 1 + nx, cy : cy + ny] - c_ux)
        west = h0 - (c_ux - ux[cx - 1 : cx - 1 + nx, cy : cy + ny])
        north = h0 - (uy[cx : cx + nx, cy + 1 : cy + 1 + ny] - c_uy)
        south = h0 - (c_uy - uy[cx : cx + nx, cy - 1 : cy - 1 + ny])
        return east, west, north, south

    def _local_u(self, X):
        """Ghosted displacements with the fixed nodes at exactly 0.

        Reading fixed nodes as 0 makes interior residuals independent of them, which is the
        symmetric elimination the Jacobian assumes (and what ``-mech_snes_test_jacobian``
        checks).
        """
        self.lat.node_da.globalToLocal(X, self._uloc)
        U = grid_view(self._uloc.getArray(readonly=True), 2, *self._gshape).copy()
        U[:, self._gfixed] = 0.0
        return U

    def _springs_at(self, X):
        """``(H, F, K)`` of the four springs of every owned node (east, west, north, south).

        SNES evaluates the Jacobian where it just evaluated the residual, and the radii are
        read at the solution: the springs are computed once per displacement.
        """
        U = self._local_u(X)
        if self._cache_u is None or not np.array_equal(U, self._cache_u):
            H = np.stack(self._contractions(U))
            with np.errstate(invalid="ignore"):
                F, K = hertz_force_stiffness(H, self.cfg.E_star, self.cfg.a)
            # nan (no spring) carries no stiffness
            self._cache_u, self._cache = U, (H, F, np.nan_to_num(K, nan=0.0))
        return self._cache

    def _residual(self, snes, X, F):
        _, Fs, _ = self._springs_at(X)
        R = np.stack([Fs[0] - Fs[1], Fs[2] - Fs[3]]) - self.force
        own = grid_view(X.getArray(readonly=True), 2, self.lat.nnx, self.lat.nny)
        R[:, self.fixed] = self.K0 * own[:, self.fixed]
        grid_view(F.getArray(), 2, self.lat.nnx, self.lat.nny)[...] = R

    def _jacobian(self, snes, X, J, P):
        _, _, K = self._springs_at(X)
        V = self._jac_vals
        lo, hi = K[1::2], K[0::2]  # west/south and east/north of the x and y rows
        # k_stab keeps a node whose two contacts on an axis are open nonsingular.
        np.add(lo, hi, out=V[:, 0])
        V[:, 0] += self.cfg.k_stab
        np.negative(lo, out=V[:, 1])
        np.negative(hi, out=V[:, 2])
        V[:, 0, self.fixed] = self.K0
        V[:, 1:, self.fixed] = 0.0
        # rows d * N + i + nnx j (see __init__), entries (centre, lo, hi)
        self._stencil.set_values(V.transpose(0, 3, 2, 1).reshape(-1, 3))
        if J != P:
            J.assemble()

    # ------------------------------------------------------------------ public
    def set_pressure(self, p_frame_box):
        """Pore-pressure forces on the owned nodes from a box-stencil pore frame of ``p``.

        Each of the four pores around a node pushes with ``p sqrt(2) a D`` along the diagonal
        from the pore centre to the node (MODEL.md section 6).
        """
        nx, ny = self.lat.nnx, self.lat.nny
        P = p_frame_box
        sw, se = P[0:nx, 0:ny], P[1 : nx + 1, 0:ny]
        nw, ne = P[0:nx, 1 : ny + 1], P[1 : nx + 1, 1 : ny + 1]
        aD = self.cfg.a * self.cfg.D
        self.force[0] = aD * ((sw + nw) - (se + ne))
        self.force[1] = aD * ((sw + se) - (nw + ne))
        self.force[:, self.fixed] = 0.0

    def solve(self):
        """Newton from the current displacement (warm start); raise on failure.

        Returns
        -------
        int
            SNES iterations.
        """
        self.snes.solve(None, self.u)
        reason = self.snes.getConvergedReason()
        its = self.snes.getIterationNumber()
        self.its_total += its
        if reason <= 0:
            raise ConvergenceError(
                "mechanics SNES", reason, its,
                f"|F| = {self.snes.getFunctionNorm():.3e}, linear its "
                f"{self.snes.getLinearSolveIterations()}")
        return its

    def springs(self, X=None):
        """Contractions of the owned edges, ``(2, nnx, nny)`` (x-spring east, y-spring north).

        At the solver's displacement, or at the global vector ``X``. Entries of edges that
        do not exist are ``nan``.
        """
        H = self._springs_at(self.u if X is None else X)[0]
        return H[0::2].copy()

    def radii(self, r0):
        """Throat radii from the springs, with the physical-limit checks (collective).

        Parameters
        ----------
        r0 : ndarray
            Initial radii ``(2, nnx, nny)`` of the owned edges.

        Returns
        -------
        r : ndarray
            Radii ``(2, nnx, nny)`` (``r0`` where the edge does not exist).
        h : ndarray
            Contractions, ``nan`` where the edge does not exist.
        """
        r, h, bad_h, bad_r = self._radii(r0)
        self._raise_where(bad_h, "contraction beyond 2a (particles overlap)", h)
        self._raise_where(bad_r, "non-positive throat radius", r)
        return r, h

    def try_radii(self, r0, u):
        """Radii at a trial displacement, or None on every rank if a spring is unphysical.

        For an accelerated coupling iterate, which is an extrapolation and may be rejected;
        the solver's own displacement ``self.u`` is left alone.

        Parameters
        ----------
        r0 : ndarray
            Initial radii ``(2, nnx, nny)`` of the owned edges.
        u : ndarray
            This rank's block of the trial displacement (the layout of ``self.u``).
        """
        self._trial.setArray(u)
        r, _, bad_h, bad_r = self._radii(r0, self._trial)
        if self.lat.mpi.allreduce(bool((bad_h | bad_r).any()), op=MPI.LOR):
            return None
        return r

    def _radii(self, r0, X=None):
        cfg = self.cfg
        h = self.springs(X)
        valid = ~np.isnan(h)
        r = np.where(valid, radius_from_contraction(r0, np.where(valid, h, cfg.h0),
                                                    cfg.h0, cfg.a), r0)
        return r, h, valid & (h > 2.0 * cfg.a), valid & (r <= 0.0)

    def _raise_where(self, bad, what, values):
        # Collective, so that every rank raises together and none is left waiting.
        n = self.lat.mpi.allreduce(int(bad.sum()))
        if n == 0:
            return
        where = ""
        if bad.any():
            d, k, l = (int(x[0]) for x in np.nonzero(bad))
            i, j = self.lat.NI[k, l], self.lat.NJ[k, l]
            where = f"{'xy'[d]}-spring ({i}, {j}), value {values[d, k, l]:.4g}"
        where = [w for w in self.lat.mpi.allgather(where) if w][0]
        raise PhysicsError(f"{what} at {n} spring(s), first: {where}")

    def displacement_stats(self):
        """Global max and mean of ``|u|`` over all nodes (collective)."""
        U = grid_view(self.u.getArray(readonly=True), 2, self.lat.nnx, self.lat.nny)
        mag = np.hypot(U[0], U[1])
        mx = self.lat.mpi.allreduce(float(mag.max()) if mag.size else 0.0, op=MPI.MAX)
        tot = self.lat.mpi.allreduce(float(mag.sum()))
        n = (self.lat.Nx + 1) * (self.lat.Ny + 1)
        return mx, tot / n

    def destroy(self):
        """Free the PETSc objects."""
        for obj in (self.snes, self.J, self.u, self._F, self._trial, self._uloc):
            obj.destroy()
