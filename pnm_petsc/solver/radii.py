"""Throat radii as the coupling moves them (MODEL.md sections 2, 6 and 7).

Each edge's radius lives with its lower/left node, as numpy ``(2, nnx, nny)`` arrays and
in a node vector whose ghosts the pressure problem reads. The initial radii are the
network's disorder; the current ones follow the solid's springs (``radius_from_contraction``
of MODEL.md section 6), or an accelerated coupling iterate.
"""

import numpy as np

from ..model.errors import PhysicsError
from ..model.physics import radius_from_contraction
from .lattice import grid_view, initial_radii


class Radii:
    """The initial and the current throat radii, and the contractions they came from.

    Parameters
    ----------
    lattice : Lattice
    cfg : Config

    Attributes
    ----------
    r0, r : ndarray
        Initial and current radii of the owned edges ``(2, nnx, nny)``.
    vec : PETSc.Vec
        The node vector holding ``r`` (for ghost exchange).
    u : ndarray or None
        The displacement the radii are of (None: the undeformed solid).
    h : ndarray or None
        Contractions of the solid's last equilibrium (``nan`` where an edge does not
        exist); None before the first solve of the solid.
    """

    def __init__(self, lattice, cfg):
        self.lat = lattice
        self.r0 = initial_radii(lattice, cfg.seed, cfg.lam, cfg.rbar)
        self.vec = lattice.node_da.createGlobalVec()
        self.h = None
        self._keep_u = cfg.pore_volume == "deformed"  # only deformed pores need it
        self.set(self.r0)

    def set(self, r, u=None):
        """Make ``r`` the current radii (the array is kept, not copied), those of the
        displacement ``u`` (owned node array, copied; None: the undeformed solid), whose
        pore volumes deformed pores take (:class:`~.volumes.Storage`)."""
        self.r = r
        grid_view(self.vec.getArray(), 2, self.lat.nnx, self.lat.nny)[...] = r
        self.u = None if u is None or not self._keep_u else np.array(u, copy=True)

    def follow(self, solid):
        """The radii of the solid's equilibrium, with its physical-limit checks."""
        r, self.h = solid.radii(self.r0)
        self.set(r, solid.u.getArray(readonly=True))

    def open_contacts(self):
        """Owned ``(2, nnx, nny)`` mask of open springs (``h <= 0``)."""
        if self.h is None:
            return np.zeros_like(self.r, dtype=bool)
        with np.errstate(invalid="ignore"):
            return self.h <= 0.0

    def checkpoint(self):
        """``(scalars, fields)`` of a checkpoint (with deformed pores, the displacement
        the radii are of too)."""
        fields = {"r": ("node", self.r, np.float64)}
        if self._keep_u:
            u = np.zeros_like(self.r) if self.u is None else grid_view(
                self.u, 2, self.lat.nnx, self.lat.nny)
            fields["u_of_r"] = ("node", u, np.float64)
        return {}, fields

    def restore(self, ck):
        """Load the radii :meth:`checkpoint` saved (a :class:`~.checkpoint.CheckpointFile`)."""
        self.set(ck.field("r", "node"))
        if self._keep_u:
            u = np.asarray(ck.field("u_of_r", "node"), dtype=float)
            self.u = u.reshape(-1, order="F").copy()

    def destroy(self):
        """Free the PETSc vector."""
        self.vec.destroy()


def radii_of_contractions(r0, h, cfg):
    """Throat radii of contractions ``h`` (MODEL.md section 6, Eq. 6 integrated) and the
    springs past a physical limit.

    Parameters
    ----------
    r0 : ndarray
        Initial radii ``(2, nnx, nny)`` of the owned edges.
    h : ndarray
        Contractions, ``nan`` where an edge does not exist.
    cfg : Config
        ``h0`` and ``a``.

    Returns
    -------
    r, h : ndarray
        Radii (``r0`` where an edge does not exist) and the contractions.
    bad_h, bad_r : ndarray of bool
        Contractions beyond ``2a`` (particles overlap) and non-positive radii.
    """
    valid = ~np.isnan(h)
    r = np.where(valid, radius_from_contraction(r0, np.where(valid, h, cfg.h0),
                                                cfg.h0, cfg.a), r0)
    return r, h, valid & (h > 2.0 * cfg.a), valid & (r <= 0.0)


def raise_where(lattice, bad, what, values):
    """PhysicsError naming the first edge of mask ``bad`` and its value, if any (collective,
    so that every rank raises together and none is left waiting)."""
    n = lattice.mpi.allreduce(int(bad.sum()))
    if n == 0:
        return
    where = ""
    if bad.any():
        d, k, l = (int(x[0]) for x in np.nonzero(bad))
        i, j = lattice.NI[k, l], lattice.NJ[k, l]
        where = f"{'xy'[d]}-spring ({i}, {j}), value {values[d, k, l]:.4g}"
    where = [w for w in lattice.mpi.allgather(where) if w][0]
    raise PhysicsError(f"{what} at {n} spring(s), first: {where}")


__all__ = ["Radii", "radii_of_contractions", "raise_where"]
