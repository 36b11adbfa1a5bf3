"""Pore volumes that follow the solid (``pore_volume = "deformed"``, docs/model-notes.md
note 18).

MODEL.md keeps every pore at ``Vp``; with ``deformed`` a pore's volume is the void of the
cell of its four particles (:func:`~pnm_petsc.model.physics.deformed_pore_volume`), and
its change over a step is storage in the pore's mass balance (the fluids are
incompressible): the pressure problem takes it as a source (:meth:`PressureProblem.
set_storage`), the step rule fills against the volumes at the step's end. The volumes at
a step's start are the invasion state's (``InvasionState.V``); this room computes those
of a displacement.
"""

import numpy as np
from mpi4py import MPI
from petsc4py import PETSc

from ..model.physics import deformed_pore_volume, hertz_force_stiffness
from .lattice import Lattice, grid_view
from .state import FREE, FREE_INVADED, HELD_INJ

#: The fixed-stress estimate of a pore's compliance uses its springs' mean tangent
#: stiffness, no smaller than this fraction of K(h0) (open contacts have none).
STIFFNESS_FLOOR = 0.05
#: How far the coupling loop may raise the fixed-stress coefficient over its estimate.
BETA_SCALE_MAX = 1024.0


def pore_compliance(K, a, D, K_floor):
    """A pore's volume change per unit of its own pressure through the solid, ``8 a^2 D^2 /
    K`` (m^3/Pa): its pressure pushes each of its four corner nodes with ``a D p`` along
    a diagonal, a node moves about ``a D p / K`` on each axis (held by two springs of
    stiffness ``K`` whose far ends give way too), and the volume changes by ``a D`` per
    unit of that move on each axis of each corner
    (:func:`~pnm_petsc.model.physics.deformed_pore_volume_gradient`). Measured as the
    fixed-stress coefficient (16 x 16, E* = 50 kPa, the plain loop): coupling iterations
    a step 12 with this estimate, 26 with half of it (a node held as by ``2 K``), 16 and
    20 with 1.5 and 2 times it; a quarter of it diverges.

    Parameters
    ----------
    K : ndarray
        ``(4, nx, ny)`` tangent stiffnesses of each pore's four springs (N/m).
    a, D : float
        Particle radius and cell depth (m).
    K_floor : float
        The smallest stiffness taken (N/m).

    Returns
    -------
    ndarray
        ``(nx, ny)`` compliances, the fixed-stress coefficients of the coupling loop.
    """
    return 8.0 * a * a * D * D / np.maximum(np.nanmean(K, axis=0), K_floor)


class PoreVolumes:
    """The volumes of this rank's pores for a displacement of the solid.

    Parameters
    ----------
    lattice : Lattice
    cfg : Config
        ``a``, ``D``.
    """

    def __init__(self, lattice, cfg):
        self.lat, self.cfg = lattice, cfg
        # A cell needs its NE corner node, a diagonal ghost: a box stencil.
        self._da = lattice.node_da.duplicate(stencil_type=PETSc.DMDA.StencilType.BOX)
        self._vec = self._da.createGlobalVec()
        self._loc = self._da.createLocalVec()
        (gxs, gxe), (gys, gye) = self._da.getGhostRanges()
        self._ghost = (gxe - gxs, gye - gys)
        self._off = (lattice.xs - gxs, lattice.ys - gys)

    def corners(self, x):
        """Node values ``x`` (owned, flat or ``(2, nnx, nny)``) at the corners of the
        owned pores, ``(2, nx + 1, ny + 1)`` (a copy; collective)."""
        lat = self.lat
        grid_view(self._vec.getArray(), 2, lat.nnx, lat.nny)[...] = np.reshape(
            x, (2, lat.nnx, lat.nny), order="F")
        self._da.globalToLocal(self._vec, self._loc)
        g = grid_view(self._loc.getArray(readonly=True), 2, *self._ghost)
        ox, oy = self._off
        return g[:, ox:ox + lat.nx + 1, oy:oy + lat.ny + 1].copy()

    def of(self, u):
        """Volumes ``(nx, ny)`` of the owned pores for the displacement ``u`` (the owned
        node array of the solid's vector, flat or ``(2, nnx, nny)``); collective."""
        return deformed_pore_volume(self.corners(u), self.cfg.a, self.cfg.D)

    def compliance(self, h):
        """:func:`pore_compliance` of the owned pores for the contractions ``h`` (owned
        ``(2, nnx, nny)``, ``nan`` where an edge does not exist); collective."""
        cfg = self.cfg
        K = hertz_force_stiffness(np.nan_to_num(self.corners(h), nan=0.0), cfg.E_star,
                                  cfg.a)[1]
        K_floor = STIFFNESS_FLOOR * float(hertz_force_stiffness(cfg.h0, cfg.E_star, cfg.a)[1])
        return pore_compliance(Lattice.pore_throats(K), cfg.a, cfg.D, K_floor)

    def destroy(self):
        """Free the PETSc objects."""
        for obj in (self._loc, self._vec, self._da):
            obj.destroy()


class Storage:
    """The storage term of every pressure solve of a step (deformed pores).

    Each solve sees the volumes of the displacement whose radii it is solved on
    (``Radii.u``) less those of the step's start (``InvasionState.V``), drawn over the
    step's expected length ``dt``: the length the loop's last solve gives the step
    (:meth:`expect`), the step before's at a step's first solve. The length is part of
    the loop's fixed point; the step itself then fills by the event rule under the last
    solve's storage rates (:meth:`rates`, :meth:`StepRule.fill`), so that its volume
    balance is exact whatever is left of that difference.

    Parameters
    ----------
    lattice : Lattice
    cfg : Config
    radii : Radii
    state : InvasionState
    rule : StepRule
        Gives the expected length (a fill on a copy of the saturations).
    """

    def __init__(self, lattice, cfg, radii, state, rule):
        self.volumes = PoreVolumes(lattice, cfg)
        self.radii, self.state, self.rule = radii, state, rule
        self.dt = cfg.Vp / cfg.q  # before the first step: one pore's worth at the rate
        #: max |change of a pore's volume over the step| / Vp between the loop's last two
        #: solves (:meth:`expect`): the loop's stopping test on volumes, as on radii.
        self.change = 0.0
        self._grown = 0.0
        self._target, self._target_here = None, False
        self.beta_scale = 1.0  # the split's coefficient over its estimate (stiffen)
        #: The fixed-stress split of the coupling loop: the pressures ``(p, P_inj)`` of the
        #: loop's last solve, or None (a plain solve: the coupled Newton's).
        self.split = None

    def start(self, state):
        """A step's loop begins: its first fixed-stress reference is the state's pressure,
        its volume changes are measured from none, and its first solve picks the pore
        that ends it (:meth:`expect`)."""
        self.split = (state.p, state.P_inj)
        self._grown = 0.0
        self._target = None
        self.beta_scale = 1.0

    def stiffen(self):
        """The loop's radius change grew: the split underestimates the compliance (near
        open contacts a node is held by much less than :func:`pore_compliance` assumes),
        so its coefficient doubles for the rest of the step, up to ``BETA_SCALE_MAX``;
        the fixed point is the same for every coefficient."""
        self.beta_scale = min(2.0 * self.beta_scale, BETA_SCALE_MAX)

    def apply(self, problem):
        """Give ``problem`` the storage of the current radii's displacement.

        In the coupling loop (``split`` set) the pressure also pays ``beta (p - p_last) /
        dt`` in each free pore and held pore, ``beta`` its compliance through the solid:
        the fixed-stress split (model note 18), the linear prediction of how much more the
        pore would grow under the new pressure. Without it the loop diverges wherever a
        step is shorter than the solid's consolidation time (the storage's pressure
        deforms the solid by more than the deformation that caused it); at the loop's
        fixed point ``p = p_last`` and the term vanishes.
        """
        u = self.radii.u
        V = self.volumes.of(np.zeros_like(self.radii.r) if u is None else u)
        self._dV, self._tau = V - self.state.V, 1.0 / self.dt
        self._beta = self._p_last = None
        if self.split is not None and self.radii.h is not None:
            self._beta = self.beta_scale * self.volumes.compliance(self.radii.h)
            self._p_last = self.split[0]
        problem.set_storage(self._dV, self.dt, self._beta, self.split)

    def rates(self, res):
        """The owned pores' rates of volume change (m^3/s) of the solve ``res`` (after
        :meth:`apply`): the storage each pore's balance took, ``(dV + beta (p - p_last))
        / dt``. The pores out of the solve keep their volume (0): a trapped pore's fluid
        is locked in and incompressible, and one held at ``p = 0`` (trapping off) is
        treated alike."""
        kind = self.state.kind
        balanced = (kind == FREE) | (kind == FREE_INVADED) | (kind == HELD_INJ)
        dV = self._dV
        if self._beta is not None:
            dV = dV + self._beta * (res.p - self._p_last)
        return np.where(balanced, dV * self._tau, 0.0)

    def expect(self, res):
        """The next solve's ``dt`` and, in the loop, its fixed-stress reference (``res``'s
        pressures).

        A step's first solve sets it by the step rule (its window, batch and caps) and
        picks the pore whose filling ends it; later solves follow that pore's fill time
        under their rates. Following the rule's minimum instead would make the length a
        discontinuous function of the pressures: where two pores fill at nearly the same
        time, the storage of one length makes the other pore first, and the loop cycled
        between the two lengths (case A, 80 x 80, step 152: 4.3 and 10.4 ms).
        """
        st, rule = self.state, self.rule
        rates = self.rates(res)
        *_, tau, _ = rule.fill_times(st.s, res, st.step, st.V, rates)
        dt = None
        if self._target is not None:
            mine = tau[self._target] if self._target_here else np.inf
            t_target = st.lat.mpi.allreduce(float(mine), op=MPI.MIN)
            if np.isfinite(t_target) and t_target > 0:
                dt = min(t_target, st.cfg.dt_max, rule.stop_dt(st.t))
        if dt is None:
            dt = rule.fill(st.s.copy(), res, st.t, st.step, st.V, rates)[1]
            self._pick_target(tau, dt)
        self.dt = dt
        grown = rates * self.dt  # each pore's volume change over the step
        change = float(np.max(np.abs(grown - self._grown), initial=0.0)) / st.cfg.Vp
        self.change = st.lat.mpi.allreduce(change, op=MPI.MAX)
        self._grown = grown
        if self.split is not None:
            self.split = (res.p, res.P_inj)

    def _pick_target(self, tau, dt):
        """The pore whose fill time is the step's ``dt`` (the lowest global number among
        ties), or none (a step capped by ``dt_max`` or the stop)."""
        lat = self.state.lat
        gap = np.abs(tau - dt)
        near = gap <= 1e-9 * dt
        gid = np.where(near, lat.I + lat.Nx * lat.J, np.iinfo(np.int64).max)
        best = lat.mpi.allreduce(int(gid.min(initial=np.iinfo(np.int64).max)), op=MPI.MIN)
        self._target = None
        if best < np.iinfo(np.int64).max:
            i, j = best % lat.Nx - lat.xs, best // lat.Nx - lat.ys
            self._target_here = 0 <= i < lat.nx and 0 <= j < lat.ny
            self._target = (i, j) if self._target_here else (0, 0)

    def checkpoint(self):
        """``(scalars, fields)`` of a checkpoint: the expected length of the next step."""
        return {"storage_dt": self.dt}, {}

    def restore(self, ck):
        """The expected length from a :class:`~.checkpoint.CheckpointFile`."""
        self.dt = float(ck.scalars["storage_dt"])

    def destroy(self):
        """Free the PETSc objects."""
        self.volumes.destroy()


__all__ = ["PoreVolumes", "Storage"]
