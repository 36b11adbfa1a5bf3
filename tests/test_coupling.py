"""Coupling and time stepping: sections 7-9 of MODEL.md on small networks."""

import re
import warnings

import numpy as np
import pytest
from petsc4py import PETSc

from pnm_petsc.model.config import Config
from pnm_petsc.solver.simulation import Simulation


def run(**kw):
    # One pore a step (fill_tol = 0), MODEL.md section 8 literally, unless a test asks.
    base = dict(Nx=16, Ny=16, lam=0.3, seed=2, fill_tol=0.0)
    base.update(kw)
    sim = Simulation(Config.from_dict(base), PETSc.COMM_WORLD)
    summary = sim.run()
    return sim, summary, {k: np.asarray(v) for k, v in sim.record.series.items()}


@pytest.fixture(scope="module")
def coupled():
    return run()


def test_coupling_lowers_the_injection_pressure(coupled):
    sim, summary, ser = coupled
    _, usummary, user = run(mechanics=False)
    # Throats near the inlet widen under the pore pressure: lower entry and viscous losses.
    assert summary["P_avg"] < usummary["P_avg"]
    assert summary["P_p"] < usummary["P_p"]
    assert summary["u_max"] > 0 and usummary["u_max"] == 0
    assert np.all(ser["coupling_its"] >= 2)
    assert np.all(user["coupling_its"] == 1)


def test_uncoupled_radii_stay_initial():
    sim, _, _ = run(mechanics=False, Nx=8, Ny=8)
    np.testing.assert_array_equal(sim.r, sim.r0)


def test_volume_balance_every_step(coupled):
    _, _, ser = coupled
    assert np.max(ser["volume_error"]) < 1e-12
    np.testing.assert_allclose(ser["volume"], 1e-6 * ser["t"], rtol=1e-14)
    # One pore fills per step (fill_batch = 1) before percolation.
    assert np.all(np.diff(ser["n_invaded"]) <= 1)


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
    assert sim.V_out > 0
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


def test_haines_jumps_at_low_rate():
    sim, summary, ser = run(q=1e-10, Nx=16, Ny=16)
    assert summary["n_haines"] > 3
    P = ser["P_inj"]
    for step, _t, before, after, drop in sim.record.haines:
        assert P[step - 1] == before and P[step] == after
        assert drop > 0.05
    drops = 1 - P[1:] / P[:-1]
    assert summary["n_haines"] == np.count_nonzero(drops > 0.05)


def test_couple_max_it_warns_and_is_recorded():
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        _, summary, _ = run(Nx=8, Ny=8, couple_max_it=1, couple_newton=False)
    assert summary["couple_maxed"] > 0
    assert any("couple_max_it" in str(w.message) for w in caught)


def test_coupled_newton_reaches_the_loops_equilibrium():
    # couple_max_it = 1 hands every step to the coupled Newton (model note 13): it must
    # find the state the converged staggered loop finds (the same pores in the same steps).
    s_loop, sum_loop, ser_loop = run(Nx=8, Ny=8)
    s_newton, sum_newton, ser_newton = run(Nx=8, Ny=8, couple_max_it=1)
    assert sum_newton["couple_newton"] == sum_newton["steps"] == sum_loop["steps"]
    assert sum_newton["couple_maxed"] == 0 == sum_loop["couple_newton"]
    np.testing.assert_array_equal(s_newton.kind, s_loop.kind)
    np.testing.assert_allclose(ser_newton["P_inj"], ser_loop["P_inj"], rtol=1e-6)
    np.testing.assert_allclose(ser_newton["u_max"], ser_loop["u_max"], rtol=1e-5)
    assert np.max(np.abs(s_newton.r - s_loop.r)) <= 1e-5 * s_loop.cfg.rbar


def test_continuation_lands_where_the_loop_does(monkeypatch):
    # Every step to the coupled Newton (couple_max_it = 1), and its direct attempt made to
    # fail: each step goes on by continuation from the step's start (model note 13), from
    # the force the solid balanced there to the step's, and must find the state the
    # converged staggered loop finds.
    from pnm_petsc.model.errors import ConvergenceError
    from pnm_petsc.solver.coupling import CoupledNewton

    s_loop, sum_loop, ser_loop = run(Nx=8, Ny=8)
    orig_solve, orig_newton = CoupledNewton.solve, CoupledNewton._newton
    lams = []

    def solve(self, u_start, f_start, u_loop=None):
        self._failing = 2  # both direct attempts
        return orig_solve(self, u_start, f_start, u_loop)

    def newton(self, lam, max_it=None):
        if self._failing:
            self._failing -= 1
            raise ConvergenceError("coupled Newton (couple_ SNES)", -5, 0, "made to fail")
        lams.append(lam)
        return orig_newton(self, lam, max_it)

    monkeypatch.setattr(CoupledNewton, "solve", solve)
    monkeypatch.setattr(CoupledNewton, "_newton", newton)
    s_c, sum_c, ser_c = run(Nx=8, Ny=8, couple_max_it=1)
    assert sum_c["couple_newton"] == sum_c["steps"] == sum_loop["steps"]
    assert s_c._coupled.continued == sum_c["steps"]
    assert 0.0 < min(lams) < 1.0 and lams.count(1.0) >= sum_c["steps"]
    np.testing.assert_array_equal(s_c.kind, s_loop.kind)
    np.testing.assert_allclose(ser_c["P_inj"], ser_loop["P_inj"], rtol=1e-6)
    np.testing.assert_allclose(ser_c["u_max"], ser_loop["u_max"], rtol=1e-5)
    assert np.max(np.abs(s_c.r - s_loop.r)) <= 1e-5 * s_loop.cfg.rbar


def test_a_stop_says_where_the_equilibrium_path_ends():
    # E* = 12 kPa, another disorder: at step 7 neither the loop nor a direct Newton
    # converges, and the continuation from the step's start stops short of the step's
    # load. The message says how far it got and which contact was about to
    # open; the state it reached is an equilibrium of that fraction of the load (checked
    # here by recomputing its residual). The relaxation past that end, which finds this
    # step's equilibrium in 28 pseudo-time steps (model note 15), is cut at 5 here, so
    # that the stop and its message are what is tested.
    from pnm_petsc.model.errors import PhysicsError

    opts = PETSc.Options()
    opts.setValue("couple_relax_max_it", 5)
    try:
        sim = Simulation(Config.from_dict(dict(Nx=16, Ny=16, lam=0.3, seed=7, E_star=12e3,
                                               couple_anderson=10)), PETSc.COMM_WORLD)
        with pytest.raises(PhysicsError, match=r"equilibria connected to the step's start "
                           r"end at 0\.\d+ of the way.*the contact that opens first along "
                           r"the path.*does not settle either"):
            sim.run()
    finally:
        opts.delValue("couple_relax_max_it")
    cn = sim._coupled
    lam, rates, where, (changed, solves, dlam), relaxed = cn.reached
    assert 0.0 < lam < 1.0 and cn.continued >= 1 and len(rates) >= 1
    # nor does the solid settle when let go at the step's load (model note 15): the
    # relaxation ran its course without reaching an equilibrium, and the message says so
    steps, f_end, moved = cn.relax_log
    assert steps == cn.relax_max_it == 5 and f_end > 1e3 * cn.ATOL and moved > 0.1
    assert f"{steps} pseudo-time steps" in relaxed
    assert sim.record.couple_snapped == 0
    # the last attempt: an increment below 2e-3 of the way, no meniscus switch within it
    assert 0.0 < dlam < 2e-3 and solves >= 1 and changed == 0
    h = float(re.search(r"contacts at h = ([0-9.e+-]+)", where).group(1))
    assert 0.0 < h < 0.01  # closed, and nearly open (in h0)
    cn.lam = lam
    try:
        cn._residual(None, cn.X, cn.F)
    finally:
        cn.lam = 1.0
    assert cn.F.norm(PETSc.NormType.INFINITY) < 1e-8 * sim.mech.F0


def test_past_the_end_of_its_path_the_solid_snaps_to_an_equilibrium(monkeypatch):
    # E* = 15 kPa, seed 3: at one step the path of equilibria from the last step ends
    # short of the step's load, and the solid, let go at that load, relaxes to an
    # equilibrium several h0 away (a snap, model note 15). That state balances the
    # pressure solved on its own radii (recomputed here), and the run goes on to
    # percolation with the volume balance intact.
    from pnm_petsc.solver.coupling import CoupledNewton

    seen, relax = [], CoupledNewton._relax

    def recorded(self, start):
        its = relax(self, start)
        seen.append((self.reached[0], self.relax_log, self._true_norm() / self.sim.mech.F0))
        return its

    monkeypatch.setattr(CoupledNewton, "_relax", recorded)
    sim = Simulation(Config.from_dict(dict(Nx=16, Ny=16, lam=0.3, seed=3, E_star=15e3,
                                           couple_anderson=10)), PETSc.COMM_WORLD)
    summary = sim.run()
    assert summary["percolated"] and summary["couple_snapped"] == len(seen) == 1
    lam, (steps, f_end, moved), f_again = seen[0]
    assert 0.0 < lam < 1.0  # the continuation stopped short of the load
    assert steps < CoupledNewton.RELAX_STEPS and moved > 1.0  # a jump of several h0
    assert f_end <= CoupledNewton.ATOL and f_again <= CoupledNewton.ATOL
    assert summary["volume_error_max"] < 1e-12


def test_the_stop_message_says_what_the_evidence_shows():
    # A meniscus switch within the last increment, growing rates (a fold), or neither.
    end = Simulation._branch_end
    switch = end(0.5, [0.1, 0.1], "", (2, 7, 0.001))
    assert "changed in 2 of its 7 pressure solves" in switch and "kink" in switch
    fold = end(0.5, [0.1, 0.3], "", (0, 7, 0.001))
    assert "folds there" in fold and "grew" in fold and "switch" not in fold
    either = end(0.5, [0.1, 0.1], "", (0, 7, 0.001))
    assert "folds there" in either and "switch of contacts or menisci" in either
    assert "settle" not in either
    relaxed = end(0.5, [0.1, 0.1], "", (0, 7, 0.001), "500 pseudo-time steps ...")
    assert relaxed.startswith(either) and relaxed.endswith(
        "the solid does not settle either (overdamped relaxation: 500 pseudo-time steps ...)")


def test_snes_options_prefix_and_failure_is_loud():
    opts = PETSc.Options()
    opts.setValue("mech_snes_max_it", 1)
    opts.setValue("mech_snes_rtol", 1e-14)
    try:
        from pnm_petsc.model.errors import ConvergenceError

        with pytest.raises(ConvergenceError, match="mechanics SNES.*reason -?\\d+"):
            run(Nx=8, Ny=8, couple_newton=False)  # (with it, the coupled Newton takes over)
        # A solid that cannot balance the loop's pressure hands the step to the coupled
        # Newton (its own SNES, prefix couple_), which finds the loop's equilibrium.
        sim, summary, ser = run(Nx=8, Ny=8)
    finally:
        opts.delValue("mech_snes_max_it")
        opts.delValue("mech_snes_rtol")
    ref, ref_summary, ref_ser = run(Nx=8, Ny=8)
    # (a step whose solid the energy line search still balances in its 3 x 1 iterations
    # stays with the loop)
    assert summary["steps"] == ref_summary["steps"]
    assert summary["steps"] - 2 <= summary["couple_newton"] <= summary["steps"]
    np.testing.assert_array_equal(sim.kind, ref.kind)
    np.testing.assert_allclose(ser["P_inj"], ref_ser["P_inj"], rtol=1e-6)


def test_past_percolation_the_outlet_can_take_the_whole_flow():
    # Slow enough that, once percolated, every meniscus holds: steps with no filling pore.
    sim, summary, ser = run(q=1e-7, stop="pv:0.8", Nx=12, Ny=10)
    assert summary["percolated"] and ser["PV"][-1] == pytest.approx(0.8, rel=1e-9)
    after = ser["PV"] > summary["PV_p"]
    assert np.any(np.diff(ser["n_invaded"])[after[1:]] == 0)
    assert np.max(ser["volume_error"]) < 1e-12


# ---------------------------------------------------------------- Anderson acceleration
def test_anderson_solves_a_slow_linear_fixed_point_in_few_iterations():
    from mpi4py import MPI

    from pnm_petsc.solver.coupling import Anderson

    # x -> M x + b with rates up to 0.99: the plain iteration needs ~2000 iterations for
    # 1e-9; Anderson (depth 10) takes ~30 (12 distinct rates, a window of 10).
    rng = np.random.default_rng(0)
    rates = np.repeat(np.linspace(0.5, 0.99, 12), 5)
    b = rng.standard_normal(rates.size)
    fixed = b / (1.0 - rates)
    mix = Anderson(10, MPI.COMM_SELF)
    x, its = np.zeros_like(b), 0
    while its < 200:
        its += 1
        g = rates * x + b
        if np.max(np.abs(g - x)) < 1e-9 * np.max(np.abs(fixed)):
            break
        x = mix.step(x, g)
    assert its <= 40  # against ~2000 for the plain iteration
    # residual 1e-9 with rates up to 0.99: the error is at most 100 times that
    assert np.max(np.abs(x - fixed)) <= 1e-7 * np.max(np.abs(fixed))
    with pytest.raises(ValueError, match="depth"):
        Anderson(0, MPI.COMM_SELF)


def test_anderson_history_across_a_jump_offsets_the_iterates():
    from mpi4py import MPI

    from pnm_petsc.solver.coupling import Anderson

    # Why the loop forgets its history where a contact opens or closes (README model note
    # 10): the solid jumps to another equilibrium for one iteration (here: a unit jump of
    # one component at iteration 12) and back. Kept in the history, that difference
    # offsets every later mixed iterate by a fraction of the jump, and the residual
    # stalls for as long as it stays in the window; forgotten, the residual keeps falling.
    rng = np.random.default_rng(1)
    rates = np.linspace(0.3, 0.9, 40)
    c = rng.standard_normal(rates.size)
    jump = np.zeros(rates.size)
    jump[3] = 1.0
    stalled = {}
    for reset in (False, True):
        mix, x, res = Anderson(10, MPI.COMM_SELF), np.zeros_like(c), []
        for k in range(1, 25):
            g = c + rates * (x - c) + (jump if k == 12 else 0.0)
            res.append(np.max(np.abs(g - x)))
            if reset and k in (12, 13):  # the switch and the switch back
                mix.reset()
            x = mix.step(x, g)
        stalled[reset] = res[22] / res[18]  # iterations 19 to 23
    assert stalled[False] > 0.9  # stuck at ~1e-5 of the jump
    assert stalled[True] < 0.5


def test_anderson_restarts_where_contacts_switch(monkeypatch):
    # E* = 10 kPa: contacts open and close within some steps' loops; the history restarts
    # there (only with ANDERSON_RESET_ON_SWITCH), and the states reached agree to the
    # tolerance. (The 80 x 80 step it was made for is in README model note 10.)
    from pnm_petsc.solver import coupling, simulation

    resets, out = {}, {}
    original = coupling.Anderson.reset
    for flag in (False, True):
        monkeypatch.setattr(simulation, "ANDERSON_RESET_ON_SWITCH", flag)
        calls = []
        monkeypatch.setattr(coupling.Anderson, "reset",
                            lambda self, _o=original, _c=calls: (_c.append(1), _o(self)))
        out[flag] = run(E_star=10e3, seed=3, couple_anderson=10, max_steps=40)
        resets[flag] = len(calls)
    assert resets[True] > resets[False]
    (s0, _, ser0), (s1, _, ser1) = out[False], out[True]
    assert ser1["n_open"].max() > 0
    np.testing.assert_array_equal(s0.kind, s1.kind)
    np.testing.assert_allclose(ser1["P_inj"], ser0["P_inj"], rtol=1e-5)
    assert np.max(np.abs(s0.r - s1.r)) <= 2e-5 * s0.cfg.rbar


@pytest.fixture(scope="module")
def soft_plain_and_anderson():
    # E* = 10 kPa on 16 x 16: the literal loop (MODEL.md section 7, not relaxed) takes up to
    # ~90 iterations a step.
    return (run(E_star=10e3, seed=3, couple_relax=False),
            run(E_star=10e3, seed=3, couple_anderson=10, couple_relax=False))


def test_relaxed_loop_reaches_the_literal_loops_fixed_point_sooner(soft_plain_and_anderson):
    # The default relaxes a loop that still changes the radii by > 0.1 rbar after 10
    # iterations (model note 13): same fixed point, fewer iterations; a stiff solid is never
    # relaxed.
    sp, sum_p, ser_p = soft_plain_and_anderson[0]
    sr, sum_r, ser_r = run(E_star=10e3, seed=3)
    assert sum_r["couple_relaxed"] > 0 == sum_p["couple_relaxed"]
    assert sum_r["steps"] == sum_p["steps"]
    np.testing.assert_array_equal(sr.kind, sp.kind)
    assert np.max(np.abs(sr.r - sp.r)) <= 2e-6 * sp.cfg.rbar
    np.testing.assert_allclose(ser_r["P_inj"], ser_p["P_inj"], rtol=1e-5)
    assert ser_r["coupling_its"].max() < 0.5 * ser_p["coupling_its"].max()
    assert ser_r["coupling_its"].sum() < ser_p["coupling_its"].sum()
    assert sum_r["couple_maxed"] == 0


def test_a_stiff_solid_is_never_relaxed(coupled):
    assert coupled[1]["couple_relaxed"] == 0


def test_anderson_reaches_the_plain_loops_fixed_point(soft_plain_and_anderson):
    (sp, sum_p, ser_p), (sa, sum_a, ser_a) = soft_plain_and_anderson
    assert sum_p["steps"] == sum_a["steps"]
    np.testing.assert_array_equal(sp.kind, sa.kind)  # the same pores, in the same steps
    # Both stop on the same test, |dr| < couple_rtol rbar (1e-6): states within it.
    assert np.max(np.abs(sp.r - sa.r)) <= 2e-6 * sp.cfg.rbar
    np.testing.assert_allclose(ser_a["P_inj"], ser_p["P_inj"], rtol=1e-5)
    np.testing.assert_allclose(ser_a["u_max"], ser_p["u_max"], rtol=1e-5)
    assert sum_a["couple_maxed"] == sum_p["couple_maxed"] == 0


def test_anderson_needs_fewer_coupling_iterations(soft_plain_and_anderson):
    (_, _, ser_p), (_, _, ser_a) = soft_plain_and_anderson
    assert ser_p["coupling_its"].max() > 50
    assert ser_a["coupling_its"].sum() < 0.75 * ser_p["coupling_its"].sum()
    assert ser_a["coupling_its"].max() < 0.6 * ser_p["coupling_its"].max()


def _soft_15kpa(**kw):
    return Simulation(Config.from_dict(dict(Nx=16, Ny=16, lam=0.3, seed=3, fill_tol=0.0,
                                            E_star=15e3, couple_anderson=10, **kw)),
                      PETSc.COMM_WORLD)


def test_anderson_falls_back_to_the_last_equilibrium(monkeypatch):
    # E* = 15 kPa, the loop not relaxed: one mixed iterate gives pressures the solid cannot
    # balance (Newton stalls); the loop restores the last equilibrium and goes on. Later a
    # particle between two open contacts makes the loop cycle, which stops the run (README
    # model note 12). That iterate comes from a history kept across a contact switch, which
    # the loop now forgets (test_anderson_restarts_where_contacts_switch): kept here, to
    # reach the fall-back.
    from pnm_petsc.model.errors import PhysicsError
    from pnm_petsc.solver import simulation

    monkeypatch.setattr(simulation, "ANDERSON_RESET_ON_SWITCH", False)
    sim = _soft_15kpa(couple_relax=False, couple_newton=False)
    unmixed, unmix = [], sim._unmix
    # counted here: the step that stops the run is no step, so its counts are not kept
    monkeypatch.setattr(sim, "_unmix", lambda *a: unmixed.append(sim.step) or unmix(*a))
    # The diagnosis names the node and why (it crosses an open gap, or the loop oscillates).
    with pytest.raises(PhysicsError, match="coupling loop cannot converge: .* node "
                                           r"\(11, 8\).* (open gap|oscillates)"):
        sim.run()
    assert unmixed
    assert sim.step > 50 and max(sim.record.series["volume_error"]) < 1e-12


def test_relaxing_the_loop_does_not_get_past_the_soft_solid_stop():
    # The same run relaxed (model note 13) without the coupled Newton: it stops near the
    # same step and node, and says it was relaxed as far as it goes.
    from pnm_petsc.model.errors import PhysicsError

    sim = _soft_15kpa(couple_newton=False)
    at_start, couple = {}, sim.couple

    def counted_couple():
        at_start.update(sim.record.counts())
        return couple()

    sim.couple = counted_couple
    with pytest.raises(PhysicsError, match=r"coupling loop cannot converge \(relaxed down to "
                                           r"0.0625\): .* node \(1[01], 8\).* "
                                           r"(open gap|oscillates)"):
        sim.run()
    # The failed step was relaxed and hit couple_max_it, but it is no step: the run file
    # written now counts only the steps done, which a restart from it does not redo.
    assert sim.record.counts() == at_start
    assert sim.record.couple_relaxed >= 1
    assert sim.step > 50 and max(sim.record.series["volume_error"]) < 1e-12


def test_coupled_newton_carries_the_soft_solid_to_percolation():
    # The defaults (relaxation, then the coupled Newton, model note 13) take the same run
    # to percolation with no step at couple_max_it; each Newton solve ends where the solid
    # balances the pressure solved on its own radii (recomputed here, independently of
    # the SNES's test), with the meniscus set of that pressure.
    sim = _soft_15kpa()
    newton, balance = sim.__class__, []

    def solve_and_check(orig):
        def wrapped(*args):
            res, its = orig(*args)
            cn, mech = sim._coupled, sim.mech
            active = sim.pressure.active.copy()
            cn._residual(None, mech.u, cn.F)
            balance.append((cn.F.norm(PETSc.NormType.INFINITY) / mech.F0,
                            bool((sim.pressure.active == active).all()), its))
            return res, its
        return wrapped

    orig_couple = newton.couple

    def couple(self):
        if self._coupled is not None and not hasattr(self._coupled, "_checked"):
            self._coupled.solve = solve_and_check(self._coupled.solve)
            self._coupled._checked = True
        return orig_couple(self)

    sim.couple = couple.__get__(sim)
    # the Newton object exists only once needed: make it now so the wrapper sees every solve
    from pnm_petsc.solver.coupling import CoupledNewton

    sim._coupled = CoupledNewton(sim)
    summary = sim.run()
    assert summary["percolated"] and summary["couple_maxed"] == 0
    assert summary["couple_newton"] == len(balance) >= 1
    assert all(f < 1e-8 and same and its >= 1 for f, same, its in balance), balance
    assert max(sim.record.series["volume_error"]) < 1e-12


def test_trial_radii_reject_unphysical_displacements(soft_plain_and_anderson):
    from pnm_petsc.model.errors import PhysicsError

    sim = soft_plain_and_anderson[1][0]
    u = sim.mech.u.getArray(readonly=True).copy()
    r = sim.mech.try_radii(sim.r0, u)
    np.testing.assert_array_equal(r, sim.mech.radii(sim.r0)[0])
    assert sim.mech.try_radii(sim.r0, u + 0.5 * np.arange(u.size) * sim.cfg.a) is None
    # the solver's own displacement is untouched
    np.testing.assert_array_equal(sim.mech.u.getArray(readonly=True), u)
    sim.mech.u.setArray(u + 0.5 * np.arange(u.size) * sim.cfg.a)
    with pytest.raises(PhysicsError, match="spring"):
        sim.mech.radii(sim.r0)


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
