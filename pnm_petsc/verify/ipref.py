"""Classic invasion percolation: the heap-based reference the simulator is compared with.

Serial and independent of the solvers: a heap of front throats keyed by entry pressure
(``1 / r``: the widest throat has the lowest ``2 sigma cos(theta) / r``), the invaded
cluster grown one pore at a time from the 4 centre pores to the first pore on the outer
ring (MODEL.md sections 4-5: the vanishing-rate limit). With trapping, defending fluid that
no path of non-invaded pores joins to the outer ring is trapped for good; the components
are found with ``scipy.ndimage.label`` only when the new pore could have split one (it has
two or more non-invaded neighbours), so a 256 x 256 network takes seconds.

Throat radii come as node edge data ``r[d, i, j]`` of shape ``(2, Nx+1, Ny+1)``: ``d = 0``
x-edges (nodes ``(i,j)-(i+1,j)``), ``d = 1`` y-edges (nodes ``(i,j)-(i,j+1)``), MODEL.md
section 1.
"""

import heapq

import numpy as np
from scipy import ndimage

__all__ = ["DIRS", "throat_radius", "pore_throats", "serial_radii", "invasion_percolation",
           "cluster_mask", "order_from_times"]

#: Neighbour offsets in throat order: west, east, south, north.
DIRS = ((-1, 0), (1, 0), (0, -1), (0, 1))
_CROSS = ndimage.generate_binary_structure(2, 1)


def throat_radius(r_nodes, i, j, d):
    """Radius of throat ``d`` (0 W, 1 E, 2 S, 3 N) of pore ``(i, j)``.

    Parameters
    ----------
    r_nodes : ndarray
        Edge radii ``(2, Nx+1, Ny+1)``.
    i, j, d : int

    Returns
    -------
    float
    """
    if d == 0:
        return r_nodes[1, i, j]
    if d == 1:
        return r_nodes[1, i + 1, j]
    if d == 2:
        return r_nodes[0, i, j]
    return r_nodes[0, i, j + 1]


def pore_throats(r_nodes):
    """Radii of the four throats of every pore, ``(4, Nx, Ny)`` in :data:`DIRS` order.

    Parameters
    ----------
    r_nodes : ndarray
        Edge radii ``(2, Nx+1, Ny+1)``.

    Returns
    -------
    ndarray
    """
    r = np.asarray(r_nodes, dtype=float)
    return np.stack([r[1, :-1, :-1], r[1, 1:, :-1], r[0, :-1, :-1], r[0, :-1, 1:]])


def serial_radii(Nx, Ny, seed, lam, rbar=0.5e-3):
    """The realization ``(seed, Nx, Ny, lam, rbar)`` of the simulator, drawn serially.

    The same global edge indices as :func:`pnm_petsc.solver.lattice.initial_radii`, so the
    network is the one a run with that seed sees, without PETSc.

    Parameters
    ----------
    Nx, Ny : int
    seed : int
    lam : float
        Disorder: radii uniform on ``[(1-lam) rbar, (1+lam) rbar]``.
    rbar : float

    Returns
    -------
    ndarray
        ``(2, Nx+1, Ny+1)``; entries of edges that do not exist hold ``rbar``.
    """
    from ..model.physics import uniform_from_index

    I, J = np.meshgrid(np.arange(Nx + 1), np.arange(Ny + 1), indexing="ij")
    r = np.full((2, Nx + 1, Ny + 1), float(rbar))
    for d, valid, index in ((0, I < Nx, I + Nx * J),
                            (1, J < Ny, Nx * (Ny + 1) + I + (Nx + 1) * J)):
        u = uniform_from_index(seed, index[valid])
        r[d][valid] = rbar * (1.0 + lam * (2.0 * u - 1.0))
    return r


def _enclosed(free, ring):
    """Pores of ``free`` in components that do not touch ``ring``."""
    labels, _ = ndimage.label(free, structure=_CROSS)
    escape = np.unique(labels[ring & free])
    return free & ~np.isin(labels, escape)


def invasion_percolation(r_nodes, Nx, Ny, trapping=True):
    """Invasion percolation from the 4 centre pores to the first outer-ring pore.

    Parameters
    ----------
    r_nodes : ndarray
        Edge radii ``(2, Nx+1, Ny+1)``.
    Nx, Ny : int
        Pores along x and y (even).
    trapping : bool
        Trap defending fluid enclosed by the invader (it is never invaded).

    Returns
    -------
    list of tuple
        The invaded pores ``(i, j)`` in invasion order (inlet pores excluded).
    """
    R = pore_throats(r_nodes)
    invaded = np.zeros((Nx, Ny), dtype=bool)
    cx, cy = Nx // 2, Ny // 2
    invaded[cx - 1: cx + 1, cy - 1: cy + 1] = True
    trapped = np.zeros_like(invaded)
    ring = np.zeros_like(invaded)
    ring[[0, -1], :] = ring[:, [0, -1]] = True
    heap = []

    def push(i, j):
        for d, (di, dj) in enumerate(DIRS):
            ni, nj = i + di, j + dj
            if 0 <= ni < Nx and 0 <= nj < Ny and not invaded[ni, nj]:
                heapq.heappush(heap, (1.0 / R[d, i, j], ni, nj))

    for i, j in np.argwhere(invaded):
        push(int(i), int(j))
    order = []
    while heap:
        _, i, j = heapq.heappop(heap)
        if invaded[i, j] or trapped[i, j]:
            continue
        invaded[i, j] = True
        order.append((i, j))
        if ring[i, j]:
            break
        push(i, j)
        if trapping:
            free_nb = sum(1 for di, dj in DIRS if 0 <= i + di < Nx and 0 <= j + dj < Ny
                          and not invaded[i + di, j + dj] and not trapped[i + di, j + dj])
            if free_nb >= 2:  # only then can the new pore split a defending component
                trapped |= _enclosed(~invaded & ~trapped, ring)
    return order


def cluster_mask(order, Nx, Ny):
    """Invaded mask ``(Nx, Ny)`` of an invasion order, the 4 inlet pores included.

    Parameters
    ----------
    order : sequence of (int, int)
    Nx, Ny : int

    Returns
    -------
    ndarray of bool
    """
    m = np.zeros((Nx, Ny), dtype=bool)
    cx, cy = Nx // 2, Ny // 2
    m[cx - 1: cx + 1, cy - 1: cy + 1] = True
    if len(order):
        idx = np.asarray(order, dtype=int)
        m[idx[:, 0], idx[:, 1]] = True
    return m


def order_from_times(t_invaded):
    """Invasion order from per-pore invasion times (``0``: inlet, ``inf``: never).

    Parameters
    ----------
    t_invaded : ndarray
        ``(Nx, Ny)`` times.

    Returns
    -------
    list of tuple
        Pores with ``0 < t < inf`` sorted by time (stable: ties in ``i, j`` order).
    """
    t = np.asarray(t_invaded, dtype=float)
    done = np.isfinite(t) & (t > 0)
    idx = np.argwhere(done)
    k = np.argsort(t[done], kind="stable")
    return [(int(a), int(b)) for a, b in idx[k]]
