"""A run kept in memory, read like a run file: what ``pnm_petsc.run`` returns without
``out`` (no PETSc, no MPI: the fields were gathered to rank 0 when they were taken).
"""

import numpy as np

from .reader import Snapshot

__all__ = ["Result", "ResultSnapshot", "haines_table"]


def haines_table(rows):
    """Haines jump rows ``(step, t, P_before, P_after, drop)`` as the run file's ``/haines``
    columns: ``name -> (n,)`` arrays."""
    h = np.asarray(rows, dtype=float).reshape(-1, 5)
    return {name: h[:, k].astype(np.int64) if name == "step" else h[:, k].copy()
            for k, name in enumerate(("step", "t", "P_before", "P_after", "drop"))}


class ResultSnapshot(Snapshot):
    """One snapshot of an in-memory :class:`Result`: a run file's
    :class:`~pnm_petsc.post.reader.Snapshot` (attributes ``t, PV, step, label`` on every
    rank, ``snap["s"]``, :meth:`fields`, :meth:`node_xy`) whose fields are in memory, on
    rank 0 only."""

    def __init__(self, run, index, attrs, fields):
        # not Snapshot.__init__: nothing to read from a file
        self.run, self.index, self.name = run, index, f"{index:04d}"
        self.attrs = dict(attrs)
        self.t, self.PV = attrs["t"], attrs["PV"]
        self.step, self.label = attrs["step"], attrs["label"]
        self._arrays = dict(fields)

    def keys(self):
        """Names of the fields (none on ranks other than 0)."""
        return list(self._arrays)

    def __contains__(self, name):
        return name in self._arrays

    def __getitem__(self, name):
        if name not in self._arrays:
            where = "" if self._arrays else " (fields are gathered on rank 0 only)"
            raise KeyError(f"snapshot {self.name} has no field {name!r}{where}")
        return self._arrays[name]

    def fields(self):
        """Every field, ``name -> array`` (``{}`` on ranks other than 0)."""
        return dict(self._arrays)


class Result:
    """A run kept in memory: what :func:`run` returns without ``out``.

    It has the attribute names of :class:`~pnm_petsc.post.reader.RunFile`, so that
    everything that reads a run file (``pnm_petsc.plot``, ``pnm_petsc.compare``) reads it
    too: ``config`` (dict, as ``/config``), ``summary`` (dict, with ``status``),
    ``timeseries`` (``name -> array``), ``haines``, ``snapshots`` and :meth:`snapshot`,
    ``network``, ``t_invaded``, ``Nx``, ``Ny``, ``status``; ``path`` is None. Also
    ``cfg``, the :class:`Config`, and ``fields``, the final snapshot's fields.

    Scalars and series are on every rank; the fields (snapshots, ``network``,
    ``t_invaded``) were gathered to rank 0 when they were taken and are there only.
    """

    path = None
    closed = False

    def __init__(self, cfg, summary, record, network, snapshots, t_invaded):
        self.cfg = cfg
        self.config = {k: None if v == "none" else v for k, v in cfg.to_attrs().items()}
        self.summary = dict(summary)
        self.timeseries = {k: np.asarray(v) for k, v in record.series.items()}
        self.haines = haines_table(record.haines)
        self.network = dict(network)
        self.t_invaded = t_invaded
        self.snapshots = [ResultSnapshot(self, k, attrs, fields)
                          for k, (attrs, fields) in enumerate(snapshots)]

    @property
    def Nx(self):
        return self.cfg.Nx

    @property
    def Ny(self):
        return self.cfg.Ny

    @property
    def name(self):
        return self.cfg.name

    @property
    def status(self):
        """``'complete'``, or ``'failed'`` (the result attached to a run's error)."""
        return self.summary["status"]

    @property
    def fields(self):
        """The fields of the last snapshot (``end`` if the run finished); rank 0 only."""
        return self.snapshots[-1].fields() if self.snapshots else {}

    def snapshot(self, which):
        """A snapshot by position (``int``, negative from the end) or by label
        (``'percolation'``, ``'end'``, ``'pv0.5'``; the first with that label)."""
        if isinstance(which, int | np.integer) and not isinstance(which, bool):
            try:
                return self.snapshots[int(which)]
            except IndexError:
                raise IndexError(f"the run has {len(self.snapshots)} snapshots, no snapshot "
                                 f"{which}") from None
        for s in self.snapshots:
            if s.label == which:
                return s
        labels = ", ".join(str(s.label) for s in self.snapshots) or "none"
        raise KeyError(f"the run has no snapshot labelled {which!r} (labels: {labels})")

    def close(self):
        """Nothing to close (for code written for a RunFile)."""

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def __repr__(self):
        return (f"<Result {self.name!r} {self.Nx} x {self.Ny}, {self.status}, "
                f"{len(self.snapshots)} snapshots>")
