"""Spread the tasks of a check over the ranks with the study farm's
:class:`~pnm_petsc.running.farm.TaskFarm`.

Tasks with ``ranks = 0`` run one after the other on every rank of ``COMM_WORLD``; the
others run on one-rank groups, each rank taking the next task from the farm's shared
counter (MPI one-sided fetch-and-add on world rank 0), most expensive first, so no rank
waits for another until the list is done. Results are gathered to world rank 0.
"""

import sys
import time

from ..running.farm import TaskFarm
from .runs import execute

__all__ = ["run_tasks"]


def _failed(task, exc, t0):
    return dict(key=task.key, status="failed", error=f"{type(exc).__name__}: {exc}",
                wall_s=time.perf_counter() - t0, ranks=1, summary={}, series={},
                fields=None, cfg=dict(task.cfg or {}))


def run_tasks(tasks, label="", log=True):
    """Run every task; returns ``{key: result}`` on world rank 0 (``{}`` elsewhere).

    Parameters
    ----------
    tasks : list of Task
        The same list on every rank.
    label : str
        Prefix of the progress lines.
    log : bool
        Print a line per finished task (from the rank that ran it).

    Returns
    -------
    dict
    """
    from mpi4py import MPI
    from petsc4py import PETSc

    world = MPI.COMM_WORLD
    keys = [t.key for t in tasks]
    if len(set(keys)) != len(keys):
        raise ValueError(f"{label}: duplicate task keys")
    mine, t_start = {}, time.perf_counter()
    total = len(tasks)

    def note(res, n_done):
        if log and res is not None:
            what = res["status"] + (f" ({res['error'].splitlines()[0]})" if res["error"] else "")
            print(f"[verify {label}] rank {world.rank}: {res['key']} {what} in "
                  f"{res['wall_s']:.1f} s ({n_done}/{total}, "
                  f"{time.perf_counter() - t_start:.0f} s into the check)", flush=True)

    done = 0
    for task in [t for t in tasks if t.ranks == 0]:
        res = execute(task, PETSc.COMM_WORLD)
        done += 1
        if world.rank == 0:
            mine[task.key] = res
            note(res, done)
    solo = [t for t in tasks if t.ranks != 0]
    if solo:
        with TaskFarm(world, solo) as farm:
            comm = PETSc.Comm(farm.group)
            for k, task in farm:
                t0 = time.perf_counter()
                try:
                    res = execute(task, comm)
                except Exception as exc:  # noqa: BLE001 - one-rank groups isolate failures
                    print(f"[verify {label}] {task.key} crashed:", exc, file=sys.stderr)
                    res = _failed(task, exc, t0)
                mine[task.key] = res
                note(res, done + k + 1)
    parts = world.gather(mine, root=0)
    out = {}
    if world.rank == 0:
        for part in parts:
            out.update(part)
    return out
