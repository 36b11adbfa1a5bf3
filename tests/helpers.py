"""Independent references the tests compare the solvers with (serial, plain Python).

The heap-based invasion percolation lives in :mod:`pnm_petsc.verify.ipref`.
"""

import numpy as np

# The invasion-percolation reference is shared with the verification report.
from pnm_petsc.verify.ipref import DIRS, invasion_percolation, throat_radius

__all__ = ["DIRS", "floating_row_force", "invasion_percolation", "net_fluxes", "throat_radius"]


def net_fluxes(cfg, p, s, invaded, trapped, r_nodes, active=None):
    """Net outflow of every pore by the flux laws of MODEL.md section 3, pore by pore."""
    Nx, Ny = cfg.Nx, cfg.Ny
    net = np.zeros((Nx, Ny))
    l = 2 * cfg.a
    for i in range(Nx):
        for j in range(Ny):
            for d, (di, dj) in enumerate(DIRS):
                r = throat_radius(r_nodes, i, j, d)
                ni, nj = i + di, j + dj
                outside = not (0 <= ni < Nx and 0 <= nj < Ny)
                sj = s[i, j] if outside else s[ni, nj]
                mu = 0.5 * (s[i, j] + sj) * cfg.mu_in + (1 - 0.5 * (s[i, j] + sj)) * cfg.mu_def
                g = np.pi * r**4 / (8 * mu * l) if mu > 0 else np.inf
                if outside:
                    if not trapped[i, j]:
                        net[i, j] += g * p[i, j]
                    continue
                if trapped[i, j] or trapped[ni, nj]:
                    continue
                pc = 2 * cfg.sigma * np.cos(cfg.theta) / r
                if invaded[i, j] and not invaded[ni, nj]:
                    net[i, j] += g * max(0.0, p[i, j] - p[ni, nj] - pc)
                elif invaded[ni, nj] and not invaded[i, j]:
                    net[i, j] -= g * max(0.0, p[ni, nj] - p[i, j] - pc)
                elif np.isfinite(g):
                    net[i, j] += g * (p[i, j] - p[ni, nj])
    return net


def floating_row_force(lat, F0, seed):
    """Node forces ``(2, nnx, nny)`` on this rank's nodes of an 8 x 4 lattice: row j = 2
    pulled apart hard at both ends (50 F0), random pushes (up to 3 F0) inside, so that
    segments of nodes no contact holds appear during Newton (the energy line search's case).
    """
    rng = np.random.default_rng(seed)
    G = np.zeros((2, lat.Nx + 1, lat.Ny + 1))
    G[0, 1, 2], G[0, 7, 2] = -50.0 * F0, 50.0 * F0
    G[0, 2:7, 2] = rng.uniform(-3.0, 3.0, 5) * F0
    G[1, 1:8, 1:3] = rng.uniform(-3.0, 3.0, (7, 2)) * F0
    return G[:, lat.NI, lat.NJ]
