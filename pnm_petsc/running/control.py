"""Run control: periodic checkpoints, and a clean stop on SIGTERM / SIGUSR1.

Batch systems send SIGTERM (or a requested SIGUSR1, e.g. SLURM ``--signal=USR1@300``)
before killing a job. The handler only sets a flag; after the current step every rank
learns of it through one reduction, the run writes a checkpoint at the next step where one
may be taken (:func:`pnm_petsc.solver.checkpoint.rebuilds_at`) and stops with
:data:`~pnm_petsc.model.errors.EXIT_CHECKPOINTED`, saying how to resume.
"""

import signal
import time

from mpi4py import MPI

from ..solver.checkpoint import rebuilds_at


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
    """An observer of the run driver (:meth:`after_step`): checkpoints and signals;
    collective.

    Parameters
    ----------
    writer : RunWriter
        Writes the checkpoints.
    every_s : float
        Wall seconds between checkpoints (0: only on a signal).
    mpi : mpi4py communicator
    shared : RunControl, optional
        Another control whose handler catches the signals (the farm installs one for all).
    """

    def __init__(self, writer, every_s, mpi, shared=None):
        self.writer, self.every_s, self.mpi = writer, every_s, mpi
        self.shared = shared
        self.signum = 0
        self.pending = False
        self.last = time.perf_counter()
        self.checkpoints = 0
        self._previous = {}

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

    def after_step(self, driver):
        """Checkpoint when due or signalled (at a checkpointable step); stop if signalled.

        Raises
        ------
        Interrupted
            A signal arrived: the checkpoint is written, the run stops here.
        """
        sim = driver.sim
        now = time.perf_counter()
        due = self.every_s > 0 and now - self.last >= self.every_s and self.mpi.rank == 0
        local = self.shared.signum if self.shared is not None else self.signum
        # One reduction a step carries both the signal and rank 0's clock.
        signum, due = self.mpi.allreduce((int(local), int(due)), op=_MAX2)
        self.pending |= bool(signum) or bool(due)
        # Only where the preconditioners are rebuilt anyway: the restart is then exact.
        if self.pending and rebuilds_at(sim.step):
            self.writer.checkpoint(driver)
            self.checkpoints += 1
            self.pending = False
            self.last = time.perf_counter()
            if signum:
                raise Interrupted(signum, sim.step, sim.t)
