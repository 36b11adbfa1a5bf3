"""The run driver (:mod:`pnm_petsc.solver.driver`): what its observers are told, and when."""

import pytest
from petsc4py import PETSc

from pnm_petsc.model.config import Config
from pnm_petsc.solver.driver import EveryStep, RunDriver, SnapshotSchedule
from pnm_petsc.solver.simulation import Simulation


class _Log:
    """Records what it is told, in order."""

    def __init__(self, events):
        self.events = events

    def snapshot(self, sim, label):
        self.events.append((sim.step, label))

    def after_step(self, driver):
        self.events.append((driver.sim.step, "after"))


@pytest.mark.unit
def test_the_schedule_is_every_snapshot_pv_and_none_for_zero():
    schedule = SnapshotSchedule(0.1)
    assert schedule.due(0.05) == [] and schedule.due(0.1) == ["pv0.1"]
    assert schedule.due(0.35) == ["pv0.2", "pv0.3"] and schedule.next == pytest.approx(0.4)
    scalars, _ = schedule.checkpoint()
    again = SnapshotSchedule(0.1)
    again.restore(scalars)
    assert again.next == schedule.next
    assert SnapshotSchedule(0.0).due(1e9) == []


def test_observers_get_percolation_then_the_schedule_then_after_step_then_the_end():
    cfg = Config.from_dict(dict(Nx=10, Ny=10, seed=1, snapshot_pv=0.02, fill_tol=0.0,
                                mechanics=False))
    sim = Simulation(cfg, PETSc.COMM_WORLD)
    events, seen = [], []
    summary = RunDriver(sim, [_Log(events), EveryStep(lambda s: seen.append(s.step))]).run()
    assert seen == list(range(1, summary["steps"] + 1))
    assert events[-1] == (summary["steps"], "end")
    perc = events.index((sim.record.percolation["step"], "percolation"))
    assert events[perc + 1:][-2:] == [(summary["steps"], "after"), (summary["steps"], "end")]
    labels = [label for _, label in events if label.startswith("pv")]
    assert labels[:3] == ["pv0.02", "pv0.04", "pv0.06"]
    # every step's snapshots come before its after_step
    for i, (step, label) in enumerate(events[:-1]):
        if label != "after":
            assert (step, "after") in events[i + 1:]
    sim.destroy()


def test_a_loop_left_early_gets_no_end_snapshot_and_continues_where_it_was():
    cfg = Config.from_dict(dict(Nx=8, Ny=8, snapshot_pv=0.0, mechanics=False))
    sim = Simulation(cfg, PETSc.COMM_WORLD)
    events = []
    driver = RunDriver(sim, [_Log(events)])
    for s in driver.steps():
        if s.step == 3:
            break
    assert all(label == "after" for _, label in events) and sim.step == 3
    driver.run()
    assert events[-1][1] == "end"
    assert [s for s, label in events if label == "after"] == list(range(1, sim.step + 1))
    sim.destroy()
