"""What the figures need of a run file, on top of :class:`pnm_petsc.post.reader.RunFile`
(no matplotlib, no PETSc).

Every file access goes through :class:`~pnm_petsc.post.reader.RunFile` (h5py, read-only,
datasets read on first use). This module only adds what is specific to the figures:
:func:`open_run` (the groups a figure needs, and errors as one ``FILE: problem`` line,
:class:`PlotError`), the choice of a snapshot from a command-line spec
(:func:`select_snapshot`), summary values as floats (:func:`stat`) and the units and
numbers of the labels. The pattern indicators and classifier are
:mod:`pnm_petsc.post.patterns`. Groups the figures do not use (``/provenance``,
``/checkpoint``, ...) are ignored.
"""

import math
import os

import numpy as np

from .reader import RunFile, RunFileError, Snapshot

#: Groups a run file must have for the figures.
REQUIRED_GROUPS = ("config", "snapshots", "timeseries", "summary")


class PlotError(Exception):
    """Bad input to a figure command: the message names the file and the problem."""


def file_problem(path, exc):
    """A :class:`~pnm_petsc.post.reader.RunFileError` as the figures' one line ``FILE: problem``."""
    path = os.fspath(path)
    if not os.path.lexists(path):
        return f"{path}: no such file"
    msg, quoted = str(exc), repr(path)
    if msg.startswith(quoted):
        msg = msg[len(quoted):].lstrip(":").strip()
    return f"{path}: {msg}"


def open_run(path, need=REQUIRED_GROUPS):
    """Open a run file for the figures: a :class:`pnm_petsc.post.reader.RunFile`.

    Parameters
    ----------
    path : str
        The run file.
    need : sequence of str
        Groups that must be present (default: :data:`REQUIRED_GROUPS`).

    Raises
    ------
    PlotError
        Missing file, not HDF5, not a pnm_petsc run file, or an incomplete one.
    """
    try:
        run = RunFile(path)
    except RunFileError as exc:
        raise PlotError(file_problem(path, exc)) from None
    try:
        missing = [g for g in need if g not in run.h5]
        if missing:
            kind = ("not a pnm_petsc run file" if "config" in missing
                    else "an incomplete run file")
            raise PlotError(f"{path}: {kind} (no {', '.join('/' + g for g in missing)})")
        for key in ("Nx", "Ny", "a"):
            if run.config.get(key) is None:
                raise PlotError(f"{path}: /config lacks {key!r}: not a pnm_petsc run file")
    except BaseException:
        run.close()
        raise
    return run


# ------------------------------------------------------------------ run values
def shown(value):
    """A configuration or summary value as the run file stores it: ``None`` as ``"none"``."""
    return "none" if value is None else value


def run_name(run):
    """The run's ``name`` (default: the file name without extension)."""
    if "name" not in run.config:
        return os.path.splitext(os.path.basename(run.path))[0]
    return str(shown(run.config["name"]))


def spacing(run):
    """Lattice spacing ``2a`` (m)."""
    return 2.0 * float(run.config["a"])


def series(run, name):
    """One ``/timeseries`` array (float)."""
    if name not in run.timeseries:
        raise PlotError(f"{run.path}: /timeseries has no {name!r}")
    return np.asarray(run.timeseries[name], dtype=float)


def haines(run):
    """``(step, P_before, P_after, drop)`` arrays of the recorded Haines jumps."""
    h = run.haines
    if "step" not in h:
        e = np.zeros(0)
        return e.astype(int), e, e, e
    return np.asarray(h["step"], dtype=int), h["P_before"], h["P_after"], h["drop"]


def stat(run, key, default=float("nan")):
    """A summary value as float (``default``, ``nan``, if absent)."""
    v = run.summary.get(key, default)
    try:
        return float(v)
    except (TypeError, ValueError):
        return default


def percolated(run):
    return bool(run.summary.get("percolated", False)) and math.isfinite(stat(run, "T_p"))


# ------------------------------------------------------------------ snapshots
def snapshots(run):
    """The run's :class:`~pnm_petsc.post.reader.Snapshot` list (:class:`PlotError` if empty)."""
    snaps = run.snapshots
    if not snaps:
        raise PlotError(f"{run.path}: the run file has no snapshots")
    return snaps


def select_snapshot(run, spec=None):
    """The :class:`~pnm_petsc.post.reader.Snapshot` for ``spec``: a label (``percolation``, ``end``,
    ``pv0.5``; the last with that label), an index ``K`` (negative from the end) or a group
    name ``0007``; default: the percolation snapshot if there is one, else the last. A
    :class:`~pnm_petsc.post.reader.Snapshot` is returned as it is."""
    if isinstance(spec, Snapshot):
        return spec
    snaps = snapshots(run)
    labels = [label_of(s) for s in snaps]
    if spec is None:
        return snaps[labels.index("percolation")] if "percolation" in labels else snaps[-1]
    spec = str(spec)
    if spec in labels:
        return snaps[len(labels) - 1 - labels[::-1].index(spec)]
    for s in snaps:
        if s.name == spec:
            return s
    try:
        k = int(spec)
    except ValueError:
        k = None
    if k is not None and -len(snaps) <= k < len(snaps):
        return snaps[k]
    raise PlotError(f"{run.path}: no snapshot {spec!r} (this file has labels "
                    f"{', '.join(labels)}; or an index 0..{len(snaps) - 1})")


def label_of(snap):
    """A snapshot's label (its group name if it has none)."""
    return str(snap.label) if snap.label is not None else snap.name


def fields(snap, names=("s", "trapped", "u", "open_x", "open_y")):
    """The named datasets of a snapshot, as a dict of arrays."""
    for n in names:
        if n not in snap:
            raise PlotError(f"{snap.run.path}: snapshot {snap.name} has no dataset {n!r}")
    return {n: snap[n] for n in names}


# ------------------------------------------------------------------ units and numbers
def length_unit(value):
    """``(scale, name)`` to show lengths of magnitude ``value`` (m): um, mm or m."""
    v = abs(value)
    if v < 1e-3:
        return 1e6, "µm"
    if v < 1.0:
        return 1e3, "mm"
    return 1.0, "m"


def pressure_unit(value):
    """``(scale, name)`` for pressures of magnitude ``value`` (Pa)."""
    return (1e-3, "kPa") if abs(value) >= 1e4 else (1.0, "Pa")


def fmt_num(v, digits=3):
    """Compact number: ``0.574``, ``2.8e-05``, ``1908``."""
    try:
        v = float(v)
    except (TypeError, ValueError):
        return str(v)
    if not math.isfinite(v):
        return str(v)
    if v == 0:
        return "0"
    a = abs(v)
    if 1e3 <= a < 1e5:
        return f"{v:.0f}"
    return f"{v:.{digits}g}"
