"""How much a displacement field favours the lattice axes: the axis/diagonal ratio.

A square lattice of central springs has no shear stiffness, so a load at the inlet moves
whole rows and columns: the displacement map shows a cross (issue #16). The measure here
is the mean ``|u|`` of the nodes in a ring around a centre that lie within
``half_width`` of a lattice axis, over the mean of those within ``half_width`` of a
diagonal: 1 for an isotropic response. Pure numpy (no PETSc), for run files and solvers.
"""

import numpy as np

__all__ = ["AXIS_HALF_WIDTH", "axis_diagonal_ratio", "sector_masks"]

#: Half-width of the angular sectors around the axes and the diagonals (11.25 degrees: a
#: quarter of the ring each way). On the default case at percolation it gives 1.36 for the
#: run and 1.36 for the linearised lattice under the same pressures (issue #16: 1.38, 1.37).
AXIS_HALF_WIDTH = np.pi / 16


def sector_masks(shape, centre, r_min, r_max, half_width=AXIS_HALF_WIDTH):
    """Masks of the nodes of the ring ``r_min <= r <= r_max`` near the axes and diagonals.

    Parameters
    ----------
    shape : tuple of int
        Node grid ``(Nx + 1, Ny + 1)``.
    centre : tuple of float
        Centre in node indices (the inlet of an ``Nx x Ny`` network: ``(Nx/2, Ny/2)``).
    r_min, r_max : float
        Ring radii in lattice spacings (pores).
    half_width : float, optional
        Angular half-width of each sector (rad), at most ``pi/8``.

    Returns
    -------
    axis, diagonal : ndarray of bool
        ``shape`` masks.
    """
    I, J = np.meshgrid(np.arange(shape[0]), np.arange(shape[1]), indexing="ij")
    x, y = I - centre[0], J - centre[1]
    r = np.hypot(x, y)
    ring = (r >= r_min) & (r <= r_max)
    # angle to the nearest lattice axis, in [0, pi/4]
    off = np.abs((np.arctan2(y, x) + np.pi / 4) % (np.pi / 2) - np.pi / 4)
    return ring & (off <= half_width), ring & (off >= np.pi / 4 - half_width)


def axis_diagonal_ratio(u, centre, r_min, r_max, half_width=AXIS_HALF_WIDTH):
    """Mean ``|u|`` near the lattice axes over the mean near the diagonals, in a ring.

    Parameters
    ----------
    u : ndarray
        Node displacements, ``(2, Nx + 1, Ny + 1)`` or ``(Nx + 1, Ny + 1, 2)`` (run-file
        layout).
    centre, r_min, r_max, half_width
        As in :func:`sector_masks`.

    Returns
    -------
    float
        The ratio (``inf`` if the diagonal sectors do not move at all).
    """
    u = np.asarray(u, dtype=float)
    if u.shape[0] != 2:
        u = np.moveaxis(u, -1, 0)
    mag = np.hypot(u[0], u[1])
    axis, diag = sector_masks(mag.shape, centre, r_min, r_max, half_width)
    num, den = mag[axis].mean(), mag[diag].mean()
    return float(num / den) if den > 0 else float("inf")
