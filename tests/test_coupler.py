"""The coupling loop (MODEL.md section 7) and its accelerations and fall-backs: Anderson
mixing, relaxation, the coupled Newton and the snap past a path's end, on small networks."""

import re
import warnings

import numpy as np
import pytest
from helpers import run_sim as run
from mpi4py import MPI
from petsc4py import PETSc

from pnm_petsc.model.config import Config
from pnm_petsc.model.errors import ConvergenceError, PhysicsError
from pnm_petsc.solver.anderson import Anderson
from pnm_petsc.solver.coupled_newton import CoupledNewton
from pnm_petsc.solver.options import OptionsScope
from pnm_petsc.solver.relaxation import Relaxation
from pnm_petsc.solver.simulation import Simulation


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
    # Without the solid the radii stay the network's: the disorder drawn again (not the
    # arrays the run started from), and the throats the last pressure solve used.
    from helpers import throat_radius

    from pnm_petsc.solver.lattice import initial_radii

    sim, _, _ = run(mechanics=False, Nx=8, Ny=8)
    cfg = sim.cfg
    drawn = initial_radii(sim.lat, cfg.seed, cfg.lam, cfg.rbar)
    np.testing.assert_array_equal(sim.radii.r, drawn)
    used = sim.pressure.problem.r
    for i, j, d in np.ndindex(cfg.Nx, cfg.Ny, 4):
        assert used[d, i, j] == throat_radius(drawn, i, j, d)


def test_volume_balance_every_step(coupled):
    _, _, ser = coupled
    assert np.max(ser["volume_error"]) < 1e-12
    np.testing.assert_allclose(ser["volume"], 1e-6 * ser["t"], rtol=1e-14)
    # One pore fills per step (fill_batch = 1) before percolation.
    assert np.all(np.diff(ser["n_invaded"]) <= 1)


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
    np.testing.assert_array_equal(s_newton.state.kind, s_loop.state.kind)
    np.testing.assert_allclose(ser_newton["P_inj"], ser_loop["P_inj"], rtol=1e-6)
    np.testing.assert_allclose(ser_newton["u_max"], ser_loop["u_max"], rtol=1e-5)
    assert np.max(np.abs(s_newton.radii.r - s_loop.radii.r)) <= 1e-5 * s_loop.cfg.rbar


class _DirectFails(CoupledNewton):
    """A coupled Newton whose two direct attempts of each solve fail (made to)."""

    def __init__(self, *args):
        super().__init__(*args)
        self.lams, self._failing = [], 0

    def solve(self, *args, **kw):
        self._failing = 2  # both direct attempts
        return super().solve(*args, **kw)

    def newton(self, lam, max_it=None):
        if self._failing:
            self._failing -= 1
            raise ConvergenceError("coupled Newton (couple_ SNES)", -5, 0, "made to fail")
        self.lams.append(lam)
        return super().newton(lam, max_it)


def test_continuation_lands_where_the_loop_does():
    # Every step to the coupled Newton (couple_max_it = 1), and its direct attempt made to
    # fail: each step goes on by continuation from the step's start (model note 13), from
    # the force the solid balanced there to the step's, and must find the state the
    # converged staggered loop finds.
    s_loop, sum_loop, ser_loop = run(Nx=8, Ny=8)
    s_c = Simulation(Config.from_dict(dict(Nx=8, Ny=8, lam=0.3, seed=2, fill_tol=0.0,
                                           couple_max_it=1)), PETSc.COMM_WORLD)
    cn = s_c.coupler.newton = _DirectFails(s_c.pressure, s_c.solid, s_c.radii)
    sum_c = s_c.run()
    ser_c = {k: np.asarray(v) for k, v in s_c.record.series.items()}
    assert sum_c["couple_newton"] == sum_c["steps"] == sum_loop["steps"]
    assert cn.continued == sum_c["steps"]
    assert 0.0 < min(cn.lams) < 1.0 and cn.lams.count(1.0) >= sum_c["steps"]
    np.testing.assert_array_equal(s_c.state.kind, s_loop.state.kind)
    np.testing.assert_allclose(ser_c["P_inj"], ser_loop["P_inj"], rtol=1e-6)
    np.testing.assert_allclose(ser_c["u_max"], ser_loop["u_max"], rtol=1e-5)
    assert np.max(np.abs(s_c.radii.r - s_loop.radii.r)) <= 1e-5 * s_loop.cfg.rbar


def test_a_stop_says_where_the_equilibrium_path_ends():
    # E* = 12 kPa, another disorder: at step 7 neither the loop nor a direct Newton
    # converges, and the continuation from the step's start stops short of the step's
    # load. The message says how far it got and which contact was about to
    # open; the state it reached is an equilibrium of that fraction of the load (checked
    # here by recomputing its residual). The relaxation past that end, which finds this
    # step's equilibrium in 28 pseudo-time steps (model note 15), is cut at 5 here, so
    # that the stop and its message are what is tested.
    with OptionsScope({"couple_relax_max_it": 5}):
        sim = Simulation(Config.from_dict(dict(Nx=16, Ny=16, lam=0.3, seed=7, E_star=12e3,
                                               couple_anderson=10)), PETSc.COMM_WORLD)
        with pytest.raises(PhysicsError, match=r"equilibria connected to the step's start "
                           r"end at 0\.\d+ of the way.*the contact that opens first along "
                           r"the path.*does not settle either"):
            sim.run()
    cn = sim.coupler.newton
    lam, rates, where, (changed, solves, dlam), relaxed = cn.reached
    assert 0.0 < lam < 1.0 and cn.continued >= 1 and len(rates) >= 1
    # nor does the solid settle when let go at the step's load (model note 15): the
    # relaxation ran its course without reaching an equilibrium, and the message says so
    steps, f_end, moved = cn.relaxation.log
    assert steps == cn.relaxation.max_it == 5 and f_end > 1e3 * cn.ATOL and moved > 0.1
    assert f"{steps} pseudo-time steps" in relaxed
    assert sim.record.couple_snapped == 0
    # the last attempt: an increment below 2e-3 of the way, no meniscus switch within it
    assert 0.0 < dlam < 2e-3 and solves >= 1 and changed == 0
    h = float(re.search(r"contacts at h = ([0-9.e+-]+)", where).group(1))
    assert 0.0 < h < 0.01  # closed, and nearly open (in h0)
    F = cn.residual(cn.X, lam)
    assert F.norm(PETSc.NormType.INFINITY) < 1e-8 * sim.solid.problem.F0


class _Recorded(Relaxation):
    """The relaxation, with what each one reached: (lam of the branch's end, its log, |F|
    recomputed at the state it left)."""

    def __init__(self, newton):
        super().__init__(newton)
        self.seen = []

    def relax(self, start):
        its = super().relax(start)
        cn = self.newton
        self.seen.append((cn.reached[0], self.log, cn.true_norm() / cn.problem.F0))
        return its


def test_past_the_end_of_its_path_the_solid_snaps_to_an_equilibrium():
    # E* = 15 kPa, seed 3: at one step the path of equilibria from the last step ends
    # short of the step's load, and the solid, let go at that load, relaxes to an
    # equilibrium several h0 away (a snap, model note 15). That state balances the
    # pressure solved on its own radii (recomputed here), and the run goes on to
    # percolation with the volume balance intact.
    sim = Simulation(Config.from_dict(dict(Nx=16, Ny=16, lam=0.3, seed=3, E_star=15e3,
                                           couple_anderson=10)), PETSc.COMM_WORLD)
    cn = sim.coupler.newton = CoupledNewton(sim.pressure, sim.solid, sim.radii)
    recorded = cn.relaxation = _Recorded(cn)
    summary = sim.run()
    assert summary["percolated"] and summary["couple_snapped"] == len(recorded.seen) == 1
    lam, (steps, f_end, moved), f_again = recorded.seen[0]
    assert 0.0 < lam < 1.0  # the continuation stopped short of the load
    assert steps < Relaxation.RELAX_STEPS and moved > 1.0  # a jump of several h0
    assert f_end <= CoupledNewton.ATOL and f_again <= CoupledNewton.ATOL
    assert summary["volume_error_max"] < 1e-12


def test_snes_options_prefix_and_failure_is_loud():
    with OptionsScope({"mech_snes_max_it": 1, "mech_snes_rtol": 1e-14}):
        with pytest.raises(ConvergenceError, match="mechanics SNES.*reason -?\\d+"):
            run(Nx=8, Ny=8, couple_newton=False)  # (with it, the coupled Newton takes over)
        # A solid that cannot balance the loop's pressure hands the step to the coupled
        # Newton (its own SNES, prefix couple_), which finds the loop's equilibrium.
        sim, summary, ser = run(Nx=8, Ny=8)
    ref, ref_summary, ref_ser = run(Nx=8, Ny=8)
    # (a step whose solid the energy line search still balances in its 3 x 1 iterations
    # stays with the loop)
    assert summary["steps"] == ref_summary["steps"]
    assert summary["steps"] - 2 <= summary["couple_newton"] <= summary["steps"]
    np.testing.assert_array_equal(sim.state.kind, ref.state.kind)
    np.testing.assert_allclose(ser["P_inj"], ref_ser["P_inj"], rtol=1e-6)


def test_anderson_solves_a_slow_linear_fixed_point_in_few_iterations():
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


def test_anderson_restarts_where_contacts_switch():
    # E* = 10 kPa: contacts open and close within some steps' loops; the history restarts
    # there (only with reset_on_switch), and the states reached agree to the tolerance.
    # (The 80 x 80 step it was made for is in docs/model-notes.md, note 10.)
    resets, out = {}, {}
    for flag in (False, True):
        cfg = Config.from_dict(dict(Nx=16, Ny=16, lam=0.3, seed=3, fill_tol=0.0,
                                    E_star=10e3, couple_anderson=10, max_steps=40))
        sim = Simulation(cfg, PETSc.COMM_WORLD)
        sim.coupler.reset_on_switch = flag
        sim.run()
        out[flag] = (sim, {k: np.asarray(v) for k, v in sim.record.series.items()})
        resets[flag] = sim.coupler.switch_resets
    assert resets[True] > 0 == resets[False]
    (s0, ser0), (s1, ser1) = out[False], out[True]
    assert ser1["n_open"].max() > 0
    np.testing.assert_array_equal(s0.state.kind, s1.state.kind)
    np.testing.assert_allclose(ser1["P_inj"], ser0["P_inj"], rtol=1e-5)
    assert np.max(np.abs(s0.radii.r - s1.radii.r)) <= 2e-5 * s0.cfg.rbar


@pytest.fixture(scope="module")
def soft_plain_and_anderson():
    # E* = 10 kPa on 16 x 16: the literal loop (MODEL.md section 7, not relaxed) takes up to
    # ~90 iterations a step.
    # (couple_anderson = 0 given: below 100 kPa mixing is the default since issue #29)
    return (run(E_star=10e3, seed=3, couple_relax=False, couple_anderson=0),
            run(E_star=10e3, seed=3, couple_anderson=10, couple_relax=False))


def test_relaxed_loop_reaches_the_literal_loops_fixed_point_sooner(soft_plain_and_anderson):
    # The default relaxes a loop that still changes the radii by > 0.1 rbar after 10
    # iterations (model note 13): same fixed point, fewer iterations; a stiff solid is never
    # relaxed.
    sp, sum_p, ser_p = soft_plain_and_anderson[0]
    sr, sum_r, ser_r = run(E_star=10e3, seed=3, couple_anderson=0)
    assert sum_r["couple_relaxed"] > 0 == sum_p["couple_relaxed"]
    assert sum_r["steps"] == sum_p["steps"]
    np.testing.assert_array_equal(sr.state.kind, sp.state.kind)
    assert np.max(np.abs(sr.radii.r - sp.radii.r)) <= 2e-6 * sp.cfg.rbar
    np.testing.assert_allclose(ser_r["P_inj"], ser_p["P_inj"], rtol=1e-5)
    assert ser_r["coupling_its"].max() < 0.5 * ser_p["coupling_its"].max()
    assert ser_r["coupling_its"].sum() < ser_p["coupling_its"].sum()
    assert sum_r["couple_maxed"] == 0


def test_a_stiff_solid_is_never_relaxed(coupled):
    assert coupled[1]["couple_relaxed"] == 0


def test_anderson_reaches_the_plain_loops_fixed_point(soft_plain_and_anderson):
    (sp, sum_p, ser_p), (sa, sum_a, ser_a) = soft_plain_and_anderson
    assert sum_p["steps"] == sum_a["steps"]
    np.testing.assert_array_equal(sp.state.kind, sa.state.kind)  # the same pores, in the same steps
    # Both stop on the same test, |dr| < couple_rtol rbar (1e-6): states within it.
    assert np.max(np.abs(sp.radii.r - sa.radii.r)) <= 2e-6 * sp.cfg.rbar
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


def test_anderson_falls_back_to_the_last_equilibrium():
    # E* = 15 kPa, the loop not relaxed: one mixed iterate gives pressures the solid cannot
    # balance (Newton stalls); the loop restores the last equilibrium and goes on. Later a
    # particle between two open contacts makes the loop cycle, which stops the run
    # (model note 12). That iterate comes from a history kept across a contact switch,
    # which the loop now forgets (test_anderson_restarts_where_contacts_switch): kept
    # here, to reach the fall-back.
    sim = _soft_15kpa(couple_relax=False, couple_newton=False)
    sim.coupler.reset_on_switch = False
    # The diagnosis names the node and why (it crosses an open gap, or the loop oscillates).
    with pytest.raises(PhysicsError, match="coupling loop cannot converge: .* node "
                                           r"\(11, 8\).* (open gap|oscillates)"):
        sim.run()
    assert sim.coupler.unmixed > 0  # counted over the coupler's life, the failed step too
    assert sim.step > 50 and max(sim.record.series["volume_error"]) < 1e-12


def test_relaxing_the_loop_does_not_get_past_the_soft_solid_stop():
    # The same run relaxed (model note 13) without the coupled Newton: it stops near the
    # same step and node, and says it was relaxed as far as it goes.
    sim = _soft_15kpa(couple_newton=False)
    with pytest.raises(PhysicsError, match=r"coupling loop cannot converge \(relaxed down to "
                                           r"0.0625\): .* node \(1[01], 8\).* "
                                           r"(open gap|oscillates)"):
        while not sim.done():
            at_start = sim.record.counts()
            sim.advance()
    # The failed step was relaxed and hit couple_max_it, but it is no step: the run file
    # written now counts only the steps done, which a restart from it does not redo.
    assert sim.record.counts() == at_start
    assert sim.record.couple_relaxed >= 1
    assert sim.step > 50 and max(sim.record.series["volume_error"]) < 1e-12


class _Checked(CoupledNewton):
    """A coupled Newton that checks each solution: the solid's force balance under the
    pressure solved on its own radii (recomputed, independently of the SNES's test), and
    that this pressure keeps the solution's meniscus set."""

    def __init__(self, *args):
        super().__init__(*args)
        self.balance = []

    def solve(self, *args, **kw):
        res, its = super().solve(*args, **kw)
        active = self.pressure.active.copy()
        F = self.residual(self.solid.u)
        self.balance.append((F.norm(PETSc.NormType.INFINITY) / self.problem.F0,
                             bool((self.pressure.active == active).all()), its))
        return res, its


def test_coupled_newton_carries_the_soft_solid_to_percolation():
    # The defaults (relaxation, then the coupled Newton, model note 13) take the same run
    # to percolation with no step at couple_max_it.
    sim = _soft_15kpa()
    cn = sim.coupler.newton = _Checked(sim.pressure, sim.solid, sim.radii)
    summary = sim.run()
    assert summary["percolated"] and summary["couple_maxed"] == 0
    assert summary["couple_newton"] == len(cn.balance) >= 1
    assert all(f < 1e-8 and same and its >= 1 for f, same, its in cn.balance), cn.balance
    assert max(sim.record.series["volume_error"]) < 1e-12


def test_trial_radii_reject_unphysical_displacements(soft_plain_and_anderson):
    sim = soft_plain_and_anderson[1][0]
    u = sim.solid.u.getArray(readonly=True).copy()
    r = sim.solid.problem.try_radii(sim.radii.r0, u)
    np.testing.assert_array_equal(r, sim.solid.radii(sim.radii.r0)[0])
    far = u + 0.5 * np.arange(u.size) * sim.cfg.a
    assert sim.solid.problem.try_radii(sim.radii.r0, far) is None
    # the solver's own displacement is untouched
    np.testing.assert_array_equal(sim.solid.u.getArray(readonly=True), u)
    sim.solid.u.setArray(u + 0.5 * np.arange(u.size) * sim.cfg.a)
    with pytest.raises(PhysicsError, match="spring"):
        sim.solid.radii(sim.radii.r0)




# ---------------------------------------------------------------- the staggered coupling
def test_the_staggered_coupling_keeps_a_steps_first_solid_solve_where_it_moves_little():
    # couple_lag (docs/model-notes.md note 17): a step whose first solid solve moves the
    # radii by less than couple_lag rbar ends there, the next starting from that solid;
    # one pore a step it lands where the converged loop does, with fewer solves.
    s_loop, sum_loop, ser_loop = run()
    s_lag, sum_lag, ser_lag = run(couple_lag=0.01)
    assert s_lag.coupler.lagged_steps == np.count_nonzero(ser_lag["coupling_its"] == 1) > 0
    assert sum_lag["steps"] == sum_loop["steps"]
    np.testing.assert_array_equal(s_lag.state.kind, s_loop.state.kind)
    np.testing.assert_allclose(ser_lag["P_inj"], ser_loop["P_inj"], rtol=1e-2)
    assert sum_lag["P_avg"] == pytest.approx(sum_loop["P_avg"], rel=1e-3)
    assert ser_lag["snes_its"].sum() < 0.8 * ser_loop["snes_its"].sum()
    # a solid too soft for that tolerance is coupled as before
    s_soft, _, ser_soft = run(E_star=15e3, couple_lag=1e-4, max_steps=20, couple_anderson=10)
    assert s_soft.coupler.lagged_steps == 0 and ser_soft["coupling_its"].min() > 1
