"""Pattern classes of a run from measured indicators: the one classifier of the package.

Two users, one rule set (docs/figures.md "Pattern classes", docs/verification.md):

- the figures (:mod:`~pnm_petsc.post.plotting_curves`, :mod:`~pnm_petsc.post.plotting_regimes`)
  classify a run file alone: :func:`pattern_indicators` reads ``S_p``, ``S_end``, ``Ca``,
  the trapped fraction and the active fraction from it;
- the verification report (:mod:`pnm_petsc.verify.check_regimes`) adds two indicators that
  need more than the run file: the boundary fraction of the invaded pattern and its overlap
  with the invasion-percolation cluster of the same network (:mod:`pnm_petsc.verify.measures`).

:func:`classify_pattern` uses every indicator it is given; where the verification's are
present they decide (they are the rules of the verification report), where they are absent
the figures' rules do. No matplotlib, no PETSc.
"""

import math

import numpy as np

from .plotting_io import fields, percolated, series, snapshots, stat

__all__ = ["PATTERNS", "S_COMPACT", "BOUNDARY_COMPACT", "IP_OVERLAP_CAPILLARY",
           "ACTIVE_CAPILLARY", "CA_CAPILLARY", "TRAPPED_CAPILLARY", "count_menisci",
           "pattern_indicators", "classify_pattern"]

#: The pattern classes, in this order everywhere (legends, tables).
PATTERNS = ("compact", "viscous fingering", "capillary fingering")

# --- thresholds (docs/figures.md "Pattern classes"; docs/verification.md) ------------------
#: Saturation (at percolation, else at the end) above which the pattern is compact.
S_COMPACT = 0.5
#: A pattern with fewer than this fraction of its invaded pores on the front is compact
#: (a disk of radius R pores has about 2 / R; a fractal cluster nearly all of them).
BOUNDARY_COMPACT = 0.5
#: Overlap with the invasion-percolation cluster of the same network at or above which a
#: non-compact pattern is capillary fingering.
IP_OVERLAP_CAPILLARY = 0.5
#: Mean fraction of the free menisci that flow in a step, below which the invasion advances
#: essentially one meniscus at a time (invasion percolation): capillary fingering.
ACTIVE_CAPILLARY = 0.2
#: Fallback when no snapshot gives the active fraction: capillary fingering if Ca is below
#: this, or if at least TRAPPED_CAPILLARY of the pores behind the front are trapped.
CA_CAPILLARY = 1e-4
TRAPPED_CAPILLARY = 0.1


def count_menisci(s, trapped):
    """Throats between an invaded pore (``s = 1``) and a free (non-trapped) one.

    Parameters
    ----------
    s : array_like
        Saturations ``(Nx, Ny)``.
    trapped : array_like
        Trapped flags ``(Nx, Ny)``.

    Returns
    -------
    int
    """
    inv = np.asarray(s) >= 1.0
    free = ~inv & (np.asarray(trapped) == 0)
    return int(np.count_nonzero(inv[:-1] & free[1:]) + np.count_nonzero(free[:-1] & inv[1:])
               + np.count_nonzero(inv[:, :-1] & free[:, 1:])
               + np.count_nonzero(free[:, :-1] & inv[:, 1:]))


def pattern_indicators(run):
    """The indicators :func:`classify_pattern` can take from a run file alone.

    Parameters
    ----------
    run : RunFile
        An open :class:`pnm_petsc.post.reader.RunFile` with snapshots.

    Returns
    -------
    dict
        ``S_p``, ``S_end``, ``percolated``, ``Ca``, ``Mo`` (summary), ``trapped_fraction``
        (trapped pores / invaded pores, final snapshot) and ``active_fraction`` (mean over
        the snapshots up to percolation of the number of flowing menisci in the next step,
        ``/timeseries/n_active``, over the menisci of the snapshot; ``nan`` if no snapshot
        has a front).

    Raises
    ------
    PlotError
        No snapshots, or a snapshot or series missing.
    """
    snaps = snapshots(run)
    last = fields(snaps[-1], ("s", "trapped"))
    n_inv = np.count_nonzero(last["s"] >= 1.0)
    n_active = series(run, "n_active")
    t_p = stat(run, "T_p") if percolated(run) else np.inf
    fr = []
    for snap in snaps:
        t = float(snap.t) if snap.t is not None else float("nan")
        step = int(snap.step) if snap.step is not None else -1
        if step < 0 or t > t_p * (1 + 1e-12):
            continue
        g = fields(snap, ("s", "trapped"))
        m = count_menisci(g["s"], g["trapped"])
        i = step if step < len(n_active) else len(n_active) - 1
        if m > 0 and i >= 0 and step > 0:
            fr.append(n_active[i] / m)
    return dict(
        S_p=stat(run, "S_p"), S_end=stat(run, "S_end"), percolated=percolated(run),
        Ca=stat(run, "Ca"), Mo=stat(run, "Mo"),
        trapped_fraction=float(np.count_nonzero(last["trapped"]) / max(n_inv, 1)),
        active_fraction=float(np.mean(fr)) if fr else float("nan"),
    )


def classify_pattern(ind):
    """Pattern class of a run from its measured indicators (a pure function).

    Parameters
    ----------
    ind : mapping
        Any of: ``S_p`` (saturation at percolation; ``nan`` if none), ``S_end``,
        ``percolated`` (default true), ``boundary`` (fraction of the invaded pores with a
        non-invaded neighbour), ``ip_overlap`` (overlap with the invasion-percolation
        cluster of the same network), ``active_fraction``, ``Ca``, ``trapped_fraction``
        (see :func:`pattern_indicators`). Missing or non-numeric entries count as
        unavailable.

    Returns
    -------
    str
        One of :data:`PATTERNS`:

        1. ``"compact"`` (stable displacement) if the saturation at percolation (at the end
           if the run did not percolate) exceeds :data:`S_COMPACT` = 0.5, or if
           ``boundary`` < :data:`BOUNDARY_COMPACT` = 0.5;
        2. otherwise, if ``ip_overlap`` is given: ``"capillary fingering"`` if it is
           >= :data:`IP_OVERLAP_CAPILLARY` = 0.5, else ``"viscous fingering"``;
        3. otherwise ``"capillary fingering"`` if the invasion advanced essentially one
           meniscus at a time: ``active_fraction`` < :data:`ACTIVE_CAPILLARY` = 0.2 (if it
           is not available: ``Ca`` < :data:`CA_CAPILLARY` = 1e-4 or
           ``trapped_fraction`` >= :data:`TRAPPED_CAPILLARY` = 0.1);
        4. otherwise ``"viscous fingering"``.
    """
    def num(key, default=float("nan")):
        v = ind.get(key, default)
        try:
            return float(v)
        except (TypeError, ValueError):
            return default

    s = num("S_p")
    if not (ind.get("percolated", True) and math.isfinite(s)):
        s = num("S_end")
    b = num("boundary")
    if (math.isfinite(s) and s > S_COMPACT) or (math.isfinite(b) and b < BOUNDARY_COMPACT):
        return "compact"
    # The verification's indicator: the pattern against invasion percolation itself.
    ov = num("ip_overlap")
    if math.isfinite(ov):
        return "capillary fingering" if ov >= IP_OVERLAP_CAPILLARY else "viscous fingering"
    # From the run file alone: how many menisci flow at once.
    act = num("active_fraction")
    if math.isfinite(act):
        return "capillary fingering" if act < ACTIVE_CAPILLARY else "viscous fingering"
    ca, trapped = num("Ca"), num("trapped_fraction", 0.0)
    if (math.isfinite(ca) and ca < CA_CAPILLARY) or trapped >= TRAPPED_CAPILLARY:
        return "capillary fingering"
    return "viscous fingering"
