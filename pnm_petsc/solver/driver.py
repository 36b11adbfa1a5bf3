"""The run driver: steps a simulation to its stop rule and tells its observers.

The one loop of every run: the command line's and the study farm's (with the run-file
writer, signals and checkpoints, progress lines), the Python API's (an in-memory keeper,
or the caller's own loop over :meth:`RunDriver.steps`) and the verification's. Observers
are duck-typed, each with either or both of

- ``snapshot(sim, label)``: the fields at percolation, every ``snapshot_pv`` injected pore
  volumes (:class:`SnapshotSchedule`, labels ``pv0.05``, ...) and at the end;
- ``after_step(driver)``: after every step, in the order given (progress, then control).

The driver's own state (the snapshot schedule) is a piece of the checkpoint.
"""

import numpy as np

from . import checkpoint


class SnapshotSchedule:
    """Snapshots every ``every`` injected pore volumes (MODEL.md section 9); 0: none.

    Parameters
    ----------
    every : float
        Pore volumes between snapshots (``snapshot_pv``).
    """

    def __init__(self, every):
        self.every = every
        self.next = every if every > 0 else np.inf

    def due(self, pv):
        """The labels of the snapshots due at ``pv`` injected pore volumes (and move on)."""
        labels = []
        while pv >= self.next * (1 - 1e-12):
            labels.append(f"pv{self.next:.6g}")
            self.next += self.every
        return labels

    def checkpoint(self):
        """``(scalars, fields)`` of a checkpoint."""
        return {"next_snapshot": self.next}, {}

    def restore(self, scalars):
        """The schedule from a checkpoint's scalars."""
        self.next = float(scalars["next_snapshot"])


class EveryStep:
    """An observer that calls ``fn(sim)`` after every step."""

    def __init__(self, fn):
        self.fn = fn

    def after_step(self, driver):
        """Call the function with the simulation."""
        self.fn(driver.sim)


class RunDriver:
    """Steps ``sim`` to its stop rule, telling ``observers``.

    Parameters
    ----------
    sim : Simulation
    observers : sequence, optional
        See the module docstring; more can be appended to :attr:`observers` later.
    """

    def __init__(self, sim, observers=()):
        self.sim = sim
        self.observers = list(observers)
        self.schedule = SnapshotSchedule(sim.cfg.snapshot_pv)

    def _snapshot(self, label):
        for obs in self.observers:
            if hasattr(obs, "snapshot"):
                obs.snapshot(self.sim, label)

    def steps(self):
        """Step until the stop rule: a generator yielding the simulation after each step.

        After a step the observers get its snapshots (percolation, then the scheduled
        ones), then ``after_step``, before the yield. When the stop rule is met they get
        the ``end`` snapshot; a caller that stops iterating earlier gets none.
        """
        sim = self.sim
        while not sim.done():
            sim.advance()
            if sim.percolated_now:
                self._snapshot("percolation")
            for label in self.schedule.due(sim.pv):
                self._snapshot(label)
            for obs in self.observers:
                if hasattr(obs, "after_step"):
                    obs.after_step(self)
            yield sim
        self._snapshot("end")

    def run(self):
        """Step until the stop rule; returns the summary."""
        for _ in self.steps():
            pass
        return self.sim.summary()

    # ------------------------------------------------------------------ checkpoint
    def checkpoint_state(self):
        """``(scalars, fields)`` of a checkpoint: the simulation's pieces and the schedule."""
        return checkpoint.collect([*self.sim.checkpoint_pieces(), self.schedule])

    def restore(self, path):
        """Continue from the checkpoint in run file ``path`` (any number of ranks)."""
        self.schedule.restore(self.sim.restore(path))


__all__ = ["EveryStep", "RunDriver", "SnapshotSchedule"]
