"""One run's pieces, wired, and the event-driven step over them (MODEL.md sections 7-9).

A step: the coupling loop (:mod:`.coupler`) at the current state, then the step rule
(:mod:`.steprule`) fills pores under its fluxes, the invasion state (:mod:`.state`) takes
the new pores and the trapping update, and the record (:mod:`.record`) the step's row.
Running a simulation to its stop rule with output and checkpoints is the run driver's job
(:mod:`.driver`); what a checkpoint holds is :mod:`.checkpoint`'s.
"""

import gc

import numpy as np
from petsc4py import PETSc

from ..model.errors import PnmError
from . import checkpoint
from .coupler import Coupler
from .gather import gather
from .lattice import Lattice, grid_view
from .pressure_problem import PressureProblem
from .pressure_solver import PressureSolver
from .radii import Radii
from .record import RunClock, RunRecord, measure_step, open_cluster_measures, summary
from .solid_problem import SolidProblem
from .solid_solver import SolidSolver
from .state import InvasionState
from .steprule import step_rule
from .volumes import Storage


class Simulation:
    """Injection into a deformable network: the lattice, both physics and the state.

    Parameters
    ----------
    cfg : Config
        Resolved configuration.
    comm : PETSc.Comm
        Communicator of this run.

    Attributes
    ----------
    state : InvasionState
        Saturations, pore kinds, time, step, ``P_inj``.
    pressure : PressureSolver
    solid : SolidSolver or None
        None when ``mechanics = false``.
    radii : Radii
    record : RunRecord
    percolated_now : bool
        Whether the last step made the run percolate.
    """

    def __init__(self, cfg, comm):
        self.cfg, self.comm = cfg, comm
        self.lat = lat = Lattice(cfg.Nx, cfg.Ny, comm)
        self.pressure = PressureSolver(PressureProblem(lat, cfg), cfg)
        self.solid = SolidSolver(SolidProblem(lat, cfg), cfg) if cfg.mechanics else None
        self.radii = Radii(lat, cfg)
        self.state = InvasionState(lat, cfg)
        self.record = RunRecord()
        self.clock = RunClock(lat.mpi)
        self.coupler = Coupler(cfg, self.pressure, self.solid, self.radii, self.record)
        self.pressure.set_state(self.state.kind, self.state.s, self.state.p_trapped)
        self.rule = step_rule(cfg, lat.mpi)
        self.storage = None
        if self.state.deformed:  # pore volumes that follow the solid (model note 18)
            self.storage = Storage(lat, cfg, self.radii, self.state, self.rule)
            self.pressure.storage = self.storage
        self.percolated_now = False
        self.destroyed = False

    # ------------------------------------------------------------------ shorthands
    @property
    def step(self):
        """Steps done."""
        return self.state.step

    @property
    def t(self):
        """Time (s)."""
        return self.state.t

    @property
    def pv(self):
        """Injected pore volumes."""
        return self.state.pv

    @property
    def percolated(self):
        """Whether an outer-ring pore is invaded."""
        return self.state.percolated

    @property
    def P_inj(self):
        """Injection pressure of the last solve (Pa)."""
        return self.state.P_inj

    @property
    def n_pores(self):
        """Pores of the network."""
        return self.state.n_pores

    # ------------------------------------------------------------------ one step
    def advance(self):
        """One event-driven step: couple, fill, invade, trap, record."""
        st = self.state
        if checkpoint.rebuilds_at(st.step):
            self.pressure.refresh_preconditioner()
            if self.solid is not None:
                self.solid.refresh_preconditioner()
        counts = self.record.counts()
        try:
            res, its, ksp, snes = self.coupler.couple(st)
        except PnmError:
            # A failed step is no step: its counts would be counted again by a restart
            # from the run file written now (it redoes this step).
            self.record.set_counts(counts)
            raise
        st.p = res.p
        dt, flux_error, percolating = self.rule.advance(st, res, self.pressure)
        self.record.add(measure_step(st, self.radii, self.solid, res, dt, its, ksp, snes,
                                     flux_error), st.step, st.t, self.cfg.haines_drop)
        st.step += 1
        self.percolated_now = percolating and not st.percolated
        if self.percolated_now:
            st.percolated = True
            self.record.mark_percolation(T_p=st.t, P_p=res.P_inj, PV_p=st.pv, step=st.step)

    def done(self):
        """Has the run reached its stop condition?"""
        return self.rule.done(self.state.step, self.state.t, self.state.percolated)

    def run(self):
        """Step to the stop condition, nothing written; returns the summary dict."""
        while not self.done():
            self.advance()
        return self.summary()

    def summary(self, final=True):
        """Run summary (MODEL.md section 9); collective.

        ``final``: with the clusters of open contacts (:func:`.record.open_cluster_measures`),
        whose labelling needs the contacts of the whole network on rank 0: gathered once at
        the end of a run, never in the step loop (checkpoints ask without).
        """
        out = summary(self.cfg, self.record, self.state, self.clock.total(), self.lat.mpi.size)
        if final:
            full = gather(self, ("open_x", "open_y"))
            measures = (open_cluster_measures(full["open_x"], full["open_y"])
                        if self.lat.mpi.rank == 0 else None)
            out.update(self.lat.mpi.bcast(measures))
        return out

    # ------------------------------------------------------------------ checkpoint
    def checkpoint_pieces(self):
        """The pieces whose state a checkpoint holds (see :mod:`.checkpoint`)."""
        pieces = [self.state, self.record, self.radii, self.pressure, self.clock]
        pieces += [self.storage] if self.storage is not None else []
        return pieces + ([self.solid] if self.solid is not None else [])

    def checkpoint_state(self):
        """``(scalars, fields)`` of this simulation's pieces (see :func:`checkpoint.collect`)."""
        return checkpoint.collect(self.checkpoint_pieces())

    def restore(self, path):
        """Continue from the checkpoint in run file ``path`` (any number of ranks).

        Each piece reads its own state; each rank only its own block of every field.

        Returns
        -------
        dict
            The checkpoint's scalars (for the run driver's own: its snapshot schedule).
        """
        st = self.state
        with checkpoint.CheckpointFile(path, self.lat) as ck:
            for piece in (st, self.record, self.radii, self.clock, self.storage):
                if piece is not None:
                    piece.restore(ck)
            self.record.restore_series(ck.h5)
            if self.solid is not None:
                self.solid.restore(ck)
                self.radii.h = self.solid.springs()
            self.pressure.set_state(st.kind, st.s, st.p_trapped)
            self.pressure.restore(ck)  # its flowing set on the menisci of that state
            return dict(ck.scalars)

    # ------------------------------------------------------------------ fields
    def fields(self):
        """Owned fields of a snapshot: pore arrays and ``(2, nnx, nny)`` node arrays."""
        radii = self.radii
        nodes = dict(r=radii.r, open=radii.open_contacts().astype(np.int8))
        if self.solid is not None:
            nodes["u"] = grid_view(self.solid.u.getArray(readonly=True), 2,
                                   self.lat.nnx, self.lat.nny).copy()
        else:
            nodes["u"] = np.zeros_like(radii.r)
        st = self.state
        pores = dict(s=st.s, p=st.p, trapped=st.trapped.astype(np.int8))
        if st.deformed:
            pores["V"] = st.V
        return pores, nodes

    def destroy(self):
        """Free the PETSc objects (collective); the fields of the solid are gone after.

        PETSc objects the Python garbage collector frees in parallel are only queued for
        destruction, rank by rank; they are destroyed here together, so that none is left
        for PETSc's finalisation, whose cleanup deadlocked when the ranks' queues differed.
        """
        self.destroyed = True
        self.coupler.destroy()
        self.pressure.destroy()
        if self.storage is not None:
            self.storage.destroy()
        if self.solid is not None:
            self.solid.destroy()
        self.radii.destroy()
        self.lat.destroy()
        gc.collect()
        PETSc.garbage_cleanup(self.comm)


__all__ = ["Lattice", "Simulation"]
