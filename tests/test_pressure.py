"""Pressure problem: conservation, rate control, analytic strips, sealing and trapping."""

import numpy as np
import pytest
from helpers import DIRS, net_fluxes, throat_radius
from petsc4py import PETSc

from pnm_petsc.model.config import Config
from pnm_petsc.model.physics import (
    conductance,
    effective_viscosity,
    entry_pressure,
    meniscus_flux,
)
from pnm_petsc.solver.simulation import Simulation
from pnm_petsc.solver.state import FREE_INVADED, HELD_INJ, HELD_ZERO, TRAPPED


def make_sim(**kw):
    base = dict(Nx=12, Ny=12, mechanics=False, lam=0.3, seed=4)
    base.update(kw)
    return Simulation(Config.from_dict(base), PETSc.COMM_WORLD)


def solve(sim, P_guess=0.0):
    sim.pressure.set_state(sim.state.kind, sim.state.s, sim.state.p_trapped)
    sim.pressure.set_radii(sim.radii.vec)
    return sim.pressure.solve(P_guess, sim.percolated)


def fill_fluxes(cfg, p, s, invaded, trapped, r_nodes):
    """Invading-fluid flux into every pore, pore by pore, from the solved pressures.

    The flux law of MODEL.md section 3 on each meniscus from an invaded neighbour, with the
    throats and their conductances found here (not the solver's arrays).
    """
    Nx, Ny = cfg.Nx, cfg.Ny
    fill = np.zeros((Nx, Ny))
    for i in range(Nx):
        for j in range(Ny):
            if invaded[i, j] or trapped[i, j]:
                continue
            for d, (di, dj) in enumerate(DIRS):
                ni, nj = i + di, j + dj
                if not (0 <= ni < Nx and 0 <= nj < Ny) or not invaded[ni, nj]:
                    continue
                r = throat_radius(r_nodes, i, j, d)
                g = conductance(r, effective_viscosity(s[i, j], s[ni, nj], cfg.mu_in,
                                                       cfg.mu_def), 2 * cfg.a)
                fill[i, j] += meniscus_flux(g, p[ni, nj] - p[i, j],
                                            entry_pressure(r, cfg.sigma, cfg.theta))
    return fill


def assert_fill_fluxes(sim, res):
    """The solver's fill fluxes are the flux law's, and with the outflow they carry q."""
    cfg = sim.cfg
    want = fill_fluxes(cfg, res.p, sim.state.s, sim.state.invaded, sim.state.trapped,
                     sim.radii.r)
    # Menisci inside the activity band (|drive| < 1e-9 Pc) count as stuck in the solver.
    np.testing.assert_allclose(res.fill_flux, want, rtol=0, atol=1e-8 * cfg.q)
    assert np.all(res.fill_flux >= 0.0)
    # Invaded pores hold no more fluid: what enters them leaves through menisci or the outlet.
    assert res.fill_flux.sum() + res.outflow == pytest.approx(cfg.q, rel=1e-8)


@pytest.mark.parametrize("kw", [
    dict(),
    dict(mu_in=1e-5),
    dict(sigma=0.0, mu_in=1e-3),
    dict(q=1e-9, lam=0.6),
    dict(mu_in=0.0),
])
def test_mass_conservation_and_rate(kw):
    sim = make_sim(**kw)
    for _ in range(15):
        sim.advance()
    res = solve(sim, sim.P_inj)
    cfg = sim.cfg
    net = net_fluxes(cfg, res.p, sim.state.s, sim.state.invaded, sim.state.trapped,
                     sim.radii.r)
    free = (sim.state.kind == 0) | (sim.state.kind == FREE_INVADED)
    assert np.max(np.abs(net[free])) <= 1e-8 * cfg.q
    held = sim.state.kind == HELD_INJ
    if cfg.mu_in > 0:
        # Flow out of the inlet equals the injection rate.
        assert abs(net[held].sum() - cfg.q) <= 1e-8 * cfg.q
    assert_fill_fluxes(sim, res)
    # Every step so far kept the volume balance to round-off.
    assert max(sim.record.series["volume_error"]) < 1e-12


def strip_sim(sigma):
    """A network whose only conducting throats run east from the inlet to the outlet."""
    sim = make_sim(Nx=10, Ny=10, lam=0.0, sigma=sigma, mu_in=1e-3, mu_def=1e-3, q=1e-8)
    rbar = sim.cfg.rbar
    r = np.full_like(sim.radii.r, 1e-3 * rbar)
    j0 = sim.cfg.Ny // 2
    r[1, sim.cfg.Nx // 2 + 1 :, j0] = rbar  # y-edges east of pore (Nx/2, j0)
    sim.radii.set(r)
    return sim, j0


@pytest.mark.parametrize("sigma", [0.0, 0.045])
def test_strip_analytic(sigma):
    sim, j0 = strip_sim(sigma)
    cfg = sim.cfg
    res = solve(sim)
    g = conductance(cfg.rbar, cfg.mu_def, 2 * cfg.a)
    Nx = cfg.Nx
    i = np.arange(Nx // 2 + 1, Nx)
    expected = cfg.q / g * (Nx - i)
    np.testing.assert_allclose(res.p[i, j0], expected, rtol=1e-8)
    pc = entry_pressure(cfg.rbar, sigma)
    assert res.P_inj == pytest.approx(cfg.q / g * (Nx // 2) + pc, rel=1e-8)


@pytest.mark.parametrize("bordered", [True, False])
def test_sealed_cluster_pumps_to_weakest_entry_pressure(bordered):
    # No meniscus flows at the start. The two-solve path pumps to the seal pressure of
    # MODEL.md section 5; the bordered one (solver/inlet.py) starts its set from the
    # meniscus closest to giving way (its system is singular with none) and iterates.
    sim = make_sim(Nx=8, Ny=8, q=1e-16)
    sim.pressure.bordered = bordered
    res = solve(sim)
    assert sim.pressure.path_solves == ([1, 0] if bordered else [0, 1])
    radii = []
    for i in range(3, 5):
        for j in range(3, 5):
            for d in range(4):
                radii.append(throat_radius(sim.radii.r, i, j, d))
    # The 8 throats out of the 2 x 2 inlet are the 8 not shared inside it.
    radii = sorted(radii)
    outward = [r for r in radii if radii.count(r) == 1]
    assert len(outward) == 8
    pc_min = entry_pressure(max(outward), sim.cfg.sigma)
    assert 0 < res.P_inj / pc_min - 1 < 1e-6
    assert res.n_active == 1


@pytest.mark.parametrize("kw", [dict(), dict(mu_in=1e-5), dict(q=1e-9, lam=0.6),
                                dict(sigma=0.0, mu_in=1e-3)])
def test_bordered_solve_is_the_two_solve_solution(kw):
    # P_inj an unknown of one solve (solver/inlet.py) against phi, psi and the Newton on
    # P_inj, on the same state and radii: the same fixed point of the meniscus set.
    sim = make_sim(**kw)
    for _ in range(15):
        sim.advance()
    ps = sim.pressure
    assert ps.bordered
    before = list(ps.path_solves)
    one = solve(sim, sim.P_inj)
    assert ps.path_solves[0] == before[0] + 1  # the bordered path took it
    assert ps.problem.bordered and ps.problem.A.isSymmetric(tol=1e-14)
    ps.bordered = False
    try:
        two = solve(sim, sim.P_inj)
    finally:
        ps.bordered = True
    assert ps.path_solves[1] == before[1] + 1 and two.newton_its >= 1
    assert one.P_inj == pytest.approx(two.P_inj, rel=1e-9)
    np.testing.assert_allclose(one.p, two.p, rtol=0, atol=1e-9 * two.P_inj)
    np.testing.assert_allclose(one.fill_flux, two.fill_flux, rtol=0, atol=1e-8 * sim.cfg.q)
    assert one.n_active == two.n_active


def test_bordered_off_by_option_and_for_an_inviscid_cluster():
    db = PETSc.Options()
    db.setValue("pressure_bordered", "false")
    try:
        assert not make_sim().pressure.bordered
    finally:
        db.delValue("pressure_bordered")
    assert make_sim().pressure.bordered
    # mu_in = 0 holds every invaded pore at P_inj: not one node of fixed shape
    assert not make_sim(mu_in=0.0).pressure.bordered


def _enclose(sim):
    """Invade a square ring around the inlet with a bridge to it; return the enclosed mask."""
    I, J = np.meshgrid(np.arange(10), np.arange(10), indexing="ij")
    ring = (np.maximum(abs(I - 4.5), abs(J - 4.5)) == 2.5)
    bridge = (I == 6) & (J == 4)
    inside = (np.maximum(abs(I - 4.5), abs(J - 4.5)) < 2.5) & ~bridge & (sim.state.kind != HELD_INJ)
    sim.state.kind[ring | bridge] = FREE_INVADED
    sim.state.s[ring | bridge] = 1.0
    sim.state.p[...] = 123.0
    sim.state.update_trapping()
    return inside


def test_enclosed_region_is_trapped_and_solve_stays_nonsingular():
    sim = make_sim(Nx=10, Ny=10)
    inside = _enclose(sim)
    assert inside.sum() == 11
    np.testing.assert_array_equal(sim.state.kind == TRAPPED, inside)
    res = solve(sim)
    assert np.all(res.p[inside] == 123.0)
    assert np.all(np.isfinite(res.p))
    assert np.all(res.fill_flux[inside] == 0.0)
    assert_fill_fluxes(sim, res)
    net = net_fluxes(sim.cfg, res.p, sim.state.s, sim.state.invaded, sim.state.trapped,
                     sim.radii.r)
    free = (sim.state.kind == 0) | (sim.state.kind == FREE_INVADED)
    assert np.max(np.abs(net[free])) <= 1e-8 * sim.cfg.q


def test_trapping_off_holds_enclosed_region_at_zero():
    sim = make_sim(Nx=10, Ny=10, trapping=False)
    inside = _enclose(sim)
    np.testing.assert_array_equal(sim.state.kind == HELD_ZERO, inside)
    res = solve(sim)
    assert np.all(res.p[inside] == 0.0)
    assert_fill_fluxes(sim, res)
    # The enclosed pores, held at 0 with menisci on the ring, draw invading fluid.
    assert res.fill_flux[inside].sum() > 1e-3 * sim.cfg.q


def test_throat_radii_used_by_the_solver_are_the_network_radii():
    sim = make_sim(Nx=6, Ny=6, lam=0.5)
    solve(sim)
    r = sim.pressure.problem.r
    for i in range(6):
        for j in range(6):
            for d in range(4):
                assert r[d, i, j] == throat_radius(sim.radii.r, i, j, d)


def test_no_path_and_no_meniscus_that_can_move_stops_with_a_message():
    from pnm_petsc.model.errors import PhysicsError

    sim = make_sim(Nx=8, Ny=8)
    # Every pore but the inlet holds trapped fluid: nothing can flow, nothing can move.
    sim.state.kind[sim.state.kind != HELD_INJ] = TRAPPED
    with pytest.raises(PhysicsError, match="sealed and no meniscus can move"):
        solve(sim)


def test_the_local_update_balances_each_new_pore_by_the_flux_laws():
    # The front rule's local update (docs/model-notes.md note 17): a pore invaded since the
    # solve takes the pressure at which its own throats carry no net flow, the flux laws of
    # MODEL.md section 3 with its neighbours' pressures given (recomputed pore by pore).
    sim = make_sim(Nx=12, Ny=12, mechanics=False)
    for _ in range(6):
        sim.advance()
    st, pr = sim.state, sim.pressure
    pr.set_radii(sim.radii.vec)
    res = pr.solve(st.P_inj, st.percolated)
    st.p = res.p
    # invade the filling pore that is nearest to full, as a round of the front rule does
    nearest = np.unravel_index(np.argmax(np.where(res.fill_flux > 0, st.s, -1)), st.s.shape)
    full = np.zeros_like(st.inlet)
    full[nearest] = True
    new = st.invade(full)
    st.s[nearest] = 1.0
    pr.set_state(st.kind, st.s, st.p_trapped)
    lagged, error = pr.lagged(new)
    p = lagged.p
    net = net_fluxes(sim.cfg, p, st.s, st.invaded, st.trapped, sim.radii.r)
    assert abs(net[nearest]) <= 1e-9 * sim.cfg.q
    assert p[nearest] > res.p[nearest]  # it now belongs to the cluster: a higher pressure
    others = ~new
    np.testing.assert_array_equal(p[others], res.p[others])
    assert error > 0  # its neighbours are out of balance now
