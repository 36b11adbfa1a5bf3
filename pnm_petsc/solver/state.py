"""The invasion state: where the invading fluid is, and the run's clock (MODEL.md sections
4 and 8).

One object holds the owned pore arrays (kind, saturation, pressure, frozen pressure of
trapped pores, invasion time) and the scalars every rank shares (time, step, ``P_inj``,
the volume that left through the outlet, percolation). It changes only through its
methods: a fill (:meth:`InvasionState.advance`), newly invaded pores (:meth:`invade`), and
the trapping update; it saves itself to a checkpoint and loads itself from one.
"""

import numpy as np

from .trapping import escaping

#: Pore kinds, one number per pore so that one ghost exchange carries the whole state:
#: free (defending fluid, maybe filling), free and invaded, held at ``P_inj``, held at
#: ``p = 0`` (enclosed, trapping off), trapped. ``OUTSIDE`` fills ghosts beyond the network.
FREE, FREE_INVADED, HELD_INJ, HELD_ZERO, TRAPPED = 0, 1, 2, 3, 4
OUTSIDE = -1

#: The checkpoint's scalars and owned pore fields of the state.
SCALARS = ("t", "step", "P_inj", "V_out", "percolated")
FIELDS = (("kind", np.int8), ("s", np.float64), ("p", np.float64),
          ("p_trapped", np.float64), ("t_invaded", np.float64))


def inlet_pores(Nx, Ny):
    """The four inlet pores at the centre (MODEL.md section 4), natural ``(i, j)``, the
    south-west one first."""
    cx, cy = Nx // 2, Ny // 2
    return [(cx - 1, cy - 1), (cx, cy - 1), (cx - 1, cy), (cx, cy)]


class InvasionState:
    """Saturations, pore kinds and the clock of one run, on this rank's block.

    Parameters
    ----------
    lattice : Lattice
        The distributed lattice (for the block and the trapping update).
    cfg : Config
        Resolved configuration.

    Attributes
    ----------
    kind, s, p, p_trapped, t_invaded : ndarray
        Owned ``(nx, ny)`` pore arrays (see :data:`FREE` ...).
    V : ndarray
        Owned pore volumes (m^3): ``Vp`` for good unless ``pore_volume = "deformed"``,
        then those of the solid at the end of the last step (docs/model-notes.md note 18).
    deformed : bool
        Whether the volumes follow the solid.
    inlet : ndarray of bool
        The four pores at the centre, invaded from the start (MODEL.md section 4).
    t, step, P_inj, V_out, percolated
        Time (s), steps done, injection pressure (Pa), invading fluid that left through
        the outlet (m^3), whether an outer-ring pore is invaded; the same on every rank.
    """

    def __init__(self, lattice, cfg):
        self.lat, self.cfg = lattice, cfg
        nx, ny = lattice.nx, lattice.ny
        (i0, j0), (i1, j1) = inlet_pores(cfg.Nx, cfg.Ny)[::3]
        self.inlet = ((lattice.I >= i0) & (lattice.I <= i1)
                      & (lattice.J >= j0) & (lattice.J <= j1))
        self.kind = np.where(self.inlet, HELD_INJ, FREE).astype(np.int8)
        self.s = np.where(self.inlet, 1.0, 0.0)
        self.p = np.zeros((nx, ny))
        self.p_trapped = np.zeros((nx, ny))
        self.t_invaded = np.where(self.inlet, 0.0, np.inf)
        self.deformed = cfg.pore_volume == "deformed" and cfg.mechanics
        self.V = np.full((nx, ny), cfg.Vp)
        self._fields = FIELDS + ((("V", np.float64),) if self.deformed else ())
        self.t = 0.0
        self.step = 0
        self.P_inj = 0.0
        self.V_out = 0.0
        self.percolated = False

    @property
    def invaded(self):
        """Owned mask of invaded pores."""
        return (self.kind == FREE_INVADED) | (self.kind == HELD_INJ)

    @property
    def trapped(self):
        """Owned mask of trapped pores."""
        return self.kind == TRAPPED

    @property
    def n_pores(self):
        """Pores of the whole network."""
        return self.cfg.Nx * self.cfg.Ny

    def invading_volume(self, s_total):
        """Invading fluid injected so far and still held, ``sum s V - 4 Vp`` (m^3, global;
        the inlet's four pores were full at the start), given ``s_total = sum s`` (global);
        collective with deformed pores."""
        if not self.deformed:
            return (s_total - 4.0) * self.cfg.Vp
        return self.lat.mpi.allreduce(float((self.s * self.V).sum())) - 4.0 * self.cfg.Vp

    @property
    def pv(self):
        """Injected pore volumes ``q t / (Nx Ny Vp)``."""
        return self.cfg.q * self.t / (self.n_pores * self.cfg.Vp)

    # ------------------------------------------------------------------ changes
    def advance(self, s, dt, outflow, V=None):
        """A fill of ``dt`` seconds: the new saturations, ``outflow`` (m^3/s) out and (with
        deformed pores) the volumes at the step's end."""
        self.s = s
        if V is not None:
            self.V = V
        self.t += dt
        self.V_out += outflow * dt

    def invade(self, full):
        """The pores of mask ``full`` that were not yet invaded become invaded now.

        Returns
        -------
        ndarray of bool
            The newly invaded pores (owned mask).
        """
        new = full & ~self.invaded
        self.kind[new] = HELD_INJ if self.cfg.mu_in == 0 else FREE_INVADED
        self.t_invaded[new] = self.t
        return new

    def update_trapping(self):
        """Enclosed defending fluid (MODEL.md section 4): trapped with its last pressure,
        or (trapping off) held at ``p = 0``; collective."""
        non_inv = (self.kind == FREE) | (self.kind == HELD_ZERO)
        enclosed = non_inv & ~escaping(self.lat, non_inv)
        if self.cfg.trapping:
            self.kind[enclosed] = TRAPPED
            self.p_trapped[enclosed] = self.p[enclosed]
        else:
            self.kind[non_inv] = np.where(enclosed[non_inv], HELD_ZERO, FREE)

    # ------------------------------------------------------------------ checkpoint
    def checkpoint(self):
        """``(scalars, fields)`` of a checkpoint: fields map a name to ``(kind, owned
        values, dtype)`` (see :class:`pnm_petsc.solver.fieldio.FieldIO`)."""
        scalars = {k: getattr(self, k) for k in SCALARS}
        return scalars, {name: ("pore", getattr(self, name), dtype)
                         for name, dtype in self._fields}

    def restore(self, ck):
        """Load what :meth:`checkpoint` saved from a :class:`~.checkpoint.CheckpointFile`."""
        scalars = ck.scalars
        self.t, self.step = float(scalars["t"]), int(scalars["step"])
        self.P_inj, self.V_out = float(scalars["P_inj"]), float(scalars["V_out"])
        self.percolated = bool(scalars["percolated"])
        for name, _ in self._fields:
            getattr(self, name)[...] = ck.field(name, "pore")


__all__ = ["FREE", "FREE_INVADED", "HELD_INJ", "HELD_ZERO", "OUTSIDE", "TRAPPED",
           "InvasionState", "inlet_pores"]
