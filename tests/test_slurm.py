"""The batch scripts of ``runs/cluster/`` under a real SLURM: a one-node cluster on localhost.

``make test-slurm`` runs this module inside ``runs/cluster/localhost/cluster.sh run``, which
installs Debian's slurm-wlm and munge if missing, starts munged, slurmctld and slurmd with
their state in a temporary directory, exports ``SLURM_CONF`` and ``PNM_SLURM_LOCALHOST``,
and stops the daemons afterwards. Without that cluster every test here is skipped (so the
plain ``make test`` skips them). The tests submit the real scripts with ``sbatch`` from the
repository root, wait for events (a line in the job's log, the job's state in ``scontrol``),
never for fixed times, and compare the run files with uninterrupted runs dataset by
dataset, as ``tests/test_restart.py`` does.
"""

import csv
import os
import re
import signal
import subprocess
import sys
import time

import h5py
import pytest
from conftest import MPI_ENV, ROOT, run_cli

CLUSTER = os.environ.get("PNM_SLURM_LOCALHOST")
pytestmark = [
    pytest.mark.slurm,
    pytest.mark.skipif(not CLUSTER, reason="needs the one-node SLURM of `make test-slurm`"),
]

# Job states after which a job does nothing more (a requeued job is PENDING in between).
FINAL = {"COMPLETED", "FAILED", "CANCELLED", "TIMEOUT", "NODE_FAIL", "OUT_OF_MEMORY",
         "BOOT_FAIL", "DEADLINE", "PREEMPTED"}
# Deadlines for events: generous, the machine may be shared by other test runs.
START_S = 180    # a job starts and its run prints its first line
RUN_S = 600      # a short run (a few seconds when the machine is idle) ends
CHAIN_S = 1500   # the chain of one-minute jobs finishes

# The cases are bounded by max_steps, not by percolation, so that their length follows
# the cost of a step and not how many pores a step fills (which model defaults may change).
CASE = "runs/cases/small.toml"
# The chain: case A on 128 x 128 for 1500 steps, about 75 s on one idle core (it must
# outlast the first signal, at most 50 s in).
CHAIN = ["--set", "Nx=128", "--set", "Ny=128", "--set", "max_steps=1500",
         "--set", "snapshot_pv=0.1", "--set", "checkpoint_every_s=0"]
# 2-rank runs: 64 x 64 for 400 steps, about 10 s on 2 idle cores. SLURM sends the script's
# --signal=USR1@300 330 s before the end at the latest, so --time=30 keeps it away.
SMALL = ("--set Nx=64 --set Ny=64 --set lam=0.4 --set seed=9 --set max_steps=400 "
         "--set checkpoint_every_s=0")
LONG = ["--time=30"]
# 4 one-rank runs of a few seconds each.
STUDY = """
name = "slurm"
base = "small"
realizations = 2
study_seed = 5
[set]
Nx = 48
Ny = 48
max_steps = 300
snapshot_pv = 0
[grid]
E_star = [500e3, 5e6]
"""


# ------------------------------------------------------------------ helpers
def _env(**extra):
    """The submitting environment (sbatch exports it to the job, and so to requeued ones)."""
    env = dict(os.environ, **MPI_ENV)
    env.update(PNM_PETSC_PYTHON=sys.executable, PNM_SRUN_OPTS="--mpi=pmix",
               PYTHONPATH=ROOT + os.pathsep + env.get("PYTHONPATH", ""))
    env.update({k: str(v) for k, v in extra.items()})
    return env


def _sbatch(script, tmp_path, *args, opts=(), output="%x-%j.out", **env):
    """Submit ``runs/cluster/SCRIPT`` from the repository root; its job id."""
    cmd = ["sbatch", "--parsable", f"--output={tmp_path}/{output}", *opts,
           f"runs/cluster/{script}", *map(str, args)]
    proc = subprocess.run(cmd, cwd=ROOT, env=_env(**env), capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 0, f"{' '.join(cmd)}: {proc.stderr}"
    return int(proc.stdout.strip().split(";")[0])


def _jobs(jobid):
    """``scontrol show job -o``: one dict per job (per task of an array)."""
    proc = subprocess.run(["scontrol", "show", "job", "-o", str(jobid)], capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    return [dict(re.findall(r"(\S+?)=(\S*)", line)) for line in proc.stdout.splitlines()
            if line.strip()]


def _job(jobid):
    (job,) = _jobs(jobid)
    return job


def _diagnostics(*logs):
    text = subprocess.run(["squeue"], capture_output=True, text=True).stdout
    for log in logs:
        if os.path.exists(log):
            with open(log) as fh:
                text += f"\n--- {log}:\n" + fh.read()[-3000:]
    return text


def _wait(what, timeout, check, *logs):
    """Poll ``check()`` until it returns something true; fail after ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while True:
        result = check()
        if result:
            return result
        if time.monotonic() > deadline:
            pytest.fail(f"no {what} after {timeout} s\n{_diagnostics(*logs)}")
        time.sleep(0.5)


def _read(path):
    if not os.path.exists(path):
        return ""
    with open(path) as fh:
        return fh.read()


def _wait_line(log, pattern, timeout=START_S, count=1):
    """Wait until ``pattern`` (a regex) occurs ``count`` times in the log."""
    return _wait(f"{count} x '{pattern}' in {log}", timeout,
                 lambda: len(re.findall(pattern, _read(log), re.M)) >= count, log)


def _wait_final(jobid, log, timeout=RUN_S):
    """Wait until the job is over (not only between two of its requeued runs)."""
    def over():
        job = _job(jobid)
        return job if job["JobState"] in FINAL else None

    return _wait(f"end of job {jobid}", timeout, over, log)


def _scancel(*args):
    proc = subprocess.run(["scancel", *map(str, args)], capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 0, proc.stderr


def _seconds(stamp):
    """Seconds since the epoch of a script's ``YYYY-MM-DD HH:MM:SS`` time stamp."""
    return time.mktime(time.strptime(stamp, "%Y-%m-%d %H:%M:%S"))


def _same_run(a, b):
    """Every dataset and attribute equal to 1e-10, as tests/test_restart.py compares an
    exact restart with an uninterrupted run (imported here, so that ``make test`` collects
    this module even if that one changes)."""
    from test_restart import SKIP_SERIES, _compare

    _compare(a, b, rtol=1e-10, skip=SKIP_SERIES)


def _status(path):
    with h5py.File(path, "r") as f:
        return str(f["summary"].attrs["status"]), int(f["provenance"].attrs.get("restarts", 0))


@pytest.fixture(scope="module")
def reference2(tmp_path_factory):
    """The 2-rank case, uninterrupted, under mpiexec."""
    out = tmp_path_factory.mktemp("ref2") / "ref.h5"
    run_cli(["run", CASE, *SMALL.split(), "--progress", "0", "--out", str(out)], np=2,
            timeout=RUN_S)
    return out


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    """A 4-run study file and the study.h5 of its 2-rank mpiexec farm."""
    tmp = tmp_path_factory.mktemp("study")
    path = tmp / "slurm.toml"
    path.write_text(STUDY)
    run_cli(["study", str(path), "--out", str(tmp / "mpiexec")], np=2, timeout=RUN_S)
    return path, tmp / "mpiexec" / "study.h5"


# ------------------------------------------------------------------ slurm-run.sh
def test_chain_keeps_its_options_and_equals_an_uninterrupted_run(tmp_path):
    """The run is longer than its one-minute --time: each job is signalled, checkpoints and
    requeues itself with the options given to sbatch (1 task, not the script's 4; the same
    --time and --signal), until the run is done: two or three jobs on an idle core, more
    when the machine is loaded. SLURM checks every 30 s and sends USR1@10 at the first
    check with at most 40 s left: the first job 20 to 50 s in, and then (a requeued job
    starts 11 to 16 s after a check) 45 to 50 s in."""
    out, ref = tmp_path / "chain.h5", tmp_path / "ref.h5"
    # The uninterrupted run, beside the chain on the node's other core.
    reference = subprocess.Popen(
        [sys.executable, "-m", "pnm_petsc", "run", CASE, *CHAIN, "--progress", "0",
         "--out", str(ref)], cwd=ROOT, env=_env(), stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT, text=True)
    try:
        jobid = _sbatch("slurm-run.sh", tmp_path, opts=["--ntasks=1", "--time=1",
                                                        "--signal=USR1@10", "--job-name=chain"],
                        PNM_CASE=CASE, PNM_OUT=out, PNM_RUN_ARGS=" ".join(CHAIN),
                        PNM_MAX_RESUBMITS=100)
        log = str(tmp_path / f"chain-{jobid}.out")
        job = _wait_final(jobid, log, timeout=CHAIN_S)
        stdout, _ = reference.communicate(timeout=RUN_S)
    finally:
        if reference.poll() is None:
            reference.kill()
    assert reference.returncode == 0, stdout
    text = _read(log)
    assert job["JobState"] == "COMPLETED" and job["ExitCode"] == "0:0", text
    restarts = int(job["Restarts"])
    assert restarts >= 1, f"the run fitted in one job: make CHAIN longer\n{text}"
    # The requeued job kept the command line's options, not the script's #SBATCH lines.
    assert job["NumTasks"] == "1" and job["TimeLimit"] == "00:01:00", job
    # Every job but the last checkpointed on SLURM's SIGUSR1 and requeued itself, before
    # the time limit's kill.
    assert len(re.findall(r"^SIGUSR1 received: checkpoint written", text, re.M)) == restarts
    assert len(re.findall(r"checkpointed: requeueing \(resubmission", text)) == restarts
    assert "TIME LIMIT" not in text and "SIGTERM" not in text, text
    # Each job that requeued itself did so within its minute (the script's time stamps).
    stamps = re.findall(r"^(\S+ \S+) job \d+: (new run|resubmission \d+, resuming|"
                        r"checkpointed: requeueing)", text, re.M)
    starts = [_seconds(t) for t, what in stamps if not what.startswith("checkpointed")]
    ends = [_seconds(t) for t, what in stamps if what.startswith("checkpointed")]
    assert len(starts) == restarts + 1 and len(ends) == restarts, stamps
    assert all(0 < end - start < 60 for start, end in zip(starts, ends, strict=False)), stamps
    assert len(re.findall(r"job \d+: resubmission \d+, resuming", text)) == restarts
    assert _status(out) == ("complete", restarts)
    _same_run(out, ref)


def test_scancel_signal_term_requeues_until_max_resubmits(reference2, tmp_path):
    """``scancel --signal=TERM`` (and ``--signal=USR1``) signals the ranks only, as
    ``--signal`` before the wall time does: the run checkpoints and the job requeues itself;
    after MAX_RESUBMITS requeues it stops, and ``sbatch ... slurm-run.sh N`` resumes it."""
    out = tmp_path / "run.h5"
    env = dict(PNM_CASE=CASE, PNM_OUT=out, PNM_RUN_ARGS=f"{SMALL} --progress 0.5",
               PNM_MAX_RESUBMITS=1)
    opts = ["--ntasks=2", "--job-name=term", *LONG]
    jobid = _sbatch("slurm-run.sh", tmp_path, opts=opts, **env)
    log = str(tmp_path / f"term-{jobid}.out")
    _wait_line(log, r"^ +\d+ +\d")  # a progress line: the run is stepping
    _scancel("--signal=TERM", jobid)
    _wait_line(log, r"^SIGTERM received: checkpoint written at step")
    _wait_line(log, r"checkpointed: requeueing \(resubmission 1\)")
    _wait_line(log, r"continuing .* from step")  # the requeued job restarts the run
    assert _job(jobid)["Restarts"] == "1"
    _scancel("--signal=USR1", jobid)
    job = _wait_final(jobid, log)
    text = _read(log)
    assert "SIGUSR1 received: checkpoint written" in text, text
    assert "1 resubmissions reached MAX_RESUBMITS=1: not requeued" in text, text
    assert job["JobState"] == "FAILED" and job["ExitCode"] == "4:0", job
    assert job["Restarts"] == "1" and job["NumTasks"] == "2", job
    assert _status(out) == ("checkpoint", 1)
    # Resume by hand, as the message says: a new job; the count > 0 means --restart.
    jobid = _sbatch("slurm-run.sh", tmp_path, 2, opts=opts, **env)
    log = str(tmp_path / f"term-{jobid}.out")
    job = _wait_final(jobid, log)
    assert job["JobState"] == "COMPLETED", _read(log)
    assert "resubmission 2, resuming" in _read(log)
    assert _status(out) == ("complete", 2)
    _same_run(out, reference2)


def test_plain_scancel_checkpoints_and_stops(reference2, tmp_path):
    """A plain ``scancel`` (like the wall-time kill) sends SIGTERM to the ranks and the
    script, and SIGKILL KillWait (30 s) later: the run checkpoints, the job is not
    requeued, the run file is intact, and ``sbatch ... slurm-run.sh 1`` completes it."""
    out = tmp_path / "run.h5"
    env = dict(PNM_CASE=CASE, PNM_OUT=out, PNM_RUN_ARGS=f"{SMALL} --progress 0.5")
    opts = ["--ntasks=2", "--job-name=cancel", *LONG]
    jobid = _sbatch("slurm-run.sh", tmp_path, opts=opts, **env)
    log = str(tmp_path / f"cancel-{jobid}.out")
    _wait_line(log, r"^ +\d+ +\d")
    _scancel(jobid)
    job = _wait_final(jobid, log)
    _wait_line(log, r"checkpointed on SIGTERM .*: not requeued")
    text = _read(log)
    assert job["JobState"] == "CANCELLED" and job["Restarts"] == "0", job
    assert "SIGTERM received: checkpoint written at step" in text, text
    assert not os.path.exists(f"{out}.partial")
    assert _status(out) == ("checkpoint", 0)
    jobid = _sbatch("slurm-run.sh", tmp_path, 1, opts=opts, **env)
    log = str(tmp_path / f"cancel-{jobid}.out")
    job = _wait_final(jobid, log)
    assert job["JobState"] == "COMPLETED", _read(log)
    assert _status(out) == ("complete", 1)
    _same_run(out, reference2)


def test_bad_input_is_not_requeued(tmp_path):
    """A configuration error exits 2 before MPI starts: the job fails and stays failed."""
    jobid = _sbatch("slurm-run.sh", tmp_path, opts=["--ntasks=2", "--job-name=bad", *LONG],
                    PNM_CASE=CASE, PNM_OUT=tmp_path / "bad.h5", PNM_RUN_ARGS="--set Nx=3")
    log = str(tmp_path / f"bad-{jobid}.out")
    job = _wait_final(jobid, log)
    _wait_line(log, r"exit status 2: not requeued")
    assert job["JobState"] == "FAILED" and job["ExitCode"] == "2:0", job
    assert job["Restarts"] == "0" and "Nx" in _read(log)
    assert not os.path.exists(tmp_path / "bad.h5")


# ------------------------------------------------------------------ studies
def test_slurm_study_srun_farm_equals_the_mpiexec_farm(study, tmp_path):
    """One srun task farm over the job's 2 tasks (given on the command line, overriding the
    script's 2 nodes x 64 tasks) runs the study as ``mpiexec -n 2`` does, and aggregates."""
    path, reference = study
    out = tmp_path / "srun"
    jobid = _sbatch("slurm-study.sh", tmp_path, opts=["--ntasks=2", "--nodes=1",
                                                      "--job-name=study", *LONG],
                    PNM_STUDY=path, PNM_OUT=out, PNM_RANKS_PER_RUN=1, PNM_ISOLATE=0)
    log = str(tmp_path / f"study-{jobid}.out")
    job = _wait_final(jobid, log)
    assert job["JobState"] == "COMPLETED" and job["NumTasks"] == "2", _read(log)
    assert "2 group(s) of 1" in _read(log)  # one farm over the job's 2 tasks
    assert (out / "aggregate.csv").is_file()
    _same_run(out / "study.h5", reference)


def _rank_of_run(out, k):
    """The pid of a rank of run ``k`` of the study writing to ``out`` (its srun step's
    ``python ... study ... --only k``, not the srun client), or None."""
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            with open(f"/proc/{d}/cmdline", "rb") as fh:
                argv = fh.read().decode(errors="replace").split("\0")
        except OSError:
            continue
        if ("--only" in argv and argv[argv.index("--only") + 1] == str(k)
                and str(out) in argv and "srun" not in os.path.basename(argv[0])
                and "pnm_petsc" in argv):
            return int(d)
    return None


def test_slurm_study_isolated_a_killed_rank_fails_its_run_alone(tmp_path):
    """The default of slurm-study.sh: each run its own srun step. kill -9 of one rank of a
    2-rank run leaves that run failed and every other run complete, in one job."""
    path = tmp_path / "iso.toml"
    path.write_text(STUDY.replace('name = "slurm"', 'name = "iso"'))
    out = tmp_path / "iso"
    jobid = _sbatch("slurm-study.sh", tmp_path, opts=["--ntasks=2", "--nodes=1",
                                                      "--job-name=iso", *LONG],
                    PNM_STUDY=path, PNM_OUT=out, PNM_RANKS_PER_RUN=2)
    log = str(tmp_path / f"iso-{jobid}.out")
    partial = out / "runs" / "p000_r00.h5.partial"
    _wait("run 0 in progress", START_S, partial.exists, log)
    pid = _wait("a rank of run 0", START_S, lambda: _rank_of_run(out, 0), log)
    os.kill(pid, signal.SIGKILL)
    job = _wait_final(jobid, log)
    text = _read(log)
    assert job["JobState"] == "FAILED" and job["ExitCode"].startswith("3:"), text
    with open(out / "index.csv") as fh:
        rows = {r["run_id"]: r for r in csv.DictReader(fh)}
    assert rows["p000_r00"]["status"] == "failed", text
    assert "crashed: its job ended with" in rows["p000_r00"]["error"]
    assert [r["status"] for k, r in sorted(rows.items()) if k != "p000_r00"] == \
        ["complete"] * 3, text
    assert "srun --ntasks=2 --exact" in (out / "runs" / "p000_r00.log").read_text()
    assert (out / "aggregate.csv").is_file()


def test_slurm_array_index_equals_the_mpiexec_farm(study, tmp_path):
    """One array task per run; task 0 is signalled mid-run (``scancel --signal=USR1``),
    checkpoints and requeues itself alone; the index built afterwards equals the farm's."""
    path, reference = study
    out = tmp_path / "array"
    arrayid = _sbatch("slurm-array.sh", tmp_path, opts=["--array=0-3", "--ntasks=1",
                                                        "--job-name=array", *LONG],
                      output="%x-%A_%a.out", PNM_STUDY=path, PNM_OUT=out)
    log0 = str(tmp_path / f"array-{arrayid}_0.out")
    # Run 0's file is being written: the run is stepping.
    partial = out / "runs" / "p000_r00.h5.partial"
    _wait("run 0 in progress", START_S, partial.exists, log0)
    # Signal task 0's step by the task's own job id: "scancel --signal=USR1 ARRAYID_0"
    # signals it too, but while other tasks are pending it exits 229 ("Job can not be
    # altered now, try again later") and retries for seconds, which may hit the requeued task.
    task0 = _job(f"{arrayid}_0")
    assert task0["ArrayTaskId"] == "0" and task0["JobState"] == "RUNNING", task0
    _scancel("--signal=USR1", f"{task0['JobId']}.0")

    def all_over():
        tasks = _jobs(arrayid)
        done = len(tasks) == 4 and all(t["JobState"] in FINAL for t in tasks)
        return tasks if done else None

    tasks = _wait("end of the array", RUN_S, all_over, log0)
    by_task = {int(t["ArrayTaskId"]): t for t in tasks}
    text = _read(log0)
    assert all(t["JobState"] == "COMPLETED" for t in tasks), tasks
    assert "checkpointed: requeueing run 0 (resubmission 1)" in text, text
    assert by_task[0]["Restarts"] == "1", by_task[0]
    assert [by_task[k]["Restarts"] for k in (1, 2, 3)] == ["0", "0", "0"]
    # The plain command on the login node builds the index (every run is complete).
    run_cli(["study", str(path), "--out", str(out)], timeout=RUN_S)
    _same_run(out / "study.h5", reference)
