"""How the solid is solved (MODEL.md section 6): SNES, prefix ``mech_``.

Newton with a backtracking line search from the previous displacement, the analytic
Jacobian of :class:`~.solid_problem.SolidProblem`. The axial model's Jacobian is SPD: CG
with ICC (exact on its chains of axial springs), redundant on small parallel networks. The
Mindlin solid's is not: GMRES, right-preconditioned (so it tests the true force residual),
with a lagged Cholesky factor of ``P``. A solve that stalls is retried (the lagged factor
rebuilt; backtracking on the axial solid's energy; the critical-point line search) before
it raises with the converged reason and where the residual is largest.
"""

import numpy as np
from mpi4py import MPI
from petsc4py import PETSc

from ..model.errors import ConvergenceError
from .diagnosis import SolidDiagnosis
from .lattice import grid_view
from .options import (
    DIRECT_MAX_PORES,
    SOLID_REDUNDANT_MAX_PORES,
    LagBudget,
    TemporaryOption,
    factor_choice,
    set_from_options,
)

#: Extra GMRES iterations (over the count right after a rebuild) that the lagged factor of
#: the Mindlin solid may cost before it is rebuilt at the next Jacobian.
PC_LAG_BUDGET = 20
#: Relative force residual at which a solve whose radii only drive the next pressure solve
#: of the loop stops (``-mech_drive_rtol``, docs/model-notes.md note 20): the loop's next
#: solid solve, from there, is exact.
DRIVE_RTOL = 1e-5
#: Force residual (relative to F(h0)) down to which backtracking on the energy leads,
#: before Newton goes on with backtracking on |F| (below it, energy differences are
#: round-off).
ENERGY_ATOL = 1e-6


class SolidSolver:
    """Equilibrium of a :class:`~.solid_problem.SolidProblem` under its pore-pressure force.

    Parameters
    ----------
    problem : SolidProblem
        The equations.
    cfg : Config
        Resolved configuration.

    Attributes
    ----------
    u : PETSc.Vec
        The displacement (the warm start of the next solve, the solution after it).
    """

    def __init__(self, problem, cfg):
        self.problem, self.cfg, self.lat = problem, cfg, problem.lat
        self.mindlin = problem.mindlin
        self.u = self.lat.node_da.createGlobalVec()
        self.u.set(0.0)
        self._F = self.lat.node_da.createGlobalVec()
        self.diagnosis = SolidDiagnosis(problem)
        self.snes = PETSc.SNES().create(comm=self.lat.comm)
        self.snes.setOptionsPrefix("mech_")
        self.snes.setType(PETSc.SNES.Type.NEWTONLS)
        self.snes.setFunction(lambda snes, X, F: problem.residual(X, F), self._F)
        self.snes.setJacobian(self._jacobian, problem.J, problem.P)
        # Force balance to well below what changes a radius by couple_rtol.
        self.snes.setTolerances(rtol=1e-10, atol=1e-10 * problem.F0, max_it=100)
        ksp = self.snes.getKSP()
        if self.mindlin:
            self._mindlin_krylov(ksp)
        else:
            ksp.setType(PETSc.KSP.Type.CG)
            # atol is a force: test the true residual, not the preconditioned one (whose
            # units are displacements, tiny on a stiff solid: with E* = 1e12 CG "converged"
            # at once).
            ksp.setNormType(PETSc.KSP.NormType.UNPRECONDITIONED)
        ksp.setTolerances(rtol=1e-12, atol=1e-14 * problem.F0)
        defaults = None
        choice = factor_choice(self.lat.Nx * self.lat.Ny, self.lat.mpi.size,
                               parallel_max=DIRECT_MAX_PORES if self.mindlin
                               else SOLID_REDUNDANT_MAX_PORES)
        if choice == "redundant":
            ksp.getPC().setType(PETSc.PC.Type.REDUNDANT)
            defaults = ({"redundant_pc_type": "icc"} if not self.mindlin
                        else {"redundant_pc_type": "cholesky",
                              "redundant_pc_factor_mat_ordering_type": "nd"})
        elif self.mindlin and choice == "serial":
            ksp.getPC().setType(PETSc.PC.Type.CHOLESKY)
            ksp.getPC().setFactorOrdering(PETSc.Mat.OrderingType.ND)
        self._release_defaults = set_from_options(self.snes, "mech_", defaults,
                                                  at_setup=defaults or ())
        self.its_total = 0
        self.linesearch_retries = 0  # solves finished with the critical-point line search
        self.energy_retries = 0  # solves finished with backtracking on the energy
        #: Force residual (units of F(h0)) above which a stalled axial solve is retried
        #: with backtracking on the energy (inf: never).
        self.energy_atol = ENERGY_ATOL
        # Lagged preconditioner of the Mindlin solid (see _jacobian).
        self.lag = LagBudget(PETSc.Options("mech_").getInt("pc_lag_budget", PC_LAG_BUDGET))
        #: ``-mech_drive_rtol r``: :meth:`solve`'s ``drive`` tolerance (0: always exact)
        self.drive_rtol = PETSc.Options("mech_").getReal("drive_rtol", DRIVE_RTOL)
        self._lin_pending, self._fresh = False, True

    def _mindlin_krylov(self, ksp):
        """GMRES for the non-symmetric Jacobian of the Mindlin contacts.

        Right preconditioning, so that GMRES monitors the true residual (a force, as for
        CG). The tangential springs couple the chains, so ICC is no longer exact; the
        preconditioner is a (lagged) Cholesky factor of ``P``: 4-6 iterations on case A,
        about 18 on E* = 25 kPa where many contacts slide. Measured on case A (30 steps):
        LU of the Jacobian 70 s (0.4 s a factor), UMFPACK 13 s, ILU(1) 9.8 s, this 2.4 -
        3.5 s, the axial model 1.3 s.
        """
        ksp.setType(PETSc.KSP.Type.GMRES)
        # A stale factor shows as many iterations: give up early and rebuild (solve()).
        ksp.setTolerances(max_it=200)
        ksp.setPCSide(PETSc.PC.Side.RIGHT)
        ksp.setNormType(PETSc.KSP.NormType.UNPRECONDITIONED)

    @property
    def force(self):
        """The pore-pressure force the solve balances (the problem's, ``(2, nnx, nny)``)."""
        return self.problem.force

    def _jacobian(self, snes, X, J, P):
        """The SNES's Jacobian: the problem's, with the Mindlin factor lagged.

        The lagged factor's cost is known only after the linear solve that used it: it is
        counted at the next Jacobian, which then decides whether to rebuild.
        """
        if not self.mindlin:
            self.problem.jacobian(X)
        else:
            if self._lin_pending:
                self.lag.record(self.snes.getKSP().getIterationNumber(), self._fresh)
            self._lin_pending = True
            self._fresh = self.lag.take()
            self.snes.getKSP().getPC().setReusePreconditioner(not self._fresh)
            self.problem.jacobian(X, fill_pc=self._fresh)
        if J != P:
            J.assemble()

    def jacobian_at(self, X):
        """The solid's Jacobian at ``X`` into ``J`` and (always) ``P``, for a solver other
        than this one's SNES (the coupled Newton's preconditioner)."""
        self.lag.refresh()  # fills P too, and rebuilds this SNES's factor after
        self._jacobian(None, X, self.problem.J, self.problem.P)
        self.lag.refresh()

    def refresh_preconditioner(self):
        """Build the lagged factor of the Mindlin solid afresh at the next Jacobian (the
        simulation does so where it checkpoints, so that a restart continues exactly); a
        no-op for the axial model, whose factor is built at every Jacobian."""
        self.lag.refresh()

    # ------------------------------------------------------------------ the solve
    def solve(self, drive=False):
        """Newton from the current displacement (warm start); raise on failure.

        With ``drive`` (the coupling loop's first iteration, whose radii only drive the
        next pressure solve, docs/model-notes.md note 20) Newton stops once the force
        residual has fallen by ``-mech_drive_rtol`` (1e-5); the loop's next solve, from
        there, is exact.

        Returns
        -------
        int
            SNES iterations.

        Raises
        ------
        ConvergenceError
            With the converged reason, the iterations and where the residual is largest.
        """
        if drive and self.drive_rtol > 0.0:
            tol = self.snes.getTolerances()
            self.snes.setTolerances(rtol=max(self.drive_rtol, tol[0]))
            try:
                return self._solve()
            finally:
                self.snes.setTolerances(rtol=tol[0])
        return self._solve()

    def _solve(self):
        """:meth:`solve` at the SNES's tolerances."""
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
            self.lag.refresh()
            self.snes.solve(None, self.u)
            reason = self.snes.getConvergedReason()
            its += self.snes.getIterationNumber()
        if u0 is not None:
            u0.destroy()
        stalled = (PETSc.SNES.ConvergedReason.DIVERGED_LINE_SEARCH,
                   PETSc.SNES.ConvergedReason.DIVERGED_MAX_IT)
        if (reason in stalled and not self.mindlin
                and self.snes.getFunctionNorm() > self.energy_atol * self.problem.F0):
            # A stall far from equilibrium (nearer, energy differences are round-off and
            # the critical-point search below takes over).
            its += self._solve_on_energy()
            reason = self.snes.getConvergedReason()
            self.energy_retries += 1
        if reason == PETSc.SNES.ConvergedReason.DIVERGED_LINE_SEARCH:
            its, reason = self._retry_critical_point(its, reason)
        self.its_total += its
        if reason <= 0:
            self.snes.computeFunction(self.u, self._F)  # at the displacement kept
            where = self.diagnosis.worst_residual(
                self.u, self._F, "Newton did not carry it to the next contact")
            raise ConvergenceError(
                "mechanics SNES", reason, its,
                f"|F| = {self._F.norm():.3e}, linear its "
                f"{self.snes.getLinearSolveIterations()}; {where}")
        return its

    def _retry_critical_point(self, its, reason):
        """Go on from a stalled backtracking search with the critical-point one.

        Backtracking on |F| stalls where contacts sit at h ~ 0 (a Hertz stiffness ~ sqrt(h)
        makes the linear model poor there; on very soft solids). The critical-point line
        search (exact for the axial model, whose residual is the gradient of a convex
        energy; it also got the Mindlin solid past such stalls) goes on from where it
        stopped; if it does no better, the stall is reported, not wherever the retry went.
        """
        stalled = self.u.copy()
        its += self._solve_with_linesearch("cp")
        if self.snes.getConvergedReason() <= 0:
            self.u.copy(stalled)
        else:
            reason = self.snes.getConvergedReason()
        stalled.destroy()
        self.linesearch_retries += 1
        return its, reason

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
        snes.setObjective(lambda snes, X: self.problem.energy(X))
        snes.setTolerances(atol=ENERGY_ATOL * self.problem.F0)  # max_it: the user's, or 100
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
        for this solve, then back to the user's (or ``bt``).
        """
        with TemporaryOption("mech_", "snes_linesearch_type", kind) as option:
            self.snes.setFromOptions()
            try:
                self.snes.solve(None, self.u)
                return self.snes.getIterationNumber()
            finally:
                with TemporaryOption("mech_", "snes_linesearch_type", option.before or "bt"):
                    self.snes.setFromOptions()

    # ------------------------------------------------------------------ at the solution
    def radii(self, r0):
        """Throat radii and contractions at the solution (see :meth:`SolidProblem.radii`)."""
        return self.problem.radii(r0, self.u)

    def springs(self):
        """Contractions of the owned edges at the solution (``nan`` where none)."""
        return self.problem.springs(self.u)

    def displacement_stats(self):
        """Global max and mean of ``|u|`` over all nodes at the solution (collective)."""
        lat = self.lat
        U = grid_view(self.u.getArray(readonly=True), 2, lat.nnx, lat.nny)
        mag = np.hypot(U[0], U[1])
        mx = lat.mpi.allreduce(float(mag.max()) if mag.size else 0.0, op=MPI.MAX)
        tot = lat.mpi.allreduce(float(mag.sum()))
        return mx, tot / ((lat.Nx + 1) * (lat.Ny + 1))

    def cycle_diagnosis(self, u_prev, change=0.0):
        """Why the coupling loop cannot converge, if it cannot (see
        :meth:`SolidDiagnosis.cycle_diagnosis`)."""
        return self.diagnosis.cycle_diagnosis(self.u, u_prev, change)

    def checkpoint(self):
        """``(scalars, fields)`` of a checkpoint: the displacement."""
        u = grid_view(self.u.getArray(readonly=True), 2, self.lat.nnx, self.lat.nny)
        return {}, {"u": ("node", u, np.float64)}

    def restore(self, ck):
        """Load the displacement :meth:`checkpoint` saved."""
        grid_view(self.u.getArray(), 2, self.lat.nnx, self.lat.nny)[...] = ck.field("u",
                                                                                   "node")

    def destroy(self):
        """Free the PETSc objects (the problem's too)."""
        self._release_defaults()
        for obj in (self.snes, self.u, self._F):
            obj.destroy()
        self.problem.destroy()


__all__ = ["ENERGY_ATOL", "PC_LAG_BUDGET", "SolidSolver"]
