"""How time advances (MODEL.md section 8): the step rule on fluxes given by hand, then on
runs (``fill_batch``, the ``fill_tol`` window, ``dt_max``, the stop rule)."""

import warnings
from types import SimpleNamespace

import numpy as np
import pytest
from helpers import run_sim as run
from mpi4py import MPI
from petsc4py import PETSc

from pnm_petsc.model.config import Config
from pnm_petsc.model.errors import PhysicsError
from pnm_petsc.solver.simulation import Simulation
from pnm_petsc.solver.steprule import FILL_TIE, StepRule

Q = 1e-6


def _rule(**kw):
    cfg = Config.from_dict({"Nx": 4, "Ny": 4, "q": Q, "fill_tol": 0.0, **kw})
    return cfg, StepRule(cfg, MPI.COMM_SELF)


def _fill(rule, s, F, outflow=0.0, t=0.0):
    res = SimpleNamespace(fill_flux=np.asarray(F, float), outflow=outflow, P_inj=1e3)
    return rule.fill(np.asarray(s, float), res, t, step=0)


@pytest.mark.unit
def test_one_pore_a_step_ends_when_the_first_filling_pore_is_full():
    cfg, rule = _rule()
    Vp = cfg.Vp
    F = np.array([0.5, 0.3, 0.2, 0.0]) * Q
    s, dt, outflow, full, err = _fill(rule, [0.0, 0.2, 0.5, 0.0], F)
    # fill times (1 - s) Vp / F: 2, 2.67, 2.5 Vp/q and never; the first ends the step
    assert dt == pytest.approx(2.0 * Vp / Q, rel=1e-14)
    np.testing.assert_array_equal(full, [True, False, False, False])
    assert s[0] == 1.0 and s[3] == 0.0 and err == pytest.approx(0.0, abs=1e-15)
    # the volume injected is in the pores, to round-off (MODEL.md section 8)
    assert (s - [0.0, 0.2, 0.5, 0.0]).sum() * Vp == pytest.approx(Q * dt, rel=1e-14)


@pytest.mark.unit
def test_fluxes_are_projected_onto_the_rate():
    # The solver's fluxes sum to q only to its tolerance (model note 2): the step fills with
    # q exactly, and reports how far off they were.
    cfg, rule = _rule()
    F = np.array([0.6, 0.4]) * Q * (1 + 3e-9)
    s, dt, outflow, full, err = _fill(rule, [0.0, 0.0], F, outflow=0.0)
    assert err == pytest.approx(3e-9, rel=1e-6)
    assert s.sum() * cfg.Vp == pytest.approx(Q * dt, rel=1e-14)


@pytest.mark.unit
def test_fill_batch_steps_to_the_kth_fill_and_places_the_overshoot_pro_rata():
    cfg, rule = _rule(fill_batch=2, dt_max=1e6)
    Vp = cfg.Vp
    F = np.array([0.4, 0.3, 0.2, 0.1]) * Q
    s, dt, _, full, _ = _fill(rule, [0.0, 0.0, 0.0, 0.0], F)
    # the second fill time ends the step: pore 0 (sooner) would overshoot, and its excess
    # goes to the pores still filling, pro rata to their inflow; the volume balances
    assert full[:2].all() and (s[full] == 1.0).all()
    assert (s <= 1.0).all() and s.sum() * Vp == pytest.approx(Q * dt, rel=1e-13)
    assert s[2] / s[3] == pytest.approx(2.0, rel=1e-12)
    assert dt <= Vp / F[1]  # the overshoot shortens nothing here, it is placed


@pytest.mark.unit
def test_the_window_completes_every_pore_filling_within_it():
    # Model note 11: with fill_tol = eps the step ends at the last fill time within
    # (1 + eps) of the first; every pore inside completes.
    cfg, rule = _rule(fill_tol=1.0)
    F = np.array([0.5, 0.3, 0.1, 0.1]) * Q  # fill times 2, 3.33, 10, 10 (in Vp/q)
    s, dt, _, full, _ = _fill(rule, np.zeros(4), F)
    np.testing.assert_array_equal(full, [True, True, False, False])
    assert dt == pytest.approx(cfg.Vp / F[1], rel=1e-12)  # the last fill inside 2 x 2
    assert s.sum() * cfg.Vp == pytest.approx(Q * dt, rel=1e-13)


@pytest.mark.unit
def test_ties_fill_together():
    # Model note 1: fill times within FILL_TIE of the step's are simultaneous.
    cfg, rule = _rule()
    F = np.array([1.0, 1.0 - 0.1 * FILL_TIE, 1.0 - 10 * FILL_TIE]) * Q / 3
    _, _, _, full, _ = _fill(rule, np.zeros(3), F)
    np.testing.assert_array_equal(full, [True, True, False])


@pytest.mark.unit
def test_when_every_filling_pore_is_full_the_step_ends_with_the_last():
    # Model note 3: nothing left to take the overshoot, so the step is shortened.
    cfg, rule = _rule(fill_batch=3, dt_max=1e6)
    F = np.array([0.5, 0.5]) * Q
    s, dt, _, full, _ = _fill(rule, [0.0, 0.5], F)
    assert full.all() and (s == 1.0).all()
    assert dt == pytest.approx(1.5 * cfg.Vp / Q, rel=1e-13)


@pytest.mark.unit
def test_dt_max_caps_a_step_and_past_percolation_the_outlet_takes_the_flow():
    cfg, rule = _rule(dt_max=0.1 * Config().Vp / Q)
    s, dt, _, full, _ = _fill(rule, [0.0], [Q])
    assert dt == cfg.dt_max and not full.any()
    # No filling pore at all: the outlet takes everything, the step is dt_max.
    s, dt, outflow, full, _ = _fill(rule, [0.0], [0.0], outflow=Q)
    assert dt == cfg.dt_max and outflow == Q and s[0] == 0.0


@pytest.mark.unit
def test_a_rate_the_solve_cannot_resolve_is_an_error_not_a_stall():
    _, rule = _rule()
    with pytest.raises(PhysicsError, match="below what the pressure solve resolves"):
        _fill(rule, [0.0], [0.0])


@pytest.mark.unit
def test_the_stop_rule():
    cfg, rule = _rule(stop="pv:2")
    t_end = 2 * cfg.n_pores * cfg.Vp / Q
    assert rule.stop_dt(0.0) == pytest.approx(t_end, rel=1e-15)
    assert not rule.done(5, 0.5 * t_end, True)  # past percolation it goes on
    assert rule.done(5, t_end, False)
    cfg, rule = _rule(stop="time:0.5")
    assert rule.stop_dt(0.2) == pytest.approx(0.3) and rule.done(1, 0.5, False)
    cfg, rule = _rule()
    assert rule.stop_dt(1e9) == np.inf and rule.done(3, 0.0, True) and not rule.done(3, 0, 0)
    cfg, rule = _rule(max_steps=7)
    assert rule.done(7, 0.0, False) and not rule.done(6, 0.0, False)
    # a step never passes the stop target
    cfg, rule = _rule(stop="time:0.5", dt_max=1e6)
    s, dt, _, _, _ = _fill(rule, [0.0], [Q], t=0.499)
    assert dt == pytest.approx(0.001, rel=1e-9) and 0.001 < cfg.Vp / Q


# ------------------------------------------------------------------ on runs
def test_stop_at_pv_goes_past_percolation_and_relaxes():
    sim, summary, ser = run(stop="pv:2", Nx=14, Ny=14)
    assert summary["percolated"]
    assert ser["PV"][-1] == pytest.approx(2.0, rel=1e-9)
    after = ser["PV"] > summary["PV_p"]
    assert after.sum() > 20
    # Past percolation the invading fluid leaves through the outlet; the viscous invader
    # first keeps filling (pressure still rising), then the pressure falls from its peak and
    # settles (whether below P_p depends on the realization), and the deformation partly
    # recovers.
    assert sim.state.V_out > 0
    P = ser["P_inj"]
    assert P[-1] < P[after].max()
    assert np.ptp(P[-3:]) < 1e-3 * P[-1]
    assert ser["u_max"][-1] < ser["u_max"].max()


def test_stop_at_time():
    sim, summary, ser = run(stop="time:0.05", Nx=10, Ny=10)
    assert ser["t"][-1] == pytest.approx(0.05, rel=1e-9)


def test_fill_batch_and_dt_max():
    _, s1, ser1 = run(Nx=12, Ny=12, mechanics=False)
    _, s4, ser4 = run(Nx=12, Ny=12, mechanics=False, fill_batch=4)
    assert s4["steps"] < s1["steps"] / 2
    assert np.max(ser4["volume_error"]) < 1e-12
    # At least fill_batch pores a step; the overshoot of the first ones, given to the others
    # pro rata, can complete a few more.
    assert np.min(np.diff(ser4["n_invaded"])[:-1]) >= 4
    assert np.mean(np.diff(ser4["n_invaded"])) < 8
    dt_max = 0.2 * 4 * 1e-3**2 * 2e-3 * (1 - np.pi / 6) / 1e-6  # a fifth of a pore's fill
    _, sd, serd = run(Nx=12, Ny=12, mechanics=False, dt_max=dt_max)
    assert np.all(serd["dt"] <= dt_max * (1 + 1e-12))
    assert np.any(np.diff(serd["n_invaded"]) == 0)
    # Sub-steps follow the saturation-dependent viscosity more closely: close, not equal.
    assert sd["S_p"] == pytest.approx(s1["S_p"], rel=1e-2)


def test_fill_tol_window_and_its_default():
    from pnm_petsc.model.config import FILL_TOL_STABLE, ConfigError

    # The window is the default where the invader is at least as viscous as the defender.
    assert Config().fill_tol == FILL_TOL_STABLE > 0  # case A: mu_in = 28 mPa s > mu_def
    assert Config(mu_in=1e-3, mu_def=1e-3).fill_tol == FILL_TOL_STABLE
    assert Config(mu_in=1e-4).fill_tol == 0.0  # fingers: one pore a step (model note 11)
    assert Config(mu_in=0.0).fill_tol == 0.0  # the invasion-percolation limit
    assert Config(fill_tol=0.0).fill_tol == 0.0  # MODEL.md section 8 literally, on request
    assert Config(mu_in=1e-4, fill_tol=0.5).fill_tol == 0.5
    with pytest.raises(ConfigError, match="fill_tol must be in"):
        Config(fill_tol=-0.1)
    _, s1, ser1 = run(Nx=12, Ny=12, mechanics=False)
    _, sw, serw = run(Nx=12, Ny=12, mechanics=False, fill_tol=None)  # the default
    assert sw["steps"] < s1["steps"] / 2
    assert np.max(serw["volume_error"]) < 1e-12
    assert np.max(np.diff(serw["n_invaded"])) > 1
    # With fill_batch as well, a step completes at least fill_batch pores, and the window.
    _, sb, serb = run(Nx=12, Ny=12, mechanics=False, fill_batch=4, fill_tol=FILL_TOL_STABLE,
                      dt_max=1e6)
    assert np.min(np.diff(serb["n_invaded"])[:-1]) >= 4
    assert sb["steps"] <= sw["steps"]



def test_past_percolation_the_outlet_can_take_the_whole_flow():
    # Slow enough that, once percolated, every meniscus holds: steps with no filling pore.
    sim, summary, ser = run(q=1e-7, stop="pv:0.8", Nx=12, Ny=10)
    assert summary["percolated"] and ser["PV"][-1] == pytest.approx(0.8, rel=1e-9)
    after = ser["PV"] > summary["PV_p"]
    assert np.any(np.diff(ser["n_invaded"])[after[1:]] == 0)
    assert np.max(ser["volume_error"]) < 1e-12



def test_fill_batch_held_back_by_dt_max_warns():
    def warned(**kw):
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            sim = Simulation(Config.from_dict(dict(Nx=8, Ny=8, mechanics=False, **kw)),
                             PETSc.COMM_WORLD)
        sim.destroy()
        return any("raise dt_max" in str(w.message) for w in caught)

    # The default dt_max injects 10 pore volumes a step.
    assert warned(fill_batch=16)
    assert not warned(fill_batch=8)
    assert not warned(fill_batch=16, dt_max=1e3)
    assert not warned(fill_batch=1, dt_max=1e-4)  # a fine time resolution is a choice


# ------------------------------------------------------------------ the front rule
def test_the_front_rule_fills_many_steps_a_solve_and_keeps_the_volume():
    # docs/model-notes.md note 17: rounds of the event rule on the lagged fields of one
    # coupled solve; the volume balance is exact every step, trapping and percolation are
    # found as with the event rule, and it needs fewer solves for the same run.
    _, s_event, ser_event = run(Nx=24, Ny=24, seed=4, fill_tol=2.0)
    sim, s_front, ser_front = run(Nx=24, Ny=24, seed=4, fill_tol=2.0, step_rule="front",
                                  front_eps=0.01)
    assert s_front["percolated"] and s_front["steps"] < s_event["steps"]
    assert np.max(ser_front["volume_error"]) < 1e-12
    np.testing.assert_allclose(ser_front["volume"], Q * ser_front["t"], rtol=1e-14)
    assert np.max(np.diff(ser_front["n_invaded"])) > np.max(np.diff(ser_event["n_invaded"]))
    assert s_front["S_p"] == pytest.approx(s_event["S_p"], abs=0.03)
    assert s_front["P_avg"] == pytest.approx(s_event["P_avg"], rel=0.02)
    # trapped pores are the enclosed ones, found again here from the final state
    from pnm_petsc.solver.trapping import escaping

    st = sim.state
    non_inv = ~st.invaded
    enclosed = non_inv & ~escaping(sim.lat, non_inv | st.trapped)
    np.testing.assert_array_equal(st.trapped, enclosed & non_inv)


def test_a_front_step_ends_once_the_lagged_fields_are_off_by_front_eps():
    # A tolerance far below what one pore's local update leaves is the event rule's steps;
    # a loose one fills much more a step.
    _, s_event, _ = run(Nx=16, Ny=16, seed=1, fill_tol=2.0)
    _, s_tight, _ = run(Nx=16, Ny=16, seed=1, fill_tol=2.0, step_rule="front",
                        front_eps=1e-12)
    _, s_loose, _ = run(Nx=16, Ny=16, seed=1, fill_tol=2.0, step_rule="front",
                        front_eps=0.05)
    assert s_tight["steps"] == s_event["steps"]
    assert s_tight["S_p"] == pytest.approx(s_event["S_p"], rel=1e-8)  # (the next solve
    # starts from the set of the lagged drives: the same fixed point, other round-off)
    assert s_loose["steps"] < 0.5 * s_event["steps"]
