"""Pore pressures at constant injection rate (MODEL.md sections 3-5), prefix ``pressure_``.

The meniscus law ``q = g max(0, dp - Pc)`` (:func:`~pnm_petsc.model.physics.meniscus_flux`)
makes the problem piecewise linear. For a fixed set of flowing menisci the pressures are
affine in ``P_inj``: ``p = P_inj phi + psi`` (one matrix, one preconditioner setup, two
solves). The set is iterated to a fixed point at fixed ``P_inj`` (semismooth Newton), and
``P_inj`` is then set by Newton on the piecewise-linear, convex ``Q(P_inj) = P_inj Q1 + Qpsi``
until ``Q = q``.
"""

from dataclasses import dataclass

import numpy as np
from mpi4py import MPI
from petsc4py import PETSc

from ..model.errors import ConvergenceError, PhysicsError
from ..model.physics import (
    conductance,
    effective_viscosity,
    entry_pressure,
    meniscus_drive,
    meniscus_flux,
    plain_flux,
)
from .assembly import StencilMatrix
from .lattice import Lattice, grid_view
from .solver_defaults import (
    DIRECT_MAX_PORES,
    SERIAL_DIRECT_MAX_PORES,
    no_defaults_to_release,
    with_defaults,
)

# Pore kinds, one number per pore so that one ghost exchange carries the whole state.
FREE, FREE_INVADED, HELD_INJ, HELD_ZERO, TRAPPED = 0, 1, 2, 3, 4
OUTSIDE = -1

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

SET_BAND = 1e-9  # relative activity band of a meniscus (MODEL.md section 4)
#: All-at-once set updates that do not lower the violations below the fewest seen before
#: one meniscus flips at a time (Judice and Pires 1994 use 3).
SET_BLOCK_TRIES = 3
SET_ITS_MAX = 2000
Q_RTOL = 1e-10  # flow-rate tolerance (MODEL.md section 5)
SEAL_BUMP = 1e-8  # how far past the weakest entry pressure a sealed cluster is pumped


@dataclass
class PressureResult:
    """What one pressure solve gives the coupling loop and the time step."""

    P_inj: float
    p: np.ndarray  # owned pore pressures (nx, ny)
    fill_flux: np.ndarray  # invading-fluid flux into each owned pore (nx, ny), >= 0
    outflow: float  # invading fluid leaving through the outlet (global)
    n_active: int  # flowing menisci (global)
    ksp_its: int
    solves: int
    newton_its: int
    set_its: int
    v_num: float  # sum |q| v over throats carrying invading fluid (global, for Ca)
    v_den: float  # sum |q| over the same throats (global)


class PressureProblem:
    """Pressure solver owning the pore matrix, its KSP and the meniscus active set.

    Parameters
    ----------
    lattice : Lattice
        The distributed lattice.
    cfg : Config
        Resolved configuration.
    """

    def __init__(self, lattice, cfg):
        self.lat, self.cfg = lattice, cfg
        da = lattice.pore_da
        self._stencil = StencilMatrix(lattice.local_rows[:, None], lattice.local_cols,
                                      lattice.comm, da.createMatrix)
        self.A = self._stencil.mat
        self.A.setOption(PETSc.Mat.Option.NEW_NONZERO_ALLOCATION_ERR, True)
        self.A.setOption(PETSc.Mat.Option.SYMMETRIC, True)
        self.A.setOption(PETSc.Mat.Option.SPD, True)
        self.b_phi, self.b_psi = da.createGlobalVec(), da.createGlobalVec()
        self.b_p, self.x_p = da.createGlobalVec(), da.createGlobalVec()
        self.phi, self.psi = da.createGlobalVec(), da.createGlobalVec()
        self.phi.set(0.0)
        self.psi.set(0.0)
        shape4 = (4, lattice.nx, lattice.ny)
        # Global number of every throat of the owned pores (W, E, S, N), the same from
        # both sides: 2 (i + Nx j) for the x-throat east of pore (i, j), + 1 for the north.
        I, J, Nx = lattice.I.astype(np.int64), lattice.J.astype(np.int64), cfg.Nx
        self._throat_id = np.stack([2 * ((I - 1) + Nx * J), 2 * (I + Nx * J),
                                    2 * (I + Nx * (J - 1)) + 1, 2 * (I + Nx * J) + 1])
        self.active = np.zeros(shape4, dtype=bool)
        # Conductance scale of the assembled (dimensionless) matrix.
        self.g_ref = 4.0 * float(conductance(cfg.rbar, max(cfg.mu_in, cfg.mu_def), 2 * cfg.a))
        self.ksp = self._make_ksp()
        self._dirty = True
        self._phi_current = False
        self.kind = None
        opts = PETSc.Options("pressure_")
        #: ``-pressure_pc_lag_budget N``: rebuild the preconditioner when the extra CG
        #: iterations since its last build exceed N (0: at every assembly).
        default = PC_LAG_BUDGET.get(self.ksp.getPC().getType())
        if default is None:
            default = PC_LAG_BUDGET_AMG
        else:
            # A factorization costs more solves' worth the larger the network (its setup
            # grows faster than its triangular solves).
            default = max(default, round(default * np.sqrt(cfg.Nx * cfg.Ny / 6400)))
        self.pc_lag_budget = opts.getInt("pc_lag_budget", default)
        self.pc_lag = self.pc_lag_budget > 0
        #: ``-pressure_loose_rtol r``: the tolerance of the solves of ``p`` whose meniscus
        #: set is still settling (0: every solve at the KSP's rtol); by default LOOSE_RTOL
        #: with an iterative preconditioner, 0 with a factorization (whose solves take a
        #: few iterations whatever the tolerance).
        direct = self.ksp.getPC().getType() in PC_LAG_BUDGET
        self.loose_rtol = opts.getReal("loose_rtol", 0.0 if direct else LOOSE_RTOL)
        self._rtol = self.ksp.getTolerances()[0]  # the KSP's own (its options read)
        if self.loose_rtol <= self._rtol:
            self.loose_rtol = 0.0  # no looser than every solve: nothing to gain
        self._need_setup = True
        self._base_its = 1
        self._excess_its = 0
        self._setups = 0
        self.noise_stops = 0  # set iterations ended on a meniscus flipping back (see below)
        self.single_flips = 0  # set updates that flipped one meniscus (_update_set)
        self._fewest, self._tries, self._last_flip = np.inf, SET_BLOCK_TRIES, None

    def _make_ksp(self):
        ksp = PETSc.KSP().create(comm=self.lat.comm)
        ksp.setOptionsPrefix("pressure_")
        ksp.setOperators(self.A)
        ksp.setType(PETSc.KSP.Type.CG)
        # The true residual is the flux imbalance of the pores: test that, not the
        # preconditioned one (same iterations here, 100x better conservation at small q).
        ksp.setNormType(PETSc.KSP.NormType.UNPRECONDITIONED)
        # A warm start from a quite different right-hand side is no divergence: no dtol.
        ksp.setTolerances(rtol=1e-10, atol=1e-300, divtol=1e300, max_it=2000)
        ksp.setInitialGuessNonzero(True)
        pc = ksp.getPC()
        pores = self.cfg.Nx * self.cfg.Ny
        small = pores <= DIRECT_MAX_PORES
        if self.lat.mpi.size == 1 and pores <= SERIAL_DIRECT_MAX_PORES:
            pc.setType(PETSc.PC.Type.CHOLESKY)
            pc.setFactorOrdering(PETSc.Mat.OrderingType.ND)
        elif small:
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

    # ------------------------------------------------------------------ state
    def set_state(self, kind, s, p_trapped):
        """Pore kinds, saturations and the frozen pressures of trapped pores (owned arrays).

        Called once per time step: exchanges the ghosts the assembly needs.
        """
        lat = self.lat
        self.kind_f = lat.pore_values_ghosts(kind.astype(float), fill=OUTSIDE)
        self.s_f = lat.pore_values_ghosts(s, fill=0.0)
        self.kind = kind
        self.p_trapped = p_trapped
        kc = Lattice.center(self.kind_f)[None]
        kn = Lattice.neighbours(self.kind_f)
        inv_c = (kc == FREE_INVADED) | (kc == HELD_INJ)
        inv_n = (kn == FREE_INVADED) | (kn == HELD_INJ)
        trapped_any = (kc == TRAPPED) | (kn == TRAPPED)
        exists = lat.has_nb
        self.inv_c = np.broadcast_to(inv_c, exists.shape)
        self.meniscus = exists & (inv_c != inv_n) & ~trapped_any
        self.plain = exists & (inv_c == inv_n) & ~trapped_any
        self.outlet = ~exists & (kc != TRAPPED)
        self.free_row = (kc[0] == FREE) | (kc[0] == FREE_INVADED)
        self.nb_free = (kn == FREE) | (kn == FREE_INVADED)
        self.kc, self.kn = np.broadcast_to(kc, exists.shape), kn
        # A throat that stopped being a meniscus (both sides invaded) keeps no activity.
        self.active &= self.meniscus
        # The pores held at P_inj (the 4 inlet pores when mu_in > 0) and the frame indices of
        # their neighbours: the injected flow (_flow, several times a solve) needs only them.
        ii, jj = np.nonzero(self.kc[0] == HELD_INJ)
        self._inj = (slice(None), ii, jj)
        self._inj_nb = (np.stack([ii, ii + 2, ii + 1, ii + 1]),
                        np.stack([jj + 1, jj + 1, jj, jj + 2]))
        self._dirty = True

    def set_radii(self, r_vec):
        """Throat radii from the node vector of edge radii (exchanges ghosts)."""
        cfg = self.cfg
        corners = self.lat.node_corners(self.lat.node_ghosts(r_vec))
        self.r = Lattice.pore_throats(corners)
        self.Pc = entry_pressure(self.r, cfg.sigma, cfg.theta)
        s_c = Lattice.center(self.s_f)[None]
        s_n = np.where(self.lat.has_nb, Lattice.neighbours(self.s_f), s_c)
        mu = effective_viscosity(s_c, s_n, cfg.mu_in, cfg.mu_def)
        self.g = conductance(self.r, mu, 2.0 * cfg.a)
        self._dirty = True

    def refresh_preconditioner(self):
        """Build the preconditioner afresh at the next solve."""
        self._need_setup = True

    # ------------------------------------------------------------------ linear problems
    def _assemble(self):
        """Matrix and the two right-hand sides of ``phi`` (unit ``P_inj``) and ``psi``."""
        # Scaled by g_ref: entries O(1) keep factorizations clear of their zero-pivot test.
        g, kc, kn = self.g / self.g_ref, self.kc[0], self.kn
        cond = self.plain | self.outlet | (self.meniscus & self.active)
        free = self.free_row
        gc = np.where(cond & free[None], g, 0.0)
        diag = np.where(free, gc.sum(axis=0), 1.0)
        off = np.where(self.nb_free, -gc, 0.0)
        self._stencil.set_values(np.concatenate([diag[None], off]).reshape(5, -1, order="F").T)

        to_inj = np.where(kn == HELD_INJ, gc, 0.0).sum(axis=0)
        rhs_phi = np.where(free, to_inj, 1.0 * (kc == HELD_INJ))
        # A flowing meniscus carries meniscus_flux = g (dp - Pc): a plain throat (in the
        # matrix) with the source g Pc moved to the right-hand side; a stuck one carries 0.
        flowing = self.meniscus & self.active
        sign = np.where(self.inv_c, 1.0, -1.0)
        src = np.where(flowing & free[None], sign * g * self.Pc, 0.0).sum(axis=0)
        rhs_psi = np.where(free, src, np.where(kc == TRAPPED, self.p_trapped, 0.0))
        nx, ny = self.lat.nx, self.lat.ny
        grid_view(self.b_phi.getArray(), 1, nx, ny)[...] = rhs_phi
        grid_view(self.b_psi.getArray(), 1, nx, ny)[...] = rhs_psi
        self._dirty = False
        self._phi_current = False

    def _solve_p(self, P, rtol=None, warm=True):
        """Pressures ``p`` at injection pressure ``P`` for the assembled set: one solve
        (to ``rtol`` if given; ``warm = False`` goes on from the ``p`` in ``x_p``)."""
        self.b_p.waxpy(P, self.b_phi, self.b_psi)
        if warm:
            self.x_p.waxpy(P, self.phi, self.psi)  # the last solution, as the warm start
        if rtol is not None:
            self.ksp.setTolerances(rtol=rtol)
        try:
            self._ksp_solve(self.b_p, self.x_p, "p")
        finally:
            if rtol is not None:
                self.ksp.setTolerances(rtol=self._rtol)
        self.p_f = self.lat.pore_ghosts(self.x_p)
        self._p_at = P

    def _solve_phi(self):
        """``phi`` for the converged set, and ``psi = p - P phi`` from the same ``p``."""
        self._ksp_solve(self.b_phi, self.phi, "phi")
        self.psi.waxpy(-self._p_at, self.phi, self.x_p)
        self.phi_f = self.lat.pore_ghosts(self.phi)
        self.psi_f = self.lat.pore_ghosts(self.psi)
        self._phi_current = True

    def _ksp_solve(self, b, x, name):
        """One CG solve with the preconditioner lagged across assemblies.

        Between assemblies only a few throats change, so the factor (or AMG hierarchy) of an
        earlier matrix stays a good preconditioner; it is rebuilt once the iterations it
        lost since its last build exceed ``pc_lag_budget`` (or when it fails).
        """
        if b.norm(PETSc.NormType.INFINITY) == 0.0:
            x.set(0.0)
            return
        pc = self.ksp.getPC()
        fresh = self._need_setup or not self.pc_lag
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
            raise ConvergenceError("pressure KSP", reason, n,
                                   f"{name} solve, residual {self.ksp.getResidualNorm():.3e}")
        if fresh:
            self._base_its = max(n, 1)
            self._excess_its = 0
            self._setups += 1
        else:
            self._excess_its += max(n - self._base_its, 0)
        # Rebuild once the iterations lost to the old preconditioner add up to about what a
        # rebuild costs (counted in iterations, so that the decision is deterministic).
        self._need_setup = self._excess_its > self.pc_lag_budget

    def _differences(self):
        """``(dphi, dpsi)`` across every throat from the invaded to the other side."""
        return self._across(self.phi_f), self._across(self.psi_f)

    def _across(self, f):
        """Difference of a pore frame across every throat, from the invaded side."""
        d = Lattice.center(f)[None] - Lattice.neighbours(f)
        return np.where(self.inv_c, d, -d)

    def _update_set(self, drive_dp):
        """Flowing menisci from the drives; returns how many were violated (global).

        Block principal pivoting (Judice and Pires 1994): every violated meniscus flips
        at once while that lowers the number of violations below the fewest seen, and for
        up to ``SET_BLOCK_TRIES`` iterations that do not; then only the violated meniscus
        of lowest global throat number flips (Murty's least-index rule, which terminates
        for the P-matrix complementarity problem of a convex energy, where the
        all-at-once update can cycle), until the count falls below the fewest seen again.
        """
        drive = meniscus_drive(drive_dp, self.Pc)
        band = SET_BAND * self.Pc
        new = np.where(drive > band, True, np.where(drive < -band, False, self.active))
        new &= self.meniscus
        flip = new != self.active
        changed = self.lat.mpi.allreduce(int(np.count_nonzero(flip)))
        if changed == 0:
            return 0
        if changed < self._fewest:
            self._fewest, self._tries = changed, SET_BLOCK_TRIES
        elif self._tries > 0:
            self._tries -= 1
        else:
            ids = np.where(flip, self._throat_id, np.iinfo(np.int64).max)
            first = self.lat.mpi.allreduce(int(ids.min(initial=np.iinfo(np.int64).max)),
                                           op=MPI.MIN)
            if first == self._last_flip:
                # It flips straight back: its drive is below what the solves resolve (a
                # 1e4 viscosity contrast leaves errors of 1e-6 P_inj, above the 1e-9 Pc
                # band). Either state carries no flux worth the name: keep this one.
                self.noise_stops += 1
                return 0
            self._last_flip = first
            self.single_flips += 1
            new = np.where(flip & (self._throat_id != first), self.active, new)
        self.active = new
        return changed

    def _converge_set(self, P):
        """Iterate the flowing set to its fixed point at ``P``; ``phi, psi`` are then current.

        Each set iteration needs only ``p`` at this ``P`` (one solve); ``phi`` is solved once
        the set has settled and ``psi`` follows from ``p`` (one solve more), so a set that
        settles after ``k`` assemblies costs ``k + 1`` solves rather than ``2 k``. The
        semismooth update changes all violated menisci at once and settles in 2-4
        iterations; where it does not (it was seen to cycle between two sets on
        viscous-fingering networks, invader 1e4 times less viscous, and for hundreds of
        iterations on 1024 x 1024 case A), :meth:`_update_set` falls back to one meniscus
        at a time until the violations fall, and the loop stops when a meniscus flips
        straight back.

        With an iterative preconditioner, a solve of ``p`` after an assembly stops at
        ``loose_rtol`` (1e-4) while each update lowers the violations: while the set
        changes, its pressures only decide the next set. Once a set holds on such a solve,
        ``p`` is solved again to the KSP's tolerance from there, and the set is checked on
        that: the loop ends only on a set that holds on a full solve, so its fixed point is
        the same.
        Once the violations stop falling the solves are full ones: on 1024 x 1024 case A
        the loose solves' error alone kept the all-at-once update from settling (27 set
        iterations where full solves took 9).
        """
        self._last_flip = None
        self._fewest, self._tries = np.inf, SET_BLOCK_TRIES
        loose = False
        for _ in range(SET_ITS_MAX):
            if self._dirty:
                self._assemble()
                # loose while the violations fall; a stall may be the loose solve's error
                loose = self.loose_rtol > 0.0 and self._tries == SET_BLOCK_TRIES
                self._solve_p(P, self.loose_rtol if loose else None)
            elif loose:
                # the set held on a loose solve: confirm it on a full one, from there
                self._solve_p(P, warm=False)
                loose = False
            self._set_its += 1
            if self._phi_current:
                dp = P * self._across(self.phi_f) + self._across(self.psi_f)
            else:
                dp = self._across(self.p_f)  # p was solved at this P
            if self._update_set(dp) == 0:
                if not loose:
                    break
                continue
            self._dirty = True
        else:
            raise ConvergenceError("meniscus active set", "cycling", self._set_its,
                                   f"P_inj = {P:.6g} Pa")
        if not self._phi_current:
            self._solve_phi()

    def _flow(self):
        """``(Q1, Qpsi)``: flow out of the pores held at ``P_inj`` for unit and zero ``P_inj``.

        Evaluated on the throats of those pores only (``_inj``, from :meth:`set_state`).
        """
        sel = self._inj
        men = self.meniscus[sel]
        cond = self.plain[sel] | self.outlet[sel] | (men & self.active[sel])
        m = cond & (self.kn[sel] != HELD_INJ)
        has = self.lat.has_nb[sel]
        g_all = self.g[sel]
        g = np.where(m, g_all, 0.0)
        phi_n = np.where(has, self.phi_f[self._inj_nb], 0.0)
        psi_n = np.where(has, self.psi_f[self._inj_nb], 0.0)
        q1 = np.sum(g * (1.0 - phi_n))
        # The flowing menisci's meniscus_flux at unit and zero P_inj, as in _assemble.
        flowing = m & men
        qpsi = np.sum(g * (-psi_n)) - np.sum(np.where(flowing, g_all * self.Pc[sel], 0.0))
        return self.lat.mpi.allreduce(np.array([q1, qpsi])).tolist()

    def _seal_pressure(self):
        """Injection pressure at which the weakest meniscus of a sealed cluster gives way."""
        # meniscus_drive(P dphi + dpsi, Pc) = 0 solved for P, meniscus by meniscus.
        dphi, dpsi = self._differences()
        ok = self.meniscus & (dphi > 0)
        crit = np.where(ok, (self.Pc - dpsi) / np.where(ok, dphi, 1.0), np.inf)
        best = self.lat.mpi.allreduce(float(crit.min()) if crit.size else np.inf, op=MPI.MIN)
        if not np.isfinite(best):
            raise PhysicsError("the invaded cluster is sealed and no meniscus can move "
                               "(no path to the outlet)")
        if best > 0:
            return (1.0 + SEAL_BUMP) * best
        # No capillary barrier (sigma = 0): any pressure above the critical one will do.
        return best + self.cfg.q / self.g_ref

    # ------------------------------------------------------------------ the solve
    def solve(self, P_guess, percolated=False):
        """Pressures at the injection rate ``q`` for the current state and radii.

        Parameters
        ----------
        P_guess : float
            Starting injection pressure (the previous solve's).
        percolated : bool
            Whether an invaded pore touches the outlet (then the cluster is never sealed).

        Returns
        -------
        PressureResult
        """
        q = self.cfg.q
        self._ksp_its = self._solves = self._set_its = 0
        P = float(P_guess)
        Q = float("nan")
        self._converge_set(P)
        newton, converged = 0, False
        while newton < 100:
            newton += 1
            # Counted on the invaded side: once per meniscus, whichever rank owns it.
            n_active = self.lat.mpi.allreduce(int(np.count_nonzero(self.active & self.inv_c)))
            if n_active == 0 and not percolated:
                P = self._seal_pressure()
                self._converge_set(P)
                continue
            Q1, Qpsi = self._flow()
            if Q1 <= 0.0:
                raise PhysicsError(f"no flow path from the inlet (Q1 = {Q1:.3e})")
            Q = P * Q1 + Qpsi
            if abs(Q - q) <= Q_RTOL * max(q, abs(P * Q1), abs(Qpsi)):
                converged = True
                break
            P = (q - Qpsi) / Q1
            self._converge_set(P)
        if not converged:
            raise ConvergenceError("injection-pressure Newton", "max_it", 100,
                                   f"P_inj = {P:.6g} Pa, Q = {Q:.6e}, q = {q:.6e}")
        return self._result(P, newton, n_active)

    def _result(self, P, newton, n_active):
        c, n = Lattice.center, Lattice.neighbours
        p_f = P * self.phi_f + self.psi_f
        p = c(p_f).copy()
        dp = p[None] - n(p_f)  # from this pore to its neighbour
        flowing = self.meniscus & self.active
        # Flux from the invaded side into the other, per meniscus; clipped inside the band.
        with np.errstate(invalid="ignore"):
            qm = np.where(flowing, meniscus_flux(self.g, np.where(self.inv_c, dp, -dp),
                                                 self.Pc), 0.0)
        fill = np.where(~self.inv_c[0] & (self.kc[0] != TRAPPED),
                        np.where(self.inv_c, 0.0, qm).sum(axis=0), 0.0)
        out_m = self.outlet & self.inv_c
        outflow_local = float(np.sum(np.where(out_m, plain_flux(self.g, p[None]), 0.0)))
        # Mean velocity of the invading fluid: plain invaded throats and flowing menisci.
        if self.cfg.mu_in > 0:
            carry = self.plain & self.inv_c
            qp = np.where(carry, np.abs(plain_flux(self.g, np.where(carry, dp, 0.0))), 0.0)
        else:
            qp = np.zeros_like(qm)  # an inviscid cluster has no resolved internal flux
        qa = qm + qp
        v = qa / (np.pi * self.r**2)
        outflow, v_num, v_den = self.lat.mpi.allreduce(
            np.array([outflow_local, float(np.sum(qa * v)), float(np.sum(qa))])).tolist()
        return PressureResult(
            P_inj=P, p=p, fill_flux=fill, outflow=outflow, n_active=n_active,
            ksp_its=self._ksp_its, solves=self._solves, newton_its=newton,
            set_its=self._set_its, v_num=v_num, v_den=v_den)

    def destroy(self):
        """Free the PETSc objects."""
        self._release_defaults()
        for obj in (self.ksp, self.A, self.b_phi, self.b_psi, self.phi, self.psi,
                    self.b_p, self.x_p):
            obj.destroy()
