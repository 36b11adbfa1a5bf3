"""What a run reports (MODEL.md section 9): the series, Haines jumps, percolation, the
summary's averages and dimensionless numbers."""

from types import SimpleNamespace

import numpy as np
import pytest
from petsc4py import PETSc

from pnm_petsc.model.config import Config
from pnm_petsc.model.physics import skeletal_force
from pnm_petsc.solver.record import SERIES, RunRecord, summary
from pnm_petsc.solver.simulation import Simulation


def _row(**kw):
    row = {k: 0.0 for k in SERIES}
    row.update(kw)
    return row


@pytest.mark.unit
def test_a_haines_jump_is_a_fall_of_more_than_haines_drop():
    rec = RunRecord()
    for step, P in enumerate([100.0, 120.0, 113.0, 114.0, 108.0, 50.0]):
        rec.add(_row(P_inj=P), step, 0.1 * step, 0.05)
    # 120 -> 113 is 5.8 %, 114 -> 108 is 5.3 %, 108 -> 50 is 54 %; 100 -> 120 a rise
    assert [h[0] for h in rec.haines] == [2, 4, 5]
    step, t, before, after, drop = rec.haines[0]
    assert (before, after, t) == (120.0, 113.0, pytest.approx(0.2))
    assert drop == pytest.approx(7.0 / 120.0)
    assert rec.series["P_inj"] == [100.0, 120.0, 113.0, 114.0, 108.0, 50.0]


@pytest.mark.unit
def test_the_summary_averages_over_time_and_gives_the_dimensionless_numbers():
    cfg = Config()
    rec = RunRecord()
    for dt, P, V, S in ((1.0, 100.0, 1e-3, 0.1), (3.0, 200.0, 3e-3, 0.2)):
        rec.add(_row(dt=dt, P_inj=P, V=V, S=S, u_max=1e-5), 0, 0.0, 0.05)
    rec.mark_percolation(T_p=4.0, P_p=200.0, PV_p=0.3, step=2)
    I, J = np.meshgrid(np.arange(cfg.Nx), np.arange(cfg.Ny), indexing="ij")
    lat = SimpleNamespace(I=I, J=J, mpi=SimpleNamespace(allreduce=lambda x: x))
    state = SimpleNamespace(percolated=True, step=2, t=4.0, pv=0.3, lat=lat,
                            t_invaded=np.full((cfg.Nx, cfg.Ny), np.inf))
    out = summary(cfg, rec, state, wall_s=1.5, ranks=2)
    assert out["P_avg"] == pytest.approx(175.0)  # (100 + 3 x 200) / 4
    assert out["P_std"] == pytest.approx(np.sqrt((75.0**2 + 3 * 25.0**2) / 4))
    V = (1e-3 + 3 * 3e-3) / 4
    assert out["V"] == pytest.approx(V)
    assert out["Ca"] == pytest.approx(cfg.mu_in * V / cfg.sigma)
    assert out["Mo"] == pytest.approx(cfg.mu_in / cfg.mu_def)
    F_sk = skeletal_force(cfg.E_star, cfg.a, cfg.h0)
    assert out["Fs_Fsk"] == pytest.approx(6 * np.pi * cfg.mu_in * cfg.a * V / F_sk)
    assert out["Fc_Fsk"] == pytest.approx(np.pi * cfg.a * cfg.sigma / F_sk)
    assert (out["S_p"], out["T_p"], out["P_p"], out["PV_p"]) == (0.2, 4.0, 200.0, 0.3)
    assert out["S_end"] == 0.2 and out["wall_s"] == 1.5 and out["ranks"] == 2
    assert summary(cfg.replace(sigma=0.0), rec, state, 0.0, 1)["Ca"] == np.inf
    assert out["M_p"] == 0 and np.isnan(out["D_mass"]) and np.isnan(out["trapped_fraction"])
    assert out["haines_pores_max"] == 0 and np.isnan(out["haines_pores_mean"])


def test_the_summary_measures_the_whole_cluster_at_percolation():
    """``D_mass``, ``M_p``, the bursts and the open-contact clusters of the summary against
    the functions of post.cluster on the gathered fields (docs/studies.md)."""
    from helpers import run_sim

    from pnm_petsc.post.cluster import bursts, edge_clusters, fractal_dimension
    from pnm_petsc.solver.gather import gather

    sim, out, ser = run_sim(Nx=24, Ny=24, E_star=20e3, q=1e-10, seed=5)
    try:
        full = gather(sim, ("t_invaded", "open_x", "open_y"))
        T_p, k = sim.record.percolation["T_p"], sim.record.percolation["step"]
        mask = full["t_invaded"] <= T_p
        assert out["M_p"] == np.count_nonzero(mask) == ser["n_invaded"][k - 1]
        assert out["D_mass"] == fractal_dimension(mask)[0]
        assert 1.0 < out["D_mass"] < 2.5  # 1.5-3 pore spacings on 24 x 24: lattice-bound
        assert out["trapped_fraction"] == ser["n_trapped"][k - 1] / out["M_p"]
        b = bursts(ser["P_inj"], ser["n_invaded"], sim.cfg.haines_drop)
        assert b["pores"].size == out["n_haines"] > 0
        closed = b["closed"]
        assert 0 < closed.sum()
        assert out["haines_pores_max"] == b["pores"][closed].max()
        assert out["haines_dP_mean"] == pytest.approx(b["dP"][closed].mean(), rel=1e-12)
        sizes = edge_clusters(full["open_x"], full["open_y"])
        assert sizes.sum() == ser["n_open"][-1] > 0
        assert (out["open_clusters"], out["open_cluster_max"]) == (sizes.size, sizes[0])
    finally:
        sim.destroy()


@pytest.mark.unit
def test_the_counters_a_checkpoint_keeps_come_back():
    rec = RunRecord(couple_maxed=2, couple_relaxed=3, couple_newton=4, couple_snapped=1,
                    couple_unmixed=9)
    rec.add(_row(S=0.4), 0, 0.0, 0.05)
    rec.mark_percolation(T_p=1.0, P_p=2.0, PV_p=0.5, step=7)
    scalars, fields = rec.checkpoint()
    assert fields == {} and "couple_unmixed" not in scalars  # one session's diagnostic
    back = RunRecord()
    back.restore(SimpleNamespace(scalars=scalars))
    assert back.counts() == {**rec.counts(), "couple_unmixed": 0}
    assert back.percolation == rec.percolation and isinstance(back.percolation["step"], int)


def test_haines_jumps_at_low_rate():
    sim = Simulation(Config.from_dict(dict(Nx=16, Ny=16, lam=0.3, seed=2, fill_tol=0.0,
                                           q=1e-10)), PETSc.COMM_WORLD)
    out = sim.run()
    assert out["n_haines"] > 3
    P = np.asarray(sim.record.series["P_inj"])
    for step, _t, before, after, drop in sim.record.haines:
        assert P[step - 1] == before and P[step] == after
        assert drop > 0.05
    drops = 1 - P[1:] / P[:-1]
    assert out["n_haines"] == np.count_nonzero(drops > 0.05)
    sim.destroy()
