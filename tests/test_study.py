"""Studies: grid expansion, the task farm on 1- and 2-rank groups, resume, failures."""

import csv
import json
import os
import re
import shutil
import subprocess
import sys

import pytest
from conftest import MPI_ENV, ROOT, run_cli

from pnm_petsc.running.study import derive_seed, load_study

STUDY = """
name = "t"
base = "small"
realizations = 2
study_seed = 3
[set]
Nx = 10
Ny = 10
snapshot_pv = 0
fill_tol = 0  # one pore a step: long enough to be checkpointed at step 20
[grid]
E_star = [{bad}500e3, 5e6]
"""


def _study(tmp_path, bad=""):
    path = tmp_path / "s.toml"
    path.write_text(STUDY.format(bad=bad))
    return str(path)


def _index(out):
    with open(os.path.join(out, "index.csv")) as fh:
        return list(csv.DictReader(fh))


def test_grid_and_seeds(tmp_path):
    st = load_study(_study(tmp_path))
    assert [r.run_id for r in st.runs] == ["p000_r00", "p000_r01", "p001_r00", "p001_r01"]
    assert [r.params["E_star"] for r in st.runs] == [500e3, 500e3, 5e6, 5e6]
    assert st.runs[0].cfg.Nx == 10 and st.runs[0].cfg.E_star == 500e3
    seeds = [r.seed for r in st.runs]
    assert len(set(seeds)) == 4 and seeds[1] == derive_seed(3, 0, 1)
    # Deterministic: the same file gives the same seeds.
    assert [r.seed for r in load_study(_study(tmp_path)).runs] == seeds


def test_bad_study_files_exit_2(tmp_path):
    p = tmp_path / "b.toml"
    p.write_text('[grid]\nlam = [0.1, 1.5]\n')
    proc = run_cli(["study", str(p), "--dry-run"], check=False)
    assert proc.returncode == 2 and "grid point 1" in proc.stderr and "lam" in proc.stderr
    p.write_text('realisations = 3\n')
    proc = run_cli(["study", str(p), "--dry-run"], check=False)
    assert proc.returncode == 2 and "unknown key" in proc.stderr
    proc = run_cli(["study", str(tmp_path / "none.toml")], check=False)
    assert proc.returncode == 2 and "not found" in proc.stderr


def test_dry_run_lists_every_run(tmp_path):
    proc = run_cli(["study", _study(tmp_path), "--dry-run"])
    lines = proc.stdout.strip().splitlines()
    assert len(lines) == 4 and lines[3].startswith("3 p001_r01 seed=")


@pytest.mark.mpi
def test_groups_of_1_and_2_ranks_give_the_same_results(tmp_path):
    study = _study(tmp_path)
    a, b = str(tmp_path / "a"), str(tmp_path / "b")
    run_cli(["study", study, "--ranks-per-run", "1", "--out", a], np=2)
    run_cli(["study", study, "--ranks-per-run", "2", "--out", b], np=2)
    ra, rb = _index(a), _index(b)
    assert [r["status"] for r in ra] == ["complete"] * 4
    for x, y in zip(ra, rb, strict=True):
        assert x["run_id"] == y["run_id"] and x["steps"] == y["steps"]
        for k in ("S_p", "P_avg", "P_std", "u_max", "Ca"):
            assert float(x[k]) == pytest.approx(float(y[k]), rel=1e-8), k
    assert os.path.isfile(os.path.join(a, "study.h5"))


@pytest.mark.mpi
def test_resume_skips_complete_runs_and_continues_checkpointed_ones(tmp_path):
    study = _study(tmp_path)
    out = str(tmp_path / "o")
    run_cli(["study", study, "--out", out], np=2)
    first = _index(out)
    files = {r["run_id"]: os.path.join(out, r["file"]) for r in first}
    mtimes = {k: os.path.getmtime(f) for k, f in files.items()}
    # Turn one run into a checkpoint: rerun it alone and stop it with SIGUSR1.
    st = load_study(study)
    run = st.runs[3]
    os.remove(files[run.run_id])
    # (tests/inject.py: as if SIGUSR1 came after step 12, whatever the speed.)
    proc = run_cli(["run", "runs/cases/small.toml", "--set", "Nx=10", "--set", "Ny=10",
                    "--set", "snapshot_pv=0", "--set", "E_star=5e6", "--set",
                    f"seed={run.seed}", "--set", f"name={run.run_id}", "--set", "fill_tol=0",
                    "--progress", "0", "--out", files[run.run_id]], check=False, timeout=60,
                   signal_at=12)
    assert proc.returncode == 4, proc.stderr
    assert "SIGUSR1 received: checkpoint written at step 20" in proc.stderr
    proc = run_cli(["study", study, "--out", out], np=2)
    again = _index(out)
    assert [r["status"] for r in again] == ["complete"] * 4
    for k in ("p000_r00", "p000_r01", "p001_r00"):
        assert os.path.getmtime(files[k]) == mtimes[k]  # skipped, untouched
    assert "p001_r01 complete" in proc.stdout
    assert again[3]["S_p"] == first[3]["S_p"] and again[3]["steps"] == first[3]["steps"]


@pytest.mark.mpi
def test_a_failing_run_is_recorded_and_the_others_go_on(tmp_path):
    study = _study(tmp_path, bad="100, ")  # E* = 100 Pa: particles overlap at once
    out = str(tmp_path / "f")
    proc = run_cli(["study", study, "--out", out], np=2, check=False)
    assert proc.returncode == 3
    rows = _index(out)
    status = {r["run_id"]: r["status"] for r in rows}
    assert status["p000_r00"] == status["p000_r01"] == "failed"
    assert all(s == "complete" for k, s in status.items() if not k.startswith("p000"))
    # The solid gives way: SNES fails or the particles overlap, either way said in the index.
    assert "mechanics SNES" in rows[0]["error"] or "contraction beyond 2a" in rows[0]["error"]


def test_only_runs_one_run_for_job_arrays(tmp_path):
    out = str(tmp_path / "j")
    run_cli(["study", _study(tmp_path), "--only", "2", "--out", out])
    assert sorted(os.listdir(os.path.join(out, "runs")))[0].startswith("p001_r00")
    assert not os.path.exists(os.path.join(out, "index.csv"))


@pytest.mark.mpi
def test_a_crash_in_a_one_rank_group_is_recorded_and_the_others_go_on(tmp_path):
    out = str(tmp_path / "c")
    # an unexpected error in one run (tests/inject.py)
    proc = run_cli(["study", _study(tmp_path), "--out", out], np=2, check=False,
                   fault="0:3:p001_r00")
    assert proc.returncode == 3, proc.stderr
    status = {r["run_id"]: (r["status"], r["error"]) for r in _index(out)}
    assert status["p001_r00"][0] == "failed"
    assert "injected fault" in status["p001_r00"][1]
    assert [s for k, (s, _) in status.items() if k != "p001_r00"] == ["complete"] * 3


FARM_SCRIPT = """
import json, sys
from types import SimpleNamespace
from mpi4py import MPI
from pnm_petsc.running.farm import TaskFarm

world, R = MPI.COMM_WORLD, int(sys.argv[1])
tasks = [SimpleNamespace(name=f"t{i}", cost=c) for i, c in enumerate([3, 9, 1, 9, 5, 2, 7])]
with TaskFarm(world, tasks, ranks_per_group=R, slots=2) as farm:
    mine = []
    for k, task in farm:
        mine.append([k, task.name])
        if farm.leader:
            farm.counter.add(1, 10)
    world.Barrier()
    total = farm.counter.add(1, 0)
    seen = farm.group.allgather(mine)
    me = dict(group=farm.index, leader=farm.leader, total=total, mine=mine,
              same_in_group=all(x == mine for x in seen), order=[t.name for t in farm.order])
everyone = world.gather(me, root=0)
if world.rank == 0:
    print(json.dumps(everyone))
"""


@pytest.mark.mpi
@pytest.mark.parametrize("np_, per_group", [(3, 1), (4, 2)])
def test_task_farm_hands_out_every_task_once_longest_first(np_, per_group):
    mpiexec = shutil.which("mpiexec")
    if mpiexec is None:
        pytest.skip("mpiexec not found")
    env = dict(os.environ, **MPI_ENV, PYTHONPATH=ROOT)
    proc = subprocess.run([mpiexec, "-n", str(np_), sys.executable, "-c", FARM_SCRIPT,
                           str(per_group)], cwd=ROOT, env=env, capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    ranks = json.loads(proc.stdout.strip().splitlines()[-1])
    assert len(ranks) == np_
    assert [r["group"] for r in ranks] == [i // per_group for i in range(np_)]
    assert [r["leader"] for r in ranks] == [i % per_group == 0 for i in range(np_)]
    # Ties keep the list order; every rank of a group runs the group's tasks.
    assert all(r["order"] == ["t1", "t3", "t6", "t4", "t0", "t5", "t2"] for r in ranks)
    assert all(r["same_in_group"] for r in ranks)
    taken = sorted(k for r in ranks if r["leader"] for k, _ in r["mine"])
    assert taken == list(range(7))  # each task to exactly one group
    # The caller's slot: every leader added 10 per task, seen the same on every rank.
    assert all(r["total"] == 70 for r in ranks)


def test_task_farm_refuses_groups_that_do_not_divide_the_ranks():
    from mpi4py import MPI

    from pnm_petsc.running.farm import TaskFarm

    with pytest.raises(ValueError, match="do not divide"):
        TaskFarm(MPI.COMM_WORLD, [], ranks_per_group=MPI.COMM_WORLD.size + 1)


# ------------------------------------------------------------------ fault isolation
LAUNCHED = """
name = "iso"
base = "small"
realizations = 2
study_seed = 4
[set]
Nx = {n}
Ny = {n}
snapshot_pv = 0
[grid]
lam = [0.3, 0.6]
"""


def _children(pid):
    """Pids of the processes whose parent is ``pid`` (from /proc)."""
    out = []
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                with open(f"/proc/{d}/stat") as fh:
                    stat = fh.read()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                out.append(int(d))
    return out


def _wait_for(cond, what, timeout=120):
    """Until ``cond()`` is true (a condition, polled; ``timeout`` only bounds a bug)."""
    import time

    t0 = time.monotonic()
    while not cond():
        assert time.monotonic() - t0 < timeout, f"gave up waiting for {what}"
        time.sleep(0.05)


def _rank_of(line, out, run_id):
    """A rank of the job announced by a launcher line ``<run_id> started (pid N)``, once
    its run file is open (the run is on its way)."""
    pid = int(line.rsplit("pid ", 1)[1].rstrip(")\n"))
    _wait_for(lambda: os.path.exists(os.path.join(out, "runs", f"{run_id}.h5.partial")),
              f"{run_id} to start")
    ranks = _children(pid)
    assert ranks, f"no rank of {run_id}"
    return ranks[0]


@pytest.mark.mpi
def test_a_killed_rank_and_a_hung_one_fail_only_their_runs(tmp_path):
    """Two 2-rank runs at a time, each its own mpiexec: kill -9 a rank of the first, stop a
    rank of the second (its partner then waits in a collective for ever); both fail alone,
    the second at the per-run time limit, and the other runs complete."""
    import signal

    path = tmp_path / "iso.toml"
    path.write_text(LAUNCHED.format(n=40))
    out = str(tmp_path / "out")
    env = dict(os.environ, **MPI_ENV)
    env["PYTHONPATH"] = ROOT + os.pathsep + env.get("PYTHONPATH", "")
    proc = subprocess.Popen([sys.executable, "-m", "pnm_petsc", "study", str(path), "--out", out,
                             "--launcher", "mpiexec", "--ranks-per-run", "2", "--jobs", "2",
                             "--run-time-limit", "60"], cwd=ROOT, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    lines = []
    for line in proc.stdout:
        lines.append(line)
        if line.startswith("p000_r00 started"):
            os.kill(_rank_of(line, out, "p000_r00"), signal.SIGKILL)
        elif line.startswith("p000_r01 started"):
            os.kill(_rank_of(line, out, "p000_r01"), signal.SIGSTOP)
    _, err = proc.communicate(timeout=300)
    text = "".join(lines)
    assert proc.returncode == 3, text + err
    rows = {r["run_id"]: r for r in _index(out)}
    assert rows["p000_r00"]["status"] == "failed"
    assert "crashed: its job ended with" in rows["p000_r00"]["error"]
    assert rows["p000_r01"]["status"] == "failed"
    assert "past the per-run time limit of 60 s" in rows["p000_r01"]["error"]
    assert [rows[k]["status"] for k in ("p001_r00", "p001_r01")] == ["complete"] * 2
    assert "4 of 4 runs to do" in text
    with open(os.path.join(out, "runs", "p000_r00.log")) as fh:
        assert "--only 0" in fh.read()
    # A rerun skips the failed runs as the farm does.
    again = subprocess.run(proc.args, cwd=ROOT, env=env, capture_output=True, text=True,
                           timeout=120)
    assert again.returncode == 3 and "0 of 4 runs to do" in again.stdout


def test_launcher_options_are_checked_before_anything_starts(tmp_path):
    path = tmp_path / "iso.toml"
    path.write_text(LAUNCHED.format(n=10))
    for args, word in ((["--launcher", "qsub"], "--launcher must be one of mpiexec, srun"),
                       (["--launcher", "mpiexec", "--jobs", "0"], "--jobs must be >= 1"),
                       (["--launcher", "mpiexec", "--run-time-limit", "-1"],
                        "--run-time-limit must be >= 0"),
                       (["--launcher", "mpiexec", "--only", "1"], "--only runs one")):
        proc = run_cli(["study", str(path), "--out", str(tmp_path / "o"), *args], check=False)
        assert proc.returncode == 2 and word in proc.stderr, proc.stderr
        assert not (tmp_path / "o").exists()


def test_same_keys_follow_a_swept_one(tmp_path):
    path = tmp_path / "same.toml"
    path.write_text(LAUNCHED.format(n=10).replace("lam = [0.3, 0.6]", "Nx = [8, 12]")
                    .replace("Nx = 10\nNy = 10\n", "") + '[same]\nNy = "Nx"\n')
    study = load_study(str(path))
    assert [(r.cfg.Nx, r.cfg.Ny) for r in study.runs] == [(8, 8), (8, 8), (12, 12), (12, 12)]
    assert study.keys == ["Nx"]
    for same, word in (('Ny = "lam"', "not a swept key of [grid]"),
                       ('Nx = "Nx"', "also in [grid] or [set]"),
                       ('bogus = "Nx"', "not a configuration key")):
        path.write_text(LAUNCHED.format(n=10).replace("lam = [0.3, 0.6]", "Nx = [8, 12]")
                        .replace("Nx = 10\nNy = 10\n", "") + f"[same]\n{same}\n")
        with pytest.raises(Exception, match=re.escape(word)):
            load_study(str(path))
