"""The coupled Newton a coupling loop that cannot converge falls back to (``couple_newton``),
options prefix ``couple_``.

Where the staggered loop has no fixed point it can reach (a particle or a row of them that
the pressure of each position pushes to the other, docs/model-notes.md notes 12 and 13),
:class:`CoupledNewton` solves the force balance with the pressure eliminated: the residual
at a displacement ``u`` is the solid's force balance under the pressure solved on the radii
of ``u``, so the pressure's dependence on ``u`` is inside the Newton step (matrix-free,
``-couple_snes_mf_operator``, preconditioned by the solid's own Jacobian). Where even its
continuation finds the path of equilibria from the last step ending short of the step's
load, :class:`~.relaxation.Relaxation` lets the solid snap (note 15).
"""

import numpy as np
from mpi4py import MPI
from petsc4py import PETSc

from ..model.errors import ConvergenceError
from .messages import LAM_MIN
from .options import factor_choice, with_defaults
from .relaxation import Relaxation

__all__ = ["CoupledNewton"]


class CoupledNewton:
    """Newton on the coupled force balance ``F(u) = K(u) - f(p(u))``.

    ``p(u)`` is the pressure solved (with its meniscus set and ``P_inj``) on the radii of
    ``u``, so each residual costs one pressure solve. The Jacobian is applied matrix-free
    (finite differences of ``F``: the pressure's response to ``u`` included); the
    preconditioner is the solid's Jacobian at fixed pressure, which misses only that
    response. Made on first use: runs whose loops converge never pay for it.

    Parameters
    ----------
    pressure : PressureSolver
        Solves the pressure on the radii it is given.
    solid : SolidSolver
        The solid: its problem gives the residual, the Jacobian and the radii of a
        displacement; its displacement ``u`` receives the solution.
    radii : Radii
        The throat radii the pressure is solved on (set to those of each trial).

    Attributes
    ----------
    P_inj : float
        The injection pressure of the last residual (the next one's first guess).
    reached : tuple or None
        After a failed continuation: how far it got (see :meth:`solve`).
    snapped : bool
        Whether the last solve went past the end of its path of equilibria.
    """

    #: Force tolerance (units of ``F(h0)``): below what changes a radius by couple_rtol.
    ATOL = 1e-9
    MAX_IT = 50
    #: Continuation (see :meth:`solve`): first and smallest load increments.
    LAM_FIRST = 0.25
    LAM_MIN = LAM_MIN
    #: Newton iterations an increment may take (it starts next to its solution).
    LAM_MAX_IT = 20

    def __init__(self, pressure, solid, radii):
        self.pressure, self.solid, self.radii = pressure, solid, radii
        self.problem = problem = solid.problem
        self.lat, self.cfg = solid.lat, solid.cfg
        self.F = solid.u.duplicate()
        self.X = solid.u.duplicate()
        self._before = solid.u.duplicate()
        self.snes = PETSc.SNES().create(comm=solid.u.getComm())
        self.snes.setOptionsPrefix("couple_")
        self.snes.setFunction(self._residual, self.F)
        self.snes.setJacobian(self._jacobian, problem.J, problem.P)
        self.snes.setTolerances(rtol=1e-10, atol=self.ATOL * problem.F0, max_it=self.MAX_IT)
        choice = factor_choice(self.lat.Nx * self.lat.Ny, self.lat.mpi.size)
        pc = {"serial": "cholesky", "redundant": "redundant"}.get(choice, "gamg")
        defaults = {"snes_mf_operator": "", "ksp_type": "gmres", "pc_type": pc}
        if pc == "redundant":
            defaults["redundant_pc_type"] = "cholesky"
        self._release_defaults = with_defaults(self.snes, "couple_", defaults,
                                               at_setup=("redundant_pc_type",))
        self.max_it = self.snes.getTolerances()[3]  # MAX_IT, or -couple_snes_max_it
        self.result = None
        self.P_inj, self.percolated = 0.0, False
        self.its_total = self.solves = self.set_changes = self.residuals = 0
        self.continued = 0  # solves that went on by continuation
        self.lam, self.f_start = 1.0, None  # the continuation's load factor and base force
        # pseudo-time relaxation: shift sigma K0 towards the anchor displacement
        self.shift, self.anchor = 0.0, solid.u.duplicate()
        self.snapped = False
        self.reached = None
        self.relaxation = Relaxation(self)

    # ------------------------------------------------------------------ SNES callbacks
    def _residual(self, snes, X, F):
        problem = self.problem
        r = problem.try_radii(self.radii.r0, X.getArray(readonly=True))
        if r is None:
            # a trial past a physical limit (a spring contracted past 2a): tell the line
            # search this is no place to go (a residual it will reject), on every rank
            F.set(1e10 * problem.F0)
            return
        self.radii.set(r, X.getArray(readonly=True))
        self.pressure.set_radii(self.radii.vec)
        before = self.pressure.active.copy()
        self.residuals += 1
        res = self.pressure.solve(self.P_inj, self.percolated)
        self.set_changes += self.lat.mpi.allreduce(
            bool((self.pressure.active != before).any()), op=MPI.LOR)
        self.P_inj, self.result = res.P_inj, res
        problem.set_pressure(self.lat.pore_values_ghosts(res.p, box=True))
        if self.lam < 1.0:
            # part of the way from the force the solid balanced at the step's start
            problem.force *= self.lam
            problem.force += (1.0 - self.lam) * self.f_start
        problem.residual(X, F)
        if self.shift:
            F.axpy(self.shift * problem.K0, X)
            F.axpy(-self.shift * problem.K0, self.anchor)

    def _jacobian(self, snes, X, J, P):
        self.solid.jacobian_at(X)
        if self.shift:
            P.shift(self.shift * self.problem.K0)
        if J != P:
            J.assemble()

    # ------------------------------------------------------------------ the solve
    def solve(self, P_inj, percolated, u_start, f_start, u_loop=None):
        """The coupled equilibrium of the step, from the step's first state.

        Newton goes straight for it first, from where the loop left the solid (``u_loop``)
        and then from the step's start. If that fails, it is followed by continuation
        from the equilibrium the step started from: the pore-pressure force is
        ``(1 - lam) f_start + lam f(p(u))``, so ``u_start`` solves ``lam = 0`` exactly and
        ``lam = 1`` is the step's problem; each increment starts from the last converged
        state and is halved when Newton fails, doubled when it succeeds. Should the
        increment fall below :attr:`LAM_MIN`, the branch of equilibria connected to the
        step's start ends there (a fold, where the solid would snap, or a switch of
        contacts or menisci with no equilibrium beyond it): ``self.reached`` then holds
        ``(lam, |du/dlam| of the last increments, the closed contact that opens first if
        the last increment's path goes on, (meniscus-set changes, pressure solves,
        increment) of the last attempt))`` for the message. From there the solid is
        relaxed at the step's load (:class:`~.relaxation.Relaxation`); if that reaches an
        equilibrium the solve returns it (``self.snapped``), otherwise ``self.reached``
        gains the relaxation's account (empty if it was switched off) and the solve raises.

        Parameters
        ----------
        P_inj : float
            The injection pressure to start the pressure solves from.
        percolated : bool
            Whether the invaded cluster touches the outlet.
        u_start : ndarray
            This rank's block of the displacement at the step's start.
        f_start : ndarray
            The pore-pressure force the solid balanced there.
        u_loop : ndarray, optional
            The solid's last equilibrium in the loop (its block), tried first.

        Returns
        -------
        res : PressureResult
            The pressure solved on the final radii (the radii and ``solid.u`` are the
            solution's).
        its : int
            Newton iterations (all attempts).

        Raises
        ------
        ConvergenceError
            With the converged reason and the iteration counts of the last attempt.
        """
        self.P_inj, self.percolated = P_inj, percolated
        self.set_changes, self.reached, self.snapped = 0, None, False
        self.f_start = f_start
        its = 0
        try:
            same = u_loop is not None and np.array_equal(u_loop, u_start)
            its += self._direct(None if same else u_loop, u_start)
        except ConvergenceError as direct:
            # (without its traceback: see Coupler's loop.no_solid)
            its += self._continue(direct.with_traceback(None), u_start)
        finally:
            self.lam = 1.0
        # the state of the final iterate: its pressure, then the solid there
        self._residual(None, self.X, self.F)
        self.X.copy(self.solid.u)
        self.radii.follow(self.solid)
        return self.result, its

    def _continue(self, direct, u_start):
        """The continuation of :meth:`solve` after Newton at full load failed (``direct``);
        its iterations, or a raise where the branch ends and the solid does not settle."""
        self.continued += 1
        its, lam, dlam, good = 0, 0.0, self.LAM_FIRST, u_start.copy()
        before, step = good, 1.0  # the last accepted increment: from, and its size
        rates = []
        while lam < 1.0:
            target = min(1.0, lam + dlam)
            self.X.setArray(good)
            changes, residuals = self.set_changes, self.residuals
            try:
                its += self.newton(target, min(self.LAM_MAX_IT, self.max_it))
            except ConvergenceError as exc:
                its += exc.iterations
                dlam /= 2.0
                if dlam >= self.LAM_MIN:
                    continue
                self.X.setArray(good)
                self._before.setArray(before)
                # in the last, smallest increment: did the meniscus set switch?
                switches = (self.set_changes - changes, self.residuals - residuals,
                            target - lam)
                opens = self.solid.diagnosis.next_to_open(self.X, self._before, step)[0]
                self.reached = (lam, rates[-3:], opens, switches)
                snap_its, why_not = self.relaxation.snap(good)
                its += snap_its
                if why_not is None:
                    self.snapped = True
                    return its
                self.reached += (why_not,)
                raise ConvergenceError(
                    direct.solver, direct.reason, its,
                    f"{direct.detail}; continued from the step's start, the "
                    f"equilibrium branch ends at lam = {lam:.4g}") from exc
            now = self.X.getArray(readonly=True)
            move = self.largest_move(now, good)
            rates.append(move / (target - lam) / self.cfg.h0)
            before, good, step, lam = good, now.copy(), target - lam, target
            dlam *= 2.0
        return its

    def largest_move(self, u, u_from):
        """``max |u - u_from|`` over all ranks (blocks of this rank given)."""
        return self.lat.mpi.allreduce(float(np.max(np.abs(u - u_from), initial=0.0)),
                                      op=MPI.MAX)

    def residual(self, X, lam=1.0):
        """The coupled force balance at displacement ``X`` and load factor ``lam`` (no
        pseudo-time term) into :attr:`F`, which it returns: one pressure solve."""
        self.lam, self.shift = lam, 0.0
        try:
            self._residual(None, X, self.F)
        finally:
            self.lam = 1.0
        return self.F

    def true_norm(self):
        """|F| at ``self.X``, the step's full load, no pseudo-time term (a pressure solve)."""
        return self.residual(self.X).norm()

    def _direct(self, *starts):
        """Newton at the step's load from each start in turn (None: skipped) until one
        converges; its iterations, or the last failure."""
        its, failed = 0, None
        for u in starts:
            if u is None:
                continue
            self.X.setArray(u)
            try:
                return its + self.newton(1.0)
            except ConvergenceError as exc:
                its, failed = its + exc.iterations, exc.with_traceback(None)
        raise ConvergenceError(failed.solver, failed.reason, its, failed.detail)

    def newton(self, lam, max_it=None):
        """One Newton solve at load factor ``lam`` from ``self.X``; raise on failure."""
        self.lam = lam
        self.snes.setTolerances(max_it=self.max_it if max_it is None else max_it)
        self.snes.solve(None, self.X)
        self._release_defaults()  # the first solve has read them (a no-op after)
        reason, its = self.snes.getConvergedReason(), self.snes.getIterationNumber()
        self.its_total += its
        self.solves += 1
        self.solid.refresh_preconditioner()  # its matrices now hold this solve's Jacobian
        if reason <= 0:
            raise ConvergenceError(
                "coupled Newton (couple_ SNES)", reason, its,
                f"|F| = {self.snes.getFunctionNorm():.3e} N (F(h0) = "
                f"{self.problem.F0:.3e} N), linear its {self.snes.getLinearSolveIterations()}"
                f", meniscus set changed in {self.set_changes} of its pressure solves")
        return its

    def destroy(self):
        """Free the PETSc objects."""
        self._release_defaults()
        for obj in (self.snes, self.F, self.X, self._before, self.anchor):
            obj.destroy()
