"""Anderson acceleration of the staggered coupling loop (opt-in: ``couple_anderson``), and
the coupled Newton solve a loop that cannot converge falls back to (``couple_newton``).

The loop of MODEL.md section 7 is a fixed-point iteration ``u -> G(u)`` on the node
displacements: radii from ``u``, pressure on those radii, then the solid's equilibrium
``G(u)`` under that pressure. It contracts fast on case A (rate about 1e-3) but slowly on a
solid ten times softer (E* = 50 kPa: rates 0.7 - 0.95, so 20 - 100 iterations a step).
Anderson mixing (Walker and Ni 2011, "type II") picks the next displacement as the
combination of the last ``depth`` mechanics outputs that minimises the linearised residual
``G(u) - u``. The fixed point, and the stopping test on ``max |dr| / rbar``, are those of
the plain loop: only the iterates that lead there differ.

Where the staggered loop has no fixed point it can reach (a particle or a row of them that
the pressure of each position pushes to the other, README model notes 12 and 13),
:class:`CoupledNewton` solves the force balance with the pressure eliminated: the residual
at a displacement ``u`` is the solid's force balance under the pressure solved on the radii
of ``u``, so the pressure's dependence on ``u`` is inside the Newton step (matrix-free,
``-couple_snes_mf_operator``, preconditioned by the solid's own Jacobian). Where even its
continuation finds the path of equilibria from the last step ending short of the step's
load, :meth:`CoupledNewton._relax` lets the solid snap: a damped relaxation at the step's
load to the equilibrium it reaches (README model note 15).
"""

import numpy as np
from mpi4py import MPI
from petsc4py import PETSc

from ..model.errors import ConvergenceError
from .solver_defaults import DIRECT_MAX_PORES, with_defaults

__all__ = ["Anderson", "CoupledNewton"]


class Anderson:
    """Anderson mixing of a distributed fixed-point iteration ``x -> g(x)``.

    Each rank passes its own block of ``x`` and ``g`` (flat arrays); the small least-squares
    problem is formed from global dot products, so every rank takes the same step.

    Parameters
    ----------
    depth : int
        Number of past residual differences kept (>= 1).
    comm : mpi4py.MPI.Comm
        Communicator of the distributed vectors.
    """

    def __init__(self, depth, comm):
        if depth < 1:
            raise ValueError(f"Anderson depth must be >= 1, got {depth}")
        self.depth, self.comm = int(depth), comm
        self.reset()

    def reset(self):
        """Forget the history (the map changed, or a mixed iterate was rejected)."""
        self._dF, self._dG = [], []
        self._f = self._g = None

    def _global(self, local):
        out = np.empty_like(local)
        self.comm.Allreduce(local, out, op=MPI.SUM)
        return out

    def step(self, x, g):
        """The next iterate from the current one ``x`` and its image ``g = G(x)``.

        Parameters
        ----------
        x, g : ndarray
            This rank's block of the iterate and of its image (same shape).

        Returns
        -------
        ndarray
            The mixed iterate (``g`` itself while there is no history).
        """
        f = (g - x).ravel()
        gf = g.ravel()
        if self._f is not None:
            self._dF.append(f - self._f)
            self._dG.append(gf - self._g)
            if len(self._dF) > self.depth:
                del self._dF[0], self._dG[0]
        self._f, self._g = f, gf.copy()
        if not self._dF:
            return g.copy()
        dF = np.stack(self._dF)
        A = self._global(dF @ dF.T)
        b = self._global(dF @ f)
        # Tikhonov-regularised normal equations: near-collinear differences (a converging
        # iteration) must not blow the coefficients up.
        A[np.diag_indices_from(A)] += 1e-10 * max(float(np.trace(A)), np.finfo(float).tiny)
        gamma = np.linalg.solve(A, b)
        return (gf - gamma @ np.stack(self._dG)).reshape(g.shape)


class CoupledNewton:
    """Newton on the coupled force balance ``F(u) = K(u) - f(p(u))``, options prefix
    ``couple_``.

    ``p(u)`` is the pressure solved (with its meniscus set and ``P_inj``) on the radii of
    ``u``, so each residual costs one pressure solve. The Jacobian is applied matrix-free
    (finite differences of ``F``: the pressure's response to ``u`` included); the
    preconditioner is the solid's Jacobian at fixed pressure, which misses only that
    response. Made on first use: runs whose loops converge never pay for it.

    Parameters
    ----------
    sim : Simulation
        The simulation whose pressure, mechanics and radii it moves.
    """

    #: Force tolerance (units of ``F(h0)``): below what changes a radius by couple_rtol.
    ATOL = 1e-9
    MAX_IT = 50

    def __init__(self, sim):
        self.sim = sim
        mech = sim.mech
        self.F = mech.u.duplicate()
        self.X = mech.u.duplicate()
        self._before = mech.u.duplicate()
        self.snes = PETSc.SNES().create(comm=mech.u.getComm())
        self.snes.setOptionsPrefix("couple_")
        self.snes.setFunction(self._residual, self.F)
        self.snes.setJacobian(self._jacobian, mech.J, mech.P)
        self.snes.setTolerances(rtol=1e-10, atol=self.ATOL * mech.F0, max_it=self.MAX_IT)
        lat = sim.lat
        small = lat.Nx * lat.Ny <= DIRECT_MAX_PORES
        pc = ("cholesky" if lat.mpi.size == 1 else "redundant") if small else "gamg"
        defaults = {"snes_mf_operator": "", "ksp_type": "gmres", "pc_type": pc}
        if pc == "redundant":
            defaults["redundant_pc_type"] = "cholesky"
        self._release_defaults = with_defaults(self.snes, "couple_", defaults,
                                               at_setup=("redundant_pc_type",))
        self.max_it = self.snes.getTolerances()[3]  # MAX_IT, or -couple_snes_max_it
        self.result = None
        self.its_total = self.solves = self.set_changes = self.residuals = 0
        self.continued = 0  # solves that went on by continuation
        self.lam, self.f_start = 1.0, None  # the continuation's load factor and base force
        # pseudo-time relaxation (see _relax): shift sigma K0 towards the anchor displacement
        self.shift, self._anchor = 0.0, mech.u.duplicate()
        self.snapped = False  # did the last solve?
        self.relax_log = None  # (pseudo steps, |F| / F(h0), displacement) of the last one
        opts = PETSc.Options("couple_")
        self.relax_max_it = opts.getInt("relax_max_it", self.RELAX_STEPS)  # <= 0: none
        self.relax_monitor = opts.getBool("relax_monitor", False)
        self.reached = None  # after a failed continuation: how far it got (see solve)

    def _residual(self, snes, X, F):
        sim, mech = self.sim, self.sim.mech
        r = mech.try_radii(sim.r0, X.getArray(readonly=True))
        if r is None:
            # a trial past a physical limit (a spring contracted past 2a): tell the line
            # search this is no place to go (a residual it will reject), on every rank
            F.set(1e10 * mech.F0)
            return
        sim.set_radii(r)
        sim.pressure.set_radii(sim.r_vec)
        before = sim.pressure.active.copy()
        self.residuals += 1
        res = sim.pressure.solve(sim.P_inj, sim.percolated)
        self.set_changes += sim.lat.mpi.allreduce(
            bool((sim.pressure.active != before).any()), op=MPI.LOR)
        sim.P_inj, self.result = res.P_inj, res
        mech.set_pressure(sim.lat.pore_values_ghosts(res.p, box=True))
        if self.lam < 1.0:
            # part of the way from the force the solid balanced at the step's start
            mech.force *= self.lam
            mech.force += (1.0 - self.lam) * self.f_start
        mech.residual_at(X, F)
        if self.shift:
            F.axpy(self.shift * mech.K0, X)
            F.axpy(-self.shift * mech.K0, self._anchor)

    def _jacobian(self, snes, X, J, P):
        mech = self.sim.mech
        mech.jacobian_at(X)
        if self.shift:
            P.shift(self.shift * mech.K0)
        if J != P:
            J.assemble()

    #: Continuation (see :meth:`solve`): first and smallest load increments.
    LAM_FIRST = 0.25
    LAM_MIN = 1e-3
    #: Newton iterations an increment may take (it starts next to its solution).
    LAM_MAX_IT = 20

    def solve(self, u_start, f_start, u_loop=None):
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
        relaxed at the step's load (:meth:`_relax`, up to ``-couple_relax_max_it``
        pseudo-time steps); if that reaches an equilibrium the solve returns it
        (``self.snapped``), otherwise ``self.reached`` gains the relaxation's account
        (empty if it was switched off) and the solve raises.

        Parameters
        ----------
        u_start : ndarray
            This rank's block of the displacement at the step's start.
        f_start : ndarray
            The pore-pressure force the solid balanced there (``mech.force``).
        u_loop : ndarray, optional
            The solid's last equilibrium in the loop (its block), tried first.

        Returns
        -------
        res : PressureResult
            The pressure solved on the final radii.
        its : int
            Newton iterations (all attempts).

        Raises
        ------
        ConvergenceError
            With the converged reason and the iteration counts of the last attempt.
        """
        sim, mech = self.sim, self.sim.mech
        self.set_changes, self.reached, self.snapped = 0, None, False
        self.f_start = f_start
        its = 0
        try:
            same = u_loop is not None and np.array_equal(u_loop, u_start)
            its += self._direct(None if same else u_loop, u_start)
        except ConvergenceError as direct:
            self.continued += 1
            lam, dlam, good = 0.0, self.LAM_FIRST, u_start.copy()
            before, step = good, 1.0  # the last accepted increment: from, and its size
            rates = []
            while lam < 1.0:
                target = min(1.0, lam + dlam)
                self.X.setArray(good)
                changes, residuals = self.set_changes, self.residuals
                try:
                    its += self._newton(target, min(self.LAM_MAX_IT, self.max_it))
                except ConvergenceError as exc:
                    its += exc.iterations
                    dlam /= 2.0
                    if dlam < self.LAM_MIN:
                        self.X.setArray(good)
                        self._before.setArray(before)
                        # in the last, smallest increment: did the meniscus set switch?
                        switches = (self.set_changes - changes, self.residuals - residuals,
                                    target - lam)
                        self.reached = (lam, rates[-3:],
                                        mech.next_to_open(self.X, self._before, step)[0],
                                        switches)
                        snap_its, why_not = self._snap(good)
                        its += snap_its
                        if why_not is None:
                            self.snapped = True
                            break
                        self.reached += (why_not,)
                        raise ConvergenceError(
                            direct.solver, direct.reason, its,
                            f"{direct.detail}; continued from the step's start, the "
                            f"equilibrium branch ends at lam = {lam:.4g}") from exc
                    continue
                now = self.X.getArray(readonly=True)
                move = self._largest_move(now, good)
                rates.append(move / (target - lam) / sim.cfg.h0)
                before, good, step, lam = good, now.copy(), target - lam, target
                dlam *= 2.0
        finally:
            self.lam = 1.0
        # the state of the final iterate: its pressure, then the solid there
        self._residual(None, self.X, self.F)
        self.X.copy(mech.u)
        r, sim.h = mech.radii(sim.r0)
        sim.set_radii(r)
        return self.result, its

    #: Relaxation past a branch's end (see :meth:`_relax`): the first pseudo-time shift
    #: (units of K(h0) per displacement: a step as stiff as one more contact at h0), the
    #: pseudo steps at most, Newton iterations a step, and the shift past which the steps
    #: move nothing.
    RELAX_SHIFT = 1.0
    RELAX_STEPS = 500
    RELAX_NEWTON_IT = 10
    RELAX_SHIFT_MAX = 1e8
    RELAX_SHIFT_MIN = 1e-6

    def _largest_move(self, u, u_from):
        """``max |u - u_from|`` over all ranks (blocks of this rank given)."""
        return self.sim.lat.mpi.allreduce(float(np.max(np.abs(u - u_from), initial=0.0)),
                                          op=MPI.MAX)

    def _snap(self, good):
        """Relax from the branch's end ``good`` (:meth:`_relax`): ``(iterations, why not)``,
        ``why not`` None where it reached an equilibrium, "" where it is switched off
        (``-couple_relax_max_it 0``); otherwise ``self.X`` is back at ``good``."""
        if self.relax_max_it <= 0:
            return 0, ""
        try:
            return self._relax(good), None
        except ConvergenceError as stuck:
            self.X.setArray(good)
            return stuck.iterations, stuck.detail

    def _true_norm(self):
        """|F| at ``self.X``, the step's full load, no pseudo-time term (a pressure solve)."""
        self.lam, self.shift = 1.0, 0.0
        self._residual(None, self.X, self.F)
        return self.F.norm()

    def _relax(self, start):
        """Overdamped relaxation at the step's load from ``start`` to an equilibrium.

        Pseudo-transient continuation (Kelley and Keyes 1998): each pseudo-time step is a
        backward-Euler step of ``sigma K(h0) du/dtau = -F(u)``, solved by a few Newton
        iterations on ``F(u) + sigma K(h0) (u - u_k)``. ``sigma`` halves after a step that
        converged (times ``|F_(k+1)| / |F_k|`` where that grew: switched evolution
        relaxation) and grows tenfold after one that did not, so the steps grow into
        Newton's as the state settles; below :attr:`RELAX_SHIFT_MIN` Newton proper is
        tried. Where the quasi-static path of equilibria ends (a fold, where the solid
        snaps; a switch Newton cannot cross) this is the jump of a damped solid, to the
        equilibrium its descent reaches (README model note 15).

        Returns
        -------
        int
            Newton iterations.

        Raises
        ------
        ConvergenceError
            No equilibrium within ``-couple_relax_max_it`` (default :attr:`RELAX_STEPS`)
            pseudo-time steps; its detail says
            how far |F| fell, how far the solid moved, and where the residual is largest.
        """
        mech, h0 = self.sim.mech, self.sim.cfg.h0
        self.X.setArray(start)
        fnorm = first = lowest = self._true_norm()
        sigma, its, moved, k = self.RELAX_SHIFT, 0, 0.0, 0
        self.relax_log = None
        while k < self.relax_max_it and sigma <= self.RELAX_SHIFT_MAX:
            k += 1
            self.X.copy(self._anchor)
            self.shift = sigma
            try:
                self.snes.setTolerances(max_it=self.RELAX_NEWTON_IT)
                self.snes.solve(None, self.X)
            finally:
                self.shift = 0.0
                self.snes.setTolerances(max_it=self.max_it)
            its += self.snes.getIterationNumber()
            reason = self.snes.getConvergedReason()
            new = self._true_norm()
            if not np.isfinite(new) or new >= 1e9 * mech.F0:
                # past a physical limit (a spring contracted past 2a): shorter steps
                self._anchor.copy(self.X)
                sigma *= 10.0
                continue
            moved = self._largest_move(self.X.getArray(readonly=True), start) / h0
            if self.relax_monitor:
                PETSc.Sys.Print(f"  relax {k}: shift {sigma:.3e} K(h0), |F| "
                                f"{new / mech.F0:.3e} F(h0), moved {moved:.4g} h0, "
                                f"reason {reason}", comm=self.X.getComm())
            lowest = min(lowest, new)
            if new <= self.ATOL * mech.F0:
                self.relax_log = (k, new / mech.F0, moved)
                return its
            # longer steps while they converge; shorter where |F| grows fast, or after a
            # step that did not converge
            sigma *= 0.5 * max(1.0, new / fnorm) if reason > 0 else 10.0
            fnorm = new
            if sigma < self.RELAX_SHIFT_MIN:
                here = self.X.getArray(readonly=True).copy()
                try:
                    its += self._newton(1.0)
                except ConvergenceError as exc:
                    its += exc.iterations
                    self.X.setArray(here)
                    sigma = 1e3 * self.RELAX_SHIFT_MIN  # some pseudo steps before the next
                else:
                    self.relax_log = (k, self._true_norm() / mech.F0, moved)
                    return its
        self._true_norm()  # the residual where it ended, for the message
        where = mech.worst_residual(self.X, self.F, "it finds no position where that "
                                    "pressure's force vanishes")
        self.relax_log = (k, fnorm / mech.F0, moved)
        raise ConvergenceError(
            "coupled relaxation (couple_ SNES)", reason, its,
            f"{k} pseudo-time steps at the step's load from |F| = {first / mech.F0:.3g} "
            f"F(h0) get |F| down to {lowest / mech.F0:.3g} F(h0) at best and end at "
            f"{fnorm / mech.F0:.3g} F(h0), the solid having moved up to {moved:.3g} h0; "
            f"{where}")

    def _direct(self, *starts):
        """Newton at the step's load from each start in turn (None: skipped) until one
        converges; its iterations, or the last failure."""
        its, failed = 0, None
        for u in starts:
            if u is None:
                continue
            self.X.setArray(u)
            try:
                return its + self._newton(1.0)
            except ConvergenceError as exc:
                its, failed = its + exc.iterations, exc
        raise ConvergenceError(failed.solver, failed.reason, its, failed.detail)

    def _newton(self, lam, max_it=None):
        """One Newton solve at load factor ``lam`` from ``self.X``; raise on failure."""
        mech = self.sim.mech
        self.lam = lam
        self.snes.setTolerances(max_it=self.max_it if max_it is None else max_it)
        self.snes.solve(None, self.X)
        self._release_defaults()  # the first solve has read them (a no-op after)
        reason, its = self.snes.getConvergedReason(), self.snes.getIterationNumber()
        self.its_total += its
        self.solves += 1
        mech.refresh_preconditioner()  # its matrices now hold this solve's last Jacobian
        if reason <= 0:
            raise ConvergenceError(
                "coupled Newton (couple_ SNES)", reason, its,
                f"|F| = {self.snes.getFunctionNorm():.3e} N (F(h0) = {mech.F0:.3e} N), "
                f"linear its {self.snes.getLinearSolveIterations()}, meniscus set changed "
                f"in {self.set_changes} of its pressure solves")
        return its

    def destroy(self):
        """Free the PETSc objects."""
        self._release_defaults()
        for obj in (self.snes, self.F, self.X, self._before, self._anchor):
            obj.destroy()
