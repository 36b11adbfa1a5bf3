"""The injection pores as one unknown: ``P_inj`` solved with the pressures (MODEL.md
section 5, docs/model-notes.md note 19).

The four inlet pores share the pressure ``P_inj`` and together take the flow ``q``. In the
bordered system the first of them (``k0``, the south-west one) carries ``P_inj`` as its
unknown, and its row is the flow balance of all four::

    (sum_t g_t) P_inj - sum_t g_t p_t = q + sum_t S_t

over the eight throats ``t`` that leave the inlet (``S_t``: the capillary source of a
flowing meniscus, ``p_t = 0`` for a held neighbour); each free neighbour's row couples to
``k0`` with ``-g_t``. The three other inlet pores keep identity rows (``p = 0`` in the
solve, ``P_inj`` after it). The matrix stays symmetric, and positive definite whenever a
path conducts from the inlet to the outlet, so one CG solve gives ``p`` and ``P_inj`` at
once: no ``phi`` solve, no Newton on ``P_inj``. Six of the couplings (the three other
pores' neighbours to ``k0``) lie outside the 5-point stencil: they are the ``extra``
entries of :class:`~.assembly.StencilMatrix`, 12 in all.
"""

import numpy as np
from petsc4py import PETSc

from ..model.physics import meniscus_source
from .state import inlet_pores

#: Directions of a pore's throats in the (4, nx, ny) arrays, and the opposite of each.
W, E, S, N = range(4)
OPPOSITE = (E, W, N, S)
STEP = ((-1, 0), (1, 0), (0, -1), (0, 1))


class InletNode:
    """Where the bordered row and column of ``P_inj`` sit on this rank, and their values.

    Parameters
    ----------
    lattice : Lattice
        The distributed lattice (collective: the global numbers come from the DMDA's AO).
    cfg : Config
        Resolved configuration (``Nx``, ``Ny``; ``Nx, Ny >= 4``, so the eight outer
        neighbours of the inlet exist).
    """

    def __init__(self, lattice, cfg):
        #: the inlet pores (natural i, j), ``k0`` first
        self.pores = inlet_pores(cfg.Nx, cfg.Ny)
        inlet = set(self.pores)
        #: the 8 throats out of the inlet: (inlet pore index, direction, neighbour (i, j))
        self.throats = []
        for a, (i, j) in enumerate(self.pores):
            for d, (di, dj) in enumerate(STEP):
                nb = (i + di, j + dj)
                if nb not in inlet:
                    self.throats.append((a, d, nb))
        naturals = [i + cfg.Nx * j for i, j in self.pores + [t[2] for t in self.throats]]
        glob = lattice.pore_da.getAO().app2petsc(np.array(naturals, dtype=PETSc.IntType))
        self.k0_global = int(glob[0])
        nb_global = [int(g) for g in glob[len(self.pores):]]

        def owned(ij):
            i, j = ij
            return lattice.xs <= i < lattice.xe and lattice.ys <= j < lattice.ye

        def local(ij):
            return ij[0] - lattice.xs, ij[1] - lattice.ys

        nx = lattice.nx
        self.k0_owned = owned(self.pores[0])
        self.k0_local = local(self.pores[0])
        self.k0_row = self.k0_local[0] + nx * self.k0_local[1]  # row in the value table
        self.siblings = tuple(np.array([local(ij) for ij in self.pores[1:] if owned(ij)],
                                       dtype=int).reshape(-1, 2).T)
        # Throats whose inlet pore this rank owns: it evaluates them (values()).
        mine = [(t, *local(self.pores[a]), d) for t, (a, d, _) in enumerate(self.throats)
                if owned(self.pores[a])]
        mine = np.array(mine, dtype=int).reshape(-1, 4).T
        self._mine_t, self._mine_at = mine[0], (mine[3], mine[1], mine[2])
        # Stencil slots (table row, column) that hold a coupling to k0: the rows of k0's own
        # neighbours (their slot towards k0) and k0's row (towards them).
        slots, slot_t = [], []
        extra_r, extra_c, extra_t = [], [], []
        for t, (a, d, nb) in enumerate(self.throats):
            if a == 0:
                if owned(nb):
                    li, lj = local(nb)
                    slots.append((li + nx * lj, 1 + OPPOSITE[d]))
                    slot_t.append(t)
                if self.k0_owned:
                    slots.append((self.k0_row, 1 + d))
                    slot_t.append(t)
            else:  # outside the stencil: an extra entry on each side
                if owned(nb):
                    extra_r.append(nb_global[t])
                    extra_c.append(self.k0_global)
                    extra_t.append(t)
                if self.k0_owned:
                    extra_r.append(self.k0_global)
                    extra_c.append(nb_global[t])
                    extra_t.append(t)
        self.slots = tuple(np.array(slots, dtype=int).reshape(-1, 2).T)
        self.slot_t = np.array(slot_t, dtype=int)
        self.extra = (np.array(extra_r, dtype=PETSc.IntType),
                      np.array(extra_c, dtype=PETSc.IntType))
        self.extra_t = np.array(extra_t, dtype=int)
        self.mpi = lattice.mpi

    def values(self, problem):
        """``(g, free, src)`` of the 8 throats out of the inlet, on every rank (one
        allreduce): the conductance of each conducting one (0 otherwise, m^3/(Pa s)),
        whether its neighbour is a free pore, and its capillary source if it is a flowing
        meniscus (m^3/s)."""
        pr, at = problem, self._mine_at
        flowing = pr.meniscus[at] & pr.active[at]
        cond = pr.plain[at] | pr.outlet[at] | flowing
        vals = np.zeros((3, len(self.throats)))
        vals[0, self._mine_t] = np.where(cond, pr.g[at], 0.0)
        vals[1, self._mine_t] = pr.nb_free[at]
        vals[2, self._mine_t] = np.where(flowing, meniscus_source(pr.g[at], pr.Pc[at]), 0.0)
        g, free, src = self.mpi.allreduce(vals)
        return g, free > 0.5, src

    def sibling_values(self, arr, value):
        """Set the owned inlet pores other than ``k0`` of an owned ``(nx, ny)`` array."""
        if self.siblings[0].size:
            arr[self.siblings] = value


__all__ = ["InletNode"]
