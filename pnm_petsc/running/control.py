"""Run control: periodic checkpoints, and a clean stop on SIGTERM / SIGUSR1.

Batch systems send SIGTERM (or a requested SIGUSR1, e.g. SLURM ``--signal=USR1@300``)
before killing a job. The handler only sets a flag; after the current step every rank
learns of it through one reduction, the run writes a checkpoint and stops with
:data:`~pnm_petsc.model.errors.EXIT_CHECKPOINTED`, saying how to resume.
"""

import os
import signal
import time

from mpi4py import MPI


def _max2(a, b, _datatype=None):
    return (max(a[0], b[0]), max(a[1], b[1]))


_MAX2 = MPI.Op.Create(_max2, commute=True)
SIGNALS = tuple(s for s in (getattr(signal, "SIGTERM", None), getattr(signal, "SIGUSR1", None))
                if s is not None)


class Interrupted(Exception):
    """The run was checkpointed and stopped on a signal."""

    def __init__(self, signum, step, t):
        self.signum, self.step, self.t = signum, step, t
        super().__init__(f"{signal.Signals(signum).name} received: checkpoint written at step "
                         f"{step}, t = {t:.6g} s")


class RunControl:
    """Called after every step by :meth:`Simulation.run`; collective.

    Parameters
    ----------
    writer : RunWriter
        Writes the checkpoints.
    every_s : float
        Wall seconds between checkpoints (0: only on a signal).
    mpi : mpi4py communicator
    """

    def __init__(self, writer, every_s, mpi, shared=None):
        self.writer, self.every_s, self.mpi = writer, every_s, mpi
        self.shared = shared  # another control whose handler catches the signals
        self.signum = 0
        self.pending = False
        self.last = time.perf_counter()
        self.checkpoints = 0
        self._previous = {}
        # Fault injection for the tests: PNM_PETSC_FAULT="RANK:STEP[:NAME]" raises on one
        # rank (of the run named NAME only, if given).
        fault = os.environ.get("PNM_PETSC_FAULT", "").split(":")
        self.fault = (int(fault[0]), int(fault[1])) if len(fault) >= 2 else None
        self.fault_name = fault[2] if len(fault) > 2 else None
        # ... and PNM_PETSC_SIGNAL_AT_STEP=N acts as if SIGUSR1 arrived after step N.
        at = os.environ.get("PNM_PETSC_SIGNAL_AT_STEP", "")
        self.signal_at = int(at) if at else None

    def install(self):
        """Catch the batch system's warning signals (main thread only)."""
        for s in SIGNALS:
            self._previous[s] = signal.signal(s, self._on_signal)
        return self

    def uninstall(self):
        """Restore the previous handlers."""
        for s, h in self._previous.items():
            signal.signal(s, h)
        self._previous = {}

    def _on_signal(self, signum, frame):
        self.signum = signum

    def __call__(self, sim):
        from ..solver.simulation import PC_REFRESH_STEPS

        if self.fault and self.fault == (self.mpi.rank, sim.step) and \
                self.fault_name in (None, sim.cfg.name):
            raise RuntimeError(f"injected fault on rank {self.mpi.rank} at step {sim.step}")
        if self.signal_at is not None and sim.step == self.signal_at:
            self.signum = signal.SIGUSR1
        now = time.perf_counter()
        due = self.every_s > 0 and now - self.last >= self.every_s and self.mpi.rank == 0
        local = self.shared.signum if self.shared is not None else self.signum
        # One reduction a step carries both the signal and rank 0's clock.
        signum, due = self.mpi.allreduce((int(local), int(due)), op=_MAX2)
        self.pending |= bool(signum) or bool(due)
        # Only where the preconditioner is rebuilt anyway: the restart is then exact.
        if self.pending and sim.step % PC_REFRESH_STEPS == 0:
            self.writer.checkpoint(sim)
            self.checkpoints += 1
            self.pending = False
            self.last = time.perf_counter()
            if signum:
                raise Interrupted(signum, sim.step, sim.t)
