"""Block-spring solid (MODEL.md section 6): node displacements by SNES, prefix ``mech_``."""

import numpy as np
from mpi4py import MPI
from petsc4py import PETSc

from ..model.errors import ConvergenceError, PhysicsError
from ..model.physics import (
    hertz_energy,
    hertz_force_stiffness,
    mindlin_force,
    radius_from_contraction,
    skeletal_force,
)
from .assembly import StencilMatrix
from .diagnosis import SolidDiagnosis
from .lattice import grid_view
from .solver_defaults import DIRECT_MAX_PORES, no_defaults_to_release, with_defaults

#: Extra GMRES iterations (over the count right after a rebuild) that the lagged factor of
#: the Mindlin solid may cost before it is rebuilt at the next Jacobian.
PC_LAG_BUDGET = 20


class MechanicsProblem(SolidDiagnosis):
    """Equilibrium of the node lattice under Hertz springs and pore-pressure forces.

    Unknowns are ``u = (ux, uy)`` on the node DMDA. Outer nodes are fixed: their residual is
    ``K0 u`` (scaled like the interior rows) and their columns are eliminated, so the
    Jacobian of the axial model stays symmetric positive definite.

    With ``cfg.contact == "mindlin"`` every closed contact also carries a tangential force
    ``T(h, delta)`` on the relative displacement ``delta`` across its axis (MODEL.md section
    6; README model note 12): Mindlin's no-slip stiffness ``K_t = 8 G* a_c`` at small
    ``delta``, partial slip up to Coulomb's ``mu_f F_n`` (:func:`mindlin_force`), a
    function of the current contraction and no energy term on the normal force. That
    residual is not a gradient, so its (exact) Jacobian is not symmetric: it couples ``ux``
    and ``uy`` of a node and its four axial neighbours (8 entries a row) and is solved
    with GMRES.

    Parameters
    ----------
    lattice : Lattice
        The distributed lattice.
    cfg : Config
        Resolved configuration (``a``, ``D``, ``h0``, ``E_star``, ``k_stab``; ``contact``,
        ``nu`` and ``mu_f`` if present: a config without ``contact`` is the axial model).
    """

    def __init__(self, lattice, cfg):
        self.lat, self.cfg = lattice, cfg
        da = lattice.node_da
        self.u = da.createGlobalVec()
        self.u.set(0.0)
        self._F = da.createGlobalVec()
        self._trial = da.createGlobalVec()
        self._uloc = da.createLocalVec()
        self.K0 = float(hertz_force_stiffness(cfg.h0, cfg.E_star, cfg.a)[1])
        # The force every contact carries at h0: the scale of the force tolerances.
        self.F0 = float(skeletal_force(cfg.E_star, cfg.a, cfg.h0))
        self.force = np.zeros((2, lattice.nnx, lattice.nny))
        self._cache_u = self._cache = self._shear = None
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
        # Ghosted local numbering for Jacobian rows and the columns of the axial neighbours.
        gi = I - I[0, 0] + ox if I.size else I
        gj = J - J[0, 0] + oy if J.size else J
        node = gi + gnx * gj
        rows, cols = [], []

        def column(si, sj, dof):
            # A fixed neighbour's column is eliminated (-1 drops the entry).
            fixed = (I + si <= 0) | (J + sj <= 0) | (I + si >= Nx) | (J + sj >= Ny)
            return np.where(fixed, -1, 2 * ((gi + si) + gnx * (gj + sj)) + dof)

        for d, (di, dj) in ((0, (1, 0)), (1, (0, 1))):
            # centre, then the two axis neighbours (axial springs)
            c = [2 * node + d, column(-di, -dj, d), column(di, dj, d)]
            if self.mindlin:
                # the two neighbours across the axis (tangential springs on this dof), then
                # the other dof of the node and of those two (the dT/dh terms)
                o = 1 - d
                c += [column(-dj, -di, d), column(dj, di, d), 2 * node + o,
                      column(-dj, -di, o), column(dj, di, o)]
            c = np.stack(c)
            c[1:, self.fixed] = -1
            rows.append((2 * node + d).ravel(order="F"))
            cols.append(c.reshape(len(c), -1, order="F").T)
        n_own = 2 * lattice.nnx * lattice.nny
        # Axial springs couple a dof only to the same dof of its two axis neighbours: 3 entries
        # a row (da.createMatrix would store 10, mostly zeros, and factor them all); the
        # Mindlin contacts add 5 (off-rank at most 7 of them, on a one-node-wide block).
        nnz = (8, 7) if self.mindlin else (3, 2)

        def make_parallel():
            J = PETSc.Mat().createAIJ(size=((n_own, None), (n_own, None)), nnz=nnz,
                                      bsize=2, comm=lattice.comm)
            J.setLGMap(da.getLGMap(), da.getLGMap())
            return J

        rows, cols = np.concatenate(rows)[:, None], np.concatenate(cols)
        self._stencil = StencilMatrix(rows, cols, lattice.comm, make_parallel, block_size=2)
        self.J = self._stencil.mat
        self.J.setOption(PETSc.Mat.Option.NEW_NONZERO_ALLOCATION_ERR, True)
        self.J.setOption(PETSc.Mat.Option.SYMMETRIC, not self.mindlin)
        self.P = self.J
        if self.mindlin:
            # The preconditioner is built from the symmetric part without the shear-normal
            # terms: normal and tangential springs only, so ux and uy decouple into two
            # 5-point operators (SPD): a Cholesky factor of those, lagged, is what GMRES
            # uses (README "How it works", mechanics).
            nnz = (5, 4)  # read by make_parallel when P is made
            self._pstencil = StencilMatrix(rows, cols[:, :5], lattice.comm, make_parallel,
                                           block_size=2)
            self.P = self._pstencil.mat
            self.P.setOption(PETSc.Mat.Option.SYMMETRIC, True)

        self.snes = PETSc.SNES().create(comm=lattice.comm)
        self.snes.setOptionsPrefix("mech_")
        self.snes.setType(PETSc.SNES.Type.NEWTONLS)
        self.snes.setFunction(self._residual, self._F)
        self.snes.setJacobian(self._jacobian, self.J, self.P)
        # Force balance to well below what changes a radius by couple_rtol.
        self.snes.setTolerances(rtol=1e-10, atol=1e-10 * self.F0, max_it=100)
        ksp = self.snes.getKSP()
        if self.mindlin:
            self._mindlin_solver(ksp)
        else:
            ksp.setType(PETSc.KSP.Type.CG)
            # atol is a force: test the true residual, not the preconditioned one (whose
            # units are displacements, tiny on a stiff solid: with E* = 1e12 CG "converged"
            # at once).
            ksp.setNormType(PETSc.KSP.NormType.UNPRECONDITIONED)
        ksp.setTolerances(rtol=1e-12, atol=1e-14 * self.F0)
        small = lattice.Nx * lattice.Ny <= DIRECT_MAX_PORES
        self._release_defaults = no_defaults_to_release
        if lattice.mpi.size > 1 and small:
            ksp.getPC().setType(PETSc.PC.Type.REDUNDANT)
            inner = ({"redundant_pc_type": "icc"} if not self.mindlin
                     else {"redundant_pc_type": "cholesky",
                           "redundant_pc_factor_mat_ordering_type": "nd"})
            self._release_defaults = with_defaults(self.snes, "mech_", inner, at_setup=inner)
        elif self.mindlin and small:
            ksp.getPC().setType(PETSc.PC.Type.CHOLESKY)
            ksp.getPC().setFactorOrdering(PETSc.Mat.OrderingType.ND)
            self.snes.setFromOptions()
        else:
            self.snes.setFromOptions()
        self.its_total = 0
        self.linesearch_retries = 0  # solves finished with the critical-point line search
        self.energy_retries = 0  # solves finished with backtracking on the energy
        # Lagged preconditioner of the Mindlin solid (see _jacobian_mindlin).
        self.pc_lag_budget = PETSc.Options("mech_").getInt("pc_lag_budget", PC_LAG_BUDGET)
        self._need_setup, self._lin_pending, self._fresh = True, False, True
        self._base_its, self._excess_its, self.pc_setups = 1, 0, 0

    def _mindlin_solver(self, ksp):
        """GMRES for the non-symmetric Jacobian of the Mindlin contacts.

        Right preconditioning, so that GMRES monitors the true residual (a force, as for
        CG above). The tangential springs couple the chains, so ICC is no longer exact; the
        preconditioner is a (lagged) Cholesky factor of ``P`` (see ``__init__``): 4-6
        iterations on case A, about 18 on E* = 25 kPa where many contacts slide. Measured
        on case A (30 steps): LU of the Jacobian 70 s (0.4 s a factor), UMFPACK 13 s, ILU(1)
        9.8 s, this 2.4 - 3.5 s, the axial model 1.3 s.
        """
        ksp.setType(PETSc.KSP.Type.GMRES)
        # A stale factor shows as many iterations: give up early and rebuild (solve()).
        ksp.setTolerances(max_it=200)
        ksp.setPCSide(PETSc.PC.Side.RIGHT)
        ksp.setNormType(PETSc.KSP.NormType.UNPRECONDITIONED)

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

    def _shears(self):
        """Tangential relative displacements of the four springs of every owned node.

        Across the axis, from the node to its neighbour: east ``uy(i+1,j) - uy(i,j)``, west
        ``uy(i,j) - uy(i-1,j)``, north ``ux(i,j+1) - ux(i,j)``, south ``ux(i,j) - ux(i,j-1)``
        (the ghosted displacements :meth:`_contractions` just put in ``self._pad``).
        """
        ox, oy = self._off
        nx, ny = self.lat.nnx, self.lat.nny
        ux, uy = self._pad[0], self._pad[1]
        cx, cy = ox + 1, oy + 1
        c_ux = ux[cx : cx + nx, cy : cy + ny]
        c_uy = uy[cx : cx + nx, cy : cy + ny]
        return np.stack([uy[cx + 1 : cx + 1 + nx, cy : cy + ny] - c_uy,
                         c_uy - uy[cx - 1 : cx - 1 + nx, cy : cy + ny],
                         ux[cx : cx + nx, cy + 1 : cy + 1 + ny] - c_ux,
                         c_ux - ux[cx : cx + nx, cy - 1 : cy - 1 + ny]])

    def _springs_at(self, X):
        """``(H, F, K)`` of the four springs of every owned node (east, west, north, south).

        SNES evaluates the Jacobian where it just evaluated the residual, and the radii are
        read at the solution: the springs are computed once per displacement. With Mindlin
        contacts ``self._shear`` then holds ``(T, k_t, C)`` of the same springs: tangential
        force, ``dT/d delta`` and ``C = dT/dh`` (the shear-normal Jacobian term).
        """
        U = self._local_u(X)
        if self._cache_u is None or not np.array_equal(U, self._cache_u):
            H = np.stack(self._contractions(U))
            with np.errstate(invalid="ignore"):
                F, K = hertz_force_stiffness(H, self.cfg.E_star, self.cfg.a)
            # nan (no spring) carries no stiffness
            self._cache_u, self._cache = U, (H, F, np.nan_to_num(K, nan=0.0))
            if self.mindlin:
                cfg = self.cfg
                with np.errstate(invalid="ignore"):
                    T = mindlin_force(H, self._shears(), cfg.E_star, cfg.a, cfg.nu, cfg.mu_f)
                # no force on an open contact, nor on a spring that does not exist (nan)
                self._shear = tuple(np.nan_to_num(x, nan=0.0) for x in T)
        return self._cache

    def _residual(self, snes, X, F):
        _, Fs, _ = self._springs_at(X)
        R = np.stack([Fs[0] - Fs[1], Fs[2] - Fs[3]]) - self.force
        if self.mindlin:
            T = self._shear[0]
            # A spring's T pulls the node toward its neighbour's displacement across the
            # axis: + on the node behind it (south / west), - on the node ahead.
            R[0] += T[3] - T[2]
            R[1] += T[1] - T[0]
        own = grid_view(X.getArray(readonly=True), 2, self.lat.nnx, self.lat.nny)
        R[:, self.fixed] = self.K0 * own[:, self.fixed]
        grid_view(F.getArray(), 2, self.lat.nnx, self.lat.nny)[...] = R

    def _energy(self, snes, X):
        """The axial solid's potential energy, whose gradient is :meth:`_residual`.

        Each spring once (east and north of its node), measured from ``h0`` with its linear
        term ``F(h0) (h - h0)`` taken out: that term sums to 0 along every chain fixed at
        both ends, and without it the energy differences the line search compares (of
        order ``|F|^2 / K``) would drown in the round-off of ``N W(h0)``.
        """
        H, _, _ = self._springs_at(X)
        cfg = self.cfg
        w0 = float(hertz_energy(cfg.h0, cfg.E_star, cfg.a))
        with np.errstate(invalid="ignore"):
            w = hertz_energy(H[[0, 2]], cfg.E_star, cfg.a) - w0 - self.F0 * (H[[0, 2]] - cfg.h0)
        U = grid_view(X.getArray(readonly=True), 2, self.lat.nnx, self.lat.nny)
        free = ~self.fixed
        e = (float(np.nansum(w)) - float(np.sum(self.force[:, free] * U[:, free]))
             + 0.5 * self.K0 * float(np.sum(U[:, self.fixed] ** 2)))
        return self.lat.mpi.allreduce(e)

    def _jacobian(self, snes, X, J, P):
        _, _, K = self._springs_at(X)
        if self.mindlin:
            self._jacobian_mindlin(K)
            if J != P:
                J.assemble()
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
        # rows d * N + i + nnx j (see __init__), entries (centre, lo, hi)
        self._stencil.set_values(V.transpose(0, 3, 2, 1).reshape(-1, 3))
        if J != P:
            J.assemble()

    def _jacobian_mindlin(self, K):
        """Exact Jacobian with tangential springs, 8 entries a row (see ``__init__``).

        Row of dof ``d`` of a node: centre, the two axis neighbours (normal ``K``), the two
        neighbours across the axis (``k_t = dT/d delta``), then the other dof of the node and
        of those two neighbours: ``dT/dh`` through the contraction of the springs across the
        axis, which only the tangential force has (the normal force does not depend on
        ``delta``), hence the asymmetry.
        """
        _, Kt, C = self._shear
        pc = self.snes.getKSP().getPC()
        if self._lin_pending:
            # the linear solve after the previous Jacobian: what the lagged factor cost
            n = self.snes.getKSP().getIterationNumber()
            self._excess_its += max(n - self._base_its, 0)
            if self._fresh:
                self._base_its, self._excess_its = max(n, 1), 0
        self._lin_pending = True
        self._fresh = self._need_setup or self._excess_its > self.pc_lag_budget
        self._need_setup = False
        pc.setReusePreconditioner(not self._fresh)
        if self._fresh:
            self.pc_setups += 1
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
        if self._fresh:
            self._pstencil.set_values(table[:, :5])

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
        u0 = self.u.copy() if self.mindlin else None
        self.snes.solve(None, self.u)
        self._release_defaults()  # the first solve has read them (a no-op after)
        reason = self.snes.getConvergedReason()
        its = self.snes.getIterationNumber()
        if (self.mindlin and reason == PETSc.SNES.ConvergedReason.DIVERGED_LINEAR_SOLVE
                and not self._fresh):
            # The lagged factor no longer preconditions this Jacobian (the solid moved far
            # since it was built): build it afresh and start again from the same point.
            self.u.copy(u0)
            self._need_setup = True
            self.snes.solve(None, self.u)
            reason = self.snes.getConvergedReason()
            its += self.snes.getIterationNumber()
        stalled = (PETSc.SNES.ConvergedReason.DIVERGED_LINE_SEARCH,
                   PETSc.SNES.ConvergedReason.DIVERGED_MAX_IT)
        if (reason in stalled and not self.mindlin
                and self.snes.getFunctionNorm() > self.ENERGY_ATOL * self.F0):
            # A stall far from equilibrium (nearer, energy differences are round-off and
            # the critical-point search below takes over).
            its += self._solve_on_energy()
            reason = self.snes.getConvergedReason()
            self.energy_retries += 1
        if reason == PETSc.SNES.ConvergedReason.DIVERGED_LINE_SEARCH:
            # Backtracking on |F| stalls where contacts sit at h ~ 0 (a Hertz stiffness
            # ~ sqrt(h) makes the linear model poor there; on very soft solids). The
            # critical-point line search (exact for the axial model, whose residual is the
            # gradient of a convex energy; it also got the Mindlin solid past such stalls)
            # goes on from where it stopped.
            stalled = self.u.copy()
            its += self._solve_with_linesearch("cp")
            if self.snes.getConvergedReason() <= 0:
                # no better: report the stall, not wherever the retry went (it may run off)
                self.u.copy(stalled)
            else:
                reason = self.snes.getConvergedReason()
            stalled.destroy()
            self.linesearch_retries += 1
        if u0 is not None:
            u0.destroy()
        self.its_total += its
        if reason <= 0:
            where = self._worst_residual()  # also evaluates F at the displacement kept
            raise ConvergenceError(
                "mechanics SNES", reason, its,
                f"|F| = {self._F.norm():.3e}, linear its "
                f"{self.snes.getLinearSolveIterations()}; {where}")
        return its

    def residual_at(self, X, F):
        """The force balance at displacement ``X`` under the current pore pressure into
        ``F`` (for the coupled Newton of :mod:`.coupling`)."""
        self._residual(None, X, F)

    def balanced_force(self, u):
        """The node forces ``(2, nnx, nny)`` the springs balance at displacement ``u``
        (this rank's block): the pore-pressure force under which ``u`` is an equilibrium
        exactly, whatever force was last set (after a restart none is). For the coupled
        Newton's continuation, which starts there."""
        applied = self.force.copy()
        self.force[...] = 0.0
        self._trial.setArray(u)
        self._residual(None, self._trial, self._F)
        self.force[...] = applied
        f = grid_view(self._F.getArray(readonly=True), 2, self.lat.nnx, self.lat.nny).copy()
        f[:, self.fixed] = 0.0
        return f

    def jacobian_at(self, X):
        """The solid's Jacobian at ``X`` into ``self.J`` and (always) ``self.P``, for a
        solver other than this one's SNES (the coupled Newton's preconditioner)."""
        self._need_setup = True  # fills P too, and rebuilds this SNES's factor after
        self._jacobian(None, X, self.J, self.P)
        self._need_setup = True

    def refresh_preconditioner(self):
        """Build the lagged factor of the Mindlin solid afresh at the next Jacobian (the
        simulation does so where it checkpoints, so that a restart continues exactly); a
        no-op for the axial model, whose factor is built at every Jacobian."""
        self._need_setup = True

    #: Force residual (relative to F(h0)) down to which backtracking on the energy leads,
    #: before Newton goes on with backtracking on |F| (below it, energy differences are
    #: round-off).
    ENERGY_ATOL = 1e-6

    def _solve_on_energy(self):
        """Newton with backtracking on the energy, from where a solve stalled (axial model).

        The axial solid's residual is the gradient of a convex energy, coercive because
        every chain is fixed at both ends: its minimum exists under any pore pressure,
        and Newton's direction (an SPD Jacobian, ``k_stab`` included) descends it. A line
        search on |F| can stall where a node must cross an open gap (``k_stab`` alone makes
        the step huge, and |F| does not fall until the node reaches the next contact);
        one on the energy accepts the fraction of the step that carries the node to that
        contact. Returns the iterations of both solves.
        """
        snes = self.snes
        tol = snes.getTolerances()
        snes.setObjective(self._energy)
        snes.setTolerances(atol=self.ENERGY_ATOL * self.F0)  # max_it: the user's, or 100
        try:
            snes.solve(None, self.u)
            its = snes.getIterationNumber()
        finally:
            snes.setObjective(None)
            snes.setTolerances(rtol=tol[0], atol=tol[1], stol=tol[2], max_it=tol[3])
        if snes.getConvergedReason() > 0:
            snes.solve(None, self.u)
            its += snes.getIterationNumber()
        return its

    def _solve_with_linesearch(self, kind):
        """One more solve from the current displacement with line search ``kind``.

        petsc4py 3.18 has no line-search object: the type goes through the options database
        (and back to the user's or ``bt`` after).
        """
        opts = PETSc.Options("mech_")
        user = opts.getString("snes_linesearch_type") if opts.hasName("snes_linesearch_type") \
            else None
        opts.setValue("snes_linesearch_type", kind)
        self.snes.setFromOptions()
        try:
            self.snes.solve(None, self.u)
            return self.snes.getIterationNumber()
        finally:
            opts.setValue("snes_linesearch_type", user or "bt")
            self.snes.setFromOptions()
            if user is None:
                opts.delValue("snes_linesearch_type")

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
        self._release_defaults()
        for obj in (self.snes, self.J, self.u, self._F, self._trial, self._uloc):
            obj.destroy()
        if self.P is not self.J:
            self.P.destroy()
