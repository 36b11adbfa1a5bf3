"""The staggered H-M coupling loop and the event-driven time loop (MODEL.md sections 7-9)."""

import time
import warnings
from dataclasses import dataclass, field

import numpy as np
from mpi4py import MPI

from ..model.errors import ConvergenceError, PhysicsError, PnmError
from ..model.physics import skeletal_force
from .coupling import Anderson, CoupledNewton
from .lattice import Lattice, grid_view, initial_radii
from .mechanics import MechanicsProblem
from .pressure import FREE, FREE_INVADED, HELD_INJ, HELD_ZERO, TRAPPED, PressureProblem
from .trapping import escaping

#: Per-step series written to ``/timeseries`` (MODEL.md section 9).
SERIES = (
    "t", "dt", "volume", "PV", "P_inj", "S", "n_invaded", "n_trapped", "n_open", "n_active",
    "u_max", "u_mean", "coupling_its", "ksp_its", "snes_its", "volume_error", "flux_error",
    "V",
)

#: The pressure preconditioner is rebuilt at every step that is a multiple of this, and
#: checkpoints are taken only there: a restart then continues exactly as the uninterrupted
#: run would (a lagged preconditioner's state cannot be saved).
PC_REFRESH_STEPS = 10

#: Fill times within this relative distance of the step's count as simultaneous (ties of
#: symmetric or homogeneous networks fill together, whatever the rank count).
FILL_TIE = 1e-9

#: A coupling loop whose radii still change by more than ``OSCILLATING`` rbar an iteration
#: after this many iterations (since the last cut) is relaxed by half, down to
#: ``RELAX_MIN`` (model note 13); one that converges never is.
RELAX_EVERY = 10
RELAX_MIN = 1.0 / 16.0

#: Anderson mixing forgets its history where a contact opened or closed (model note 10).
ANDERSON_RESET_ON_SWITCH = True


def predicted_change(change, dp_before, dp_now):
    """Radius change a mechanics solve would make, from the last one and the pressures.

    Parameters
    ----------
    change : float
        Radius change (``max |dr| / rbar``) made by the last mechanics solve.
    dp_before : float
        Pressure change (``max |dp|``) that drove it.
    dp_now : float
        Pressure change since that solve.

    Returns
    -------
    float
        ``change * dp_now / dp_before`` (0 when nothing changed, ``inf`` when the last
        change had no pressure change to scale by).
    """
    if dp_now == 0.0:
        return 0.0
    if dp_before <= 0.0 or not np.isfinite(dp_before):
        return np.inf
    return change * dp_now / dp_before


@dataclass
class RunRecord:
    """Scalars collected during a run (identical on every rank)."""

    series: dict = field(default_factory=lambda: {k: [] for k in SERIES})
    haines: list = field(default_factory=list)  # (step, t, P_before, P_after, drop)
    percolation: dict = field(default_factory=dict)
    couple_maxed: int = 0
    couple_unmixed: int = 0
    couple_relaxed: int = 0  # steps whose loop had to relax (model note 13)
    couple_newton: int = 0  # steps solved by the coupled Newton (model note 13)
    couple_snapped: int = 0  # of those, steps past the end of a path of equilibria (note 15)

    COUNTS = ("couple_maxed", "couple_unmixed", "couple_relaxed", "couple_newton",
              "couple_snapped")

    def counts(self):
        """The step counters, to restore with :meth:`set_counts`."""
        return {k: getattr(self, k) for k in self.COUNTS}

    def set_counts(self, counts):
        """Put back the counters :meth:`counts` returned."""
        for k, v in counts.items():
            setattr(self, k, v)


class Simulation:
    """Injection into a deformable network: owns the lattice, both physics and the state.

    Parameters
    ----------
    cfg : Config
        Resolved configuration.
    comm : PETSc.Comm
        Communicator of this run.
    writer : object, optional
        Receives ``snapshot(sim, label)`` calls (see :mod:`pnm_petsc.running.output`).
    progress : callable, optional
        ``progress(sim)`` called after every step (rank 0 prints from it).
    """

    def __init__(self, cfg, comm, writer=None, progress=None):
        self.cfg = cfg
        self.lat = lat = Lattice(cfg.Nx, cfg.Ny, comm)
        self.writer, self.progress = writer, progress
        self.pressure = PressureProblem(lat, cfg)
        self.mech = MechanicsProblem(lat, cfg) if cfg.mechanics else None
        self.r0 = initial_radii(lat, cfg.seed, cfg.lam, cfg.rbar)
        self.r_vec = lat.node_da.createGlobalVec()
        self.set_radii(self.r0)
        self.h = None
        nx, ny = lat.nx, lat.ny
        cx, cy = cfg.Nx // 2, cfg.Ny // 2
        self.inlet = (np.abs(lat.I - cx + 0.5) < 1) & (np.abs(lat.J - cy + 0.5) < 1)
        self.kind = np.where(self.inlet, HELD_INJ, FREE).astype(np.int8)
        self.s = np.where(self.inlet, 1.0, 0.0)
        self.p = np.zeros((nx, ny))
        self.p_trapped = np.zeros((nx, ny))
        self.t_invaded = np.where(self.inlet, 0.0, np.inf)
        self.t = 0.0
        self.step = 0
        self.P_inj = 0.0
        self.V_out = 0.0
        self.percolated = False
        self.destroyed = False
        self._coupled = None  # the coupled Newton, made on first use
        self.record = RunRecord()
        self.wall0 = time.perf_counter()
        self._wall_before = 0.0
        self._next_snapshot = cfg.snapshot_pv if cfg.snapshot_pv > 0 else np.inf
        self.pressure.set_state(self.kind, self.s, self.p_trapped)
        per_step = cfg.dt_max * cfg.q / cfg.Vp
        if cfg.fill_batch > max(1.0, per_step) and lat.mpi.rank == 0:
            warnings.warn(f"fill_batch = {cfg.fill_batch}, but dt_max = {cfg.dt_max:.3g} s "
                          f"injects only {per_step:.3g} pore volumes a step (dt_max q / Vp), "
                          f"so fewer pores fill a step: raise dt_max to let fill_batch act",
                          stacklevel=2)

    # ------------------------------------------------------------------ helpers
    def _sum(self, x):
        return self.lat.mpi.allreduce(float(x))

    def set_radii(self, r):
        self.r = r
        grid_view(self.r_vec.getArray(), 2, self.lat.nnx, self.lat.nny)[...] = r

    @property
    def invaded(self):
        """Owned mask of invaded pores."""
        return (self.kind == FREE_INVADED) | (self.kind == HELD_INJ)

    @property
    def n_pores(self):
        return self.cfg.Nx * self.cfg.Ny

    @property
    def pv(self):
        """Injected pore volumes ``q t / (Nx Ny Vp)``."""
        return self.cfg.q * self.t / (self.n_pores * self.cfg.Vp)

    def open_contacts(self):
        """Owned ``(2, nnx, nny)`` mask of open springs (``h <= 0``)."""
        if self.h is None:
            return np.zeros_like(self.r, dtype=bool)
        with np.errstate(invalid="ignore"):
            return self.h <= 0.0

    # ------------------------------------------------------------------ one step
    def couple(self):
        """The staggered loop of section 7 at the current state.

        With ``couple_extrapolate`` a mechanics solve that cannot matter is skipped: from
        the third iteration on, the radius change it would make is estimated from the last
        one, scaled by the ratio of the pressure changes that drive them,
        ``c_k ~ c_(k-1) |p_k - p_(k-1)| / |p_(k-1) - p_(k-2)|`` (the solid responds
        linearly to such small changes). When that estimate is below ``couple_rtol`` (and the
        set did not change) the loop stops with the pressures just solved on radii that are
        within the tolerance of their own update: the confirming mechanics solve of the
        literal test is saved, and the result differs from it by less than ``couple_rtol``.

        Returns
        -------
        res : PressureResult
        its : int
            Coupling iterations.
        ksp_its, snes_its : int
        """
        cfg, mpi = self.cfg, self.lat.mpi
        prev = self.pressure.active.copy()
        if self.mech is not None and cfg.couple_newton:  # where the coupled Newton sets out
            u_start = self.mech.u.getArray(readonly=True).copy()
        ksp = snes = 0
        p_last = dp_last = change = None
        accel = x = g_eq = open_before = None
        omega, cut = 1.0, 0  # relaxation of the loop and the iteration it was last cut at
        no_solid = None  # the solid's failure under the last pressures, if that ended it
        if cfg.couple_anderson and self.mech is not None:
            accel = Anderson(cfg.couple_anderson, mpi)
        for k in range(1, cfg.couple_max_it + 1):
            self.pressure.set_radii(self.r_vec)
            res = self.pressure.solve(self.P_inj, self.percolated)
            self.P_inj = res.P_inj
            ksp += res.ksp_its
            if self.mech is None:
                return res, k, ksp, snes
            set_changed = mpi.allreduce(bool((self.pressure.active != prev).any()), op=MPI.LOR)
            prev = self.pressure.active.copy()
            dp = None
            if p_last is not None and accel is None and omega == 1.0:
                dp = mpi.allreduce(float(np.max(np.abs(res.p - p_last), initial=0.0)),
                                   op=MPI.MAX)
                if (cfg.couple_extrapolate and not set_changed and dp_last is not None
                        and predicted_change(change, dp_last, dp) < cfg.couple_rtol):
                    return res, k, ksp, snes
            p_last, dp_last = res.p, dp
            if accel is not None and set_changed:
                accel.reset()  # another set is another map: old differences mislead
            self.mech.set_pressure(self.lat.pore_values_ghosts(res.p, box=True))
            u_before = self.mech.u.getArray(readonly=True).copy()  # for cycle_diagnosis
            try:
                snes += self.mech.solve()
            except ConvergenceError as exc:
                if g_eq is None and cfg.couple_newton:
                    # No equilibrium of the solid under these pressures (a particle both of
                    # whose contacts on an axis are open): the coupled one may still exist.
                    self.mech.u.setArray(u_before)
                    no_solid = exc
                    break
                if g_eq is None:
                    raise
                # Pressures on mixed radii the solid cannot balance: back to the last
                # equilibrium and plain iteration from there.
                x, g_eq = self._unmix(accel, g_eq), None
                continue
            r_new, self.h = self.mech.radii(self.r0)
            change = mpi.allreduce(
                float(np.max(np.abs(r_new - self.r), initial=0.0)), op=MPI.MAX) / cfg.rbar
            self.set_radii(r_new)
            if change < cfg.couple_rtol and not set_changed:
                return res, k, ksp, snes
            stuck = change > self.mech.OSCILLATING and k - cut >= RELAX_EVERY
            if stuck and cfg.couple_newton and omega <= RELAX_MIN:
                break  # relaxed as far as it goes and still oscillating: Newton below
            if (cfg.couple_relax and stuck and omega > RELAX_MIN):
                # Still far from a fixed point after RELAX_EVERY iterations: the loop
                # overshoots (each pressure field opens the solid so far that the next undoes
                # it). Relax it, x -> x + omega (G(x) - x), mixing the relaxed map if mixing
                # (model note 13): the fixed point is the same, only the path to it changes.
                if omega == 1.0:
                    self.record.couple_relaxed += 1
                omega, cut = omega / 2.0, k
                if accel is not None:
                    accel.reset()
            if accel is not None and ANDERSON_RESET_ON_SWITCH:
                # Contacts that opened or closed since the last equilibrium: another map
                # too, and a difference across the switch (a jump of the solid) left in
                # the history would offset every later mixed iterate (model note 10).
                opened = self.open_contacts()
                if open_before is not None and mpi.allreduce(
                        bool((opened != open_before).any()), op=MPI.LOR):
                    accel.reset()
                open_before = opened
            if (accel is not None or omega < 1.0) and k < cfg.couple_max_it:
                # the iterate the radii are of: the last mixed one, or (plain so far) the
                # equilibrium the solve started from
                x, g_eq = self._mix(accel, u_before if x is None else x, omega)
            else:
                x = None
        newton = ""
        if cfg.couple_newton:
            # The coupled equilibrium the loop cannot reach (README model note 13).
            if self._coupled is None:
                self._coupled = CoupledNewton(self)
            f_loop = self.mech.force.copy()  # what the solid's last equilibrium balances
            try:
                # From where the loop left the solid, then from the step's first displacement
                # (the last step's equilibrium), then by continuation (model note 13).
                res, its = self._coupled.solve(u_start, self.mech.balanced_force(u_start),
                                               self.mech.u.getArray(readonly=True).copy())
            except ConvergenceError as exc:
                self.mech.force[...] = f_loop
                newton = f"; the coupled Newton did not converge either ({exc})"
                if self._coupled.reached is not None:
                    newton += self._branch_end(*self._coupled.reached)
                elif self._coupled.set_changes:
                    newton += (": the menisci move with the deformation they cause (the "
                               "throats the pressure opens change which menisci advance, "
                               "and that changes the pressure), so no meniscus set was "
                               "found that is in equilibrium with its own displacement "
                               "(README model note 13)")
                r, self.h = self.mech.radii(self.r0)  # back to the solid's last equilibrium
                self.set_radii(r)
                self.pressure.set_radii(self.r_vec)
                res = self.pressure.solve(self.P_inj, self.percolated)
                self.P_inj = res.P_inj
            else:
                self.record.couple_newton += 1
                self.record.couple_snapped += self._coupled.snapped
                return res, k + its, ksp, snes
        if no_solid is not None:
            if self.mech.mindlin:
                what = "the solid found no equilibrium under the pore pressure"
            else:
                # the axial solid's energy is convex and coercive: its equilibrium exists
                what = ("the solid's Newton did not reach its equilibrium under the pore "
                        "pressure (which exists: the axial solid's energy is convex), even "
                        "with backtracking on that energy")
            raise PhysicsError(f"step {self.step}: {what} ({no_solid}){newton}")
        self.record.couple_maxed += 1
        # A loop that cycles on a node no spring holds would only go on from a state that is
        # no equilibrium: stop and say why (README model note 12).
        why = self.mech.cycle_diagnosis(u_before, change)
        if why:
            relaxed = f" (relaxed down to {omega:g})" if omega < 1.0 else ""
            raise PhysicsError(f"step {self.step}: the coupling loop cannot converge"
                               f"{relaxed}: {why}{newton}")
        if mpi.rank == 0:
            hint = "" if accel else "; couple_anderson = 10 accelerates a slow loop"
            warnings.warn(f"step {self.step}: coupling loop hit couple_max_it = "
                          f"{cfg.couple_max_it} (radius change {change:.2e} rbar{hint})"
                          f"{newton}", stacklevel=2)
        return res, cfg.couple_max_it, ksp, snes

    @staticmethod
    def _branch_end(lam, rates, weakest, switches=(0, 0, 0.0), relaxed=""):
        """Why the continuation of the coupled Newton stopped at ``lam`` (model note 13),
        and (``relaxed``) why the relaxation from there found no equilibrium either (model
        note 15).

        The evidence decides the wording: a meniscus set that changed within the last,
        smallest increment is a switch (a kink of the residual Newton did not cross);
        displacement rates that grew are a fold; otherwise both stay possible.
        """
        return Simulation._path_end(lam, rates, weakest, switches) + (
            f"; let go at the step's load from there, the solid does not settle either "
            f"(overdamped relaxation: {relaxed})" if relaxed else "")

    @staticmethod
    def _path_end(lam, rates, weakest, switches):
        """The continuation's part of :meth:`_branch_end`."""
        text = (f": the equilibria connected to the step's start end at {lam:.3g} of the way "
                f"from the pore-pressure force of the last equilibrium to this step's (Newton "
                f"finds none within {CoupledNewton.LAM_MIN:g} beyond it")
        grew = len(rates) >= 2 and rates[-1] > 1.5 * rates[0]
        if grew:
            text += ("; the displacement per unit of the way grew over the last increments, "
                     + ", ".join(f"{r:.3g}" for r in rates) + " h0")
        if weakest:
            text += f"; there {weakest}"
        changed, solves, dlam = switches
        if changed:
            text += (f"; within the last increment ({dlam:.2g} of the way) the set of moving "
                     f"menisci changed in {changed} of its {solves} pressure solves")
        text += ")"
        snap = ("the solid would snap, a jump no quasi-static step follows: where a contact "
                "unloads to h = 0, it would snap open; with Mindlin contacts, where one "
                "reaches full slip, it would slide")
        if changed:
            return text + (": a meniscus starts or stops moving right there, where the "
                           "residual has a kink (its derivative jumps); Newton does not "
                           "cross it, so the path goes on, if at all, only through that "
                           "switch, or folds at it (" + snap + ")")
        if grew:
            return text + f": the path of equilibria folds there ({snap})"
        return (text + f": the path of equilibria folds there ({snap}) or goes on only "
                "through a switch of contacts or menisci that Newton cannot cross")

    def _mix(self, accel, x, omega=1.0):
        """The Anderson and/or relaxed iterate after ``G(x)``; the next pressure solve sees
        its radii (``accel`` None: relaxation alone, ``x + omega (G(x) - x)``).

        Only the radii move to the mixed displacement: the solver keeps its equilibrium
        ``G(x)`` (its warm start, and the contacts reported), so Newton never starts from an
        extrapolation. A mixed displacement past a physical limit is rejected: the plain
        iterate is kept and the history restarts.

        Returns
        -------
        x : ndarray
            The displacement (this rank's block) whose radii are now ``self.r``.
        g : ndarray or None
            The equilibrium ``G(x)`` to fall back to, None if ``x`` is not mixed.
        """
        g = self.mech.u.getArray(readonly=True).copy()
        target = g if omega == 1.0 else x + omega * (g - x)
        mixed = target if accel is None else accel.step(x, target)
        r = self.mech.try_radii(self.r0, mixed)
        if r is None:
            if accel is not None:
                accel.reset()
            return g, None
        self.set_radii(r)
        return mixed, g

    def _unmix(self, accel, g):
        """Restore the equilibrium ``g`` and its radii after a failed mixed iterate."""
        self.record.couple_unmixed += 1
        if accel is not None:
            accel.reset()
        self.mech.u.setArray(g)
        r, self.h = self.mech.radii(self.r0)
        self.set_radii(r)
        return g

    def _kth_smallest(self, tau, k):
        if k == 1:
            return self.lat.mpi.allreduce(float(tau.min(initial=np.inf)), op=MPI.MIN)
        local = np.sort(tau.ravel())[:k] if tau.size else np.empty(0)
        everything = np.sort(np.concatenate(self.lat.mpi.allgather(local)))
        everything = everything[np.isfinite(everything)]
        return float(everything[min(k, everything.size) - 1]) if everything.size else np.inf

    def _fill_dt(self, tau):
        """End of the step: the ``fill_batch``-th fill time, or the last one within the
        window ``(1 + fill_tol) tau_min`` of the first, whichever is later (model note 11).

        Both come from global reductions, so every rank ends the step at the same time.
        """
        dt = self._kth_smallest(tau, self.cfg.fill_batch)
        tol = self.cfg.fill_tol
        if tol > 0.0 and np.isfinite(dt):
            first = dt if self.cfg.fill_batch == 1 else self._kth_smallest(tau, 1)
            inside = tau[tau <= first * (1.0 + tol)]
            last = self.lat.mpi.allreduce(float(inside.max(initial=first)), op=MPI.MAX)
            dt = max(dt, last)
        return dt

    def _stop_dt(self):
        cfg = self.cfg
        if cfg.stop_kind == "pv":
            return cfg.stop_value * self.n_pores * cfg.Vp / cfg.q - self.t
        if cfg.stop_kind == "time":
            return cfg.stop_value - self.t
        return np.inf

    def advance(self):
        """One event-driven step: couple, fill, invade, trap, record."""
        cfg, lat = self.cfg, self.lat
        if self.step % PC_REFRESH_STEPS == 0:
            self.pressure.refresh_preconditioner()
            if self.mech is not None:
                self.mech.refresh_preconditioner()
        counts = self.record.counts()
        try:
            res, its, ksp, snes = self.couple()
        except PnmError:
            # A failed step is no step: its counts would be counted again by a restart
            # from the run file written now (it redoes this step).
            self.record.set_counts(counts)
            raise
        self.p = res.p
        Vp, q = cfg.Vp, cfg.q

        F = res.fill_flux
        total = self._sum(F.sum()) + res.outflow
        flux_error = abs(total - q) / q
        if total <= 0.0:
            # The flowing menisci carry q in the linear solve, but their drives are below
            # what it resolves (about 1e-10 P_inj): nothing would ever fill (dt_max steps).
            raise PhysicsError(
                f"step {self.step}: q = {q:.3g} m3/s is below what the pressure solve "
                f"resolves at P_inj = {res.P_inj:.6g} Pa (no flowing meniscus has a "
                "positive drive): raise q or mu_def; the capillary limit is reached well "
                "above this rate")
        # Project the solver's round-off out of the fluxes so that volume balances exactly.
        scale = q / total if total > 0 else 1.0
        F = F * scale
        outflow = res.outflow * scale
        filling = F > 0
        with np.errstate(divide="ignore"):
            tau = np.where(filling, (1.0 - self.s) * Vp / np.where(filling, F, 1.0), np.inf)
        dt_fill = self._fill_dt(tau)
        dt = min(dt_fill, cfg.dt_max, self._stop_dt())
        if not np.isfinite(dt) or dt <= 0:
            raise PhysicsError(f"step {self.step}: no time step possible (dt = {dt})")

        s = self.s + F * dt / Vp
        full = filling & (tau <= dt * (1.0 + FILL_TIE))
        dt = self._place_excess(s, full, filling, F, dt)
        self.s = s
        self.t += dt
        self.V_out += outflow * dt

        new = full & ~self.invaded
        self.kind[new] = HELD_INJ if cfg.mu_in == 0 else FREE_INVADED
        self.t_invaded[new] = self.t
        # One reduction: any pore invaded, and any on the outer ring.
        flags = np.array([new.any(), (new & lat.on_ring).any()], dtype=np.int32)
        self.lat.mpi.Allreduce(MPI.IN_PLACE, flags, op=MPI.MAX)
        invaded_any, percolating = bool(flags[0]), bool(flags[1])
        if invaded_any:
            self.update_trapping()
        self.pressure.set_state(self.kind, self.s, self.p_trapped)
        self._record(res, dt, its, ksp, snes, flux_error)
        self.step += 1
        if percolating and not self.percolated:
            self.percolated = True
            self.record.percolation = dict(
                S_p=self.record.series["S"][-1], T_p=self.t, P_p=res.P_inj, PV_p=self.pv,
                step=self.step)
            if self.writer is not None:
                self.writer.snapshot(self, "percolation")
        while self.pv >= self._next_snapshot * (1 - 1e-12):
            if self.writer is not None:
                self.writer.snapshot(self, f"pv{self._next_snapshot:.6g}")
            self._next_snapshot += cfg.snapshot_pv

    def _place_excess(self, s, full, filling, F, dt):
        """Set filled pores to ``s = 1`` and give the volume they over- or undershoot to the
        other filling pores pro rata to their inflow; returns the (possibly trimmed) ``dt``.
        """
        Vp = self.cfg.Vp
        for _ in range(64):
            excess = self._sum(((s - 1.0) * Vp)[full].sum())
            s[full] = 1.0
            others = filling & ~full
            W = self._sum(F[others].sum())
            if W <= 0.0:
                # Every filling pore is full: end the step when the last one is. (With no
                # filling pore at all, the outlet takes the whole flow: nothing to place.)
                inflow = self._sum(F[filling].sum())
                return dt - excess / inflow if inflow > 0 else dt
            s[others] += excess * F[others] / (W * Vp)
            over = others & (s >= 1.0)
            if not self.lat.mpi.allreduce(bool(over.any()), op=MPI.LOR):
                return dt
            full |= over
        raise PhysicsError("overshoot redistribution did not settle")

    def update_trapping(self):
        non_inv = (self.kind == FREE) | (self.kind == HELD_ZERO)
        enclosed = non_inv & ~escaping(self.lat, non_inv)
        if self.cfg.trapping:
            self.kind[enclosed] = TRAPPED
            self.p_trapped[enclosed] = self.p[enclosed]
        else:
            self.kind[non_inv] = np.where(enclosed[non_inv], HELD_ZERO, FREE)

    def _record(self, res, dt, its, ksp, snes, flux_error):
        cfg, rec = self.cfg, self.record.series
        s_total = self._sum(self.s.sum())
        inj = s_total - 4.0
        volume = cfg.q * self.t
        n_open = self._sum(np.count_nonzero(self.open_contacts()))
        u_max, u_mean = self.mech.displacement_stats() if self.mech else (0.0, 0.0)
        counts = self.lat.mpi.allreduce(np.array(
            [np.count_nonzero(self.invaded), np.count_nonzero(self.kind == TRAPPED)]))
        P_prev = rec["P_inj"][-1] if rec["P_inj"] else None
        values = dict(
            t=self.t, dt=dt, volume=volume, PV=self.pv, P_inj=res.P_inj,
            S=s_total / self.n_pores, n_invaded=int(counts[0]),
            n_trapped=int(counts[1]), n_open=int(n_open), n_active=res.n_active,
            u_max=u_max, u_mean=u_mean, coupling_its=its, ksp_its=ksp, snes_its=snes,
            volume_error=abs(inj * cfg.Vp + self.V_out - volume) / volume,
            flux_error=flux_error, V=res.v_num / res.v_den if res.v_den > 0 else 0.0,
        )
        for k, v in values.items():
            rec[k].append(v)
        if P_prev is not None and res.P_inj < (1.0 - cfg.haines_drop) * P_prev:
            self.record.haines.append(
                (self.step, self.t, P_prev, res.P_inj, 1.0 - res.P_inj / P_prev))

    # ------------------------------------------------------------------ the run
    def done(self):
        """Has the run reached its stop condition?"""
        cfg = self.cfg
        if cfg.max_steps and self.step >= cfg.max_steps:
            return True
        if self.percolated and (cfg.stop_kind == "percolation" or cfg.mu_in == 0):
            return True
        if cfg.stop_kind in ("pv", "time"):
            return self._stop_dt() <= 1e-12 * max(self.t, 1e-300)
        return False

    def steps(self, control=None):
        """The time loop, one step at a time: a generator that yields this simulation after
        every step until the stop condition.

        The one loop of a run: :meth:`run` drains it, the Python API
        (:class:`pnm_petsc.api.Simulation`) hands its steps to the caller. After every step
        ``progress(sim)``, then ``control(sim)`` (checkpoints, signals), if given, are
        called before the yield. When the stop condition is reached the writer, if any,
        takes the ``end`` snapshot; a caller that stops iterating earlier gets none.

        Parameters
        ----------
        control : callable, optional
            ``control(sim)`` after every step.

        Yields
        ------
        Simulation
            ``self``, after the step.
        """
        while not self.done():
            self.advance()
            if self.progress is not None:
                self.progress(self)
            if control is not None:
                control(self)
            yield self
        if self.writer is not None:
            self.writer.snapshot(self, "end")

    def run(self, control=None):
        """Step until the stop condition; returns the summary dict.

        ``control(sim)``, if given, is called after every step (checkpoints, signals).
        """
        for _ in self.steps(control):
            pass
        return self.summary()

    def summary(self):
        """Run summary (MODEL.md section 9)."""
        cfg, rec = self.cfg, self.record
        ser = {k: np.asarray(v, dtype=float) for k, v in rec.series.items()}
        dt = ser["dt"]
        T = dt.sum()
        P = ser["P_inj"]
        P_avg = float(np.sum(P * dt) / T) if T > 0 else 0.0
        P_std = float(np.sqrt(np.sum((P - P_avg) ** 2 * dt) / T)) if T > 0 else 0.0
        V = float(np.sum(ser["V"] * dt) / T) if T > 0 else 0.0
        F_sk = skeletal_force(cfg.E_star, cfg.a, cfg.h0)
        perc = rec.percolation
        nan = float("nan")
        return dict(
            S_p=perc.get("S_p", nan), P_p=perc.get("P_p", nan), T_p=perc.get("T_p", nan),
            PV_p=perc.get("PV_p", nan), P_avg=P_avg, P_std=P_std, V=V,
            Ca=cfg.mu_in * V / cfg.sigma if cfg.sigma > 0 else float("inf"),
            Mo=cfg.mu_in / cfg.mu_def,
            Fs_Fsk=6.0 * np.pi * cfg.mu_in * cfg.a * V / F_sk,
            Fc_Fsk=np.pi * cfg.a * cfg.sigma / F_sk,
            n_haines=len(rec.haines), percolated=bool(self.percolated), steps=self.step,
            t_end=self.t, PV_end=self.pv, S_end=float(ser["S"][-1]) if self.step else nan,
            u_max=float(ser["u_max"].max(initial=0.0)),
            n_open_max=int(ser["n_open"].max(initial=0)),
            volume_error_max=float(ser["volume_error"].max(initial=0.0)),
            couple_maxed=rec.couple_maxed, couple_relaxed=rec.couple_relaxed,
            couple_newton=rec.couple_newton, couple_snapped=rec.couple_snapped,
            wall_s=self._wall_total(), ranks=self.lat.mpi.size,
        )

    # ------------------------------------------------------------------ checkpoint
    def checkpoint_state(self):
        """Everything a restart needs beyond the series: ``(scalars, fields)``.

        ``fields`` maps a dataset name to ``(kind, owned values, dtype)`` for
        :class:`pnm_petsc.solver.fieldio.FieldIO`.
        """
        lat, pr = self.lat, self.pressure
        perc = {f"perc_{k}": v for k, v in self.record.percolation.items()}
        scalars = dict(t=self.t, step=self.step, P_inj=self.P_inj, V_out=self.V_out,
                       percolated=self.percolated, next_snapshot=self._next_snapshot,
                       couple_maxed=self.record.couple_maxed,
                       couple_relaxed=self.record.couple_relaxed,
                       couple_newton=self.record.couple_newton,
                       couple_snapped=self.record.couple_snapped, wall_before=self._wall_total(),
                       **perc)
        own = (lat.nx, lat.ny)
        fields = dict(
            kind=("pore", self.kind, np.int8), s=("pore", self.s, np.float64),
            p=("pore", self.p, np.float64), p_trapped=("pore", self.p_trapped, np.float64),
            t_invaded=("pore", self.t_invaded, np.float64), r=("node", self.r, np.float64),
            phi=("pore", grid_view(pr.phi.getArray(readonly=True), 1, *own), np.float64),
            psi=("pore", grid_view(pr.psi.getArray(readonly=True), 1, *own), np.float64),
        )
        for d, name in enumerate("WESN"):
            fields[f"active_{name}"] = ("pore", pr.active[d], np.int8)
        if self.mech is not None:
            u = grid_view(self.mech.u.getArray(readonly=True), 2, lat.nnx, lat.nny)
            fields["u"] = ("node", u, np.float64)
        return scalars, fields

    def restore(self, path):
        """Continue from the checkpoint in run file ``path`` (any number of ranks).

        Each rank reads only its own block of every field.
        """
        import h5py

        from .fieldio import FieldIO

        lat, pr = self.lat, self.pressure
        io = FieldIO(lat, parallel=False)
        own = (lat.nx, lat.ny)
        with h5py.File(path, "r") as f:
            ck = f["checkpoint"]
            a = dict(ck.attrs)
            self.t, self.step = float(a["t"]), int(a["step"])
            self.P_inj, self.V_out = float(a["P_inj"]), float(a["V_out"])
            self.percolated = bool(a["percolated"])
            self._next_snapshot = float(a["next_snapshot"])
            self._wall_before = float(a["wall_before"])
            self.record.couple_maxed = int(a["couple_maxed"])
            self.record.couple_relaxed = int(a.get("couple_relaxed", 0))  # older files: 0
            self.record.couple_newton = int(a.get("couple_newton", 0))
            self.record.couple_snapped = int(a.get("couple_snapped", 0))
            self.record.percolation = {k[5:]: (int(v) if k == "perc_step" else float(v))
                                       for k, v in a.items() if k.startswith("perc_")}
            self.kind[...] = io.read(f, "checkpoint/kind", "pore")
            for name in ("s", "p", "p_trapped", "t_invaded"):
                getattr(self, name)[...] = io.read(f, f"checkpoint/{name}", "pore")
            for name, vec in (("phi", pr.phi), ("psi", pr.psi)):
                grid_view(vec.getArray(), 1, *own)[...] = io.read(f, f"checkpoint/{name}",
                                                                  "pore")
            for d, name in enumerate("WESN"):
                pr.active[d] = io.read(f, f"checkpoint/active_{name}", "pore") != 0
            self.set_radii(io.read(f, "checkpoint/r", "node"))
            if self.mech is not None:
                grid_view(self.mech.u.getArray(), 2, lat.nnx, lat.nny)[...] = io.read(
                    f, "checkpoint/u", "node")
                self.h = self.mech.springs()
            ts = f["timeseries"]
            self.record.series = {k: ts[k][...].tolist() for k in SERIES}
            h = f["haines"]
            self.record.haines = [
                (int(st), float(t), float(b), float(c), float(d)) for st, t, b, c, d in
                zip(h["step"][...], h["t"][...], h["P_before"][...], h["P_after"][...],
                    h["drop"][...], strict=True)]
        active = pr.active.copy()
        pr.set_state(self.kind, self.s, self.p_trapped)
        pr.active = active & pr.meniscus

    def _wall_total(self):
        # Rank 0's clock, so that every rank writes the same attribute.
        return self.lat.mpi.bcast(self._wall_before + time.perf_counter() - self.wall0)

    # ------------------------------------------------------------------ fields
    def fields(self):
        """Owned fields of a snapshot: pore arrays and ``(2, nnx, nny)`` node arrays."""
        nodes = dict(r=self.r, open=self.open_contacts().astype(np.int8))
        if self.mech is not None:
            nodes["u"] = grid_view(self.mech.u.getArray(readonly=True), 2,
                                   self.lat.nnx, self.lat.nny).copy()
        else:
            nodes["u"] = np.zeros_like(self.r)
        pores = dict(s=self.s, p=self.p, trapped=(self.kind == TRAPPED).astype(np.int8))
        return pores, nodes

    def destroy(self):
        """Free the PETSc objects (collective); the fields of the solid are gone after."""
        self.destroyed = True
        if self._coupled is not None:
            self._coupled.destroy()
        self.pressure.destroy()
        if self.mech is not None:
            self.mech.destroy()
        self.r_vec.destroy()
        self.lat.destroy()


__all__ = ["Simulation", "SERIES", "PC_REFRESH_STEPS"]
