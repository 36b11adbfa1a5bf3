"""Spread the tasks of a check over the ranks, as :func:`pnm_petsc.running.study.farm` does.

Tasks with ``ranks = 0`` run one after the other on every rank of ``COMM_WORLD``; the
others run on one-rank groups, each rank taking the next task from a shared counter (MPI
one-sided fetch-and-add on world rank 0), most expensive first, so no rank waits for
another until the list is done. Results are gathered to world rank 0.
"""

import sys
import time

import numpy as np

from .runs import execute

__all__ = ["run_tasks"]


def _counter(world):
    from mpi4py import MPI

    win = MPI.Win.Allocate(8 if world.rank == 0 else 0, 8, comm=world)
    if world.rank == 0:
        np.frombuffer(win.tomemory(), dtype=np.int64)[:] = 0
    world.Barrier()

    def take():
        val = np.zeros(1, dtype=np.int64)
        win.Lock(0)
        win.Fetch_and_op(np.ones(1, dtype=np.int64), val, 0, 0, MPI.SUM)
        win.Unlock(0)
        return int(val[0])

    return win, take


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
    solo = sorted((t for t in tasks if t.ranks != 0), key=lambda t: -t.cost)
    if solo:
        group = world.Split(world.rank, 0)
        comm = PETSc.Comm(group)
        win, take = _counter(world)
        while True:
            k = take()
            if k >= len(solo):
                break
            t0 = time.perf_counter()
            try:
                res = execute(solo[k], comm)
            except Exception as exc:  # noqa: BLE001 - one-rank groups isolate failures
                print(f"[verify {label}] {solo[k].key} crashed:", exc, file=sys.stderr)
                res = _failed(solo[k], exc, t0)
            mine[solo[k].key] = res
            note(res, done + k + 1)
        world.Barrier()
        win.Free()
        group.Free()
    parts = world.gather(mine, root=0)
    out = {}
    if world.rank == 0:
        for part in parts:
            out.update(part)
    return out
