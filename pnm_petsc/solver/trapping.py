"""Enclosed defending fluid (MODEL.md section 4): distributed connected components.

Each rank labels the non-invaded pores of its own block (``scipy.ndimage.label``, C speed);
components that touch the outer ring escape. Escape then spreads across rank boundaries by
ghost exchange of a per-pore flag until no rank changes, so no field is ever gathered: the
number of rounds is bounded by how often a path crosses between blocks.
"""

import numpy as np
from scipy import ndimage

from .lattice import Lattice

_CROSS = ndimage.generate_binary_structure(2, 1)  # pores connect through the 4 throats


def escaping(lattice, non_invaded):
    """Which non-invaded owned pores connect to the outer ring through non-invaded pores.

    Collective over the lattice's communicator.

    Parameters
    ----------
    lattice : Lattice
        The distributed lattice.
    non_invaded : ndarray of bool
        Owned ``(nx, ny)`` mask of the pores that can carry defending fluid.

    Returns
    -------
    ndarray of bool
        ``(nx, ny)``: True where the pore's defending fluid can reach the outlet.
    """
    labels, n = ndimage.label(non_invaded, structure=_CROSS)
    esc = np.zeros(n + 1, dtype=bool)
    esc[np.unique(labels[lattice.on_ring & non_invaded])] = True
    esc[0] = False
    # Every round but the last turns at least one component somewhere into an escaping one.
    for _ in range(lattice.mpi.allreduce(n) + 2):
        flag = np.where(non_invaded, np.where(esc[labels], 2.0, 1.0), 0.0)
        nb = Lattice.neighbours(lattice.pore_values_ghosts(flag, fill=0.0))
        reach = (nb == 2.0).any(axis=0) & non_invaded
        newly = np.unique(labels[reach])
        newly = newly[~esc[newly]]
        esc[newly] = True
        if lattice.mpi.allreduce(int(newly.size)) == 0:
            return esc[labels] & non_invaded
    raise RuntimeError("escape flags did not settle: this is a bug")  # bounded by geometry
