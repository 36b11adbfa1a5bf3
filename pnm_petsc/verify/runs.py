"""One task of the verification: a simulation run (or a plain function) on a communicator.

A simulation task builds :class:`pnm_petsc.solver.simulation.Simulation` directly (no run file),
steps it to its stop condition and returns, on the communicator's rank 0, a dict with the
summary, chosen time series, chosen fields gathered to global ``[i, j]`` order at the end
(and at percolation when the run goes on past it), the wall time and any error. Needs
PETSc initialised by the caller.
"""

import time
import traceback
from dataclasses import dataclass, field

import numpy as np

__all__ = ["Task", "execute", "make_config"]

#: Series kept by default (MODEL.md section 9 names).
SERIES = ("t", "PV", "P_inj", "S", "u_max", "n_open", "volume_error")


@dataclass
class Task:
    """A unit of work for the farm.

    Attributes
    ----------
    key : str
        Unique name (the result's key).
    cfg : dict, optional
        Configuration: ``case`` (a case file or preset name, optional) plus keys of
        :class:`pnm_petsc.model.config.Config`. Absent for function tasks.
    fn : callable, optional
        A function task: ``fn(**args)`` returns the result dict (rank 0 of a 1-rank group).
    args : dict
        Arguments of ``fn``, or of ``post``.
    ranks : int
        1 (a one-rank group) or 0 (every rank of the world).
    cost : float
        Relative cost estimate: the farm starts the most expensive tasks first.
    fields : tuple of str
        Fields to gather: pore ``s p trapped t_invaded invaded``, node ``r r0 u open``
        (``r0``: the initial radii).
    series : tuple of str
        Time series to keep.
    post : callable, optional
        ``post(result, **args)`` on rank 0 after the run; returns a dict merged into the
        result (and may drop bulky fields).
    opts : dict
        PETSc options set while the simulation is built (then removed).
    max_wall_s : float, optional
        Stop the run (status ``timeout``) after this many wall seconds; default
        ``max(300, 6 cost)`` (a stalled run must not eat the report's budget).
    """

    key: str
    cfg: dict | None = None
    fn: object = None
    args: dict = field(default_factory=dict)
    ranks: int = 1
    cost: float = 1.0
    fields: tuple = ("t_invaded",)
    series: tuple = SERIES
    post: object = None
    opts: dict = field(default_factory=dict)
    max_wall_s: float | None = None

    def __post_init__(self):
        if self.max_wall_s is None:
            self.max_wall_s = max(300.0, 6.0 * self.cost)


def make_config(spec):
    """A validated :class:`~pnm_petsc.model.config.Config` from a task's ``cfg`` dict."""
    from ..model.config import Config, load_case

    spec = dict(spec)
    case = spec.pop("case", None)
    base = load_case(case) if case else {}
    base.pop("name", None)
    return Config.from_dict({**base, **spec})


def _gather(sim, names):
    """Requested fields in global order on the run's rank 0 (None elsewhere): pore fields
    ``(Nx, Ny)`` (``trapped``, ``invaded`` as bool), node fields ``(2, Nx+1, Ny+1)``."""
    from ..solver.gather import FLAGS, NODE_FIELDS, gather

    out = gather(sim, names)
    if sim.lat.mpi.rank != 0:
        return None
    for name in names:
        if name in NODE_FIELDS:
            out[name] = np.ascontiguousarray(np.moveaxis(out[name], -1, 0).astype(float))
        elif name in FLAGS:
            out[name] = out[name] > 0
        else:
            out[name] = out[name].astype(float)
    return out


def execute(task, comm):
    """Run ``task`` on ``comm`` (collective); the result dict on its rank 0, else None.

    Parameters
    ----------
    task : Task
    comm : PETSc.Comm
        The task's communicator.

    Returns
    -------
    dict or None
        ``key, status ('complete' | 'failed' | 'timeout'), error, wall_s, ranks`` and, for
        a simulation, ``summary, series, fields, perc_fields, perc_step, steps``.
    """
    mpi = comm.tompi4py()
    t0 = time.perf_counter()
    if task.fn is not None:
        try:
            res = dict(task.fn(**task.args), status="complete", error="")
        except Exception as exc:  # noqa: BLE001 - recorded, the other tasks go on
            res = dict(status="failed", error=f"{type(exc).__name__}: {exc}")
        res.update(key=task.key, wall_s=time.perf_counter() - t0, ranks=mpi.size)
        return res if mpi.rank == 0 else None
    from ..model.errors import PnmError
    from ..solver.driver import RunDriver
    from ..solver.options import OptionsScope
    from ..solver.simulation import Simulation

    cfg = make_config(task.cfg)
    with OptionsScope(task.opts):
        sim = Simulation(cfg, comm)
    status, error, perc, perc_step = "complete", "", None, None
    try:
        for _ in RunDriver(sim).steps():
            if sim.percolated_now and not sim.done():
                perc, perc_step = _gather(sim, task.fields), sim.step
            if sim.step % 20 == 0:
                late = mpi.bcast(time.perf_counter() - t0 > task.max_wall_s)
                if late:
                    status = "timeout"
                    error = f"stopped after {task.max_wall_s:.0f} s at step {sim.step}"
                    break
    except PnmError as exc:  # raised on every rank together
        status, error = "failed", f"step {sim.step}: {exc}"
    except Exception as exc:  # noqa: BLE001
        if mpi.size > 1:
            raise  # the other ranks may wait in a collective: let the caller abort
        status = "failed"
        error = f"step {sim.step}: {type(exc).__name__}: {exc}\n{traceback.format_exc(limit=3)}"
    fields = _gather(sim, task.fields)
    summary = sim.summary()
    ser = {k: np.asarray(sim.record.series[k], dtype=float) for k in task.series}
    steps = sim.step
    sim.destroy()
    if mpi.rank != 0:
        return None
    res = dict(key=task.key, status=status, error=error, summary=summary, series=ser,
               fields=fields, perc_fields=perc, perc_step=perc_step, steps=steps,
               ranks=mpi.size, cfg=dict(task.cfg), a=cfg.a, Vp=cfg.Vp)
    if task.post is not None and status != "failed":
        try:
            res.update(task.post(res, **task.args))
        except Exception as exc:  # noqa: BLE001 - a post-processing bug fails this task only
            res.update(status="failed", error=f"post: {type(exc).__name__}: {exc}")
    res["wall_s"] = time.perf_counter() - t0
    return res
