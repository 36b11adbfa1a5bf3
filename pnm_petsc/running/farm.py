"""The MPI task farm shared by studies (:mod:`.study`) and the verification report.

``COMM_WORLD`` is split into groups of equal size; each group's leader takes the next task
from a counter on world rank 0 with one-sided fetch-and-add (no rank serves the counter, so
groups never wait for each other) and the tasks go out longest first, which keeps the last
group from starting a long task when the others are done.

Importing this module initialises neither MPI nor PETSc (mpi4py is imported on use).
"""

import numpy as np

__all__ = ["SharedCounter", "TaskFarm"]


class _FreedOnSuccess:
    """Context manager: :meth:`free` (collective) when the block ends without an error."""

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        # Not on an error: the free is collective, and the other ranks may be stuck in a
        # collective of the failed task; the caller aborts them all (entry.collective_main).
        if exc_type is None:
            self.free()
        return False


class SharedCounter(_FreedOnSuccess):
    """Integer counters on rank 0 of ``comm`` that every rank updates on its own.

    An ``MPI.Win.Allocate`` window of ``slots`` 64-bit integers, all 0 at the start, updated
    with ``Fetch_and_op`` under an exclusive lock: atomic, and rank 0 takes no part. Creating
    and freeing are collective; use it as a context manager (freed at the end of the block,
    unless it ends in an error) or call :meth:`free`.

    Parameters
    ----------
    comm : mpi4py.MPI.Comm
        The ranks that share the counters.
    slots : int, optional
        Number of counters.
    """

    def __init__(self, comm, slots=1):
        from mpi4py import MPI

        self._sum = MPI.SUM
        self.slots = int(slots)
        self.win = MPI.Win.Allocate(8 * self.slots if comm.rank == 0 else 0, 8, comm=comm)
        if comm.rank == 0:
            np.frombuffer(self.win.tomemory(), dtype=np.int64)[:] = 0
        comm.Barrier()  # nobody adds before rank 0 has zeroed the window

    def _fetch_and_add(self, slot, by):
        if not 0 <= slot < self.slots:
            raise IndexError(f"counter slot {slot} out of range(0, {self.slots})")
        old = np.zeros(1, dtype=np.int64)
        self.win.Lock(0)
        self.win.Fetch_and_op(np.array([by], dtype=np.int64), old, 0, slot, self._sum)
        self.win.Unlock(0)
        return int(old[0])

    def take(self, slot=0):
        """A ticket: the value of ``slot`` before adding 1 (0, 1, 2, ... over all ranks).

        Parameters
        ----------
        slot : int, optional

        Returns
        -------
        int
            No two calls, on any ranks, get the same ticket.
        """
        return self._fetch_and_add(slot, 1)

    def add(self, slot, by=1):
        """Add ``by`` to ``slot``; returns the new total (``by = 0`` reads it).

        Parameters
        ----------
        slot : int
        by : int, optional

        Returns
        -------
        int
        """
        return self._fetch_and_add(slot, by) + int(by)

    def free(self):
        """Free the window (collective; it synchronises, like a barrier). Idempotent."""
        if self.win is not None:
            self.win.Free()
            self.win = None


class TaskFarm(_FreedOnSuccess):
    """Groups of ranks taking tasks, longest first, from a :class:`SharedCounter`.

    Collective on ``world``. Iterating gives this group's tasks as ``(k, task)`` (``k``:
    the task's place in the longest-first order), the same on every rank of the group; the
    group leader takes the ticket and broadcasts it. Slot 0 of :attr:`counter` hands out
    the tasks; slots ``1 .. slots-1`` are the caller's (e.g. runs done, runs failed).

    Parameters
    ----------
    world : mpi4py.MPI.Comm
        All ranks of the farm.
    tasks : sequence
        The same tasks on every rank, each with a ``cost`` (relative run time).
    ranks_per_group : int, optional
        Must divide ``world.size``.
    slots : int, optional
        Counters, slot 0 included.

    Attributes
    ----------
    group : mpi4py.MPI.Comm
        This rank's group (world ranks ``g R .. g R + R - 1`` for group ``g``).
    index : int
        The group's number ``g``.
    leader : bool
        Whether this rank is the group's rank 0.
    n_groups : int
    order : list
        The tasks, longest first.
    counter : SharedCounter
    """

    def __init__(self, world, tasks, ranks_per_group=1, slots=1):
        if ranks_per_group < 1 or world.size % ranks_per_group:
            raise ValueError(f"{ranks_per_group} ranks per group do not divide the "
                             f"{world.size} ranks")
        self.index = world.rank // ranks_per_group
        self.n_groups = world.size // ranks_per_group
        self.group = world.Split(self.index, world.rank)
        self.leader = self.group.rank == 0
        # Longest first: a long task started last would keep every other group waiting.
        self.order = sorted(tasks, key=lambda t: -t.cost)
        self.counter = SharedCounter(world, max(int(slots), 1))

    def __iter__(self):
        while True:
            k = self.counter.take(0) if self.leader else None
            if self.group.size > 1:
                k = self.group.bcast(k)
            if k >= len(self.order):
                return
            yield k, self.order[k]

    def free(self):
        """Free the counter and the group (collective on ``world``). Idempotent."""
        self.counter.free()
        if self.group is not None:
            self.group.Free()
            self.group = None
