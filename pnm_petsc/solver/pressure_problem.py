"""The pore-pressure equations (MODEL.md sections 3-5): what is solved, not how.

For a set of flowing menisci the problem is linear: mass conservation at every free pore,
plain and outlet throats as Hagen-Poiseuille conductances, a flowing meniscus as a plain
throat with the source ``g Pc`` moved to the right-hand side
(:func:`~pnm_petsc.model.physics.meniscus_source`), a stuck one carrying nothing. Pores
held at a pressure (the inlet at ``P_inj``; every invaded pore when ``mu_in = 0``;
enclosed pores when trapping is off) become identity rows with their columns moved to the
right-hand side, so the matrix stays symmetric positive definite. The pressures are affine
in ``P_inj``: ``p = P_inj phi + psi``, with ``phi`` the solution for a unit ``P_inj``
without capillary sources and ``psi`` the one for ``P_inj = 0`` with them; this class
assembles the matrix and both right-hand sides, and evaluates what follows from a solution
(drives across menisci, the injected flow, the seal pressure, fluxes into filling pores).
The solver (:mod:`.pressure_solver`) owns the KSP, the meniscus set iteration and the rate
control.
"""

from dataclasses import dataclass

import numpy as np
from mpi4py import MPI
from petsc4py import PETSc

from ..model.errors import PhysicsError
from ..model.physics import (
    conductance,
    effective_viscosity,
    entry_pressure,
    meniscus_drive,
    meniscus_flux,
    meniscus_source,
    plain_flux,
)
from .assembly import StencilMatrix
from .lattice import Lattice, grid_view
from .meniscus_set import SET_BAND
from .state import FREE, FREE_INVADED, HELD_INJ, HELD_ZERO, OUTSIDE, TRAPPED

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
    #: False for a solve the coupling loop asked only to drive the solid (its set held on a
    #: solve at the looser ``drive_rtol``, its flow balance not tested: issue #27 item 2)
    exact: bool = True


class PressureProblem:
    """The pore matrix, its two right-hand sides and the throat classes of this rank.

    Parameters
    ----------
    lattice : Lattice
        The distributed lattice.
    cfg : Config
        Resolved configuration.

    Attributes
    ----------
    A : PETSc.Mat
        The (dimensionless, scaled by ``g_ref``) matrix, values rewritten in place.
    b_phi, b_psi : PETSc.Vec
        Right-hand sides of ``phi`` (unit ``P_inj``) and ``psi`` (capillary sources).
    active : ndarray of bool
        ``(4, nx, ny)``: the flowing menisci, the set the solver iterates.
    dirty : bool
        Whether the state, the radii or the set changed since the last assembly.
    """

    def __init__(self, lattice, cfg):
        self.lat, self.cfg = lattice, cfg
        da = lattice.pore_da
        #: the bordered inlet row (:meth:`border`); None: P_inj is not an unknown
        self.inlet = None
        self.bordered = False  # whether the last assembly was the bordered system
        self._make_matrix()
        self.b_phi, self.b_psi = da.createGlobalVec(), da.createGlobalVec()
        self.b_inj = None  # right-hand side of the bordered system
        # Global number of every throat of the owned pores (W, E, S, N), the same from
        # both sides: 2 (i + Nx j) for the x-throat east of pore (i, j), + 1 for the north.
        I, J, Nx = lattice.I.astype(np.int64), lattice.J.astype(np.int64), cfg.Nx
        self.throat_id = np.stack([2 * ((I - 1) + Nx * J), 2 * (I + Nx * J),
                                   2 * (I + Nx * (J - 1)) + 1, 2 * (I + Nx * J) + 1])
        self.active = np.zeros((4, lattice.nx, lattice.ny), dtype=bool)
        # Conductance scale of the assembled (dimensionless) matrix.
        self.g_ref = 4.0 * float(conductance(cfg.rbar, max(cfg.mu_in, cfg.mu_def), 2 * cfg.a))
        self.dirty = True
        self.kind = None
        # Storage of deformed pores (set_storage): volume changes, 1/dt, held pores' part.
        self.store, self.store_tau, self.store_held = None, 0.0, 0.0
        # its fixed-stress split: beta tau / g_ref per free pore, beta p_last tau / g_ref,
        # and the held pores' total beta tau and P_inj of the last solve
        self.split_diag = self.split_rhs = None
        self.split_held, self.split_P = 0.0, 0.0

    def _make_matrix(self, extra=None):
        lat = self.lat
        self._stencil = StencilMatrix(lat.local_rows[:, None], lat.local_cols, lat.comm,
                                      lat.pore_da.createMatrix, extra=extra)
        self.A = self._stencil.mat
        if extra is None:
            self.A.setOption(PETSc.Mat.Option.NEW_NONZERO_ALLOCATION_ERR, True)
        self.A.setOption(PETSc.Mat.Option.SYMMETRIC, True)
        self.A.setOption(PETSc.Mat.Option.SPD, True)

    def border(self, inlet):
        """Make ``P_inj`` an unknown (an :class:`~.inlet.InletNode`): the matrix is made
        again with the inlet's couplings outside the stencil, before any solver uses it.
        Then :meth:`assemble` ``(bordered=True)`` gives the bordered system (its
        right-hand side :attr:`b_inj`), ``bordered=False`` the two-solve one."""
        self.A.destroy()
        self.inlet = inlet
        self._make_matrix(extra=inlet.extra)
        self.b_inj = self.lat.pore_da.createGlobalVec()
        self.dirty = True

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
        # their neighbours: the injected flow (flow, several times a solve) needs only them.
        ii, jj = np.nonzero(self.kc[0] == HELD_INJ)
        self._inj = (slice(None), ii, jj)
        self._inj_nb = (np.stack([ii, ii + 2, ii + 1, ii + 1]),
                        np.stack([jj + 1, jj + 1, jj, jj + 2]))
        self.dirty = True

    def set_radii(self, r_vec):
        """Throat radii from the node vector of edge radii (exchanges ghosts)."""
        cfg = self.cfg
        corners = self.lat.node_corners(self.lat.node_ghosts(r_vec))
        self.r = Lattice.pore_throats(corners)
        self.Pc = entry_pressure(self.r, cfg.sigma, cfg.theta)
        self.conductances()

    def set_storage(self, dV, dt, beta=None, last=None):
        """Storage of the step (``pore_volume = "deformed"``): each owned pore's volume
        change ``dV`` (m^3) over a step of ``dt`` s is drawn from (or pushed into) its
        throats at the rate ``dV / dt``; the pores held at ``P_inj`` take theirs from the
        injection. ``dV = None``: no storage. Collective (the held pores' totals).

        ``beta`` (owned compliances, m^3/Pa) and ``last = (p, P_inj)`` of the loop's last
        solve add the fixed-stress term ``beta (p - p_last) / dt`` to every free pore's
        balance and ``sum beta (P_inj - P_last) / dt`` over the held ones to the rate
        (:class:`~.volumes.Storage`); None: a plain solve.
        """
        self.store = dV
        self.store_tau = tau = 0.0 if dV is None else 1.0 / dt
        held_mask = self.kind == HELD_INJ
        held = [0.0 if dV is None else float(dV[held_mask].sum()),
                0.0 if beta is None else float(beta[held_mask].sum())]
        self.store_held, beta_held = self.lat.mpi.allreduce(np.array(held)).tolist()
        if beta is None:
            self.split_diag = self.split_rhs = None
            self.split_held = self.split_P = 0.0
        else:
            p_last, self.split_P = last
            self.split_diag = beta * (tau / self.g_ref)
            self.split_rhs = self.split_diag * p_last
            self.split_held = beta_held * tau
        self.dirty = True

    def set_active(self, active):
        """A new set of flowing menisci (the matrix is assembled again at the next use)."""
        self.active = active
        self.dirty = True

    # ------------------------------------------------------------------ the linear problem
    def assemble(self, bordered=False):
        """Matrix and the two right-hand sides of ``phi`` (unit ``P_inj``) and ``psi``;
        ``bordered``: the system with ``P_inj`` an unknown (:mod:`.inlet`) and its one
        right-hand side :attr:`b_inj` (``b_phi`` and ``b_psi`` are then not written)."""
        # Scaled by g_ref: entries O(1) keep factorizations clear of their zero-pivot test.
        g, kc, kn = self.g / self.g_ref, self.kc[0], self.kn
        cond = self.plain | self.outlet | (self.meniscus & self.active)
        free = self.free_row
        gc = np.where(cond & free[None], g, 0.0)
        diag = np.where(free, gc.sum(axis=0), 1.0)
        if self.split_diag is not None:
            diag = np.where(free, diag + self.split_diag, 1.0)
        off = np.where(self.nb_free, -gc, 0.0)
        table = np.concatenate([diag[None], off]).reshape(5, -1, order="F").T
        extra = None
        if self.inlet is not None:
            extra, k0_rhs = self._border_values(table, bordered)
        self._stencil.set_values(table, extra)

        # A flowing meniscus is a plain throat (in the matrix) with its source on the
        # right-hand side, signed towards the pore it fills; a stuck one carries 0.
        flowing = self.meniscus & self.active
        sign = np.where(self.inv_c, 1.0, -1.0)
        src = np.where(flowing & free[None], sign * meniscus_source(g, self.Pc), 0.0).sum(axis=0)
        if self.store is not None:
            # a growing pore draws its storage rate dV/dt from its throats
            src = src - self.store * (self.store_tau / self.g_ref)
            if self.split_rhs is not None:
                src = src + self.split_rhs
        rhs_psi = np.where(free, src, np.where(kc == TRAPPED, self.p_trapped, 0.0))
        nx, ny = self.lat.nx, self.lat.ny
        if bordered:
            b = grid_view(self.b_inj.getArray(), 1, nx, ny)
            b[...] = rhs_psi
            if self.inlet.k0_owned:
                b[self.inlet.k0_local] = k0_rhs
        else:
            to_inj = np.where(kn == HELD_INJ, gc, 0.0).sum(axis=0)
            rhs_phi = np.where(free, to_inj, 1.0 * (kc == HELD_INJ))
            grid_view(self.b_phi.getArray(), 1, nx, ny)[...] = rhs_phi
            grid_view(self.b_psi.getArray(), 1, nx, ny)[...] = rhs_psi
        self.bordered = bordered
        self.dirty = False

    def _border_values(self, table, bordered):
        """The bordered row and column of ``k0`` written into the value ``table`` (rows of
        owned pores, columns diagonal, W, E, S, N), the extra entries' values, and the
        right-hand side of ``k0``'s row (:mod:`.inlet`); ``bordered = False``: zeros, and
        ``k0`` keeps its identity row."""
        inlet = self.inlet
        if not bordered:
            return np.zeros(inlet.extra_t.size), 0.0
        g, free, src = inlet.values(self)
        couple = np.where(free, -g / self.g_ref, 0.0)
        if inlet.slot_t.size:
            table[inlet.slots] = couple[inlet.slot_t]
        if inlet.k0_owned:
            # the flow balance of the four pores, with the held pores' fixed-stress term
            table[inlet.k0_row, 0] = (g.sum() + self.split_held) / self.g_ref
        rhs = (self.rate() + src.sum() + self.split_held * self.split_P) / self.g_ref
        return couple[inlet.extra_t], rhs

    # ------------------------------------------------------------------ from a solution
    def across(self, f):
        """Difference of a pore frame across every throat, from the invaded side."""
        d = Lattice.center(f)[None] - Lattice.neighbours(f)
        return np.where(self.inv_c, d, -d)

    def n_flowing(self):
        """Flowing menisci, counted once on their invaded side whichever rank owns them."""
        return self.lat.mpi.allreduce(int(np.count_nonzero(self.active & self.inv_c)))

    def rate(self):
        """The flow the inlet's throats carry (m^3/s): ``q``, less the storage the pores
        held at ``P_inj`` keep for themselves (deformed pores, :meth:`set_storage`)."""
        return self.cfg.q - self.store_held * self.store_tau

    def rate_flow(self, phi_f, psi_f):
        """:meth:`flow` with the held pores' fixed-stress term (see :meth:`set_storage`):
        ``(Q1, Qpsi)`` of the balance ``P Q1 + Qpsi = rate()``."""
        Q1, Qpsi = self.flow(phi_f, psi_f)
        if self.split_held:
            Q1, Qpsi = Q1 + self.split_held, Qpsi - self.split_held * self.split_P
        return Q1, Qpsi

    def flow(self, phi_f, psi_f):
        """``(Q1, Qpsi)``: flow out of the pores held at ``P_inj`` for unit and zero ``P_inj``.

        Evaluated on the throats of those pores only (see :meth:`set_state`).
        """
        sel = self._inj
        men = self.meniscus[sel]
        cond = self.plain[sel] | self.outlet[sel] | (men & self.active[sel])
        m = cond & (self.kn[sel] != HELD_INJ)
        has = self.lat.has_nb[sel]
        g_all = self.g[sel]
        g = np.where(m, g_all, 0.0)
        phi_n = np.where(has, phi_f[self._inj_nb], 0.0)
        psi_n = np.where(has, psi_f[self._inj_nb], 0.0)
        q1 = np.sum(g * (1.0 - phi_n))
        # The flowing menisci's capillary part does not scale with P_inj.
        flowing = m & men
        qpsi = np.sum(g * (-psi_n)) - np.sum(np.where(flowing,
                                                      meniscus_source(g_all, self.Pc[sel]),
                                                      0.0))
        return self.lat.mpi.allreduce(np.array([q1, qpsi])).tolist()

    def seal_pressure(self, phi_f, psi_f):
        """Injection pressure at which the weakest meniscus of a sealed cluster gives way."""
        # meniscus_drive(P dphi + dpsi, Pc) = 0 solved for P, meniscus by meniscus.
        dphi, dpsi = self.across(phi_f), self.across(psi_f)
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

    def result(self, P, phi_f, psi_f, n_active, counts):
        """The :class:`PressureResult` of ``p = P phi + psi``: pressures, the flux into every
        filling pore, the outflow and the invading fluid's mean velocity (for ``Ca``).

        ``counts`` is ``(ksp_its, solves, newton_its, set_its)`` of the solve.
        """
        return self.result_of(P, P * phi_f + psi_f, n_active, counts)

    def result_of(self, P, p_f, n_active, counts):
        """:meth:`result` of the pressure frame ``p_f`` (pores and their ghosts)."""
        c, n = Lattice.center, Lattice.neighbours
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
        ksp_its, solves, newton_its, set_its = counts
        return PressureResult(
            P_inj=P, p=p, fill_flux=fill, outflow=outflow, n_active=n_active,
            ksp_its=ksp_its, solves=solves, newton_its=newton_its, set_its=set_its,
            v_num=v_num, v_den=v_den)

    def lagged(self, P, p_f, new):
        """Pressures solved before the state changed, updated where it changed, and their
        fluxes on the current state (the front rule's local update, docs/model-notes.md
        note 17).

        Each pore invaded since the solve (``new``) takes the pressure that balances its
        own throats on the current state, its neighbours' pressures given (one pore's
        piecewise-linear mass balance, solved exactly: :func:`balance_pressure`); held
        pores take ``P``; everything else keeps its pressure. Every meniscus whose drive on
        these pressures is positive flows (the set becomes the next solve's first guess).

        Parameters
        ----------
        P : float
            The injection pressure of the solve.
        p_f : ndarray
            The lagged pressure frame (pores and ghosts).
        new : ndarray of bool
            Owned pores invaded since ``p_f`` was last updated.

        Returns
        -------
        res : PressureResult
            As :meth:`result` (no solver counts).
        error : float
            The largest pressure correction the updated pressures still need to balance a
            free pore's throats (its net outflow over its conductance), over ``P``:
            global, 0 for pressures that solve this state.
        p_f : ndarray
            The updated frame (ghosts exchanged).
        """
        self.conductances()
        held = self.kind_f == HELD_INJ
        p_f = np.where(held, P, p_f)
        p = Lattice.center(p_f).copy()
        local = new & self.free_row
        if self.lat.mpi.allreduce(bool(local.any()), op=MPI.LOR):
            p[local] = balance_pressure(self, p_f, local)
            p_f = self.lat.pore_values_ghosts(p, fill=0.0)  # held pores, ghosts too: P
        d = self.across(p_f)
        self.set_active(self.meniscus & (meniscus_drive(d, self.Pc) > SET_BAND * self.Pc))
        res = self.result_of(P, p_f, self.n_flowing(), (0, 0, 0, 0))
        net, cond = self.net_outflow(p_f)
        free = self.free_row & (cond > 0)
        worst = float(np.max(np.abs(net[free]) / cond[free], initial=0.0))
        worst = self.lat.mpi.allreduce(worst, op=MPI.MAX)
        return res, worst / P if P > 0 else np.inf, p_f

    def conductances(self):
        """The throat conductances for the current saturations (after :meth:`set_state`),
        on the radii of the last :meth:`set_radii`."""
        cfg = self.cfg
        s_c = Lattice.center(self.s_f)[None]
        s_n = np.where(self.lat.has_nb, Lattice.neighbours(self.s_f), s_c)
        mu = effective_viscosity(s_c, s_n, cfg.mu_in, cfg.mu_def)
        self.g = conductance(self.r, mu, 2.0 * cfg.a)
        self.dirty = True

    def net_outflow(self, p_f):
        """Net flow out of every owned pore (m^3/s) for the pressure frame ``p_f`` by the
        flux laws of MODEL.md section 3 on the current throat classes and flowing set, and
        the sum of each pore's conducting throats' conductances."""
        c, n = Lattice.center, Lattice.neighbours
        p = c(p_f)
        dp = p[None] - n(p_f)
        out = np.where(self.plain, plain_flux(self.g, dp), 0.0)
        out += np.where(self.outlet, plain_flux(self.g, p[None]), 0.0)
        # a flowing meniscus carries meniscus_flux from its invaded side to the other
        flowing = self.meniscus & self.active
        q_m = plain_flux(self.g, np.where(self.inv_c, dp, -dp)) - meniscus_source(self.g,
                                                                                 self.Pc)
        out += np.where(flowing, np.where(self.inv_c, q_m, -q_m), 0.0)
        cond = np.where(self.plain | self.outlet | flowing, self.g, 0.0).sum(axis=0)
        return out.sum(axis=0), cond

    def destroy(self):
        """Free the PETSc objects."""
        for obj in (self.A, self.b_phi, self.b_psi, self.b_inj):
            if obj is not None:
                obj.destroy()


def balance_pressure(problem, p_f, pores):
    """The pressure of each pore of mask ``pores`` (invaded, free) that balances its own
    throats, the neighbours' pressures of frame ``p_f`` given.

    ``f(p) = sum_plain g (p - p_j) + sum_outlet g p + sum_menisci g max(0, p - p_j - Pc) = 0``
    is increasing, convex and piecewise linear: Newton from the pressure of its plain
    throats alone (no meniscus flowing) converges from above in at most five steps, one per
    breakpoint.
    """
    sel = (slice(None), *np.nonzero(pores))
    pn = Lattice.neighbours(p_f)[sel]
    g = problem.g[sel]
    lin = (problem.plain | problem.outlet)[sel]
    target = np.where(problem.outlet[sel], 0.0, pn)  # an outlet throat leads to p = 0
    men = problem.meniscus[sel]
    brk = pn + problem.Pc[sel]
    num0 = np.where(lin, g * target, 0.0).sum(axis=0)
    den0 = np.where(lin, g, 0.0).sum(axis=0)
    on = np.zeros_like(men)
    p = np.where(den0 > 0, num0 / np.where(den0 > 0, den0, 1.0), pn.max(axis=0))
    for _ in range(5):
        on_new = men & (p[None] > brk)
        if np.array_equal(on_new, on):
            break
        on = on_new
        num = num0 + np.where(on, g * brk, 0.0).sum(axis=0)
        den = den0 + np.where(on, g, 0.0).sum(axis=0)
        p = np.where(den > 0, num / np.where(den > 0, den, 1.0), p)
    return p


__all__ = ["FREE", "FREE_INVADED", "HELD_INJ", "HELD_ZERO", "TRAPPED", "PressureProblem",
           "PressureResult", "SEAL_BUMP", "balance_pressure"]
