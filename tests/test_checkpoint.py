"""What a checkpoint holds, and that a run continued from one is the uninterrupted run: bit
for bit on the same ranks, whatever stopped it (a signal, a wall-time kill) and whatever
continues it (``--restart``, ``pnm_petsc.resume``)."""

import os
import textwrap
from types import SimpleNamespace

import h5py
import numpy as np
import pytest
from conftest import ROOT, run_cli, run_python
from helpers import runfile_diff, stepped_and_restored

from pnm_petsc.model.config import Config, ConfigError
from pnm_petsc.solver import checkpoint
from pnm_petsc.solver.driver import SnapshotSchedule


@pytest.mark.unit
def test_checkpoints_fall_where_the_preconditioners_are_rebuilt():
    assert [s for s in range(35) if checkpoint.rebuilds_at(s)] == [0, 10, 20, 30]
    assert checkpoint.CHECKPOINT_STEPS == 10


@pytest.mark.unit
def test_a_checkpoint_is_what_its_pieces_save():
    pieces = [SimpleNamespace(checkpoint=lambda: ({"a": 1}, {"f": ("pore", 0, float)})),
              SimpleNamespace(checkpoint=lambda: ({"b": 2}, {})), SnapshotSchedule(0.05)]
    scalars, fields = checkpoint.collect(pieces)
    assert scalars == {"a": 1, "b": 2, "next_snapshot": 0.05} and list(fields) == ["f"]


def test_every_piece_comes_back_from_the_checkpoint(tmp_path):
    # A simulation stepped, checkpointed through the run file's writer, and a fresh one
    # restored from it: every field and scalar a piece saved is back, and the next steps
    # are the same.
    cfg = Config.from_dict(dict(Nx=12, Ny=10, seed=4, snapshot_pv=0.02, fill_tol=0.0,
                                contact="mindlin"))
    a, driver, b, restored = stepped_and_restored(cfg, 10, tmp_path / "c.h5")
    (sa, fa), (sb, fb) = driver.checkpoint_state(), restored.checkpoint_state()
    sa.pop("wall_before"), sb.pop("wall_before")
    assert sa == sb and set(fa) == set(fb)
    for name in fa:
        np.testing.assert_array_equal(fa[name][1], fb[name][1], err_msg=name)
    assert b.record.series == a.record.series and b.record.haines == a.record.haines
    assert restored.schedule.next == driver.schedule.next
    for sim in (a, b):  # the same next steps
        for _ in range(3):
            sim.advance()
    assert b.record.series == a.record.series
    a.destroy()
    b.destroy()


@pytest.mark.unit
def test_a_restart_may_change_run_control_only(tmp_path):
    with pytest.raises(ConfigError, match="holds no checkpoint|cannot read"):
        checkpoint.restart_config(str(tmp_path / "none.h5"), [])
    path = tmp_path / "plain.h5"
    with h5py.File(path, "w") as f:
        f.create_group("config").attrs.update(Config(Nx=8, Ny=8).to_attrs())
    with pytest.raises(ConfigError, match="holds no checkpoint"):
        checkpoint.restart_config(str(path), [])
    with h5py.File(path, "a") as f:
        f.create_group("checkpoint")
    assert checkpoint.restart_config(str(path), ["stop=pv:2"]).stop == "pv:2"
    assert checkpoint.restart_config(str(path), []).Nx == 8
    with pytest.raises(ConfigError, match="lam cannot change on restart"):
        checkpoint.restart_config(str(path), ["lam=0.5"])


SMALL = ["runs/cases/small.toml", "--set", "Nx=24", "--set", "Ny=24", "--set", "lam=0.4",
         "--set", "seed=9", "--set", "snapshot_pv=0.1", "--set", "checkpoint_every_s=0",
         "--set", "fill_tol=0"]
#: checkpointed at step 10, just before the snap of step 17 (docs/model-notes.md, note 15)
SNAP = ["runs/cases/A.toml", "--set", "Nx=16", "--set", "Ny=16", "--set", "lam=0.3",
        "--set", "seed=3", "--set", "E_star=15e3", "--set", "couple_anderson=10",
        "--set", "snapshot_pv=0"]
#: name -> (ranks, case, how the run goes on)
RESTARTS = {
    "two ranks": (2, SMALL, "restart"),
    "a snap": (1, SNAP, "restart"),
    "mindlin contacts": (2, [*SMALL, "--set", "contact=mindlin"], "restart"),
    "the default window, from python": (1, [*SMALL[:-2], "--set", "Nx=20"], "resume"),
    "the front rule, staggered": (2, [*SMALL[:-2], "--set", "step_rule=front", "--set",
                                      "front_eps=0.003", "--set", "couple_lag=0.01"],
                                  "restart"),
    # an iterative preconditioner: the coupling iterations that only drive the solid
    # (model note 20), and a GAMG hierarchy rebuilt at the restart
    "gamg, pressures that drive the solid": (2, [*SMALL, "-pressure_pc_type", "gamg"],
                                             "restart"),
}


@pytest.mark.mpi
@pytest.mark.parametrize("name", RESTARTS)
def test_a_run_continued_from_its_checkpoint_is_the_uninterrupted_run(name, tmp_path):
    ranks, case, how = RESTARTS[name]
    ref, part = tmp_path / "ref.h5", tmp_path / "part.h5"
    run_cli(["run", *case, "--progress", "0", "--out", str(ref)], np=ranks)
    # as if SIGUSR1 came after step 10 (tests/inject.py)
    proc = run_cli(["run", *case, "--progress", "0", "--out", str(part)], np=ranks,
                   check=False, signal_at=10)
    assert proc.returncode == 4, proc.stderr
    with h5py.File(part, "r") as f:
        assert f["summary"].attrs["status"] == "checkpoint"
        assert int(f["checkpoint"].attrs["step"]) == 10
    if how == "restart":
        # the PETSc options are given again, as a user would (each with its value)
        petsc = [w for i, a in enumerate(case) if a.startswith("-pressure_")
                 for w in (a, case[i + 1])]
        run_cli(["--restart", str(part), "--progress", "0", *petsc], np=ranks)
    else:
        code = f"import pnm_petsc\npnm_petsc.resume({str(part)!r}).close()\n"
        script = tmp_path / "resume.py"
        script.write_text(textwrap.dedent(code))
        run_python([str(script)], np=ranks)
    with h5py.File(part, "r") as f, h5py.File(ref, "r") as g:
        assert f["summary"].attrs["status"] == "complete"
        assert f["summary"].attrs["steps"] == g["summary"].attrs["steps"] > 10
    assert runfile_diff(part, ref) == []
    assert os.path.exists(os.path.join(ROOT, "runs", "cases", "small.toml"))
