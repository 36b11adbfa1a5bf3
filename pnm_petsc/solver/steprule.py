"""How time advances (MODEL.md section 8): the one module to open to change it.

The event-driven step **(choice)** ends when the ``fill_batch``-th filling pore is full, or
(with ``fill_tol = eps > 0``) at the last fill time within ``(1 + eps)`` of the first
(docs/model-notes.md, note 11), capped by ``dt_max`` and the stop target. Pores that fill
get ``s = 1``; the volume they would overshoot goes to the other filling pores pro rata
(note 3), so that ``sum s Vp + V_out = q t`` to round-off. The fluxes are first projected
onto the rate: the pressure solve makes them sum to ``q`` only to its tolerance (note 2).
Fill times within :data:`FILL_TIE` of the step's count as simultaneous (note 1). The stop
rule (``stop``, ``max_steps``) is here too: the time to the stop target caps a step.
"""

import warnings

import numpy as np
from mpi4py import MPI

from ..model.errors import PhysicsError
from . import messages

#: Fill times within this relative distance of the step's count as simultaneous (ties of
#: symmetric or homogeneous networks fill together, whatever the rank count).
FILL_TIE = 1e-9
#: Rounds of overshoot placement before it is declared unsettled (each completes pores).
PLACE_ROUNDS = 64


class StepRule:
    """The event-driven step of MODEL.md section 8, with the window of ``fill_tol``.

    Parameters
    ----------
    cfg : Config
        ``fill_batch``, ``fill_tol``, ``dt_max``, ``stop``, ``max_steps``, ``q``, ``Vp``.
    mpi : mpi4py communicator
        Every decision is a global reduction: every rank ends a step at the same time.
    """

    def __init__(self, cfg, mpi):
        self.cfg, self.mpi = cfg, mpi
        per_step = cfg.dt_max * cfg.q / cfg.Vp
        if cfg.fill_batch > max(1.0, per_step) and mpi.rank == 0:
            warnings.warn(messages.batch_held_back(cfg, per_step), stacklevel=3)

    def _sum(self, x):
        return self.mpi.allreduce(float(x))

    # ------------------------------------------------------------------ the step
    def advance(self, state, res, pressure):
        """One step after the coupled solve ``res``: fill, invade, trap (collective).

        Parameters
        ----------
        state : InvasionState
            Advanced in place: saturations, time, kinds, trapping.
        res : PressureResult
            The step's coupled pressure solve.
        pressure : PressureSolver
            Given the new state (its throat classes for the next solve).

        Returns
        -------
        dt : float
            The step.
        flux_error : float
            How far the solve's fluxes were from ``q`` (before their projection).
        percolating : bool
            Whether an outer-ring pore was invaded in the step.
        """
        dt, flux_error, _, _, percolating = self.fill_and_invade(state, res, pressure)
        return dt, flux_error, percolating

    def fill_and_invade(self, state, res, pressure):
        """One fill under ``res`` and its invasion: ``(dt, flux_error, new, invaded,
        percolating)`` (the last two over all ranks); the pressure is given the new
        state. Deformed pores (``pressure.storage``) fill at their storage rates."""
        storage = pressure.storage
        rates = storage.rates(res) if storage is not None else None
        s, dt, outflow, full, flux_error = self.fill(
            state.s, res, state.t, state.step, state.V if rates is not None else None,
            rates)
        state.advance(s, dt, outflow, None if rates is None else self.volumes_after)
        new, invaded, percolating = self.invade(state, full)
        pressure.set_state(state.kind, state.s, state.p_trapped)
        return dt, flux_error, new, invaded, percolating

    def invade(self, state, full):
        """The full pores of a fill become invaded, and trapping is updated if any did;
        ``(the newly invaded owned pores, any invaded, any on the outer ring)``, the last
        two over all ranks (one reduction)."""
        new = state.invade(full)
        flags = np.array([new.any(), (new & state.lat.on_ring).any()], dtype=np.int32)
        self.mpi.Allreduce(MPI.IN_PLACE, flags, op=MPI.MAX)
        if flags[0]:
            state.update_trapping()
        return new, bool(flags[0]), bool(flags[1])

    def fill(self, s, res, t, step, V0=None, rates=None):
        """Advance the saturations ``s`` by one step under the fluxes of a pressure solve.

        With deformed pores (``V0`` and ``rates`` given, docs/model-notes.md note 18) each
        pore's volume grows at its storage rate over the step, ``V = V0 + rate t``; the
        invading fluid of a filling pore grows at its inflow ``F``, so it is full after
        ``(1 - s) V0 / (F - rate)``, and ``s = (s V0 + F dt) / (V0 + rate dt)``; invaded
        pores stay full. The fluxes are projected onto what the injection leaves after the
        invaded pores' storage, so that ``sum s V + V_out = q t + 4 Vp`` to round-off.

        Parameters
        ----------
        s : ndarray
            Owned saturations before the step.
        res : PressureResult
            The step's coupled pressure solve: the invading-fluid flux into every owned
            pore (``fill_flux``, m^3/s) and out through the outlet (``outflow``), as solved.
        t : float
            Time at the start of the step.
        step : int
            Steps done (for messages).
        V0, rates : ndarray, optional
            Deformed pores: owned volumes at the step's start (m^3) and their rates of
            change (m^3/s).

        Returns
        -------
        s : ndarray
            Saturations after the step (the pores that filled at exactly 1).
        dt : float
            The step.
        outflow : float
            The outflow projected onto the rate.
        full : ndarray of bool
            Pores full at the end of the step.
        flux_error : float
            ``|sum F + outflow - q| / q`` (less the invaded pores' storage) before the
            projection.

        With deformed pores the volumes at the step's end are left in
        ``self.volumes_after``.
        """
        cfg = self.cfg
        F, outflow, flux_error, net, filling, tau, rates = self.fill_times(s, res, step, V0,
                                                                         rates)
        dt = min(self._fill_dt(tau), cfg.dt_max, self.stop_dt(t))
        if not np.isfinite(dt) or dt <= 0:
            raise PhysicsError(f"step {step}: no time step possible (dt = {dt})")
        if rates is None:
            s = s + F * dt / cfg.Vp
            full = filling & (tau <= dt * (1.0 + FILL_TIE))
            dt = self._place_excess(s, full, filling, F, dt)
            return s, dt, outflow, full, flux_error
        W = s * V0 + F * dt  # invading fluid held, filling pores
        full = filling & (tau <= dt * (1.0 + FILL_TIE))
        dt, W = self._place_volume(W, s, V0, rates, full, filling, F, net, dt)
        #: the deformed pores' volumes at the step's end
        self.volumes_after = V0 + rates * dt
        s = np.where(s >= 1.0, 1.0, W / self.volumes_after)
        s[full] = 1.0
        return s, dt, outflow, full, flux_error

    def fill_times(self, s, res, step, V0=None, rates=None):
        """The fluxes of ``res`` projected onto the rate, and when each pore would be full
        under them (:meth:`fill`'s arguments): ``(F, outflow, flux_error, net, filling,
        tau, rates)``, ``net`` the rate at which a pore's room closes, ``tau`` its fill time
        (``inf`` for pores not filling), ``rates`` the storage rates (projected onto the
        rate when the invaded pores' growth takes all of it)."""
        cfg = self.cfg
        q = cfg.q
        F, outflow = res.fill_flux, res.outflow
        if rates is not None:
            # the injection the invaded pores' own growth leaves to the menisci and outlet
            q = q - self._sum(rates[s >= 1.0].sum())
        total = self._sum(F.sum()) + outflow
        flux_error = abs(total - q) / cfg.q
        if total <= 0.0 and rates is not None:
            # No meniscus flows: the invaded pores' growth takes the whole injection (a
            # cavity inflating); their rates are projected onto it, nothing fills.
            inv = s >= 1.0
            grow = self._sum(rates[inv].sum())
            if grow > 0.0:
                rates = np.where(inv, rates * (cfg.q / grow), rates)
                zero = np.zeros_like(F)
                return zero, 0.0, abs(grow - cfg.q) / cfg.q, zero - rates, zero > 0, \
                    np.full_like(F, np.inf), rates
        if total <= 0.0:
            raise PhysicsError(messages.rate_unresolved(step, cfg.q, res.P_inj))
        # Project the solver's round-off out of the fluxes so that volume balances exactly.
        scale = q / total if total > 0 else 1.0
        F = F * scale
        outflow = outflow * scale
        if rates is None:
            room, net = (1.0 - s) * cfg.Vp, F
            filling = F > 0
        else:
            # a pore fills by inflow, or by shrinking around the invading fluid it holds
            room, net = (1.0 - s) * V0, F - rates
            filling = (net > 0) & ((F > 0) | (s > 0)) & (s < 1.0)
        with np.errstate(divide="ignore"):
            tau = np.where(filling, room / np.where(filling, net, 1.0), np.inf)
        return F, outflow, flux_error, net, filling, tau, rates

    def _place_volume(self, W, s0, V0, rates, full, filling, F, net, dt):
        """:meth:`_place_excess` for deformed pores, on invading volumes ``W`` (``s0`` the
        saturations at the step's start): the full pores keep their volume at the step's
        end, what they over- or undershoot goes to the other filling pores pro rata to their
        inflow, or, when none is left, the step ends when the last of them is full (their
        room closes at ``net``); returns ``(dt, W)``."""
        for _ in range(PLACE_ROUNDS):
            V1 = V0 + rates * dt
            excess = self._sum((W - V1)[full].sum())
            W = np.where(full, V1, W)
            others = filling & ~full
            inflow = self._sum(F[others].sum())
            if inflow <= 0.0:
                # every filling pore is full: the step ends when the last one is, at
                # sum room / sum net over them (their invading fluid is all that flowed)
                room = self._sum(((1.0 - s0) * V0)[filling].sum())
                closing = self._sum(net[filling].sum())
                if excess == 0.0 or closing <= 0.0:
                    return dt, W
                dt = room / closing
                return dt, np.where(full, V0 + rates * dt, W)
            W = np.where(others, W + excess * F / inflow, W)
            over = others & (W >= V1)
            if not self.mpi.allreduce(bool(over.any()), op=MPI.LOR):
                return dt, W
            full |= over
        raise PhysicsError("overshoot redistribution did not settle")

    def _kth_smallest(self, tau, k):
        if k == 1:
            return self.mpi.allreduce(float(tau.min(initial=np.inf)), op=MPI.MIN)
        local = np.sort(tau.ravel())[:k] if tau.size else np.empty(0)
        everything = np.sort(np.concatenate(self.mpi.allgather(local)))
        everything = everything[np.isfinite(everything)]
        return float(everything[min(k, everything.size) - 1]) if everything.size else np.inf

    def _fill_dt(self, tau):
        """End of the step: the ``fill_batch``-th fill time, or the last one within the
        window ``(1 + fill_tol) tau_min`` of the first, whichever is later (note 11).

        Both come from global reductions, so every rank ends the step at the same time.
        """
        dt = self._kth_smallest(tau, self.cfg.fill_batch)
        tol = self.cfg.fill_tol
        if tol > 0.0 and np.isfinite(dt):
            first = dt if self.cfg.fill_batch == 1 else self._kth_smallest(tau, 1)
            inside = tau[tau <= first * (1.0 + tol)]
            last = self.mpi.allreduce(float(inside.max(initial=first)), op=MPI.MAX)
            dt = max(dt, last)
        return dt

    def _place_excess(self, s, full, filling, F, dt):
        """Set filled pores to ``s = 1`` and give the volume they over- or undershoot to the
        other filling pores pro rata to their inflow; returns the (possibly trimmed) ``dt``.
        """
        Vp = self.cfg.Vp
        for _ in range(PLACE_ROUNDS):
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
            if not self.mpi.allreduce(bool(over.any()), op=MPI.LOR):
                return dt
            full |= over
        raise PhysicsError("overshoot redistribution did not settle")

    # ------------------------------------------------------------------ the stop rule
    def stop_dt(self, t):
        """Time left to the stop target (``inf`` for ``stop = percolation``)."""
        cfg = self.cfg
        if cfg.stop_kind == "pv":
            return cfg.stop_value * cfg.n_pores * cfg.Vp / cfg.q - t
        if cfg.stop_kind == "time":
            return cfg.stop_value - t
        return np.inf

    def done(self, step, t, percolated):
        """Has the run reached its stop condition?"""
        cfg = self.cfg
        if cfg.max_steps and step >= cfg.max_steps:
            return True
        if percolated and (cfg.stop_kind == "percolation" or cfg.mu_in == 0):
            return True
        if cfg.stop_kind in ("pv", "time"):
            return self.stop_dt(t) <= 1e-12 * max(t, 1e-300)
        return False


class FrontRule(StepRule):
    """Many steps' fills on the fields of one coupled solve (``step_rule = "front"``).

    A step of this rule is the event rule's step, repeated on the fields of the step's
    coupled solve, lagged, while what those fields get wrong stays small: after each
    round of fills (the event rule's, with its window and its exact volume balance) the
    pores just invaded keep the pressure they were solved with and push on through their
    new menisci (the local update); every meniscus's flux is that of the lagged pressures
    on the new state (:meth:`PressureSolver.lagged`), projected onto ``q`` as always. The
    step ends, and the next one solves pressure and solid afresh, once the lagged
    pressures need a correction above ``front_eps P_inj`` to balance some pore (its net
    outflow over its conductance), or when a round invades nothing, percolates, meets the
    stop target or finds no flowing meniscus (docs/model-notes.md, note 17). Trapping is
    updated after every round; Haines jumps and the series are per step, as with the
    event rule.
    """

    #: Rounds a step may take at the most (each fills at least one pore).
    MAX_ROUNDS = 100_000

    def __init__(self, cfg, mpi):
        super().__init__(cfg, mpi)
        self.eps = cfg.front_eps
        self.rounds = 0  # rounds of the last step
        self.imbalance = 0.0  # the lagged fields' relative error at the step's end

    def advance(self, state, res, pressure):
        """Rounds of :meth:`StepRule.advance` on the lagged fields (see the class)."""
        total, rounds, flux_error = 0.0, 0, None
        self.imbalance = 0.0
        while True:
            dt, err, new, invaded, percolating = self.fill_and_invade(state, res, pressure)
            flux_error = err if flux_error is None else flux_error
            total += dt
            rounds += 1
            if (percolating or not invaded or rounds >= self.MAX_ROUNDS
                    or self.stop_dt(state.t) <= 1e-12 * max(state.t, 1e-300)):
                break
            res, self.imbalance = pressure.lagged(new)
            if self.imbalance > self.eps or self._sum(res.fill_flux.sum()) + \
                    res.outflow <= 0.0:
                break
        self.rounds = rounds
        return total, flux_error, percolating


def step_rule(cfg, mpi):
    """The step rule ``cfg.step_rule`` names."""
    return FrontRule(cfg, mpi) if cfg.step_rule == "front" else StepRule(cfg, mpi)


__all__ = ["FILL_TIE", "FrontRule", "StepRule", "step_rule"]
