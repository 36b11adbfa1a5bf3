"""Ensemble curves of a study: ``P_inj``, ``S``, ``u_max`` and open contacts against ``PV``,
averaged over the realizations of a grid point on a common ``PV`` grid, with bands.

A run's series is a step function of the injected volume: the value a step ends with holds
over that step (:func:`step_value`). The common grid runs from 0 to the smallest ``PV`` any
realization of the group reached, so that every realization counts at every point; the band
is the standard error of the mean and the 10-90 % quantiles. Identical runs give a zero band.

Pure numpy (matplotlib for the figures), no PETSc.
"""

import math

import numpy as np

__all__ = ["CURVES", "GRID_POINTS", "step_value", "ensemble", "curves_figure",
           "compare_figure", "curves_csv"]

#: The series averaged, with their axis labels.
CURVES = {"P_inj": "P_inj (Pa)", "S": "saturation S", "u_max": "u_max (m)",
          "n_open": "open contacts"}
#: Points of the common PV grid.
GRID_POINTS = 400


def step_value(PV, y, x):
    """``y`` of the step that ends at or after each ``x`` (the value held there); ``x``
    beyond the last step takes the last value."""
    PV = np.asarray(PV, dtype=float)
    k = np.searchsorted(PV, np.asarray(x, dtype=float), side="left")
    return np.asarray(y, dtype=float)[k.clip(0, PV.size - 1)]


def ensemble(runs, names=tuple(CURVES), n=GRID_POINTS):
    """The mean curves of ``runs`` and their bands on their common ``PV`` range.

    Parameters
    ----------
    runs : sequence of dict
        Each ``{"PV": array, name: array, ...}`` (a run's ``/timeseries``).
    names : sequence of str
        The series to average (those every run has).
    n : int
        Grid points.

    Returns
    -------
    dict
        ``PV`` (the grid), ``n`` (realizations) and for each name ``<name>_mean``,
        ``<name>_sem`` (0 for one realization), ``<name>_q10``, ``<name>_q90``; empty
        grid when no run has a step.
    """
    runs = [r for r in runs if np.asarray(r["PV"]).size]
    if not runs:
        return {"PV": np.zeros(0), "n": 0}
    hi = min(float(np.asarray(r["PV"])[-1]) for r in runs)
    grid = np.linspace(0.0, hi, n)
    out = {"PV": grid, "n": len(runs)}
    for name in names:
        if not all(name in r for r in runs):
            continue
        Y = np.stack([step_value(r["PV"], r[name], grid) for r in runs])
        # about the first run: identical runs give a band of exactly zero
        d = Y - Y[0]
        out[f"{name}_mean"] = Y[0] + d.mean(axis=0)
        out[f"{name}_sem"] = (d.std(axis=0, ddof=1) / math.sqrt(len(runs))
                              if len(runs) > 1 else np.zeros(grid.size))
        out[f"{name}_q10"], out[f"{name}_q90"] = np.quantile(Y, [0.1, 0.9], axis=0)
    return out


def _panels():
    """A 2 x 2 figure, one panel a curve of :data:`CURVES` (labelled): ``(fig, [(ax,
    name)])``."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10.0, 7.0), layout="constrained")
    panels = list(zip(fig.subplots(2, 2).flat, CURVES, strict=True))
    for ax, name in panels:
        ax.set_xlabel("PV (pore volumes)")
        ax.set_ylabel(CURVES[name])
        ax.grid(True, alpha=0.3)
    return fig, panels


def _finish(fig, head, path, dpi):
    fig.suptitle(head, fontsize=11)
    if path:
        fig.savefig(path, dpi=dpi)
    return fig


def curves_figure(ens, title="", path=None, dpi=150):
    """The mean curves of one group with their bands (a 2 x 2 matplotlib Figure)."""
    fig, panels = _panels()
    for ax, name in panels:
        if f"{name}_mean" not in ens:
            continue
        x, m = ens["PV"], ens[f"{name}_mean"]
        ax.fill_between(x, ens[f"{name}_q10"], ens[f"{name}_q90"], color="C0", alpha=0.18,
                        lw=0, label="10-90 %")
        ax.fill_between(x, m - ens[f"{name}_sem"], m + ens[f"{name}_sem"], color="C0",
                        alpha=0.45, lw=0, label="± standard error")
        ax.plot(x, m, color="C0", lw=1.4, label="mean")
        ax.legend(fontsize=8)
    return _finish(fig, f"{title}\nmean of n = {ens['n']} realizations on their common PV "
                        "range", path, dpi)


def compare_figure(ensembles, title="", path=None, dpi=150):
    """The mean curves of several groups, ``[(label, ens)]``, with standard-error bands."""
    fig, panels = _panels()
    for ax, name in panels:
        for c, (label, ens) in enumerate(ensembles):
            if f"{name}_mean" not in ens:
                continue
            x, m, e = ens["PV"], ens[f"{name}_mean"], ens[f"{name}_sem"]
            ax.fill_between(x, m - e, m + e, color=f"C{c}", alpha=0.3, lw=0)
            ax.plot(x, m, color=f"C{c}", lw=1.3, label=f"{label} (n = {ens['n']})")
        if ensembles:
            ax.legend(fontsize=7)
    return _finish(fig, f"{title}\nmean ± standard error over each grid point's "
                        "realizations", path, dpi)


def curves_csv(ensembles, path):
    """``[(label, ens)]`` as one long CSV: ``group, PV, n, <name>_mean, _sem, _q10, _q90``."""
    import csv

    stats = [f"{k}_{s}" for k in CURVES for s in ("mean", "sem", "q10", "q90")]
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(["group", "PV", "n", *stats])
        for label, ens in ensembles:
            for i, pv in enumerate(ens["PV"]):
                w.writerow([label, repr(float(pv)), ens["n"],
                            *[repr(float(ens[s][i])) if s in ens else "" for s in stats]])
