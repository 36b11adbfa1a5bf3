"""The staggered coupling loop of one step (MODEL.md section 7), with its accelerations and
fall-backs.

    repeat: pressure on the radii r_k -> P_inj, p, flowing menisci;
            forces f(p); solid -> u; radii r_(k+1)
    until max |r_(k+1) - r_k| / rbar < couple_rtol and the meniscus set did not change

The stopping test is always that one (the fixed point is the plain loop's); what may differ
is the path to it (docs/model-notes.md): the skipped confirming solve of the solid
(``couple_extrapolate``, note 9), Anderson mixing (``couple_anderson``, note 10), halving
the loop's step while it oscillates (``couple_relax``, note 13), and, where the loop has no
fixed point it can reach, the coupled Newton (``couple_newton``, notes 13 and 15).
"""

import warnings
from dataclasses import dataclass

import numpy as np
from mpi4py import MPI

from ..model.errors import ConvergenceError, PhysicsError
from . import messages
from .anderson import Anderson
from .coupled_newton import CoupledNewton
from .diagnosis import SolidDiagnosis

#: A coupling loop whose radii still change by more than ``OSCILLATING`` rbar an iteration
#: after this many iterations (since the last cut) is relaxed by half, down to
#: ``RELAX_MIN`` (model note 13); one that converges never is.
RELAX_EVERY = 10
RELAX_MIN = 1.0 / 16.0
OSCILLATING = SolidDiagnosis.OSCILLATING

#: Deformed pores: solves in a row whose meniscus set flipped back to the one of two
#: solves before, before the coupled Newton takes the step.
SET_FLIPS = 4

_CONVERGED, _FALL_BACK = "converged", "fall back"

#: A coupling iteration after one solid solve only drives the next while that solve moved
#: the radii by at least this many ``couple_rtol`` (model note 20).
DRIVE_FAR = 100.0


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
class _Loop:
    """The state of one step's loop between its iterations."""

    prev: np.ndarray  # the flowing set of the last pressure solve
    prev2: np.ndarray | None = None  # the one before (deformed pores: set cycles)
    flips: int = 0  # consecutive solves whose set is the one of two solves before
    u_start: np.ndarray | None = None  # the solid at the step's start (coupled Newton)
    accel: Anderson | None = None
    ksp: int = 0
    snes: int = 0
    p_last: np.ndarray | None = None
    dp_last: float | None = None
    change: float | None = None
    change_before: float | None = None  # the change of the solid solve before that
    exact_next: bool = False  # the loop would have ended on an inexact solve
    x: np.ndarray | None = None  # the iterate whose radii the next pressure sees
    g_eq: np.ndarray | None = None  # the equilibrium to fall back to from a mixed x
    open_before: np.ndarray | None = None
    omega: float = 1.0  # relaxation of the loop
    cut: int = 0  # the iteration it was last cut at
    u_before: np.ndarray | None = None  # the solid before the last solve
    no_solid: ConvergenceError | None = None  # the solid's failure, if that ended it


class Coupler:
    """Couples the pressure and the solid of a step to the loop's fixed point.

    Parameters
    ----------
    cfg : Config
        ``couple_*`` keys, ``rbar``.
    pressure : PressureSolver
    solid : SolidSolver or None
        None: uncoupled (one pressure solve a step).
    radii : Radii
        The throat radii, moved by the loop.
    record : RunRecord
        Receives the loop's counters (``couple_relaxed``, ``couple_newton`` ...).
    reset_on_switch : bool, optional
        Anderson mixing forgets its history where a contact opens or closes (model note
        10); False keeps it (the behaviour before, for the tests that show why).
    """

    def __init__(self, cfg, pressure, solid, radii, record, reset_on_switch=True):
        self.cfg, self.pressure, self.solid = cfg, pressure, solid
        self.radii, self.record = radii, record
        self.mpi = radii.lat.mpi
        self.reset_on_switch = reset_on_switch
        self.newton = None  # the coupled Newton, made on first use
        #: Over the coupler's life (a failed step included): mixed iterates the solid could
        #: not balance, and Anderson histories forgotten where contacts switched.
        self.unmixed = self.switch_resets = 0
        self.lagged_steps = 0  # steps that kept the solid of the step before (couple_lag)

    # ------------------------------------------------------------------ the loop
    def couple(self, state):
        """The staggered loop at the current state; ``state.P_inj`` follows its solves.

        With deformed pores (model note 18) the loop's pressure solves carry the
        fixed-stress term of :class:`~.volumes.Storage` (it vanishes at the fixed point).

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

        Raises
        ------
        PhysicsError
            The solid has no equilibrium, or the loop cannot converge (with why and where).
        """
        storage = self.pressure.storage
        if storage is None or self.solid is None:
            return self._couple(state)
        storage.start(state)
        try:
            return self._couple(state)
        finally:
            storage.split = None

    def _couple(self, state):
        """:meth:`couple`'s loop."""
        cfg = self.cfg
        loop = _Loop(prev=self.pressure.active.copy())
        if self.solid is not None and cfg.couple_newton:  # where the coupled Newton sets out
            loop.u_start = self.solid.u.getArray(readonly=True).copy()
        if cfg.couple_anderson and self.solid is not None:
            loop.accel = Anderson(cfg.couple_anderson, self.mpi)
        for k in range(1, cfg.couple_max_it + 1):
            res = self._pressure(state, drive=self._drives_only(loop, k))
            loop.ksp += res.ksp_its
            if self.pressure.storage is not None:  # deformed pores: the step's length
                self.pressure.storage.expect(res)
            if self.solid is None:
                return res, k, loop.ksp, loop.snes
            outcome = self._iterate(loop, res, k)
            if outcome is _CONVERGED and not res.exact:
                # the test passed on pressures solved to drive the solid only: one more
                # iteration, exact, ends the loop under the same test (model note 20)
                loop.exact_next, outcome = True, None
            if outcome is _CONVERGED:
                return res, k, loop.ksp, loop.snes
            if outcome is _FALL_BACK:
                break
        return self._fall_back(state, loop, res, k)

    def _iterate(self, loop, res, k):
        """One solid solve of the loop after the pressure ``res``; converged, fall back or
        go on (None)."""
        cfg = self.cfg
        active = self.pressure.active
        set_changed = self.mpi.allreduce(bool((active != loop.prev).any()), op=MPI.LOR)
        if self.pressure.storage is not None and self._set_cycles(loop, active, set_changed):
            return _FALL_BACK
        loop.prev = active.copy()
        if self._extrapolated(loop, res, set_changed):
            return _CONVERGED
        if loop.accel is not None and set_changed:
            loop.accel.reset()  # another set is another map: old differences mislead
        self.solid.problem.set_pressure(self.radii.lat.pore_values_ghosts(res.p, box=True))
        loop.u_before = self.solid.u.getArray(readonly=True).copy()  # for cycle_diagnosis
        try:
            # the first iteration's radii only drive the next pressure (and the loop's
            # next solid solve is exact), where its pressure drove (model note 20)
            loop.snes += self.solid.solve(drive=k == 1 and not res.exact)
        except ConvergenceError as exc:
            if loop.g_eq is None and cfg.couple_newton:
                # No equilibrium of the solid under these pressures (a particle both of
                # whose contacts on an axis are open): the coupled one may still exist.
                self.solid.u.setArray(loop.u_before)
                # kept without its traceback: its frames (this one, holding the loop, and
                # the SNES callback's, holding PETSc wrappers) would make a reference cycle
                # that the garbage collector frees at different times on different ranks,
                # and PETSc's collective garbage cleanup then hangs
                loop.no_solid = exc.with_traceback(None)
                return _FALL_BACK
            if loop.g_eq is None:
                raise
            # Pressures on mixed radii the solid cannot balance: back to the last
            # equilibrium and plain iteration from there.
            loop.x, loop.g_eq = self._unmix(loop.accel, loop.g_eq), None
            return None
        try:
            r_new, self.radii.h = self.solid.radii(self.radii.r0)
        except PhysicsError:
            if self.pressure.storage is None or not cfg.couple_newton:
                raise
            # Deformed pores: an iterate's storage pressure pushed the solid past a
            # physical limit; the coupled Newton, whose trials are checked, takes the step.
            self.solid.u.setArray(loop.u_before)
            return _FALL_BACK
        before = loop.change_before = loop.change
        loop.change = self.mpi.allreduce(
            float(np.max(np.abs(r_new - self.radii.r), initial=0.0)), op=MPI.MAX) / cfg.rbar
        if self.pressure.storage is not None and before is not None and loop.change > before:
            self.pressure.storage.stiffen()  # the split overshoots: a larger beta
        self.radii.set(r_new, self.solid.u.getArray(readonly=True))
        if loop.change < cfg.couple_rtol and not set_changed and self._volumes_settled():
            return _CONVERGED
        if k == 1 and loop.change < cfg.couple_lag:
            # The staggered step (couple_lag > 0, docs/model-notes.md note 17): the radii
            # the pressure was solved on were within couple_lag rbar of the solid's answer
            # to it; the next step starts from that answer.
            self.lagged_steps += 1
            return _CONVERGED
        stuck = loop.change > OSCILLATING and k - loop.cut >= RELAX_EVERY
        if stuck and cfg.couple_newton and loop.omega <= RELAX_MIN:
            return _FALL_BACK  # relaxed as far as it goes and still oscillating: Newton
        self._relax_if_stuck(loop, stuck, k)
        self._next_iterate(loop, k)
        return None

    def _pressure(self, state, drive=False):
        """The pressure solve on the current radii; ``state.P_inj`` follows it."""
        self.pressure.set_radii(self.radii.vec)
        res = self.pressure.solve(state.P_inj, state.percolated, drive=drive)
        state.P_inj = res.P_inj
        return res

    def _drives_only(self, loop, k):
        """Whether the pressures of iteration ``k`` only drive the solid (solved to
        ``-pressure_drive_rtol``, docs/model-notes.md note 20): not where the loop may end
        on them. The loop is expected to end on iteration ``k`` once the change its solid
        solve would make, estimated from the loop's rate (``c_(k-1)^2 / c_(k-2)``, as the
        iteration contracts), is below ``couple_rtol``; with one change known, while it is
        above ``DRIVE_FAR couple_rtol`` (a step's first solid solve moves the radii by far
        more than the tolerance). Never with deformed pores, mixing, relaxation or the
        staggered step, whose first iteration may end the loop."""
        cfg = self.cfg
        if (self.solid is None or loop.exact_next or self.pressure.storage is not None
                or loop.accel is not None or loop.omega != 1.0
                or (k == 1 and cfg.couple_lag > 0.0)):
            return False
        if k == 1:
            return True
        if loop.change is None:
            return False
        if loop.change_before is None or loop.change_before <= 0.0:
            return loop.change >= DRIVE_FAR * cfg.couple_rtol
        return loop.change * loop.change / loop.change_before >= cfg.couple_rtol

    def _extrapolated(self, loop, res, set_changed):
        """Whether the confirming mechanics solve can be skipped (model note 9)."""
        dp = None
        if loop.p_last is not None and loop.accel is None and loop.omega == 1.0:
            dp = self.mpi.allreduce(float(np.max(np.abs(res.p - loop.p_last), initial=0.0)),
                                    op=MPI.MAX)
            if (self.cfg.couple_extrapolate and not set_changed and loop.dp_last is not None
                    and predicted_change(loop.change, loop.dp_last, dp) < self.cfg.couple_rtol
                    and self._volumes_settled()):
                return True
        loop.p_last, loop.dp_last = res.p, dp
        return False

    def _set_cycles(self, loop, active, set_changed):
        """Deformed pores: whether the meniscus set has flipped between the same two sets
        for ``SET_FLIPS`` solves (a meniscus that flows moves the solid, and the storage
        of that move stops it): the loop has no fixed point to find, the coupled Newton
        is handed the step (model note 18)."""
        back = (set_changed and loop.prev2 is not None and not self.mpi.allreduce(
            bool((active != loop.prev2).any()), op=MPI.LOR))
        loop.flips = loop.flips + 1 if back else 0
        loop.prev2 = loop.prev
        return self.cfg.couple_newton and loop.flips >= SET_FLIPS

    def _volumes_settled(self):
        """Deformed pores: the volumes are part of the fixed point, with the same test as
        the radii (each pore's volume change over the step moved by less than
        ``couple_rtol Vp`` between the last two solves)."""
        storage = self.pressure.storage
        return storage is None or storage.change < self.cfg.couple_rtol

    def _relax_if_stuck(self, loop, stuck, k):
        """Still far from a fixed point after RELAX_EVERY iterations: the loop overshoots
        (each pressure field opens the solid so far that the next undoes it). Relax it,
        ``x -> x + omega (G(x) - x)``, mixing the relaxed map if mixing (model note 13):
        the fixed point is the same, only the path to it changes."""
        if self.cfg.couple_relax and stuck and loop.omega > RELAX_MIN:
            if loop.omega == 1.0:
                self.record.couple_relaxed += 1
            loop.omega, loop.cut = loop.omega / 2.0, k
            if loop.accel is not None:
                loop.accel.reset()

    def _next_iterate(self, loop, k):
        """The iterate the next pressure solve sees: mixed, relaxed, or the equilibrium."""
        if loop.accel is not None and self.reset_on_switch:
            # Contacts that opened or closed since the last equilibrium: another map too,
            # and a difference across the switch (a jump of the solid) left in the history
            # would offset every later mixed iterate (model note 10).
            opened = self.radii.open_contacts()
            if loop.open_before is not None and self.mpi.allreduce(
                    bool((opened != loop.open_before).any()), op=MPI.LOR):
                loop.accel.reset()
                self.switch_resets += 1
            loop.open_before = opened
        if (loop.accel is not None or loop.omega < 1.0) and k < self.cfg.couple_max_it:
            # the iterate the radii are of: the last mixed one, or (plain so far) the
            # equilibrium the solve started from
            start = loop.u_before if loop.x is None else loop.x
            loop.x, loop.g_eq = self._mix(loop.accel, start, loop.omega)
        else:
            loop.x = None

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
            The displacement (this rank's block) whose radii are now the current ones.
        g : ndarray or None
            The equilibrium ``G(x)`` to fall back to, None if ``x`` is not mixed.
        """
        g = self.solid.u.getArray(readonly=True).copy()
        target = g if omega == 1.0 else x + omega * (g - x)
        mixed = target if accel is None else accel.step(x, target)
        r = self.solid.problem.try_radii(self.radii.r0, mixed)
        if r is None:
            if accel is not None:
                accel.reset()
            return g, None
        self.radii.set(r, mixed)
        return mixed, g

    def _unmix(self, accel, g):
        """Restore the equilibrium ``g`` and its radii after a failed mixed iterate."""
        self.record.couple_unmixed += 1
        self.unmixed += 1
        if accel is not None:
            accel.reset()
        self.solid.u.setArray(g)
        self.radii.follow(self.solid)
        return g

    # ------------------------------------------------------------------ past the loop
    def _fall_back(self, state, loop, res, k):
        """The loop ended without converging: the coupled Newton, else a stop or a warning."""
        cfg = self.cfg
        newton = ""
        if cfg.couple_newton:
            if self.pressure.storage is not None:
                # the coupled Newton's residual is the coupled balance itself: plain solves
                self.pressure.storage.split = None
            solved, res, its, newton = self._coupled_newton(state, loop)
            if solved:
                return res, k + its, loop.ksp, loop.snes
        if loop.no_solid is not None:
            raise PhysicsError(messages.solid_without_equilibrium(
                state.step, self.solid.mindlin, loop.no_solid, newton),
                headline=messages.soft_stop_headline(state.step, cfg, "the solid's Newton"))
        self.record.couple_maxed += 1
        # A loop that cycles on a node no spring holds would only go on from a state that is
        # no equilibrium: stop and say why (README model note 12).
        why = self.solid.cycle_diagnosis(loop.u_before, loop.change)
        if why:
            raise PhysicsError(messages.loop_cannot_converge(state.step, loop.omega, why,
                                                             newton),
                               headline=messages.soft_stop_headline(
                                   state.step, cfg, "the coupling loop"))
        if self.mpi.rank == 0:
            warnings.warn(messages.loop_at_max_it(state.step, cfg.couple_max_it, loop.change,
                                                  loop.accel, newton), stacklevel=3)
        if not res.exact:  # the step is filled with exact pressures (model note 20)
            res = self._pressure(state)
            loop.ksp += res.ksp_its
        return res, cfg.couple_max_it, loop.ksp, loop.snes

    def _coupled_newton(self, state, loop):
        """The coupled equilibrium the loop cannot reach (model note 13).

        Returns ``(solved, res, its, why not)``: on failure the solid is back at its last
        equilibrium in the loop and ``res`` is the pressure on its radii.
        """
        solid = self.solid
        if self.newton is None:
            self.newton = CoupledNewton(self.pressure, solid, self.radii)
        cn = self.newton
        f_loop = solid.force.copy()  # what the solid's last equilibrium balances
        try:
            # From where the loop left the solid, then from the step's first displacement
            # (the last step's equilibrium), then by continuation (model note 13).
            res, its = cn.solve(state.P_inj, state.percolated, loop.u_start,
                                solid.problem.balanced_force(loop.u_start),
                                solid.u.getArray(readonly=True).copy())
        except ConvergenceError as exc:
            state.P_inj = cn.P_inj
            solid.force[...] = f_loop
            why_not = messages.newton_failed(exc, cn.reached, cn.set_changes)
            self.radii.follow(solid)  # back to the solid's last equilibrium
            return False, self._pressure(state), 0, why_not
        state.P_inj = cn.P_inj
        self.record.couple_newton += 1
        self.record.couple_snapped += cn.snapped
        return True, res, its, ""

    def destroy(self):
        """Free the coupled Newton's PETSc objects, if it was made."""
        if self.newton is not None:
            self.newton.destroy()


__all__ = ["Coupler", "OSCILLATING", "RELAX_EVERY", "RELAX_MIN", "predicted_change"]
