"""The Python API (pnm_petsc.run, Simulation, Config, plot, compare) and docs/api.md's
examples, run as a user runs them: on one rank, and under ``mpiexec -n 2``."""

import os
import re
import shutil
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from conftest import MPI_ENV, ROOT

import pnm_petsc
from pnm_petsc.api import Result, State

DOC = os.path.join(ROOT, "docs", "api.md")
SMALL = dict(Nx=12, Ny=12)


def _env():
    env = dict(os.environ, **MPI_ENV)
    env["PYTHONPATH"] = ROOT + os.pathsep + env.get("PYTHONPATH", "")
    env.pop("MPLBACKEND", None)
    return env


def _python(code, cwd, np_=None, timeout=240):
    """Run ``code`` as a script in ``cwd`` (under ``mpiexec -n np_`` if given)."""
    script = os.path.join(cwd, "script.py")
    with open(script, "w") as f:
        f.write(code)
    cmd = [sys.executable, script]
    if np_ is not None:
        mpiexec = shutil.which("mpiexec")
        if mpiexec is None:
            pytest.skip("mpiexec not found")
        cmd = [mpiexec, "-n", str(np_), *cmd]
    proc = subprocess.run(cmd, cwd=cwd, env=_env(), capture_output=True, text=True,
                          timeout=timeout)
    assert proc.returncode == 0, f"{' '.join(cmd)}\nstdout:\n{proc.stdout}\nstderr:\n{proc.stderr}"
    return proc


@pytest.fixture(scope="module")
def cfg():
    return pnm_petsc.Config.from_case("small", **SMALL)


@pytest.fixture(scope="module")
def runs(cfg, tmp_path_factory):
    """The same 12 x 12 run in memory and into a run file."""
    d = tmp_path_factory.mktemp("api")
    memory = pnm_petsc.run(cfg)
    path = str(d / "small.h5")
    with pnm_petsc.run(cfg, out=path) as f:
        assert f.status == "complete"
    return dict(memory=memory, path=path, dir=d)


# ------------------------------------------------------------------ import
def test_import_has_no_side_effects():
    code = textwrap.dedent("""
        import sys, pnm_petsc
        names = [pnm_petsc.Config, pnm_petsc.ConfigError, pnm_petsc.case_names,
                 pnm_petsc.RunFile, pnm_petsc.plot, pnm_petsc.compare, pnm_petsc.run,
                 pnm_petsc.Simulation, pnm_petsc.ConvergenceError, pnm_petsc.PhysicsError]
        cfg = pnm_petsc.Config.from_case("small", Nx=12)
        assert pnm_petsc.__version__ and "run" in dir(pnm_petsc)
        try:
            pnm_petsc.nothing
        except AttributeError:
            pass
        else:
            raise SystemExit("no AttributeError")
        bad = [m for m in ("petsc4py", "mpi4py", "matplotlib") if m in sys.modules]
        print(bad)
        sys.exit(1 if bad else 0)
        """)
    proc = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=_env(),
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_public_names_are_the_packages_own():
    from pnm_petsc.model.config import Config
    from pnm_petsc.model.errors import ConvergenceError
    from pnm_petsc.post.reader import RunFile

    assert pnm_petsc.Config is Config and pnm_petsc.RunFile is RunFile
    assert pnm_petsc.ConvergenceError is ConvergenceError
    from pnm_petsc.model.version import __version__

    assert pnm_petsc.__version__ == __version__


# ------------------------------------------------------------------ run
def test_in_memory_result_equals_the_run_file(runs):
    res = runs["memory"]
    assert isinstance(res, Result) and res.status == "complete" and res.path is None
    with pnm_petsc.RunFile(runs["path"]) as f:
        assert res.config == f.config
        assert set(res.summary) == set(f.summary) - {"write_s", "rss_max_mb"}
        for k, v in f.summary.items():
            if k not in ("wall_s", "write_s", "rss_max_mb"):
                assert res.summary[k] == v or (v != v and res.summary[k] != res.summary[k]), k
        assert set(res.timeseries) == set(f.timeseries)
        for k in f.timeseries:
            np.testing.assert_array_equal(res.timeseries[k], f.timeseries[k])
            assert res.timeseries[k].dtype == f.timeseries[k].dtype, k
        for k in f.haines:
            np.testing.assert_array_equal(res.haines[k], f.haines[k])
        for k in f.network:
            np.testing.assert_array_equal(res.network[k], f.network[k])
        np.testing.assert_array_equal(res.t_invaded, f.t_invaded)
        assert [(s.label, s.step, s.t) for s in res.snapshots] == \
            [(s.label, s.step, s.t) for s in f.snapshots]
        # a run file may keep snapshot fields in float32: in memory they are exact
        for mine, theirs in zip(res.snapshots, f.snapshots, strict=True):
            assert sorted(mine.keys()) == sorted(theirs.keys())
            for k in theirs.keys():
                np.testing.assert_allclose(mine[k], theirs[k], rtol=1e-6, atol=1e-30, err_msg=k)
                assert mine[k].dtype.kind == theirs[k].dtype.kind, k
                assert mine[k].shape == theirs[k].shape, k
        np.testing.assert_allclose(res.snapshot("end").node_xy(), f.snapshot("end").node_xy(),
                                   rtol=1e-6, atol=1e-30)
        assert res.fields.keys() == f.snapshot("end").fields().keys()
        assert res.snapshot(-1).label == "end" and res.snapshot("percolation").step > 0


def test_run_file_records_the_command_that_repeats_it(runs, cfg):
    from pnm_petsc.cli import build_parser
    from pnm_petsc.model.config import resolve

    with pnm_petsc.RunFile(runs["path"]) as f:
        cmd = f.provenance["command"]
    import shlex

    words = shlex.split(cmd)
    args = build_parser().parse_args(words[words.index("-m") + 2:])
    assert args.out == runs["path"]
    assert resolve(args.target, args.overrides) == cfg
    assert os.path.exists(os.path.splitext(runs["path"])[0] + ".xdmf")


def test_resume_continues_a_checkpointed_run_as_the_restart_does(runs, cfg, tmp_path):
    # A signal (here tests/inject.py's, after step 10) stops a run with a checkpoint;
    # resume continues it in the same file to the end of the uninterrupted run.
    from inject import faults

    from pnm_petsc.model.config import ConfigError
    from pnm_petsc.running.control import Interrupted

    path = tmp_path / "part.h5"
    with faults(signal_at=10), pytest.raises(Interrupted):
        pnm_petsc.run(cfg, out=path)
    with pnm_petsc.RunFile(path) as f:
        assert f.status == "checkpoint" and f.summary["steps"] == 10
    with pnm_petsc.resume(path) as f, pnm_petsc.RunFile(runs["path"]) as ref:
        assert f.status == "complete" and f.summary["steps"] == ref.summary["steps"] > 10
        for k in ("t", "P_inj", "S", "u_max"):
            np.testing.assert_allclose(f.timeseries[k], ref.timeseries[k], rtol=1e-10,
                                       err_msg=k)
        # the part's own command, as a restart from the command line records it
        assert f.provenance["restarts"] == 1
        assert "-m pnm_petsc --restart " in f.provenance["restart1_command"]
    # run control may change, physics may not (named in the error)
    with pytest.raises(ConfigError, match="E_star cannot change on restart"):
        pnm_petsc.resume(path, E_star=1e5)
    with pnm_petsc.resume(path, stop="pv:0.5") as f:
        assert f.status == "complete" and f.summary["PV_end"] == pytest.approx(0.5)
    with pytest.raises(ConfigError, match="holds no checkpoint|cannot read"):
        pnm_petsc.resume(tmp_path / "none.h5")


def test_run_takes_names_mappings_and_both_communicators(cfg):
    from mpi4py import MPI
    from petsc4py import PETSc

    a = pnm_petsc.run({"Nx": 8, "Ny": 8, "max_steps": 3}, comm=MPI.COMM_WORLD)
    b = pnm_petsc.run(pnm_petsc.Config(Nx=8, Ny=8, max_steps=3), comm=PETSc.COMM_SELF)
    np.testing.assert_array_equal(a.timeseries["P_inj"], b.timeseries["P_inj"])
    assert a.summary["steps"] == 3 and a.snapshots[-1].label == "end"
    with pytest.raises(TypeError, match="communicator"):
        pnm_petsc.run(cfg, comm="world")
    with pytest.raises(pnm_petsc.ConfigError, match="not found"):
        pnm_petsc.run("no-such-case")


def test_bad_out_is_a_config_error_before_anything_runs(cfg, tmp_path):
    with pytest.raises(pnm_petsc.ConfigError) as err:
        pnm_petsc.run(cfg, out=str(tmp_path))
    assert err.value.field == "out" and str(err.value).startswith("out: ")


def test_progress_numbers_print_and_callables_get_every_state(cfg, capsys):
    seen = []
    res = pnm_petsc.run(cfg, progress=seen.append)
    assert [s.step for s in seen] == list(range(1, res.summary["steps"] + 1))
    assert all(isinstance(s, State) for s in seen)
    assert [s.P_inj for s in seen] == list(res.timeseries["P_inj"])
    capsys.readouterr()
    pnm_petsc.run(cfg.replace(max_steps=3), progress=1e-9)
    out = capsys.readouterr().out.splitlines()
    assert out[0].split()[:3] == ["step", "PV", "P_inj/Pa"] and len(out) == 4
    pnm_petsc.run(cfg.replace(max_steps=3))
    assert capsys.readouterr().out == ""
    with pytest.raises(ValueError, match="progress"):
        pnm_petsc.run(cfg, progress=-1)


# ------------------------------------------------------------------ errors and options
def _options():
    from petsc4py import PETSc

    return PETSc.Options().getAll()


def test_solver_failure_raises_with_the_run_so_far(cfg, tmp_path):
    from petsc4py import PETSc

    db = PETSc.Options()
    db.setValue("pressure_ksp_max_it", "500")  # a user's option, to be restored
    before = _options()
    bad = {"pressure_pc_type": "jacobi", "-pressure_ksp_max_it": 2}
    try:
        with pytest.raises(pnm_petsc.ConvergenceError) as err:
            pnm_petsc.run(cfg, petsc_options=bad)
        assert err.value.solver == "pressure KSP" and err.value.iterations == 2
        assert isinstance(err.value.result, Result) and err.value.result.status == "failed"
        assert _options() == before
        path = str(tmp_path / "failed.h5")
        with pytest.raises(pnm_petsc.ConvergenceError) as err:
            pnm_petsc.run(cfg, out=path, petsc_options="-pressure_pc_type jacobi "
                                                       "-pressure_ksp_max_it 2")
        assert err.value.result.path == path and err.value.result.status == "failed"
        assert "did not converge" in err.value.result.summary["error"]
        err.value.result.close()
        assert _options() == before
    finally:
        db.delValue("pressure_ksp_max_it")


def test_physics_error_is_raised_not_exited(cfg):
    with pytest.raises(pnm_petsc.PhysicsError, match="below what the pressure solve") as err:
        pnm_petsc.run(cfg.replace(q=1e-30))
    assert err.value.result.status == "failed"


def test_petsc_options_reach_the_solvers_and_leave_nothing(cfg):
    before = _options()
    opts = {"pressure_ksp_type": "gmres", "-mech_snes_type": "newtontr",
            "pressure_ksp_monitor_cancel": None}
    with pnm_petsc.Simulation(cfg, petsc_options=opts) as sim:
        assert sim._sim.pressure.ksp.getType() == "gmres"
        assert sim._sim.solid.snes.getType() == "newtontr"
        assert _options() == before  # only while the solvers read them
        next(sim.steps())
        assert _options() == before
    with pnm_petsc.Simulation(cfg) as sim:
        assert sim._sim.pressure.ksp.getType() == "cg"
    with pytest.raises(ValueError, match="not an option name"):
        pnm_petsc.Simulation(cfg, petsc_options=["pressure_ksp_type", "cg"])


# ------------------------------------------------------------------ stepping
def test_stepping_records_the_run_and_writes_nothing(cfg, runs, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    P_inj = []
    with pnm_petsc.Simulation(cfg) as sim:
        assert sim.state.step == 0 and sim.state.S == 4 / 144 and not sim.done
        for state in sim.steps():
            P_inj.append(state.P_inj)
        assert sim.done and state.percolated
        summary = sim.summary()
    assert P_inj == list(runs["memory"].timeseries["P_inj"])
    assert summary["S_p"] == runs["memory"].summary["S_p"]
    assert os.listdir(tmp_path) == []


def test_state_fields_are_current_copies_and_gather_is_the_snapshot(cfg, runs):
    with pnm_petsc.Simulation(cfg.replace(stop="pv:1")) as sim:
        for state in sim.steps():
            if state.percolated:
                break
        assert state.step == runs["memory"].snapshot("percolation").step
        snap = runs["memory"].snapshot("percolation")
        for name in ("s", "p", "trapped", "u", "r_x", "r_y", "open_x", "open_y"):
            got = state.gather(name)
            np.testing.assert_array_equal(got, snap[name])
            assert got.dtype == snap[name].dtype
        assert state.gather("r").shape == (13, 13, 2)
        s = state.s
        s[...] = -1.0  # a copy: the simulation is untouched
        np.testing.assert_array_equal(state.gather("s"), snap["s"])
        assert state.u.shape == (13, 13, 2) and state.r.shape == (13, 13, 2)
        np.testing.assert_array_equal(state.u, snap["u"])
        np.testing.assert_array_equal(state.r[:-1, :, 0], snap["r_x"])
        assert state.values["S"] == state.S and set(state.values) >= {"t", "P_inj", "V"}
        with pytest.raises(KeyError, match="no field 'x'"):
            state.gather("x")
        kept = state.p
        nxt = next(sim.steps())  # continues after the break
        assert nxt.step == state.step + 1
        assert not state.current and kept.shape == (12, 12)
        with pytest.raises(RuntimeError, match="at step"):
            _ = state.t_invaded
        with pytest.raises(RuntimeError):
            state.gather("s")
    with pytest.raises(RuntimeError, match="closed"):
        _ = nxt.s
    with pytest.raises(RuntimeError, match="closed"):
        _ = sim.state


def test_callbacks_and_run(cfg):
    seen = []
    with pnm_petsc.Simulation(cfg.replace(max_steps=5)) as sim:
        summary = sim.run(lambda st: seen.append(st.step))
        assert seen == [1, 2, 3, 4, 5] and summary["steps"] == 5
        assert list(sim.steps()) == []
        assert len(sim.timeseries["P_inj"]) == 5 and set(sim.haines) >= {"step", "drop"}


# ------------------------------------------------------------------ figures
def test_plot_and_compare_take_results_paths_and_run_files(runs):
    import matplotlib.pyplot as plt
    from matplotlib.figure import Figure

    figs = pnm_petsc.plot(runs["memory"])
    assert list(figs) == ["pattern", "displacement", "pressure"]
    assert all(isinstance(f, Figure) for f in figs.values())
    assert "small" in figs["pattern"].axes[0].get_title()
    from_file = pnm_petsc.plot(runs["path"], snapshot="end")
    with pnm_petsc.RunFile(runs["path"]) as f:
        open_file = pnm_petsc.plot(f)
    assert len(from_file["pressure"].axes[0].get_lines()) == \
        len(figs["pressure"].axes[0].get_lines())
    fig = pnm_petsc.compare([runs["memory"], runs["path"]], label="q")
    labels = [t.get_text() for t in fig.axes[0].get_legend().get_texts()][:2]
    # the same value: told apart by the run name (in memory) and the file name
    assert labels == ["q = 1e-06 m³/s (small)", "q = 1e-06 m³/s (small.h5)"]
    with pytest.raises(Exception, match="no such file"):
        pnm_petsc.plot(str(runs["dir"] / "missing.h5"))
    for f in (*figs.values(), *from_file.values(), *open_file.values(), fig):
        plt.close(f)


def test_figures_keep_a_chosen_backend(runs):
    code = textwrap.dedent(f"""
        import matplotlib
        matplotlib.use("svg")
        import matplotlib.pyplot as plt
        import pnm_petsc
        figs = pnm_petsc.plot({runs["path"]!r})
        assert matplotlib.get_backend() == "svg", matplotlib.get_backend()
        assert len(plt.get_fignums()) == 3
        """)
    proc = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=_env(),
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout + proc.stderr


# ------------------------------------------------------------------ MPI
@pytest.mark.mpi
def test_gathered_field_is_rank_independent(cfg, tmp_path):
    code = textwrap.dedent("""
        import numpy as np
        from mpi4py import MPI
        import pnm_petsc
        cfg = pnm_petsc.Config.from_case("small", Nx=12, Ny=12)
        with pnm_petsc.Simulation(cfg, comm=MPI.COMM_WORLD) as sim:
            for state in sim.steps():
                if state.step == 8:
                    s, u = state.gather("s"), state.gather("u")
                    assert state.s.shape == (12, 6), state.s.shape
                    break
        if MPI.COMM_WORLD.rank == 0:
            np.savez("fields.npz", s=s, u=u, P=state.P_inj)
        else:
            assert s is None
        """)
    _python(code, str(tmp_path), np_=2)
    two = np.load(tmp_path / "fields.npz")
    with pnm_petsc.Simulation(cfg) as sim:
        for state in sim.steps():
            if state.step == 8:
                break
        np.testing.assert_allclose(state.gather("s"), two["s"], rtol=0, atol=1e-10)
        np.testing.assert_allclose(state.gather("u"), two["u"], rtol=1e-7, atol=1e-15)
        assert state.P_inj == pytest.approx(float(two["P"]), rel=1e-9)


# ------------------------------------------------------------------ docs/api.md
def _doc_blocks():
    text = open(DOC, encoding="utf-8").read()
    return re.findall(r"^```python\n(.*?)^```", text, flags=re.S | re.M)


def test_docs_have_the_examples_the_issue_asks_for():
    blocks = _doc_blocks()
    mpi = [b for b in blocks if "mpiexec -n 2" in b.splitlines()[0]]
    assert len(mpi) == 1
    session = "\n".join(b for b in blocks if b not in mpi)
    assert "pnm_petsc.run(" in session and ".steps()" in session
    assert "P_inj.append(state.P_inj)" in session and "pnm_petsc.plot(" in session


def test_docs_examples_run_on_one_rank(tmp_path):
    """Every python block but the MPI script, in order, as one session (a notebook)."""
    blocks = [b for b in _doc_blocks() if "mpiexec -n 2" not in b.splitlines()[0]]
    proc = _python("\n\n".join(blocks), str(tmp_path))
    assert "lam | lam must be in [0, 1), got 1.2" in proc.stdout
    assert "['Nx=12', 'Ny=12', 'E_star=50000.0', 'name=\"soft\"']" in proc.stdout
    assert "<Result 'small' 12 x 12, complete, 11 snapshots>" in proc.stdout
    for f in ("pressure.png", "compare.png", "p_inj.png", "soft.toml", "runs/soft.h5"):
        assert os.path.getsize(tmp_path / f) > 0, f


@pytest.mark.mpi
def test_docs_mpi_example_runs_on_two_ranks(tmp_path):
    (block,) = [b for b in _doc_blocks() if "mpiexec -n 2" in b.splitlines()[0]]
    proc = _python(block, str(tmp_path), np_=2)
    assert "2 ranks" in proc.stdout and "blocks (12, 6) of (12, 12)" in proc.stdout
    assert "written by 2 ranks" in proc.stdout
    assert os.path.getsize(tmp_path / "pattern-mpi.png") > 0
    with pnm_petsc.RunFile(tmp_path / "runs" / "small-mpi.h5") as f:
        assert f.status == "complete" and f.provenance["ranks"] == 2
