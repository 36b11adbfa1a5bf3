"""The in-memory counterpart of the run-file writer: an observer of the run driver that
keeps the snapshots (gathered to rank 0 when they are taken, as the writer gathers them
without parallel HDF5) and makes the :class:`~pnm_petsc.post.result.Result` of
``pnm_petsc.run`` without ``out``.
"""

import numpy as np

from ..model.version import __version__
from ..post.result import Result
from ..solver.gather import gather

#: The fields of a snapshot, named and shaped as in the run file (docs/runfile.md).
SNAPSHOT_FIELDS = ("s", "p", "trapped", "u", "r_x", "r_y", "open_x", "open_y")


class Keeper:
    """Keeps a run's snapshots in memory (collective: every rank takes part in gathering).

    Parameters
    ----------
    sim : Simulation
        The run (its network is gathered now).
    """

    def __init__(self, sim):
        lat = sim.lat
        self.root = lat.mpi.rank == 0
        r0 = lat.gather_nodes(sim.radii.r0)
        inlet = lat.gather_pores(sim.state.inlet.astype(float))
        self.network = (dict(r0_x=r0[:-1, :, 0].copy(), r0_y=r0[:, :-1, 1].copy(),
                             inlet=inlet.astype(np.int8)) if self.root else {})
        self.snapshots = []

    def snapshot(self, sim, label):
        """Gather the current fields as the next snapshot (an observer's call)."""
        fields = gather(sim, SNAPSHOT_FIELDS)
        attrs = dict(t=sim.t, PV=sim.pv, step=sim.step, label=label)
        self.snapshots.append((attrs, fields if self.root else {}))

    def result(self, sim, status="complete", error=""):
        """The :class:`Result` of the run so far, with ``status`` and ``error``."""
        t_invaded = gather(sim, ["t_invaded"])["t_invaded"]
        summary = {**sim.summary(), "version": __version__, "status": status, "error": error}
        return Result(sim.cfg, summary, sim.record, self.network, self.snapshots, t_invaded)


__all__ = ["Keeper", "SNAPSHOT_FIELDS"]
