"""The block-spring solid's equations (MODEL.md section 6): residual, energy, Jacobian.

Unknowns are ``u = (ux, uy)`` on the node DMDA. Outer nodes are fixed: their residual is
``K0 u`` (scaled like the interior rows) and their columns are eliminated, so the Jacobian
of the axial model stays symmetric positive definite.

With ``cfg.contact == "mindlin"`` every closed contact also carries a tangential force
``T(h, delta)`` on the relative displacement ``delta`` across its axis (docs/model-notes.md,
note 12): Mindlin's no-slip stiffness ``K_t = 8 G* a_c`` at small ``delta``, partial slip up
to Coulomb's ``mu_f F_n`` (:func:`~pnm_petsc.model.physics.mindlin_force`), a function of
the current contraction and no energy term on the normal force. That residual is not a
gradient, so its (exact) Jacobian is not symmetric: it couples ``ux`` and ``uy`` of a node
and its four axial neighbours (8 entries a row). Its preconditioning matrix ``P`` keeps the
symmetric part without the shear-normal terms (normal and tangential springs only, so
``ux`` and ``uy`` decouple into two 5-point operators).

The solver (:mod:`.solid_solver`) owns the SNES, its preconditioner and its retries.
"""

import numpy as np
from mpi4py import MPI
from petsc4py import PETSc

from ..model.physics import hertz_energy, hertz_force_stiffness, mindlin_force, skeletal_force
from .assembly import StencilMatrix
from .lattice import grid_view
from .radii import radii_of_contractions, raise_where


class SolidProblem:
    """Force balance of the node lattice under Hertz springs and pore-pressure forces.

    Parameters
    ----------
    lattice : Lattice
        The distributed lattice.
    cfg : Config
        Resolved configuration (``a``, ``D``, ``h0``, ``E_star``, ``k_stab``; ``contact``,
        ``nu`` and ``mu_f`` if present: a config without ``contact`` is the axial model).

    Attributes
    ----------
    force : ndarray
        ``(2, nnx, nny)`` pore-pressure force on the owned nodes (:meth:`set_pressure`).
    J, P : PETSc.Mat
        The Jacobian and its preconditioning matrix (the same matrix for the axial model).
    K0, F0 : float
        Stiffness and force of a contact at ``h0``: the scales of the tolerances.
    """

    def __init__(self, lattice, cfg):
        self.lat, self.cfg = lattice, cfg
        da = lattice.node_da
        self._trial = da.createGlobalVec()
        self._uloc = da.createLocalVec()
        self.K0 = float(hertz_force_stiffness(cfg.h0, cfg.E_star, cfg.a)[1])
        # The force every contact carries at h0: the scale of the force tolerances.
        self.F0 = float(skeletal_force(cfg.E_star, cfg.a, cfg.h0))
        self.force = np.zeros((2, lattice.nnx, lattice.nny))
        self._cache_u = self._cache = self.shear = None
        self.mindlin = getattr(cfg, "contact", "normal") == "mindlin"
        self._jac_vals = np.zeros((2, 8 if self.mindlin else 3, lattice.nnx, lattice.nny))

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
        self._make_matrices()

    def _make_matrices(self):
        """``J`` (and with Mindlin contacts ``P``) with the exact pattern."""
        lattice = self.lat
        da = lattice.node_da
        rows, cols, nnz = jacobian_pattern(lattice, self.fixed, self._gshape, self._off,
                                           self.mindlin)
        n_own = 2 * lattice.nnx * lattice.nny
        sizes = [nnz]

        def make_parallel():
            J = PETSc.Mat().createAIJ(size=((n_own, None), (n_own, None)), nnz=sizes[0],
                                      bsize=2, comm=lattice.comm)
            J.setLGMap(da.getLGMap(), da.getLGMap())
            return J

        self._stencil = StencilMatrix(rows, cols, lattice.comm, make_parallel, block_size=2)
        self.J = self._stencil.mat
        self.J.setOption(PETSc.Mat.Option.NEW_NONZERO_ALLOCATION_ERR, True)
        self.J.setOption(PETSc.Mat.Option.SYMMETRIC, not self.mindlin)
        self.P = self.J
        if self.mindlin:
            sizes[0] = (5, 4)  # read by make_parallel when P is made
            self._pstencil = StencilMatrix(rows, cols[:, :5], lattice.comm, make_parallel,
                                           block_size=2)
            self.P = self._pstencil.mat
            self.P.setOption(PETSc.Mat.Option.SYMMETRIC, True)

    @property
    def pattern(self):
        """``(rows, cols)`` of the Jacobian: ghosted local row and column indices, ``-1``
        where an entry is dropped (see :class:`~.assembly.StencilMatrix`)."""
        return self._stencil.rows, self._stencil.cols

    # ------------------------------------------------------------------ springs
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

    def springs_at(self, X):
        """``(H, F, K)`` of the four springs of every owned node (east, west, north, south).

        SNES evaluates the Jacobian where it just evaluated the residual, and the radii are
        read at the solution: the springs are computed once per displacement. With Mindlin
        contacts ``self.shear`` then holds ``(T, k_t, C)`` of the same springs: tangential
        force, ``dT/d delta`` and ``C = dT/dh`` (the shear-normal Jacobian term).
        """
        U = self._local_u(X)
        if self._cache_u is None or not np.array_equal(U, self._cache_u):
            # ghosts beyond the network are nan, so springs that do not exist come out nan
            self._pad[:, 1:-1, 1:-1] = U
            shape = (self.lat.nnx, self.lat.nny)
            H = contractions(self._pad, self._off, shape, self.cfg.h0)
            with np.errstate(invalid="ignore"):
                F, K = hertz_force_stiffness(H, self.cfg.E_star, self.cfg.a)
            # nan (no spring) carries no stiffness
            self._cache_u, self._cache = U, (H, F, np.nan_to_num(K, nan=0.0))
            if self.mindlin:
                cfg = self.cfg
                with np.errstate(invalid="ignore"):
                    T = mindlin_force(H, shears(self._pad, self._off, shape), cfg.E_star,
                                      cfg.a, cfg.nu, cfg.mu_f)
                # no force on an open contact, nor on a spring that does not exist (nan)
                self.shear = tuple(np.nan_to_num(x, nan=0.0) for x in T)
        return self._cache

    # ------------------------------------------------------------------ equations
    def residual(self, X, F):
        """The force balance at displacement ``X`` under :attr:`force`, into ``F``."""
        _, Fs, _ = self.springs_at(X)
        R = np.stack([Fs[0] - Fs[1], Fs[2] - Fs[3]]) - self.force
        if self.mindlin:
            T = self.shear[0]
            # A spring's T pulls the node toward its neighbour's displacement across the
            # axis: + on the node behind it (south / west), - on the node ahead.
            R[0] += T[3] - T[2]
            R[1] += T[1] - T[0]
        own = grid_view(X.getArray(readonly=True), 2, self.lat.nnx, self.lat.nny)
        R[:, self.fixed] = self.K0 * own[:, self.fixed]
        grid_view(F.getArray(), 2, self.lat.nnx, self.lat.nny)[...] = R

    def energy(self, X):
        """The axial solid's potential energy, whose gradient is :meth:`residual`.

        Each spring once (east and north of its node), measured from ``h0`` with its linear
        term ``F(h0) (h - h0)`` taken out: that term sums to 0 along every chain fixed at
        both ends, and without it the energy differences the line search compares (of
        order ``|F|^2 / K``) would drown in the round-off of ``N W(h0)``.
        """
        H, _, _ = self.springs_at(X)
        cfg = self.cfg
        w0 = float(hertz_energy(cfg.h0, cfg.E_star, cfg.a))
        with np.errstate(invalid="ignore"):
            w = hertz_energy(H[[0, 2]], cfg.E_star, cfg.a) - w0 - self.F0 * (H[[0, 2]] - cfg.h0)
        U = grid_view(X.getArray(readonly=True), 2, self.lat.nnx, self.lat.nny)
        free = ~self.fixed
        e = (float(np.nansum(w)) - float(np.sum(self.force[:, free] * U[:, free]))
             + 0.5 * self.K0 * float(np.sum(U[:, self.fixed] ** 2)))
        return self.lat.mpi.allreduce(e)

    def jacobian(self, X, fill_pc=True):
        """The analytic Jacobian at ``X`` into :attr:`J`; with Mindlin contacts also into
        :attr:`P` when ``fill_pc`` (the solver rebuilds its lagged factor from it)."""
        _, _, K = self.springs_at(X)
        if self.mindlin:
            self._jacobian_mindlin(K, fill_pc)
            return
        V = self._jac_vals
        lo, hi = K[1::2], K[0::2]  # west/south and east/north of the x and y rows
        # k_stab keeps a node whose two contacts on an axis are open nonsingular.
        np.add(lo, hi, out=V[:, 0])
        V[:, 0] += self.cfg.k_stab
        np.negative(lo, out=V[:, 1])
        np.negative(hi, out=V[:, 2])
        V[:, 0, self.fixed] = self.K0
        V[:, 1:, self.fixed] = 0.0
        # rows d * N + i + nnx j (see _make_matrices), entries (centre, lo, hi)
        self._stencil.set_values(V.transpose(0, 3, 2, 1).reshape(-1, 3))

    def _jacobian_mindlin(self, K, fill_pc):
        """Exact Jacobian with tangential springs, 8 entries a row (see _make_matrices).

        Row of dof ``d`` of a node: centre, the two axis neighbours (normal ``K``), the two
        neighbours across the axis (``k_t = dT/d delta``), then the other dof of the node and
        of those two neighbours: ``dT/dh`` through the contraction of the springs across the
        axis, which only the tangential force has (the normal force does not depend on
        ``delta``), hence the asymmetry.
        """
        _, Kt, C = self.shear
        V = self._jac_vals
        lo, hi = K[1::2], K[0::2]  # axial springs: west/south and east/north
        # springs across the axis of the x row: south/north; of the y row: west/east
        t_lo, t_hi = Kt[[3, 1]], Kt[[2, 0]]
        c_lo, c_hi = C[[3, 1]], C[[2, 0]]
        V[:, 0] = lo + hi + t_lo + t_hi + self.cfg.k_stab
        np.negative(lo, out=V[:, 1])
        np.negative(hi, out=V[:, 2])
        np.negative(t_lo, out=V[:, 3])
        np.negative(t_hi, out=V[:, 4])
        # R_d += T_lo - T_hi with T = T(h, delta) and h = h0 - (u_o(ahead) - u_o(behind))
        V[:, 5] = -(c_lo + c_hi)
        V[:, 6] = c_lo
        V[:, 7] = c_hi
        V[:, 0, self.fixed] = self.K0
        V[:, 1:, self.fixed] = 0.0
        table = V.transpose(0, 3, 2, 1).reshape(-1, 8)
        self._stencil.set_values(table)
        if fill_pc:
            self._pstencil.set_values(table[:, :5])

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

    def balanced_force(self, u):
        """The node forces ``(2, nnx, nny)`` the springs balance at displacement ``u``
        (this rank's block): the pore-pressure force under which ``u`` is an equilibrium
        exactly, whatever force was last set (after a restart none is). For the coupled
        Newton's continuation, which starts there."""
        applied = self.force.copy()
        self.force[...] = 0.0
        X = self.trial(u)
        F = X.duplicate()
        try:
            self.residual(X, F)
            f = grid_view(F.getArray(readonly=True), 2, self.lat.nnx, self.lat.nny).copy()
        finally:
            F.destroy()
            self.force[...] = applied
        f[:, self.fixed] = 0.0
        return f

    def trial(self, u):
        """A work vector holding ``u`` (this rank's block of a displacement): for
        displacements other than the solver's, valid until the next call."""
        self._trial.setArray(u)
        return self._trial

    # ------------------------------------------------------------------ radii
    def springs(self, X):
        """Contractions of the owned edges at ``X``, ``(2, nnx, nny)`` (x-spring east,
        y-spring north); ``nan`` where an edge does not exist."""
        H = self.springs_at(X)[0]
        return H[0::2].copy()

    def radii(self, r0, X):
        """Throat radii from the springs at ``X``, with the physical-limit checks
        (collective).

        Parameters
        ----------
        r0 : ndarray
            Initial radii ``(2, nnx, nny)`` of the owned edges.
        X : PETSc.Vec
            The displacement.

        Returns
        -------
        r : ndarray
            Radii ``(2, nnx, nny)`` (``r0`` where the edge does not exist).
        h : ndarray
            Contractions, ``nan`` where the edge does not exist.
        """
        r, h, bad_h, bad_r = self._radii(r0, X)
        raise_where(self.lat, bad_h, "contraction beyond 2a (particles overlap)", h)
        raise_where(self.lat, bad_r, "non-positive throat radius", r)
        return r, h

    def try_radii(self, r0, u):
        """Radii at a trial displacement, or None on every rank if a spring is unphysical.

        For an accelerated coupling iterate, which is an extrapolation and may be rejected.

        Parameters
        ----------
        r0 : ndarray
            Initial radii ``(2, nnx, nny)`` of the owned edges.
        u : ndarray
            This rank's block of the trial displacement (the layout of the solver's ``u``).
        """
        r, _, bad_h, bad_r = self._radii(r0, self.trial(u))
        if self.lat.mpi.allreduce(bool((bad_h | bad_r).any()), op=MPI.LOR):
            return None
        return r

    def _radii(self, r0, X):
        return radii_of_contractions(r0, self.springs(X), self.cfg)

    def destroy(self):
        """Free the PETSc objects."""
        for obj in (self.J, self._trial, self._uloc):
            obj.destroy()
        if self.P is not self.J:
            self.P.destroy()


def _centred(pad, off, shape, di, dj):
    """The ``(nnx, nny)`` window of a padded ghosted array shifted by ``(di, dj)`` nodes."""
    cx, cy = off[0] + 1 + di, off[1] + 1 + dj
    return pad[..., cx : cx + shape[0], cy : cy + shape[1]]


def contractions(pad, off, shape, h0):
    """Contractions of the four springs of every owned node: east, west, north, south.

    ``h = h0 - (u(ahead) - u(behind))`` along the spring's axis (MODEL.md section 6), from
    the ghosted displacements ``pad`` (padded by one node, ``nan`` beyond the network, so
    springs that do not exist come out ``nan``); ``off`` is the owned block's offset in the
    ghosted one, ``shape`` its ``(nnx, nny)``. Returns ``(4, nnx, nny)``.
    """
    ux, uy = pad[0], pad[1]
    c_ux, c_uy = _centred(ux, off, shape, 0, 0), _centred(uy, off, shape, 0, 0)
    return np.stack([h0 - (_centred(ux, off, shape, 1, 0) - c_ux),
                     h0 - (c_ux - _centred(ux, off, shape, -1, 0)),
                     h0 - (_centred(uy, off, shape, 0, 1) - c_uy),
                     h0 - (c_uy - _centred(uy, off, shape, 0, -1))])


def shears(pad, off, shape):
    """Tangential relative displacements of the four springs of every owned node.

    Across the axis, from the node to its neighbour: east ``uy(i+1,j) - uy(i,j)``, west
    ``uy(i,j) - uy(i-1,j)``, north ``ux(i,j+1) - ux(i,j)``, south ``ux(i,j) - ux(i,j-1)``
    (arguments as :func:`contractions`). Returns ``(4, nnx, nny)``.
    """
    ux, uy = pad[0], pad[1]
    c_ux, c_uy = _centred(ux, off, shape, 0, 0), _centred(uy, off, shape, 0, 0)
    return np.stack([_centred(uy, off, shape, 1, 0) - c_uy,
                     c_uy - _centred(uy, off, shape, -1, 0),
                     _centred(ux, off, shape, 0, 1) - c_ux,
                     c_ux - _centred(ux, off, shape, 0, -1)])


def jacobian_pattern(lattice, fixed, gshape, off, mindlin):
    """Rows and columns of the solid's Jacobian in ghosted local numbering, and the
    preallocation ``(diagonal, off-diagonal)`` entries a row.

    Axial springs couple a dof only to the same dof of its two axis neighbours: 3 entries a
    row (``da.createMatrix`` would store 10, mostly zeros, and factor them all); Mindlin
    contacts add 5: the two neighbours across the axis (tangential springs on this dof),
    then the other dof of the node and of those two (the ``dT/dh`` terms). A fixed node's
    row is its diagonal alone, and a fixed neighbour's column is dropped (``-1``).
    """
    Nx, Ny = lattice.Nx, lattice.Ny
    I, J = lattice.NI, lattice.NJ
    (gnx, _), (ox, oy) = gshape, off
    gi = I - I[0, 0] + ox if I.size else I
    gj = J - J[0, 0] + oy if J.size else J
    node = gi + gnx * gj
    rows, cols = [], []

    def column(si, sj, dof):
        # A fixed neighbour's column is eliminated (-1 drops the entry).
        out = (I + si <= 0) | (J + sj <= 0) | (I + si >= Nx) | (J + sj >= Ny)
        return np.where(out, -1, 2 * ((gi + si) + gnx * (gj + sj)) + dof)

    for d, (di, dj) in ((0, (1, 0)), (1, (0, 1))):
        c = [2 * node + d, column(-di, -dj, d), column(di, dj, d)]
        if mindlin:
            o = 1 - d
            c += [column(-dj, -di, d), column(dj, di, d), 2 * node + o,
                  column(-dj, -di, o), column(dj, di, o)]
        c = np.stack(c)
        c[1:, fixed] = -1
        rows.append((2 * node + d).ravel(order="F"))
        cols.append(c.reshape(len(c), -1, order="F").T)
    # off-rank at most 7 of Mindlin's 8 entries, on a one-node-wide block
    nnz = (8, 7) if mindlin else (3, 2)
    return np.concatenate(rows)[:, None], np.concatenate(cols), nnz


__all__ = ["SolidProblem", "contractions", "jacobian_pattern", "shears"]
