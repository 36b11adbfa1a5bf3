"""Pore volumes that follow the solid (``pore_volume = "deformed"``, model note 18): the
geometric law and its derivative, the storage term of the pressure problem against a
hand-worked balance, and runs that conserve volume to round-off, restart exactly and give
the same answer on 1 and 2 ranks."""

import h5py
import numpy as np
import pytest
from conftest import run_cli
from helpers import stepped_and_restored
from petsc4py import PETSc

from pnm_petsc.model.config import Config, ConfigError, resolve
from pnm_petsc.model.physics import (
    conductance,
    deformed_pore_volume,
    deformed_pore_volume_gradient,
    pore_volume,
)
from pnm_petsc.solver.driver import RunDriver
from pnm_petsc.solver.lattice import Lattice
from pnm_petsc.solver.pressure_problem import PressureProblem
from pnm_petsc.solver.pressure_solver import PressureSolver
from pnm_petsc.solver.simulation import Simulation
from pnm_petsc.solver.state import InvasionState

A, D = 1e-3, 2e-3


def _field(nx, ny, seed=0, scale=1e-5):
    return np.random.default_rng(seed).uniform(-scale, scale, (2, nx + 1, ny + 1))


# ------------------------------------------------------------------ the law
@pytest.mark.unit
def test_the_volume_is_vp_undeformed_and_follows_the_cell_of_four_particles():
    Vp = pore_volume(A, D)
    zero = np.zeros((2, 4, 3))
    np.testing.assert_array_equal(deformed_pore_volume(zero, A, D), Vp)
    # a translation moves no particle relative to another
    shift = np.broadcast_to(np.array([3e-5, -2e-5])[:, None, None], zero.shape).copy()
    np.testing.assert_allclose(deformed_pore_volume(shift, A, D), Vp, rtol=1e-13)
    # a uniform stretch eps x, eta y: the cell is 2a(1+eps) x 2a(1+eta)
    eps, eta = 0.01, -0.02
    X, Y = np.meshgrid(2 * A * np.arange(4), 2 * A * np.arange(3), indexing="ij")
    stretch = np.stack([eps * X, eta * Y])
    box = 4 * A * A * (1 + eps) * (1 + eta)
    np.testing.assert_allclose(deformed_pore_volume(stretch, A, D),
                               Vp + D * (box - 4 * A * A), rtol=1e-12)
    # one corner pushed in along its diagonal by d: the quadrilateral loses (2a) d / sqrt 2
    # times sqrt 2 ... exactly the triangle's area, a d (the shoelace formula by hand)
    d = 1e-4
    one = np.zeros((2, 2, 2))
    one[:, 1, 1] = [-d, -d]  # the NE corner towards the SW one
    np.testing.assert_allclose(deformed_pore_volume(one, A, D)[0, 0], Vp - D * 2 * A * d,
                               rtol=1e-12)


@pytest.mark.unit
def test_the_volume_gradient_is_its_derivative_and_the_pressure_force_at_rest():
    du = _field(3, 2, seed=1)
    g = deformed_pore_volume_gradient(du, A, D)
    corner = {"SW": (0, 0), "SE": (1, 0), "NE": (1, 1), "NW": (0, 1)}
    h = 1e-9
    for name, (ci, cj) in corner.items():
        for axis in (0, 1):
            for i in range(3):
                for j in range(2):
                    up, dn = du.copy(), du.copy()
                    up[axis, i + ci, j + cj] += h
                    dn[axis, i + ci, j + cj] -= h
                    fd = (deformed_pore_volume(up, A, D)[i, j]
                          - deformed_pore_volume(dn, A, D)[i, j]) / (2 * h)
                    assert fd == pytest.approx(g[name][axis, i, j], rel=1e-6), (name, axis)
    # at u = 0 the gradient is a D along the diagonal from the pore centre to the corner:
    # MODEL.md section 6's pore-pressure force per unit pressure
    g0 = deformed_pore_volume_gradient(np.zeros((2, 2, 2)), A, D)
    for name, (sx, sy) in {"SW": (-1, -1), "SE": (1, -1), "NE": (1, 1), "NW": (-1, 1)}.items():
        np.testing.assert_allclose(g0[name][:, 0, 0], [sx * A * D, sy * A * D], rtol=1e-14)


@pytest.mark.unit
def test_deformed_pores_need_the_event_rule_and_without_a_solid_stay_vp():
    from pnm_petsc.solver.lattice import Lattice as L

    lat = L(4, 4, PETSc.COMM_SELF)
    rigid = InvasionState(lat, Config(Nx=4, Ny=4, pore_volume="deformed", mechanics=False))
    assert not rigid.deformed  # nothing moves the pores: they keep Vp
    lat.destroy()
    with pytest.raises(ConfigError, match="step_rule = 'event'"):
        Config(pore_volume="deformed", step_rule="front")
    with pytest.raises(ConfigError, match="pore_volume"):
        Config(pore_volume="bent")
    assert Config(pore_volume="deformed").couple_anderson == 0  # the split instead
    assert Config(pore_volume="deformed", E_star=15e3).couple_anderson == 0


# ------------------------------------------------------------------ the storage term
def test_storage_against_the_hand_worked_balance_of_4_x_4_pores():
    # 4 x 4 pores: the 2 x 2 inlet at P_inj and a ring of 12 (4 corners, 8 edges), every
    # throat of conductance g (lam = 0, one fluid, sigma = 0 so every meniscus conducts),
    # the 3 x 3 free nodes inside. Each edge pore e grows at w_e, each corner c at w_c,
    # each inlet pore at w_i. By symmetry p is p_e on edges, p_c on corners:
    #   edge:   g (p_e - P) + g (p_e - p_c) + g p_e = -w_e   (its other edge neighbour
    #           is at p_e too)
    #   corner: 2 g (p_c - p_e) + 2 g p_c = -w_c
    #   inlet:  8 g (P - p_e) = q - 4 w_i
    cfg = Config(Nx=4, Ny=4, lam=0.0, sigma=0.0, mu_in=1e-3, mu_def=1e-3, q=1e-7)
    lat = Lattice(4, 4, PETSc.COMM_SELF)
    solver = PressureSolver(PressureProblem(lat, cfg), cfg)
    state = InvasionState(lat, cfg)
    solver.set_state(state.kind, state.s, state.p_trapped)
    r = np.full((2, lat.nnx, lat.nny), cfg.rbar)
    vec = lat.node_da.createGlobalVec()
    vec.getArray()[...] = r.reshape(-1, order="F")
    solver.set_radii(vec)
    I, J = lat.I, lat.J
    ring = (I == 0) | (I == 3) | (J == 0) | (J == 3)
    corner = ((I == 0) | (I == 3)) & ((J == 0) | (J == 3))
    w_e, w_c, w_i, dt = 3e-9, -2e-9, 1e-9, 0.01
    dV = np.where(corner, w_c, np.where(ring, w_e, w_i)) * dt
    solver.problem.set_storage(dV, dt)
    res = solver.solve(100.0)
    g = float(conductance(cfg.rbar, 1e-3, 2 * cfg.a))
    q = cfg.q
    # from the three balances: P - p_e = (q - 4 w_i) / (8 g), 2.5 p_e = P - w_e/g - w_c/(4g)
    P = ((q - 4 * w_i) / (8 * g) - (w_e + w_c / 4) / (2.5 * g)) / 0.6
    p_e = P - (q - 4 * w_i) / (8 * g)
    p_c = (2 * p_e - w_c / g) / 4
    assert res.P_inj == pytest.approx(P, rel=1e-9)
    expect = np.where(corner, p_c, np.where(ring, p_e, P))
    np.testing.assert_allclose(res.p, expect, rtol=1e-9)
    # and the balance itself, pore by pore: net outflow = -dV/dt
    net, _ = solver.problem.net_outflow(lat.pore_values_ghosts(res.p))
    np.testing.assert_allclose(net[ring], -(dV / dt)[ring], rtol=1e-8, atol=1e-12 * q)
    solver.destroy()
    vec.destroy()
    lat.destroy()


# ------------------------------------------------------------------ runs
def _run(cfg, steps=None):
    sim = Simulation(cfg, PETSc.COMM_WORLD)
    driver = RunDriver(sim)
    for _ in zip(range(steps or 10**9), driver.steps(), strict=False):
        pass
    return sim, driver


SOFT = dict(Nx=16, Ny=16, seed=3, E_star=15e3, snapshot_pv=0.0, pore_volume="deformed")


@pytest.mark.parametrize("kw, spread", [
    (dict(Nx=16, Ny=16, snapshot_pv=0.0, pore_volume="deformed"), 1e-3), (SOFT, 0.05)],
    ids=["case A", "15 kPa"])
def test_deformed_pores_conserve_volume_to_round_off_every_step(kw, spread):
    sim, _ = _run(Config.from_case("A", **kw))
    ser = sim.record.series
    assert sim.percolated
    assert max(ser["volume_error"]) < 1e-10
    # the held invading fluid is the injected one, the pores at their deformed volumes
    st = sim.state
    held = PETSc.COMM_WORLD.tompi4py().allreduce(float((st.s * st.V).sum())) - 4 * sim.cfg.Vp
    assert held + st.V_out == pytest.approx(sim.cfg.q * st.t, rel=1e-12)
    # and they did deform: volumes away from Vp, by more on the softer solid
    assert np.abs(st.V / sim.cfg.Vp - 1).max() > spread
    sim.destroy()


def test_deformed_pores_lower_the_pressure_of_a_soft_solid_and_barely_change_case_a():
    fixed, _ = _run(Config.from_case("A", Nx=16, Ny=16, snapshot_pv=0.0))
    bent, _ = _run(Config.from_case("A", Nx=16, Ny=16, snapshot_pv=0.0,
                                    pore_volume="deformed"))
    fa, fb = fixed.summary(), bent.summary()
    assert fb["P_avg"] == pytest.approx(fa["P_avg"], rel=0.01)
    assert fb["P_avg"] != fa["P_avg"]
    for sim in (fixed, bent):
        sim.destroy()


def test_a_deformed_run_restarts_exactly(tmp_path):
    cfg = Config.from_case("A", **{**SOFT, "fill_tol": 0.0})
    # step 10: a checkpoint step (the preconditioners are rebuilt there)
    a, driver, b, restored = stepped_and_restored(cfg, 10, tmp_path / "c.h5")
    for drv in (driver, restored):
        for _ in zip(range(8), drv.steps(), strict=False):
            pass
    assert b.record.series == a.record.series
    np.testing.assert_array_equal(b.state.V, a.state.V)
    np.testing.assert_array_equal(b.state.s, a.state.s)
    for sim in (a, b):
        sim.destroy()


@pytest.mark.mpi
@pytest.mark.parametrize("E", ["500e3", "15e3"])
def test_deformed_pores_give_the_same_answer_on_one_and_two_ranks(E, tmp_path):
    # the soft solid to step 20: past its snap at step 19 (model note 18)
    args = ["run", "runs/cases/A.toml", "--set", "Nx=16", "--set", "Ny=16", "--set", "seed=3",
            "--set", f"E_star={E}", "--set", "pore_volume=deformed", "--set",
            "snapshot_pv=0.2", "--set", f"max_steps={0 if E == '500e3' else 20}",
            "--progress", "0"]
    out = {}
    for n in (1, 2):
        path = tmp_path / f"n{n}.h5"
        run_cli([*args, "--out", str(path)], np=n)
        with h5py.File(path, "r") as f:
            snaps = f["snapshots"]
            last = snaps[sorted(snaps)[-1]]
            out[n] = (f["timeseries/P_inj"][...], f["timeseries/volume_error"][...],
                      last["V"][...], f["checkpoint/V"][...])
    np.testing.assert_allclose(out[2][0], out[1][0], rtol=1e-8)
    assert out[1][1].max() < 1e-10 and out[2][1].max() < 1e-10
    # The volumes: to 1e-8 on case A; on the soft solid, whose loops take tens of
    # iterations to couple_rtol, to the loop's own test (a volume change within 1e-6 Vp;
    # measured 3.7e-7 Vp at 4 of 256 pores, P_inj within 1e-8 all the same)
    Vp = Config.from_case("A").Vp
    atol = 1e-8 * Vp if E == "500e3" else 1e-6 * Vp
    np.testing.assert_allclose(out[2][3], out[1][3], rtol=0, atol=atol)
    np.testing.assert_allclose(out[2][2], out[1][2], rtol=1e-6, atol=atol)  # float32


def test_a_deformed_run_file_keeps_v_and_plot_and_paraview_show_it(tmp_path):
    from pnm_petsc.post.plotting import plot_run
    from pnm_petsc.post.plotting_io import open_run

    path = tmp_path / "bent.h5"
    run_cli(["run", "runs/cases/A.toml", "--set", "Nx=12", "--set", "Ny=12", "--set",
             "pore_volume=deformed", "--set", "snapshot_pv=0.2", "--progress", "0",
             "--out", str(path)], np=1)
    with open_run(str(path)) as run:
        snap = run.snapshots[-1]
        assert "V" in snap and snap["V"].shape == (12, 12)
        assert np.abs(snap["V"] / Config.from_case("A").Vp - 1).max() > 1e-4
    files, _ = plot_run(str(path), outdir=str(tmp_path / "fig"))
    assert any(f.endswith(".png") and "volume-" in f for f in files)
    xdmf = (tmp_path / "bent.xdmf").read_text()
    assert 'Name="V"' in xdmf and 'Center="Cell"' in xdmf


def test_no_petsc_object_is_left_to_the_cycle_collector():
    # A caught solid failure kept with its traceback made a reference cycle through the
    # SNES callback's frames (PETSc wrappers): the cycle collector freed it at different
    # times on different ranks, and PETSc's collective garbage cleanup at the end of a
    # 2-rank run hung (this soft solid, deformed pores, found 2026-12-24).
    import gc

    cfg = resolve("A", ["Nx=16", "Ny=16", "seed=3", "E_star=15e3", "pore_volume=deformed",
                        "snapshot_pv=0", "max_steps=20"])
    sim = Simulation(cfg, PETSc.COMM_WORLD)
    gc.collect()
    gc.disable()
    gc.set_debug(gc.DEBUG_SAVEALL)
    try:
        sim.run()
        gc.collect()
        left = [type(o).__name__ for o in gc.garbage if type(o).__module__ == "petsc4py.PETSc"]
    finally:
        gc.set_debug(0)
        gc.garbage.clear()
        gc.enable()
    assert sim.coupler.newton is not None  # the soft solid's path was taken
    sim.destroy()
    assert left == []
