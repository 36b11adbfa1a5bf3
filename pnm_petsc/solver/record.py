"""What a run reports (MODEL.md section 9): the per-step series, the Haines jumps,
percolation, the coupling loop's counters, the wall clock and the summary with its
dimensionless numbers.

Every value here is the same on every rank: the quantities measured on a step come from
global reductions (:func:`measure_step`).
"""

import time
from dataclasses import dataclass, field

import numpy as np

from ..model.physics import skeletal_force
from ..post.cluster import (
    bursts,
    edge_clusters,
    fit_radii,
    mass_counts,
    pore_distance,
    slope_dimension,
)
from .state import TRAPPED

#: Per-step series written to ``/timeseries`` (MODEL.md section 9).
SERIES = (
    "t", "dt", "volume", "PV", "P_inj", "S", "n_invaded", "n_trapped", "n_open", "n_active",
    "u_max", "u_mean", "coupling_its", "ksp_its", "snes_its", "volume_error", "flux_error",
    "V",
)


@dataclass
class RunRecord:
    """Scalars collected during a run (identical on every rank)."""

    series: dict = field(default_factory=lambda: {k: [] for k in SERIES})
    haines: list = field(default_factory=list)  # (step, t, P_before, P_after, drop)
    percolation: dict = field(default_factory=dict)
    couple_maxed: int = 0
    couple_unmixed: int = 0
    couple_relaxed: int = 0  # steps whose loop had to relax (model note 13)
    couple_newton: int = 0  # steps solved by the coupled Newton (model note 13)
    couple_snapped: int = 0  # of those, steps past the end of a path of equilibria (note 15)

    COUNTS = ("couple_maxed", "couple_unmixed", "couple_relaxed", "couple_newton",
              "couple_snapped")
    #: The counters a checkpoint keeps (``couple_unmixed`` is a diagnostic of one session).
    SAVED = ("couple_maxed", "couple_relaxed", "couple_newton", "couple_snapped")

    def counts(self):
        """The step counters, to restore with :meth:`set_counts`."""
        return {k: getattr(self, k) for k in self.COUNTS}

    def set_counts(self, counts):
        """Put back the counters :meth:`counts` returned."""
        for k, v in counts.items():
            setattr(self, k, v)

    def add(self, values, step, t, haines_drop):
        """Append one step's ``values`` (every key of :data:`SERIES`), and record a Haines
        jump where ``P_inj`` fell by more than ``haines_drop`` relative to the step before
        (MODEL.md section 5)."""
        series = self.series
        P_prev = series["P_inj"][-1] if series["P_inj"] else None
        for k, v in values.items():
            series[k].append(v)
        P = values["P_inj"]
        if P_prev is not None and P < (1.0 - haines_drop) * P_prev:
            self.haines.append((step, t, P_prev, P, 1.0 - P / P_prev))

    def mark_percolation(self, T_p, P_p, PV_p, step):
        """The first invasion of an outer-ring pore, with the step's saturation."""
        self.percolation = dict(S_p=self.series["S"][-1], T_p=T_p, P_p=P_p, PV_p=PV_p,
                                step=step)

    # ------------------------------------------------------------------ checkpoint
    def checkpoint(self):
        """``(scalars, fields)``: the counters and percolation (the series and the Haines
        jumps are the run file's ``/timeseries`` and ``/haines``)."""
        scalars = {k: getattr(self, k) for k in self.SAVED}
        scalars.update({f"perc_{k}": v for k, v in self.percolation.items()})
        return scalars, {}

    def restore(self, ck):
        """Load the counters and percolation of :meth:`checkpoint` (older files: 0)."""
        scalars = ck.scalars
        self.couple_maxed = int(scalars["couple_maxed"])
        for k in self.SAVED[1:]:
            setattr(self, k, int(scalars.get(k, 0)))
        self.percolation = {k[5:]: (int(v) if k == "perc_step" else float(v))
                            for k, v in scalars.items() if k.startswith("perc_")}

    def restore_series(self, h5):
        """The series and Haines jumps of an open run file (its ``/timeseries``,
        ``/haines``)."""
        ts = h5["timeseries"]
        self.series = {k: ts[k][...].tolist() for k in SERIES}
        h = h5["haines"]
        self.haines = [
            (int(st), float(t), float(b), float(c), float(d)) for st, t, b, c, d in
            zip(h["step"][...], h["t"][...], h["P_before"][...], h["P_after"][...],
                h["drop"][...], strict=True)]


class RunClock:
    """Wall seconds of a run, across restarts (rank 0's clock, so that every rank writes
    the same attribute)."""

    def __init__(self, mpi):
        self.mpi = mpi
        self.wall0 = time.perf_counter()
        self.before = 0.0

    def total(self):
        """Wall seconds so far, this session and the ones before a restart (collective)."""
        return self.mpi.bcast(self.before + time.perf_counter() - self.wall0)

    def checkpoint(self):
        """``(scalars, fields)`` of a checkpoint."""
        return {"wall_before": self.total()}, {}

    def restore(self, ck):
        """The wall time of the sessions before."""
        self.before = float(ck.scalars["wall_before"])


def measure_step(state, radii, solid, res, dt, its, ksp, snes, flux_error):
    """One step's row of the series (:data:`SERIES`), from global reductions (collective).

    Parameters
    ----------
    state : InvasionState
    radii : Radii
    solid : SolidSolver or None
    res : PressureResult
        The step's coupled pressure solve.
    dt : float
        The step.
    its, ksp, snes : int
        Coupling iterations, KSP and SNES iterations of the step.
    flux_error : float
        Relative mismatch of the solved fluxes and ``q`` before they were projected.
    """
    cfg, mpi = state.cfg, state.lat.mpi
    s_total = mpi.allreduce(float(state.s.sum()))
    held = state.invading_volume(s_total)
    volume = cfg.q * state.t
    n_open = mpi.allreduce(float(np.count_nonzero(radii.open_contacts())))
    u_max, u_mean = solid.displacement_stats() if solid is not None else (0.0, 0.0)
    counts = mpi.allreduce(np.array(
        [np.count_nonzero(state.invaded), np.count_nonzero(state.kind == TRAPPED)]))
    return dict(
        t=state.t, dt=dt, volume=volume, PV=state.pv, P_inj=res.P_inj,
        S=s_total / state.n_pores, n_invaded=int(counts[0]),
        n_trapped=int(counts[1]), n_open=int(n_open), n_active=res.n_active,
        u_max=u_max, u_mean=u_mean, coupling_its=its, ksp_its=ksp, snes_its=snes,
        volume_error=abs(held + state.V_out - volume) / volume,
        flux_error=flux_error, V=res.v_num / res.v_den if res.v_den > 0 else 0.0,
    )


def summary(cfg, record, state, wall_s, ranks):
    """The run summary (MODEL.md section 9): percolation, the time-averaged ``P_inj`` and its
    fluctuation, ``Ca``, ``Mo``, ``Fs/Fsk``, ``Fc/Fsk`` and the run's counters.

    ``Ca`` uses ``V``, the ``dt``-weighted mean over the run of each step's flux-weighted
    mean velocity of the invading fluid (MODEL.md section 9, choice).
    """
    ser = {k: np.asarray(v, dtype=float) for k, v in record.series.items()}
    dt = ser["dt"]
    T = dt.sum()
    P = ser["P_inj"]
    P_avg = float(np.sum(P * dt) / T) if T > 0 else 0.0
    P_std = float(np.sqrt(np.sum((P - P_avg) ** 2 * dt) / T)) if T > 0 else 0.0
    V = float(np.sum(ser["V"] * dt) / T) if T > 0 else 0.0
    F_sk = skeletal_force(cfg.E_star, cfg.a, cfg.h0)
    perc = record.percolation
    nan = float("nan")
    return dict(
        S_p=perc.get("S_p", nan), P_p=perc.get("P_p", nan), T_p=perc.get("T_p", nan),
        PV_p=perc.get("PV_p", nan), P_avg=P_avg, P_std=P_std, V=V,
        Ca=cfg.mu_in * V / cfg.sigma if cfg.sigma > 0 else float("inf"),
        Mo=cfg.mu_in / cfg.mu_def,
        Fs_Fsk=6.0 * np.pi * cfg.mu_in * cfg.a * V / F_sk,
        Fc_Fsk=np.pi * cfg.a * cfg.sigma / F_sk,
        n_haines=len(record.haines), percolated=bool(state.percolated), steps=state.step,
        t_end=state.t, PV_end=state.pv, S_end=float(ser["S"][-1]) if state.step else nan,
        u_max=float(ser["u_max"].max(initial=0.0)),
        n_open_max=int(ser["n_open"].max(initial=0)),
        volume_error_max=float(ser["volume_error"].max(initial=0.0)),
        couple_maxed=record.couple_maxed, couple_relaxed=record.couple_relaxed,
        couple_newton=record.couple_newton, couple_snapped=record.couple_snapped,
        wall_s=wall_s, ranks=ranks, **cluster_measures(cfg, record, state),
    )


def cluster_measures(cfg, record, state):
    """The invaded cluster at percolation (at the end if the run did not percolate) and the
    run's bursts (docs/studies.md "Per-run measures"); collective, no field gathered.

    ``M_p`` pores invaded and ``trapped_fraction`` (trapped / invaded pores, as
    :func:`pnm_petsc.post.patterns.pattern_indicators`) then; ``D_mass``, the mass-radius
    dimension of the cluster (:func:`~pnm_petsc.post.cluster.fractal_dimension`: each rank
    counts its own pores, the counts add up) over ``D_r_lo .. D_r_hi`` pore spacings; the
    Haines jumps' bursts (:func:`~pnm_petsc.post.cluster.bursts`, those closed before the
    end): pores invaded and pressure drop, mean and largest.
    """
    lat, ser = state.lat, record.series
    nan = float("nan")
    k = record.percolation.get("step", state.step)  # steps done then: series row k - 1
    T = record.percolation.get("T_p", state.t)
    r = fit_radii(cfg.Nx, cfg.Ny)
    d = pore_distance(cfg.Nx, cfg.Ny, lat.I, lat.J)[state.t_invaded <= T]
    M = lat.mpi.allreduce(mass_counts(d, r))
    n_inv = ser["n_invaded"][k - 1] if k > 0 else 0
    b = bursts(ser["P_inj"], ser["n_invaded"], cfg.haines_drop)
    b = {k: v[b["closed"]] for k, v in b.items()}  # an open burst's size is cut by the end
    some = b["pores"].size > 0
    return dict(
        M_p=int(n_inv),
        trapped_fraction=float(ser["n_trapped"][k - 1] / n_inv) if n_inv else nan,
        D_mass=slope_dimension(r, M), D_r_lo=float(r[0]), D_r_hi=float(r[-1]),
        haines_pores_mean=float(b["pores"].mean()) if some else nan,
        haines_pores_max=int(b["pores"].max(initial=0)),
        haines_dP_mean=float(b["dP"].mean()) if some else nan,
        haines_dP_max=float(b["dP"].max(initial=0.0)),
    )


def open_cluster_measures(open_x, open_y):
    """The clusters of open contacts of the final state (open edges sharing a node are one
    cluster, :func:`~pnm_petsc.post.cluster.edge_clusters`): how many, and the open
    contacts of the largest and of the mean one."""
    sizes = edge_clusters(open_x, open_y)
    return dict(open_clusters=int(sizes.size), open_cluster_max=int(sizes.max(initial=0)),
                open_cluster_mean=float(sizes.mean()) if sizes.size else 0.0)


__all__ = ["SERIES", "RunClock", "RunRecord", "cluster_measures", "measure_step",
           "open_cluster_measures", "summary"]
