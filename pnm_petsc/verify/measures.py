"""Measures of invasion patterns and curves (pure numpy/scipy, vectorised over pores).

Pore ``(i, j)`` sits at ``(i + 1/2, j + 1/2)`` pore spacings; the inlet centre of an
``Nx x Ny`` network (``Nx``, ``Ny`` even) at ``(Nx/2, Ny/2)``.
"""

import math

import numpy as np
from scipy import ndimage, stats

# The cluster measures the run summary uses too (written once there).
from ..post.cluster import INNER, fractal_dimension, pore_distance

__all__ = ["INNER", "pore_distance", "node_distance", "fractal_dimension", "jaccard",
           "boundary_fraction", "order_distance_correlation", "ip_overlap", "linear_slope",
           "value_at", "early_drop", "relative_l2", "mean_std", "spearman", "is_monotone"]

_CROSS = ndimage.generate_binary_structure(2, 1)


def node_distance(Nx, Ny, a):
    """Distance of every node from the inlet centre in metres, ``(Nx+1, Ny+1)``."""
    x = 2.0 * a * (np.arange(Nx + 1) - Nx / 2)
    y = 2.0 * a * (np.arange(Ny + 1) - Ny / 2)
    return np.hypot(x[:, None], y[None, :])


def jaccard(a, b):
    """Pattern overlap ``|a & b| / |a | b|`` of two masks (1 for two empty masks)."""
    a, b = np.asarray(a, dtype=bool), np.asarray(b, dtype=bool)
    union = np.count_nonzero(a | b)
    return float(np.count_nonzero(a & b) / union) if union else 1.0


def boundary_fraction(invaded):
    """Fraction of invaded pores with a non-invaded neighbour (front roughness).

    A compact disk of radius ``R`` gives about ``2 / R``; a ramified cluster most of 1.
    """
    inv = np.asarray(invaded, dtype=bool)
    if not inv.any():
        return float("nan")
    interior = ndimage.binary_erosion(inv, structure=_CROSS, border_value=1)
    return float(np.count_nonzero(inv & ~interior) / np.count_nonzero(inv))


def order_distance_correlation(t_invaded):
    """Spearman correlation of invasion time with distance from the inlet (inlet excluded).

    Near 1 for a front advancing radially (compact), lower for fingers and capillary bursts.
    """
    t = np.asarray(t_invaded, dtype=float)
    done = np.isfinite(t) & (t > 0)
    if np.count_nonzero(done) < 3:
        return float("nan")
    return spearman(t[done], pore_distance(*t.shape)[done])


def ip_overlap(invaded, r_nodes, trapping=True):
    """Overlap (:func:`jaccard`) of a pattern with the invasion-percolation cluster of the
    same network (:func:`pnm_petsc.verify.ipref.invasion_percolation`), both at percolation.

    Near 1 when the invasion is capillary fingering.
    """
    from .ipref import cluster_mask, invasion_percolation

    Nx, Ny = invaded.shape
    order = invasion_percolation(r_nodes, Nx, Ny, trapping=trapping)
    return jaccard(invaded, cluster_mask(order, Nx, Ny))


def linear_slope(x, y, lo=-np.inf, hi=np.inf):
    """Least-squares slope of ``y`` against ``x`` over ``lo <= x <= hi`` (``nan`` if < 2)."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    m = (x >= lo) & (x <= hi) & np.isfinite(x) & np.isfinite(y)
    if np.count_nonzero(m) < 2 or np.ptp(x[m]) == 0:
        return float("nan")
    return float(np.polyfit(x[m], y[m], 1)[0])


def value_at(x, y, x0):
    """``y`` at the first sample with ``x >= x0`` (step curves: the value held there)."""
    x = np.asarray(x, dtype=float)
    k = int(np.searchsorted(x, x0, side="left"))
    return float(np.asarray(y)[min(k, len(x) - 1)]) if len(x) else float("nan")


def early_drop(x, y, upto):
    """The largest fall of ``y`` below its running maximum for ``x <= upto``, relative to
    that maximum: ``(size, x where it is largest)`` (0 and nan when ``y`` never falls)."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    keep = x <= upto
    if not keep.any():
        return 0.0, float("nan")
    top = np.maximum.accumulate(y[keep])
    fall = np.where(top > 0, (top - y[keep]) / np.where(top > 0, top, 1.0), 0.0)
    k = int(np.argmax(fall))
    return (float(fall[k]), float(x[keep][k])) if fall[k] > 0 else (0.0, float("nan"))


def relative_l2(x_ref, y_ref, x, y):
    """``||y - y_ref|| / ||y_ref||`` with ``y(x)`` interpolated onto the points of
    ``x_ref`` inside the range of ``x``."""
    x_ref, y_ref = np.asarray(x_ref, dtype=float), np.asarray(y_ref, dtype=float)
    inside = (x_ref >= np.min(x)) & (x_ref <= np.max(x))
    yi = np.interp(x_ref[inside], x, y)
    return float(np.linalg.norm(yi - y_ref[inside]) / np.linalg.norm(y_ref[inside]))


def mean_std(values):
    """``(mean, sample std, n)`` of the finite values (``nan`` where undefined)."""
    v = np.asarray([x for x in values if x is not None and math.isfinite(x)], dtype=float)
    if v.size == 0:
        return float("nan"), float("nan"), 0
    return float(v.mean()), float(v.std(ddof=1)) if v.size > 1 else float("nan"), int(v.size)


def spearman(x, y):
    """Spearman rank correlation (``nan`` if undefined)."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    if x.size < 2 or np.ptp(x) == 0 or np.ptp(y) == 0:
        return float("nan")
    return float(stats.spearmanr(x, y)[0])


def is_monotone(values, increasing=True, tol=0.0):
    """Whether a sequence is non-decreasing (or non-increasing) within ``tol``."""
    d = np.diff(np.asarray(values, dtype=float))
    return bool(np.all(d >= -tol) if increasing else np.all(d <= tol))
