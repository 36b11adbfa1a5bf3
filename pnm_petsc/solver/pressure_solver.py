"""How the pore pressures are solved (MODEL.md sections 4-5): KSP, prefix ``pressure_``.

The meniscus law makes the problem piecewise linear. For a fixed set of flowing menisci
``p = P_inj phi + psi`` (one matrix, one preconditioner setup). The set is iterated to
its fixed point at fixed ``P_inj`` (semismooth Newton, :class:`.MeniscusSet`), and
``P_inj`` is then set by Newton on the piecewise-linear, convex ``Q(P_inj) = P_inj Q1 +
Qpsi`` until ``Q = q``: MODEL.md section 5's two-solve path. Where the four inlet pores
are the only ones held at ``P_inj`` (``mu_in > 0``) ``P_inj`` is by default an unknown of
the same solve instead (:mod:`.inlet`, the bordered system; docs/model-notes.md note
19): the set is iterated at the rate ``q`` itself, one solve an assembly, no ``phi``. The
two-solve path stays for ``mu_in = 0`` (every invaded pore held), for a set iteration that
leaves no meniscus flowing in a cluster that does not percolate (the bordered system is
then singular; the seal pressure of section 5 needs ``phi``), and with
``-pressure_bordered false``. The solver's choices: CG on the true residual (the pores' flux
imbalance), a preconditioner chosen by size (:func:`.options.factor_choice`) and lagged
across assemblies (:class:`.options.LagBudget`), loose solves while the set settles.
"""

import numpy as np
from mpi4py import MPI
from petsc4py import PETSc

from ..model.errors import ConvergenceError, PhysicsError
from .inlet import InletNode
from .lattice import grid_view
from .meniscus_set import MeniscusSet
from .options import (
    SERIAL_DIRECT_MAX_PORES,
    LagBudget,
    factor_choice,
    no_defaults_to_release,
    with_defaults,
)

#: The redundant solve of small parallel networks: the serial default, on every rank.
REDUNDANT_DEFAULTS = {
    "redundant_pc_type": "cholesky",
    "redundant_pc_factor_mat_ordering_type": "nd",
}

#: With ``-pressure_pc_type hypre``: the fastest BoomerAMG setup on this machine
#: (../shared/PETSC-NOTES.md).
HYPRE_DEFAULTS = {
    "pc_hypre_boomeramg_coarsen_type": "HMIS",
    "pc_hypre_boomeramg_interp_type": "ext+i",
    "pc_hypre_boomeramg_P_max": "4",
    "pc_hypre_boomeramg_agg_nl": "1",
}

#: A rebuilt GAMG hierarchy must not depend on the previous one, so that a restart (whose
#: first hierarchy is new) continues exactly like the uninterrupted run.
GAMG_DEFAULTS = {"pc_gamg_reuse_interpolation": "false"}

#: Extra CG iterations (over the count right after a rebuild) that a lagged preconditioner
#: may cost before it is rebuilt. Factors: 5 (case A, 500 steps, pressure KSP time 4.2 s
#: with 5, 4.6 s with 10 or 20, 5.0 s with 40); an AMG setup costs about 20 iterations of
#: its solve (../shared/PETSC-NOTES.md).
PC_LAG_BUDGET = {"cholesky": 5, "redundant": 5, "lu": 5}
PC_LAG_BUDGET_AMG = 20

#: Tolerance of a solve of ``p`` whose set may still change (model note 14): the set it
#: settles on is then confirmed on a solve at the KSP's own tolerance. 2 ranks, GAMG,
#: case A: 256 x 256 (40 steps) 31.3 -> 29.1 s, 512 x 512 (10 steps) 39.0 -> 34.1 s,
#: 1024 x 1024 (8 steps) 152.4 -> 149.3 s.
LOOSE_RTOL = 1e-4

#: Tolerance of the solves of a coupling iteration whose pressures only drive the solid
#: (``-pressure_drive_rtol``, docs/model-notes.md note 20): the set is accepted once it
#: holds on such a solve, with no confirming solve and no flow-balance test; the loop ends
#: only on an exact one.
DRIVE_RTOL = 1e-6

SET_ITS_MAX = 2000
Q_RTOL = 1e-10  # flow-rate tolerance (MODEL.md section 5)
NEWTON_MAX_IT = 100
#: Bordered solves: re-solves, each 100x tighter, that may bring the inlet's flow balance
#: within Q_RTOL before the two-solve path takes over.
BORDER_TIGHTEN = 2


class PressureSolver:
    """Pressures at the injection rate for a :class:`~.pressure_problem.PressureProblem`.

    Parameters
    ----------
    problem : PressureProblem
        The equations (matrix, right-hand sides, throat classes, the flowing set).
    cfg : Config
        Resolved configuration.
    """

    def __init__(self, problem, cfg):
        self.problem, self.cfg, self.lat = problem, cfg, problem.lat
        opts = PETSc.Options("pressure_")
        #: ``-pressure_bordered false``: ``P_inj`` by two solves and Newton always
        #: (MODEL.md section 5 literally); by default an unknown of one solve (:mod:`.inlet`)
        #: where only the inlet is held at it (``mu_in > 0``).
        self.bordered = cfg.mu_in > 0 and opts.getBool("bordered", True)
        if self.bordered:
            problem.border(InletNode(self.lat, cfg))
        #: solves of each path (bordered, two-solve) since the start
        self.path_solves = [0, 0]
        da = self.lat.pore_da
        self.b_p, self.x_p = da.createGlobalVec(), da.createGlobalVec()
        self.phi, self.psi = da.createGlobalVec(), da.createGlobalVec()
        self.phi.set(0.0)
        self.psi.set(0.0)
        #: Deformed pores: the :class:`~.volumes.Storage` each solve takes its source from.
        self.storage = None
        self.ksp = self._make_ksp()
        self._phi_current = False
        #: ``-pressure_pc_lag_budget N``: rebuild the preconditioner when the extra CG
        #: iterations since its last build exceed N (0: at every assembly).
        default = PC_LAG_BUDGET.get(self.ksp.getPC().getType())
        if default is None:
            default = PC_LAG_BUDGET_AMG
        else:
            # A factorization costs more solves' worth the larger the network (its setup
            # grows faster than its triangular solves).
            default = max(default, round(default * np.sqrt(cfg.Nx * cfg.Ny / 6400)))
        self.lag = LagBudget(opts.getInt("pc_lag_budget", default))
        #: ``-pressure_loose_rtol r``: the tolerance of the solves of ``p`` whose meniscus
        #: set is still settling (0: every solve at the KSP's rtol); by default LOOSE_RTOL
        #: with an iterative preconditioner, 0 with a factorization (whose solves take a
        #: few iterations whatever the tolerance).
        direct = self.ksp.getPC().getType() in PC_LAG_BUDGET
        self.loose_rtol = opts.getReal("loose_rtol", 0.0 if direct else LOOSE_RTOL)
        self._rtol = self.ksp.getTolerances()[0]  # the KSP's own (its options read)
        if self.loose_rtol <= self._rtol:
            self.loose_rtol = 0.0  # no looser than every solve: nothing to gain
        #: ``-pressure_drive_rtol r``: the tolerance of the pressures that only drive the
        #: solid (:meth:`solve`'s ``drive``; 0: every solve exact). Bordered path only; by
        #: default with an iterative preconditioner (a factor's solves take a few
        #: iterations whatever the tolerance: 80 x 80 ran no faster with it).
        self.drive_rtol = opts.getReal("drive_rtol", 0.0 if direct else DRIVE_RTOL)
        if self.drive_rtol <= self._rtol or not self.bordered:
            self.drive_rtol = 0.0
        self.set_rule = MeniscusSet(self.lat.mpi, problem.throat_id)

    def _make_ksp(self):
        ksp = PETSc.KSP().create(comm=self.lat.comm)
        ksp.setOptionsPrefix("pressure_")
        ksp.setOperators(self.problem.A)
        ksp.setType(PETSc.KSP.Type.CG)
        # The true residual is the flux imbalance of the pores: test that, not the
        # preconditioned one (same iterations here, 100x better conservation at small q).
        ksp.setNormType(PETSc.KSP.NormType.UNPRECONDITIONED)
        # A warm start from a quite different right-hand side is no divergence: no dtol.
        ksp.setTolerances(rtol=1e-10, atol=1e-300, divtol=1e300, max_it=2000)
        ksp.setInitialGuessNonzero(True)
        pc = ksp.getPC()
        choice = factor_choice(self.cfg.Nx * self.cfg.Ny, self.lat.mpi.size,
                               SERIAL_DIRECT_MAX_PORES)
        if choice == "serial":
            pc.setType(PETSc.PC.Type.CHOLESKY)
            pc.setFactorOrdering(PETSc.Mat.OrderingType.ND)
        elif choice == "redundant":
            pc.setType(PETSc.PC.Type.REDUNDANT)
        else:
            pc.setType(PETSc.PC.Type.GAMG)
        ksp.setFromOptions()
        defaults = {PETSc.PC.Type.HYPRE: HYPRE_DEFAULTS,
                    PETSc.PC.Type.GAMG: GAMG_DEFAULTS,
                    PETSc.PC.Type.REDUNDANT: REDUNDANT_DEFAULTS}.get(pc.getType())
        self._release_defaults = no_defaults_to_release
        if defaults:
            self._release_defaults = with_defaults(pc, "pressure_", defaults,
                                                   at_setup=REDUNDANT_DEFAULTS)
        return ksp

    def set_state(self, kind, s, p_trapped):
        """The invasion state the pressures are solved for (the problem's; exchanges
        ghosts)."""
        self.problem.set_state(kind, s, p_trapped)

    def set_radii(self, r_vec):
        """The throat radii the pressures are solved on (the problem's)."""
        self.problem.set_radii(r_vec)

    @property
    def active(self):
        """The flowing menisci ``(4, nx, ny)`` (the problem's set)."""
        return self.problem.active

    @property
    def pc_lag(self):
        """Whether the preconditioner is lagged across assemblies."""
        return self.lag.enabled

    @property
    def noise_stops(self):
        """Set iterations ended on a meniscus flipping straight back."""
        return self.set_rule.noise_stops

    def refresh_preconditioner(self):
        """Build the preconditioner afresh at the next solve."""
        self.lag.refresh()

    # ------------------------------------------------------------------ linear solves
    def _assemble(self, bordered=False):
        if bordered != self.problem.bordered:
            self.lag.refresh()  # the other system's preconditioner is no good for this one
        self.problem.assemble(bordered)
        self._phi_current = False

    def _solve_p(self, P, rtol=None, warm=True):
        """Pressures ``p`` at injection pressure ``P`` for the assembled set: one solve
        (to ``rtol`` if given; ``warm = False`` goes on from the ``p`` in ``x_p``)."""
        pr = self.problem
        self.b_p.waxpy(P, pr.b_phi, pr.b_psi)
        if warm:
            self.x_p.waxpy(P, self.phi, self.psi)  # the last solution, as the warm start
        self._ksp_solve(self.b_p, self.x_p, "p", rtol)
        self.p_f = self.lat.pore_ghosts(self.x_p)
        self._p_at = P

    def _solve_bordered(self, rtol=None):
        """One solve of the bordered system from the ``p`` in ``x_p`` (``k0`` holds
        ``P_inj``): ``p`` (every inlet pore at ``P_inj``) and ``P_inj`` (global)."""
        inlet = self.problem.inlet
        own = (self.lat.nx, self.lat.ny)
        inlet.sibling_values(grid_view(self.x_p.getArray(), 1, *own), 0.0)  # identity rows
        self._ksp_solve(self.problem.b_inj, self.x_p, "bordered p", rtol)
        x = grid_view(self.x_p.getArray(), 1, *own)
        P = self.lat.mpi.allreduce(float(x[inlet.k0_local]) if inlet.k0_owned else 0.0)
        inlet.sibling_values(x, P)
        self.p_f = self.lat.pore_ghosts(self.x_p)
        self._p_at = P
        return P

    def _converge_bordered(self, P_guess, q, percolated, accept=None):
        """The flowing set and ``P_inj`` at the rate ``q`` by bordered solves (one a set
        iteration, loose ones as in :meth:`_converge_set`), until the set holds on a full
        solve and the inlet's flow balance meets MODEL.md's tolerance. Returns ``P_inj``,
        or None where this path cannot go on: a set with no flowing meniscus in a cluster
        that does not percolate makes the system singular (sealed, the two-solve path's
        case), or the balance stays outside its tolerance.

        With ``accept`` (the pressures only drive the solid: ``drive_rtol``) the solves stop
        there (or at the looser ``loose_rtol`` while the set settles) and the set is
        accepted once it holds on one no looser than ``accept``: no full solve, no
        flow-balance test."""
        pr, rule = self.problem, self.set_rule
        sealed_ok = percolated or pr.split_held > 0
        # the warm start: the last pressures at this P_inj, k0 carrying it (a function of
        # what a checkpoint keeps, like everything a solve starts from)
        self.x_p.waxpy(P_guess, self.phi, self.psi)
        if (not sealed_ok and pr.n_flowing() == 0
                and not self._seed_meniscus(P_guess, self.lat.pore_ghosts(self.x_p))):
            return None
        rule.start()
        loose, tighten, rtol, P = False, 0, accept, P_guess
        for it in range(SET_ITS_MAX):
            if pr.dirty or not pr.bordered:
                # (the first set has just been checked, or seeded)
                if it > 0 and not sealed_ok and pr.n_flowing() == 0:
                    return None
                self._assemble(bordered=True)
                loose = self.loose_rtol > max(rtol or 0.0, self._rtol) and rule.falling
                P = self._solve_bordered(self.loose_rtol if loose else rtol)
            elif loose or tighten:
                P = self._solve_bordered(rtol)  # confirm (or tighten) from there
                loose = False
            self._set_its += 1
            new, violated = rule.update(pr.active, pr.across(self.p_f), pr.Pc, pr.meniscus)
            if violated == 0:
                if loose:
                    continue
                if accept is not None:
                    return P  # drives the solid only: the loop ends on an exact solve
                Q, scale = self._inlet_flow(P)
                if abs(Q - q) <= Q_RTOL * max(q, scale):
                    return P
                if tighten == BORDER_TIGHTEN:
                    return None
                tighten += 1
                rtol = self._rtol * 0.01**tighten
                continue
            tighten, rtol = 0, accept
            pr.set_active(new)
        raise ConvergenceError("meniscus active set", "cycling", self._set_its,
                               f"P_inj = {P:.6g} Pa (bordered)")

    def _seed_meniscus(self, P, p_f):
        """Start a set that no meniscus drains with the one closest to giving way when the
        invaded pores stand at ``P`` (invasion percolation's pick, on the defending
        pressures of frame ``p_f``): the bordered system is then regular, and the set
        iteration corrects the guess. False if there is no meniscus."""
        pr = self.problem
        c, n = pr.lat.center(p_f), pr.lat.neighbours(p_f)
        p_def = np.where(pr.inv_c, n, c[None])
        drive = np.where(pr.meniscus, P - p_def - pr.Pc, -np.inf)
        at = np.unravel_index(np.argmax(drive), drive.shape) if drive.size else None
        mine = (-np.inf, 0) if at is None else (float(drive[at]), -int(pr.throat_id[at]))
        best, neg_id = self.lat.mpi.allreduce(mine, op=MPI.MAX)
        if not np.isfinite(best):
            return False
        pr.set_active(pr.active | (pr.meniscus & (pr.throat_id == -neg_id)))
        return True

    def _inlet_flow(self, P):
        """The flow out of the inlet on the last solve's pressures, and the largest of the
        terms that cancel in it (MODEL.md section 5's tolerance scale)."""
        # (phi = 0, psi = p: sum g and -sum g p_t - S)
        g_all, q_nb = self.problem.rate_flow(np.zeros_like(self.p_f), self.p_f)
        return P * g_all + q_nb, max(abs(P * g_all), abs(q_nb))

    def _solve_phi(self):
        """``phi`` for the converged set, and ``psi = p - P phi`` from the same ``p``."""
        self._ksp_solve(self.problem.b_phi, self.phi, "phi")
        self.psi.waxpy(-self._p_at, self.phi, self.x_p)
        self.phi_f = self.lat.pore_ghosts(self.phi)
        self.psi_f = self.lat.pore_ghosts(self.psi)
        self._phi_current = True

    def _ksp_solve(self, b, x, name, rtol=None):
        """One CG solve with the preconditioner lagged across assemblies (to ``rtol`` if
        given, else the KSP's own).

        Between assemblies only a few throats change, so the factor (or AMG hierarchy) of an
        earlier matrix stays a good preconditioner; it is rebuilt once the iterations it
        lost since its last build exceed the lag budget (or when it fails).
        """
        self.ksp.setTolerances(rtol=self._rtol if rtol is None else rtol)
        try:
            if b.norm(PETSc.NormType.INFINITY) == 0.0:
                x.set(0.0)
                return
            pc = self.ksp.getPC()
            fresh = self.lag.take()
            pc.setReusePreconditioner(not fresh)
            self.ksp.solve(b, x)
            self._release_defaults()  # the first solve has read them (a no-op after)
            reason = self.ksp.getConvergedReason()
            n = its = self.ksp.getIterationNumber()
            if reason < 0 and not fresh:
                # A lagged preconditioner gave up: rebuild it and solve again.
                pc.setReusePreconditioner(False)
                fresh = True
                self.ksp.solve(b, x)
                reason = self.ksp.getConvergedReason()
                n = self.ksp.getIterationNumber()
                its += n
            pc.setReusePreconditioner(True)
            self._ksp_its += its
            self._solves += 1
            if reason < 0:
                if fresh:
                    self.lag.refresh()  # as before this solve: the next one builds it again
                raise ConvergenceError("pressure KSP", reason, n,
                                       f"{name} solve, residual {self.ksp.getResidualNorm():.3e}")
            self.lag.record(n, fresh)
        finally:
            self.ksp.setTolerances(rtol=self._rtol)

    # ------------------------------------------------------------------ the set
    def _converge_set(self, P):
        """Iterate the flowing set to its fixed point at ``P``; ``phi, psi`` are then current.

        Each set iteration needs only ``p`` at this ``P`` (one solve); ``phi`` is solved once
        the set has settled and ``psi`` follows from ``p`` (one solve more), so a set that
        settles after ``k`` assemblies costs ``k + 1`` solves rather than ``2 k``.

        With an iterative preconditioner, a solve of ``p`` after an assembly stops at
        ``loose_rtol`` (1e-4) while each update lowers the violations: while the set
        changes, its pressures only decide the next set. Once a set holds on such a solve,
        ``p`` is solved again to the KSP's tolerance from there, and the set is checked on
        that: the loop ends only on a set that holds on a full solve, so its fixed point is
        the same. Once the violations stop falling the solves are full ones: on 1024 x 1024
        case A the loose solves' error alone kept the all-at-once update from settling (27
        set iterations where full solves took 9).
        """
        pr, rule = self.problem, self.set_rule
        rule.start()
        loose = False
        for _ in range(SET_ITS_MAX):
            if pr.dirty or pr.bordered:
                self._assemble()
                # loose while the violations fall; a stall may be the loose solve's error
                loose = self.loose_rtol > 0.0 and rule.falling
                self._solve_p(P, self.loose_rtol if loose else None)
            elif loose:
                # the set held on a loose solve: confirm it on a full one, from there
                self._solve_p(P, warm=False)
                loose = False
            self._set_its += 1
            if self._phi_current:
                dp = P * pr.across(self.phi_f) + pr.across(self.psi_f)
            else:
                dp = pr.across(self.p_f)  # p was solved at this P
            new, violated = rule.update(pr.active, dp, pr.Pc, pr.meniscus)
            if violated == 0:
                if not loose:
                    break
                continue
            pr.set_active(new)
        else:
            raise ConvergenceError("meniscus active set", "cycling", self._set_its,
                                   f"P_inj = {P:.6g} Pa")
        if not self._phi_current:
            self._solve_phi()

    # ------------------------------------------------------------------ the solve
    def solve(self, P_guess, percolated=False, drive=False):
        """Pressures at the injection rate ``q`` for the current state and radii.

        Parameters
        ----------
        P_guess : float
            Starting injection pressure (the previous solve's).
        percolated : bool
            Whether an invaded pore touches the outlet (then the cluster is never sealed).
        drive : bool, optional
            The pressures only drive the solid (a coupling iteration the loop will not end
            on): on the bordered path the solves stop at ``drive_rtol`` and the result is
            marked ``exact = False`` (docs/model-notes.md note 20). The two-solve path is
            always exact.

        Returns
        -------
        PressureResult

        Raises
        ------
        ConvergenceError
            The KSP, the set iteration or the injection-pressure Newton did not converge.
        PhysicsError
            No flow path from the inlet, or a sealed cluster no meniscus of which can move.
        """
        pr = self.problem
        if self.storage is not None:
            self.storage.apply(pr)
        q = pr.rate()  # the pores held at P_inj keep their own storage out of it
        self._ksp_its = self._solves = self._set_its = 0
        P = float(P_guess)
        if self.bordered:
            drive = drive and self.drive_rtol > 0.0
            P_b = self._converge_bordered(P, q, percolated,
                                          self.drive_rtol if drive else None)
            if P_b is not None:
                self.path_solves[0] += 1
                # psi such that P phi + psi is p: the two-solve path's warm start
                self.psi.waxpy(-P_b, self.phi, self.x_p)
                self._P, self._lag_of, self._p_final = P_b, None, self.p_f
                res = pr.result_of(P_b, self.p_f, pr.n_flowing(),
                                   (self._ksp_its, self._solves, 0, self._set_its))
                res.exact = not drive
                return res
        self.path_solves[1] += 1
        Q = float("nan")
        self._converge_set(P)
        newton, converged = 0, False
        while newton < NEWTON_MAX_IT:
            newton += 1
            n_active = pr.n_flowing()
            # (a sealed cluster, but with the held pores' fixed-stress term the rate is met
            # by their growth: no pumping to the weakest meniscus then)
            if n_active == 0 and not percolated and not pr.split_held:
                P = pr.seal_pressure(self.phi_f, self.psi_f)
                self._converge_set(P)
                continue
            Q1, Qpsi = pr.rate_flow(self.phi_f, self.psi_f)
            if Q1 <= 0.0:
                raise PhysicsError(f"no flow path from the inlet (Q1 = {Q1:.3e})")
            Q = P * Q1 + Qpsi
            if abs(Q - q) <= Q_RTOL * max(q, abs(P * Q1), abs(Qpsi)):
                converged = True
                break
            P = (q - Qpsi) / Q1
            self._converge_set(P)
        if not converged:
            raise ConvergenceError("injection-pressure Newton", "max_it", NEWTON_MAX_IT,
                                   f"P_inj = {P:.6g} Pa, Q = {Q:.6e}, q = {q:.6e}")
        self._P, self._lag_of = P, None
        self._p_final = P * self.phi_f + self.psi_f
        return pr.result_of(P, self._p_final, n_active,
                            (self._ksp_its, self._solves, newton, self._set_its))

    def lagged(self, new):
        """The last solve's pressures, updated at the pores invaded since (``new``), on the
        current state (see :meth:`PressureProblem.lagged`): ``(PressureResult, relative
        error)``. The first call after a solve starts from that solve's pressures."""
        if self._lag_of is not self._P:
            self._p_lag, self._lag_of = self._p_final, self._P
        res, error, self._p_lag = self.problem.lagged(self._P, self._p_lag, new)
        return res, error

    # ------------------------------------------------------------------ checkpoint
    def checkpoint(self):
        """``(scalars, fields)`` of a checkpoint: fields ``name -> (kind, owned values,
        dtype)``.

        ``phi`` and ``psi`` are the warm start of the next solve (a restart from them
        iterates exactly as the uninterrupted run), the active set its first guess.
        """
        own = (self.lat.nx, self.lat.ny)
        fields = dict(
            phi=("pore", grid_view(self.phi.getArray(readonly=True), 1, *own), np.float64),
            psi=("pore", grid_view(self.psi.getArray(readonly=True), 1, *own), np.float64))
        for d, name in enumerate("WESN"):
            fields[f"active_{name}"] = ("pore", self.problem.active[d], np.int8)
        return {}, fields

    def restore(self, ck):
        """Put back what :meth:`checkpoint` saved (a :class:`~.checkpoint.CheckpointFile`).

        Call after the state has been given to the problem (:meth:`set_state`): the set is
        kept on the throats that are menisci.
        """
        own = (self.lat.nx, self.lat.ny)
        for name, vec in (("phi", self.phi), ("psi", self.psi)):
            grid_view(vec.getArray(), 1, *own)[...] = ck.field(name, "pore")
        active = np.stack([ck.field(f"active_{name}", "pore") != 0 for name in "WESN"])
        self.problem.set_active(active & self.problem.meniscus)

    def destroy(self):
        """Free the PETSc objects (the problem's too)."""
        self._release_defaults()
        for obj in (self.ksp, self.phi, self.psi, self.b_p, self.x_p):
            obj.destroy()
        self.problem.destroy()


__all__ = ["LOOSE_RTOL", "PressureSolver", "Q_RTOL"]
