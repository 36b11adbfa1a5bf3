"""The per-step shortcuts of issue #6 give the answer of the full computation.

Each shortcut is checked against the path it replaces: in-place CSR values against
``setValuesLocalRCV``, the skipped confirming mechanics solve against the literal MODEL.md test,
the lagged preconditioner against one rebuilt at every assembly, and the one-solve set
iteration against the conservation and rate it must keep.
"""

import warnings

import numpy as np
import pytest
from petsc4py import PETSc

from pnm_petsc.model.config import Config
from pnm_petsc.solver.assembly import StencilMatrix
from pnm_petsc.solver.coupler import predicted_change
from pnm_petsc.solver.lattice import Lattice
from pnm_petsc.solver.options import OptionsScope
from pnm_petsc.solver.simulation import Simulation
from pnm_petsc.solver.state import HELD_INJ


def test_predicted_change_scales_with_the_pressure_change():
    assert predicted_change(2e-6, 1.0, 1e-3) == pytest.approx(2e-9)
    assert predicted_change(2e-6, 1.0, 0.0) == 0.0  # nothing moved: nothing to solve
    assert predicted_change(2e-6, 0.0, 1e-3) == np.inf  # no response to scale


def _pattern_values(lat, rng):
    vals = rng.standard_normal(lat.local_cols.shape)
    return np.where(lat.local_cols >= 0, vals, 0.0)


def test_in_place_csr_equals_setvalues():
    lat = Lattice(10, 8, PETSc.COMM_SELF)
    rows, cols = lat.local_rows[:, None], lat.local_cols
    fast = StencilMatrix(rows, cols, lat.comm, lat.pore_da.createMatrix)
    slow = StencilMatrix(rows, cols, lat.comm, lat.pore_da.createMatrix, in_place=False)
    assert fast.shares_values and not slow.shares_values
    rng = np.random.default_rng(1)
    for _ in range(3):  # rewritten values, not only the first ones, must reach PETSc
        vals = _pattern_values(lat, rng)
        fast.set_values(vals)
        slow.set_values(vals)
        x = fast.mat.createVecRight()
        x.setArray(rng.standard_normal(x.getSize()))
        y1, y2 = fast.mat.createVecLeft(), slow.mat.createVecLeft()
        fast.mat.mult(x, y1)
        slow.mat.mult(x, y2)
        np.testing.assert_allclose(y1.getArray(), y2.getArray(), rtol=0, atol=1e-14)
    lat.destroy()


def _run(**kw):
    base = dict(Nx=16, Ny=16, lam=0.3, seed=3)
    base.update(kw)
    sim = Simulation(Config.from_dict(base), PETSc.COMM_WORLD)
    summary = sim.run()
    ser = {k: np.asarray(v) for k, v in sim.record.series.items()}
    return sim, summary, ser


@pytest.fixture(scope="module")
def literal_and_extrapolated():
    return _run(couple_extrapolate=False), _run()


def test_skipped_mechanics_solves(literal_and_extrapolated):
    (_, _, lit), (_, _, ext) = literal_and_extrapolated
    # The same coupling iterations (pressure solves), fewer Newton solves of the solid.
    np.testing.assert_array_equal(ext["coupling_its"], lit["coupling_its"])
    assert np.all(ext["coupling_its"] >= 2)
    assert ext["snes_its"].sum() < 0.85 * lit["snes_its"].sum()


def test_extrapolated_coupling_stop_stays_within_tolerance(literal_and_extrapolated):
    (sl, sum_l, lit), (se, sum_e, ext) = literal_and_extrapolated
    assert sum_l["steps"] == sum_e["steps"]
    np.testing.assert_array_equal(sl.state.kind, se.state.kind)  # the same pores, in the same steps
    np.testing.assert_array_equal(np.isfinite(sl.state.t_invaded), np.isfinite(se.state.t_invaded))
    # Radii agree to well within the coupling tolerance (couple_rtol = 1e-6 of rbar) ...
    assert np.max(np.abs(sl.radii.r - se.radii.r)) <= 1e-7 * sl.cfg.rbar
    # ... and pressures and times to what such a radius change moves them.
    np.testing.assert_allclose(ext["P_inj"], lit["P_inj"], rtol=1e-6)
    np.testing.assert_allclose(ext["t"], lit["t"], rtol=1e-6)
    assert sum_e["S_p"] == pytest.approx(sum_l["S_p"], rel=1e-9)


def test_lagged_preconditioner_gives_the_rebuilt_answer():
    _, s_lag, lag = _run(Nx=12, Ny=12, max_steps=60)
    with OptionsScope({"pressure_pc_lag_budget": 0}):
        sim, s_new, new = _run(Nx=12, Ny=12, max_steps=60)
    assert not sim.pressure.pc_lag
    np.testing.assert_allclose(lag["P_inj"], new["P_inj"], rtol=1e-8)
    np.testing.assert_allclose(lag["S"], new["S"], rtol=1e-10)
    # The rebuilt one needs fewer CG iterations a solve: lagging really happened.
    assert lag["ksp_its"].sum() > new["ksp_its"].sum()


def test_loose_solves_while_the_set_settles_give_the_same_answer():
    # With an iterative preconditioner (GAMG here) the solves whose meniscus set is still
    # settling stop at 1e-4 (model note 14); the set they settle on is confirmed on a full
    # solve, so the steps, pores and pressures are those of full solves throughout.
    runs = {}
    for loose in (None, 0.0):
        options = {"pressure_pc_type": "gamg"}
        if loose is not None:
            options["pressure_loose_rtol"] = loose
        with OptionsScope(options):
            sim, summary, ser = _run(Nx=24, Ny=24, max_steps=80, fill_tol=0.0)
        runs[loose] = (sim, summary, ser, sim.pressure.loose_rtol)
    (s1, _, a, rtol_a), (s0, _, b, rtol_b) = runs[None], runs[0.0]
    assert rtol_a == 1e-4 and rtol_b == 0.0
    np.testing.assert_array_equal(s1.state.kind, s0.state.kind)
    np.testing.assert_array_equal(a["n_invaded"], b["n_invaded"])
    np.testing.assert_allclose(a["P_inj"], b["P_inj"], rtol=1e-8)
    np.testing.assert_allclose(a["t"], b["t"], rtol=1e-8)
    assert np.max(np.abs(s1.radii.r - s0.radii.r)) <= 1e-7 * s1.cfg.rbar
    # and it did something: fewer CG iterations in all
    assert a["ksp_its"].sum() < b["ksp_its"].sum()


def test_pressures_that_only_drive_the_solid_leave_the_fixed_point():
    # With an iterative preconditioner the coupling iterations the loop will not end on
    # solve to -pressure_drive_rtol (1e-6) and accept their set there, and the first
    # iteration's solid solve stops at -mech_drive_rtol (model note 20); the loop ends
    # only on exact solves, under the same test: the same pores in the same steps, and
    # pressures and radii within the coupling tolerance of the exact loop.
    # "always": every iteration drives, the safety net alone ends the loop on an exact one.
    runs = {}
    for drive in (None, 0.0, "always"):
        options = {"pressure_pc_type": "gamg"}
        if drive == 0.0:
            options["pressure_drive_rtol"] = drive
        with OptionsScope(options):
            sim = Simulation(Config.from_dict(dict(Nx=24, Ny=24, lam=0.3, seed=3,
                                                   max_steps=60, fill_tol=0.0)),
                             PETSc.COMM_WORLD)
            if drive == "always":
                sim.coupler._drives_only = lambda loop, k: True
            inexact, couple = [], sim.coupler.couple

            def checked(state, couple=couple, inexact=inexact):
                out = couple(state)
                inexact.append(not out[0].exact)  # what the step is filled with
                return out

            sim.coupler.couple = checked
            sim.run()
        runs[drive] = (sim, {k: np.asarray(v) for k, v in sim.record.series.items()},
                       sim.pressure.drive_rtol, any(inexact))
    (s0, b, rtol_b, _) = runs[0.0]
    assert rtol_b == 0.0
    for drive in (None, "always"):
        s1, a, rtol_a, inexact_a = runs[drive]
        assert rtol_a == 1e-6
        assert not inexact_a  # no step was filled with a pressure solved only to drive
        np.testing.assert_array_equal(s1.state.kind, s0.state.kind)
        np.testing.assert_array_equal(a["n_invaded"], b["n_invaded"])
        np.testing.assert_allclose(a["P_inj"], b["P_inj"], rtol=1e-7)
        np.testing.assert_allclose(a["t"], b["t"], rtol=1e-8)
        assert np.max(np.abs(s1.radii.r - s0.radii.r)) <= s1.cfg.couple_rtol * s1.cfg.rbar
    # and it did something: fewer CG iterations in all, and fewer Newton iterations of
    # the solid (the first iteration's solid solve drives too, to -mech_drive_rtol)
    assert runs[None][1]["ksp_its"].sum() < 0.9 * b["ksp_its"].sum()
    assert runs[None][1]["snes_its"].sum() < b["snes_its"].sum()


def test_a_loop_at_couple_max_it_fills_with_exact_pressures():
    # One iteration, the loop never converges: its pressures were solved to drive the
    # solid, and the step is filled with an exact solve on the same radii (model note 20).
    with OptionsScope({"pressure_pc_type": "gamg"}), warnings.catch_warnings():
        warnings.simplefilter("ignore")  # couple_max_it's warning
        sim = Simulation(Config.from_dict(dict(Nx=12, Ny=12, lam=0.3, seed=3, max_steps=8,
                                               couple_max_it=1, couple_newton=False)),
                         PETSc.COMM_WORLD)
        results, couple = [], sim.coupler.couple
        sim.coupler.couple = lambda state: results.append(couple(state)) or results[-1]
        sim.run()
    assert sim.pressure.drive_rtol > 0 and sim.record.couple_maxed == 8
    assert all(res.exact for res, *_ in results)


def test_active_set_settles_where_all_at_once_updates_cycle():
    # A 1e4 viscosity contrast: one meniscus's drive is below what the solves resolve and
    # the all-at-once update flipped it for ever at step 302 (found by make verify).
    # Pinned to the two-solve path (at fixed P_inj), where it cycled; the bordered path
    # (solver/inlet.py: the set at fixed rate) settles on this network without the rule.
    cfg = Config.from_dict(dict(Nx=64, Ny=64, mu_in=1e-7, q=1e-4, seed=0, mechanics=False,
                                max_steps=320))
    db = PETSc.Options()
    for bordered in ("false", "true"):
        db.setValue("pressure_bordered", bordered)
        try:
            sim = Simulation(cfg, PETSc.COMM_WORLD)
        finally:
            db.delValue("pressure_bordered")
        sim.run()
        assert sim.step == 320
        assert sim.pressure.noise_stops >= (1 if bordered == "false" else 0)
        assert max(sim.record.series["volume_error"]) < 1e-12
        sim.destroy()


def test_unresolvable_rate_raises_instead_of_stalling():
    from pnm_petsc.model.errors import PhysicsError

    cfg = Config.from_dict(dict(Nx=32, Ny=32, lam=0.9, mu_in=0.0, q=1e-15, mechanics=False,
                                max_steps=400))
    sim = Simulation(cfg, PETSc.COMM_WORLD)
    with pytest.raises(PhysicsError, match="below what the pressure solve resolves"):
        sim.run()


@pytest.fixture(scope="module")
def one_pore_and_window():
    return _run(fill_tol=0.0), _run(fill_tol=1.0)


def test_fill_tol_window_against_one_pore_a_step(one_pore_and_window):
    # Model note 11: the window lets the pores of a compact front that fill at about the
    # same pace complete together; the run stays close to one pore a step.
    (s1, sum1, one), (sw, sumw, win) = one_pore_and_window
    assert sum1["steps"] == np.count_nonzero(np.isfinite(s1.state.t_invaded)) - 4  # one a step
    assert sumw["steps"] < 0.8 * sum1["steps"]
    assert np.max(np.diff(win["n_invaded"])) > 1
    assert np.max(win["volume_error"]) < 1e-12
    a, b = np.isfinite(s1.state.t_invaded), np.isfinite(sw.state.t_invaded)
    assert np.count_nonzero(a & b) / np.count_nonzero(a | b) >= 0.9
    assert sumw["S_p"] == pytest.approx(sum1["S_p"], abs=0.03)
    assert sumw["P_avg"] == pytest.approx(sum1["P_avg"], rel=0.03)


def test_fill_tol_window_closes_to_one_pore_a_step(one_pore_and_window):
    # A window below the tie tolerance (FILL_TIE = 1e-9) is one pore a step again: the same
    # pores in the same steps, times equal to that window.
    (s1, sum1, one), _ = one_pore_and_window
    s0, sum0, tiny = _run(fill_tol=1e-12)
    assert sum0["steps"] == sum1["steps"]
    np.testing.assert_array_equal(tiny["n_invaded"], one["n_invaded"])
    np.testing.assert_allclose(tiny["t"], one["t"], rtol=1e-9)
    np.testing.assert_allclose(tiny["P_inj"], one["P_inj"], rtol=1e-8)


@pytest.mark.parametrize("mu_in", [28e-3, 0.0])
def test_injected_flow_is_what_leaves_the_held_pores(mu_in):
    # MODEL.md section 5: Q = P_inj Q1 + Qpsi is the flow out of the pores held at P_inj
    # (with mu_in = 0 every invaded pore, not only the inlet). The solver evaluates it on
    # those pores' throats only; the reference sums MODEL.md's flux laws pore by pore
    # (tests/helpers.net_fluxes) over the solved pressures, and both carry q.
    from helpers import net_fluxes

    sim = Simulation(Config(Nx=14, Ny=14, mu_in=mu_in, snapshot_pv=0.0), PETSc.COMM_WORLD)
    q, st, pr = sim.cfg.q, sim.state, sim.pressure
    for step in range(25):
        sim.advance()
        if step % 5:
            continue
        pr.set_radii(sim.radii.vec)
        res = pr.solve(st.P_inj, st.percolated)
        if res.newton_its == 0:  # the bordered path (solver/inlet.py): no phi, P_inj solved
            Q1, Qpsi = pr.problem.flow(np.zeros_like(pr.p_f), pr.p_f)  # sum g, the rest
        else:
            Q1, Qpsi = pr.problem.flow(pr.phi_f, pr.psi_f)
        net = net_fluxes(sim.cfg, res.p, st.s, st.invaded, st.trapped, sim.radii.r)
        held = st.kind == HELD_INJ
        assert held.sum() == (4 if mu_in > 0 else st.invaded.sum())
        assert res.P_inj * Q1 + Qpsi == pytest.approx(q, rel=1e-9)
        assert net[held].sum() == pytest.approx(q, rel=1e-8)
    sim.destroy()
