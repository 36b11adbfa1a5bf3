"""Measures of an invasion's clusters and bursts: pure numpy/scipy, vectorised, no MPI.

The run summary (:mod:`pnm_petsc.solver.record`), the post-processing (:mod:`pnm_petsc.post`)
and the verification (:mod:`pnm_petsc.verify`) use these same functions.

Pore ``(i, j)`` sits at ``(i + 1/2, j + 1/2)`` pore spacings; the inlet centre of an
``Nx x Ny`` network (``Nx``, ``Ny`` even) at ``(Nx/2, Ny/2)``. The mass-radius counts add up
over blocks (:func:`mass_counts` of each rank's pores, summed), so a distributed run gets the
dimension of its cluster without gathering it.
"""

import numpy as np
from scipy import ndimage

__all__ = ["INNER", "pore_distance", "fit_radii", "mass_counts", "slope_dimension",
           "fractal_dimension", "bursts", "edge_clusters"]

#: Default inner region of the mass-radius fit, as fractions of the network size: away from
#: the inlet's 2 x 2 pores and well inside the outer ring that stops the run.
INNER = (0.02, 0.1)
_CROSS = ndimage.generate_binary_structure(2, 1)


def pore_distance(Nx, Ny, I=None, J=None):
    """Distance of pore centres from the inlet centre, in pore spacings.

    Parameters
    ----------
    Nx, Ny : int
        Network size.
    I, J : ndarray of int, optional
        Global pore indices (a rank's block); default every pore, ``(Nx, Ny)``.
    """
    if I is None:
        I, J = np.meshgrid(np.arange(Nx), np.arange(Ny), indexing="ij")
    return np.hypot(np.asarray(I) + 0.5 - Nx / 2, np.asarray(J) + 0.5 - Ny / 2)


def fit_radii(Nx, Ny, inner=INNER, n=10, r_min=1.5):
    """The ``n`` log-spaced radii (pore spacings) of the mass-radius fit.

    ``inner`` is the range as fractions of ``min(Nx, Ny)``; its lower end is at least
    ``r_min``, and small networks widen it upwards to at least a factor 2.
    """
    L = min(Nx, Ny)
    lo = max(inner[0] * L, r_min)
    hi = max(inner[1] * L, 2.0 * lo)
    return np.geomspace(lo, hi, n)


def mass_counts(d, r):
    """Pores of a cluster within each radius of ``r``, from their distances ``d`` (any
    order; the counts of disjoint blocks add up)."""
    return np.searchsorted(np.sort(np.ravel(d)), np.asarray(r, dtype=float), side="right")


def slope_dimension(r, M):
    """Least-squares slope of ``log M`` against ``log r`` over the radii that hold pores
    (``nan`` if fewer than 2 do)."""
    r, M = np.asarray(r, dtype=float), np.asarray(M, dtype=float)
    ok = M > 0
    if np.count_nonzero(ok) < 2:
        return float("nan")
    return float(np.polyfit(np.log(r[ok]), np.log(M[ok]), 1)[0])


def fractal_dimension(mask, inner=INNER, n=10, r_min=1.5):
    """Mass-radius fractal dimension of a whole cluster: slope of ``log M(r)`` vs ``log r``.

    Parameters
    ----------
    mask : ndarray of bool
        ``(Nx, Ny)`` invaded pores (inlet included).
    inner, n, r_min
        The fit range (:func:`fit_radii`).

    Returns
    -------
    D : float
        The slope (``nan`` if fewer than 2 radii hold pores).
    r, M : ndarray
        The radii (pore spacings) and counts of the fit.
    """
    mask = np.asarray(mask, dtype=bool)
    r = fit_radii(*mask.shape, inner=inner, n=n, r_min=r_min)
    M = mass_counts(pore_distance(*mask.shape)[mask], r)
    return slope_dimension(r, M), r, M


def bursts(P_inj, n_invaded, drop):
    """The bursts of a run: each Haines jump and the invasion that follows it.

    A jump is a step whose ``P_inj`` falls below ``(1 - drop)`` times the step before (the
    run's own test, MODEL.md section 5). Its burst lasts until ``P_inj`` is back at the
    pressure before the jump (or the end of the run): the pores it invades are those of its
    steps, its pressure drop the pressure before the jump less the lowest of its steps.
    Bursts nest: a jump within a burst starts a burst of its own inside it (as the bursts
    of invasion percolation, each measured against its own threshold: Roux and Guyon 1989).

    Parameters
    ----------
    P_inj, n_invaded : array_like
        The run's series, one value a step.
    drop : float
        The relative drop of a jump (``haines_drop``).

    Returns
    -------
    dict of ndarray
        ``step`` (index of the jump's step in the series), ``pores`` (pores invaded in the
        burst, int), ``dP`` (Pa), ``P_before`` (Pa) and ``closed`` (``P_inj`` came back
        before the run ended; an open burst's size is cut by the end of the run, and the
        statistics of sizes leave it out), one entry a burst.
    """
    P = np.asarray(P_inj, dtype=float)
    n = np.asarray(n_invaded, dtype=float)
    k = np.flatnonzero(P[1:] < (1.0 - drop) * P[:-1]) + 1
    before = P[k - 1]
    end = np.full(k.size, P.size)
    low = np.empty(k.size)
    for b in range(k.size):  # after the run, a search per burst: not per step
        rest = P[k[b]:]
        back = np.flatnonzero(rest >= before[b])
        stop = back[0] if back.size else rest.size
        end[b] = k[b] + stop
        low[b] = rest[:stop].min()
    pores = n[end - 1] - n[k - 1]
    return dict(step=k, pores=pores.astype(np.int64), dP=before - low, P_before=before,
                closed=end < P.size)


def edge_clusters(open_x, open_y):
    """Sizes of the clusters of open contacts: open edges that share a node are one cluster.

    Parameters
    ----------
    open_x : array_like
        ``(Nx, Ny + 1)`` flags of the x-edges (node ``(i, j)`` to ``(i + 1, j)``).
    open_y : array_like
        ``(Nx + 1, Ny)`` flags of the y-edges (node ``(i, j)`` to ``(i, j + 1)``).

    Returns
    -------
    ndarray of int
        Open edges in each cluster, largest first.
    """
    ox, oy = np.asarray(open_x, dtype=bool), np.asarray(open_y, dtype=bool)
    nnx, nny = oy.shape[0], ox.shape[1]
    # The lattice of nodes (even, even) and edges between them (odd on one axis): nodes
    # touched by an open edge and the open edges, labelled with 4-connectivity.
    g = np.zeros((2 * nnx - 1, 2 * nny - 1), dtype=bool)
    g[1::2, 0::2] = ox
    g[0::2, 1::2] = oy
    g[0::2, 0::2] = ndimage.binary_dilation(g, structure=_CROSS)[0::2, 0::2]
    labels, count = ndimage.label(g, structure=_CROSS)
    if count == 0:
        return np.zeros(0, dtype=np.int64)
    edges = np.zeros_like(g)
    edges[1::2, 0::2], edges[0::2, 1::2] = ox, oy
    sizes = np.bincount(labels[edges], minlength=count + 1)[1:]
    return np.sort(sizes)[::-1].astype(np.int64)
