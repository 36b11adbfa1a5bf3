"""The batch scripts in ``runs/cluster/``: syntax, directives, and dry executions.

A dry execution runs a script with ``bash`` in a fake environment: ``sbatch``, ``srun``,
``scontrol``, ``qsub``, ``mpiexec`` and the Python (``PNM_PETSC_PYTHON``) are stub
executables first on PATH that log their arguments and return a chosen status, so the
resubmission logic is exercised without a batch system. One test lets the stub ``srun``
execute its command, so the command lines the script builds go through the real
``python -m pnm_petsc``. The SLURM scripts against a real SLURM: ``tests/test_slurm.py``.
"""

import os
import re
import shutil
import signal
import subprocess
import sys
import time

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CLUSTER = os.path.join(ROOT, "runs", "cluster")
SCRIPTS = ("slurm-run.sh", "slurm-study.sh", "slurm-array.sh", "pbs-study.sh")

# A stub logs "name<TAB>arg1<TAB>arg2..." to $STUB_LOG and exits with $STUB_<NAME>_STATUS.
# Modes ($STUB_<NAME>_MODE): "exec" runs its arguments (a launcher that works);
# "signal" waits up to 20 s: SIGUSR1 -> exit 4 (checkpointed), SIGTERM -> exit
# $STUB_<NAME>_TERM_STATUS (default 1, as OpenMPI's mpiexec after forwarding SIGTERM;
# srun returns the ranks' 4), else exit 0.
STUB = r"""#!/bin/bash
name=$(basename "$0")
var=$(echo "$name" | tr '[:lower:]-' '[:upper:]_')
{ printf '%s' "$name"; printf '\t%s' "$@"; printf '\n'; } >> "$STUB_LOG"
mode_var="STUB_${var}_MODE"; status_var="STUB_${var}_STATUS"; term_var="STUB_${var}_TERM_STATUS"
mode=${!mode_var:-}
if [ "$mode" = exec ]; then
    exec "$@"
elif [ "$mode" = signal ]; then
    trap 'echo "$name got USR1" >> "$STUB_LOG"; exit 4' USR1
    trap 'echo "$name got TERM" >> "$STUB_LOG"; exit "${!term_var:-1}"' TERM
    for _ in $(seq 200); do sleep 0.1; done
    exit 0
fi
exit "${!status_var:-0}"
"""


def _path(name):
    return os.path.join(CLUSTER, name)


def _text(name):
    with open(_path(name), encoding="utf-8") as fh:
        return fh.read()


@pytest.fixture
def fake(tmp_path):
    """``run(script, *args, **env) -> (proc, calls)`` with stubs first on PATH."""
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    for name in ("sbatch", "srun", "scontrol", "qsub", "mpiexec", "python-stub"):
        (bin_dir / name).write_text(STUB)
        (bin_dir / name).chmod(0o755)
    log = tmp_path / "calls.log"
    work = tmp_path / "work"
    work.mkdir()
    base = {
        "PATH": f"{bin_dir}{os.pathsep}{os.environ['PATH']}",
        "HOME": str(tmp_path), "STUB_LOG": str(log),
        "PNM_PETSC_PYTHON": "python-stub", "PNM_WORKDIR": str(work),
        "SLURM_JOB_ID": "1234", "SLURM_NTASKS": "4",
    }

    def calls():
        if not log.exists():
            return []
        return [ln.split("\t") for ln in log.read_text().splitlines()]

    def run(script, *args, background=False, **env):
        full = dict(base, **{k: str(v) for k, v in env.items()})
        cmd = ["bash", _path(script), *map(str, args)]
        if background:
            return subprocess.Popen(cmd, env=full, cwd=str(work), stdout=subprocess.PIPE,
                                    stderr=subprocess.PIPE, text=True,
                                    start_new_session=True)
        proc = subprocess.run(cmd, env=full, cwd=str(work), capture_output=True, text=True,
                              timeout=60)
        return proc, calls()

    run.calls = calls
    run.tmp = tmp_path
    return run


def _named(calls, name):
    return [c[1:] for c in calls if c[0] == name]


def _after(args, flag):
    return args[args.index(flag) + 1]


# ------------------------------------------------------------------ static checks
@pytest.mark.parametrize("name", SCRIPTS)
def test_syntax(name):
    proc = subprocess.run(["bash", "-n", _path(name)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert _text(name).startswith("#!/bin/bash\n")


@pytest.mark.parametrize("name", SCRIPTS)
def test_shellcheck(name):
    if shutil.which("shellcheck") is None:
        pytest.skip("shellcheck is not installed (apt-get install shellcheck)")
    proc = subprocess.run(["shellcheck", "-s", "bash", _path(name)], capture_output=True,
                          text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_localhost_cluster_script():
    """The one-node SLURM of ``make test-slurm``: syntax, shellcheck and its usage line."""
    path = os.path.join(CLUSTER, "localhost", "cluster.sh")
    assert subprocess.run(["bash", "-n", path]).returncode == 0
    if shutil.which("shellcheck"):
        proc = subprocess.run(["shellcheck", "-s", "bash", path], capture_output=True,
                              text=True)
        assert proc.returncode == 0, proc.stdout + proc.stderr
    proc = subprocess.run(["bash", path], capture_output=True, text=True)
    assert proc.returncode == 1 and "usage:" in proc.stderr


@pytest.mark.parametrize("name", SCRIPTS)
def test_directives(name):
    text = _text(name)
    assert "PNM_PETSC_PYTHON" in text and "MAX_RESUBMITS" in text
    if name.startswith("slurm"):
        assert re.search(r"^#SBATCH --signal=USR1@\d+$", text, re.M)
        assert re.search(r"^#SBATCH --time=", text, re.M)
        # A checkpointed job requeues itself: it keeps every option given to sbatch.
        assert re.search(r"^#SBATCH --requeue$", text, re.M)
        assert re.search(r"^#SBATCH --open-mode=append$", text, re.M)
        assert re.search(r"^\s*srun ", text, re.M)
        assert re.search(r"^\s*scontrol requeue ", text, re.M) and "SLURM_RESTART_COUNT" in text
    else:
        assert re.search(r"^#PBS -l walltime=", text, re.M)
        assert re.search(r"^#PBS -l nodes=", text, re.M)
        assert re.search(r"^\s*mpiexec ", text, re.M) and "qsub " in text and "USR1" in text
    if name == "slurm-run.sh":
        assert "--restart" in text and "-m pnm_petsc run " in text
    else:
        assert "-m pnm_petsc study" in text and "--ranks-per-run" in text
    if name == "slurm-array.sh":
        assert re.search(r"^#SBATCH --array=0-\d+$", text, re.M)
        assert "--only" in text and "SLURM_ARRAY_TASK_ID" in text and "--dry-run" in text


@pytest.mark.parametrize("name", SCRIPTS)
def test_every_setting_is_commented(name):
    """Each line a user edits (a directive or a setting) has a comment above it."""
    lines = _text(name).splitlines()
    checked = 0
    for k, line in enumerate(lines):
        directive = re.match(r"#(SBATCH|PBS) ", line)
        setting = re.match(r"[A-Z_]+=\$\{PNM_", line)
        if not (directive or setting):
            continue
        checked += 1
        j = k - 1
        while directive and re.match(r"#(SBATCH|PBS) ", lines[j]):
            j -= 1  # a group of directives under one comment
        assert lines[j].startswith("# ") and len(lines[j]) > 10, f"{name}:{k + 1}: {line}"
    assert checked >= 8


# ------------------------------------------------------------------ slurm-run.sh
REQUEUE = [["requeue", "1234"]]  # scontrol requeue of the job's own id (SLURM_JOB_ID)


def test_slurm_run_done_no_resubmission(fake):
    proc, calls = fake("slurm-run.sh", PNM_CASE="runs/cases/B.toml", PNM_OUT="out/B.h5",
                       PNM_RUN_ARGS="--set lam=0.5 --set seed=3",
                       PNM_PETSC_ARGS="-pressure_pc_type gamg")
    assert proc.returncode == 0, proc.stderr
    (srun,) = _named(calls, "srun")
    assert srun == ["python-stub", "-m", "pnm_petsc", "run", "runs/cases/B.toml", "--set",
                    "lam=0.5", "--set", "seed=3", "--out", "out/B.h5", "-pressure_pc_type",
                    "gamg"]
    assert _named(calls, "scontrol") == [] and _named(calls, "sbatch") == []


@pytest.mark.parametrize("status", [2, 3, 1])
def test_slurm_run_failure_is_not_resubmitted(fake, status):
    proc, calls = fake("slurm-run.sh", STUB_SRUN_STATUS=status)
    assert proc.returncode == status
    assert len(_named(calls, "srun")) == 1 and _named(calls, "scontrol") == []
    assert f"exit status {status}: not requeued" in proc.stderr


def test_slurm_run_checkpointed_requeues_and_restarts(fake):
    proc, calls = fake("slurm-run.sh", STUB_SRUN_STATUS=4, PNM_OUT="out/A.h5")
    assert proc.returncode == 4
    assert "run" in _named(calls, "srun")[0]
    assert _named(calls, "scontrol") == REQUEUE and _named(calls, "sbatch") == []
    assert "requeueing (resubmission 1)" in proc.stdout
    # The requeued job (SLURM_RESTART_COUNT=1): --restart the run file, no configuration
    # keys, PETSc options kept.
    (fake.tmp / "work" / "out").mkdir()
    (fake.tmp / "work" / "out" / "A.h5").write_bytes(b"")
    proc, calls = fake("slurm-run.sh", SLURM_RESTART_COUNT=1, STUB_SRUN_STATUS=0,
                       PNM_OUT="out/A.h5", PNM_RUN_ARGS="--set lam=0.5",
                       PNM_PETSC_ARGS="-log_view")
    assert proc.returncode == 0
    srun = _named(calls, "srun")[-1]
    assert srun == ["python-stub", "-m", "pnm_petsc", "--restart", "out/A.h5", "-log_view"]
    assert len(_named(calls, "scontrol")) == 1  # only the first job's
    # The count is the argument (a resume by hand) plus SLURM's restarts; at the cap, stop.
    proc, calls = fake("slurm-run.sh", 7, SLURM_RESTART_COUNT=2, STUB_SRUN_STATUS=4)
    assert proc.returncode == 4 and "requeueing (resubmission 10)" in proc.stdout
    n = len(_named(calls, "scontrol"))
    proc, calls = fake("slurm-run.sh", 1, SLURM_RESTART_COUNT=2, STUB_SRUN_STATUS=4,
                       PNM_MAX_RESUBMITS=3)
    assert proc.returncode == 4 and len(_named(calls, "scontrol")) == n
    assert "MAX_RESUBMITS=3" in proc.stderr and "slurm-run.sh 4" in proc.stderr


def test_slurm_run_restart_without_a_run_file_starts_afresh(fake):
    """A job requeued before its first checkpoint (e.g. by SLURM after a node failure)."""
    proc, calls = fake("slurm-run.sh", SLURM_RESTART_COUNT=1, PNM_OUT="out/none.h5")
    assert proc.returncode == 0 and "no out/none.h5 to resume" in proc.stdout
    assert _named(calls, "srun")[0][3] == "run"


def test_slurm_run_sigterm_checkpoints_without_requeue(fake):
    """A plain scancel or the wall-time kill: SIGTERM to the script and the ranks. The
    script waits for srun (its ranks checkpoint: 4) and does not requeue."""
    proc = fake("slurm-run.sh", background=True, STUB_SRUN_MODE="signal",
                STUB_SRUN_TERM_STATUS=4)
    try:
        for _ in range(100):
            if _named(fake.calls(), "srun"):
                break
            time.sleep(0.05)
        time.sleep(0.2)
        os.killpg(proc.pid, signal.SIGTERM)
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert ["srun got TERM"] in fake.calls()
    assert proc.returncode == 4, out + err
    assert "not requeued" in err and _named(fake.calls(), "scontrol") == []


def test_slurm_run_bad_count(fake):
    proc, calls = fake("slurm-run.sh", "x1")
    assert proc.returncode == 2 and "must be a number" in proc.stderr
    assert calls == []


def test_slurm_run_real_command_lines(fake):
    """srun executes its command: the fresh and the restart command lines the script builds
    are accepted by the real ``python -m pnm_petsc``."""
    out = fake.tmp / "real.h5"
    env = dict(STUB_SRUN_MODE="exec", PNM_PETSC_PYTHON=sys.executable, PNM_WORKDIR=ROOT,
               PNM_CASE="runs/cases/small.toml", PNM_OUT=out,
               PNM_RUN_ARGS="--set Nx=10 --set Ny=10 --progress 0",
               PNM_PETSC_ARGS="-pressure_ksp_type cg", OMP_NUM_THREADS=1)
    proc, calls = fake("slurm-run.sh", **env)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert out.exists() and _named(calls, "scontrol") == []
    proc, calls = fake("slurm-run.sh", 1, **env)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "nothing to do" in proc.stdout + proc.stderr
    assert _named(calls, "scontrol") == []


# ------------------------------------------------------------------ slurm-study.sh
def test_slurm_study_isolated(fake):
    """The default: one launcher process in the batch step, each run its own srun step."""
    env = dict(PNM_STUDY="runs/studies/q.toml", PNM_OUT="out/q", PNM_RANKS_PER_RUN=2,
               PNM_SRUN_OPTS="--mpi=pmix", PNM_RUN_TIME_LIMIT=900)
    proc, calls = fake("slurm-study.sh", **env)
    assert proc.returncode == 0, proc.stderr
    assert _named(calls, "srun") == []
    study, aggregate = _named(calls, "python-stub")
    assert study == ["-m", "pnm_petsc", "study", "runs/studies/q.toml", "--ranks-per-run", "2",
                     "--out", "out/q", "--launcher",
                     "srun --ntasks={ranks} --exact --kill-on-bad-exit=1 --mpi=pmix",
                     "--run-time-limit", "900"]
    assert aggregate == ["-m", "pnm_petsc", "aggregate", "out/q"]
    proc, calls = fake("slurm-study.sh", STUB_PYTHON_STUB_STATUS=4, **env)
    assert proc.returncode == 4 and _named(calls, "scontrol") == REQUEUE


def test_slurm_study(fake):
    env = dict(PNM_STUDY="runs/studies/q.toml", PNM_OUT="out/q", PNM_RANKS_PER_RUN=2,
               PNM_ISOLATE=0)
    proc, calls = fake("slurm-study.sh", **env)
    assert proc.returncode == 0, proc.stderr
    (srun,) = _named(calls, "srun")
    assert srun == ["python-stub", "-m", "pnm_petsc", "study", "runs/studies/q.toml",
                    "--ranks-per-run", "2", "--out", "out/q"]
    assert _named(calls, "scontrol") == []
    assert _named(calls, "python-stub") == [["-m", "pnm_petsc", "aggregate", "out/q"]]
    # checkpointed: the same command again in the requeued job, no aggregation yet
    proc, calls = fake("slurm-study.sh", SLURM_RESTART_COUNT=2, STUB_SRUN_STATUS=4, **env)
    assert proc.returncode == 4 and "resubmission 3" in proc.stdout
    assert _named(calls, "scontrol") == REQUEUE
    assert len(_named(calls, "python-stub")) == 1
    assert _named(calls, "srun")[-1] == srun  # resuming = rerunning the same command
    # some runs failed (3): aggregate what is complete, no resubmission
    proc, calls = fake("slurm-study.sh", STUB_SRUN_STATUS=3, PNM_AGGREGATE=1, **env)
    assert proc.returncode == 3 and len(_named(calls, "python-stub")) == 2
    assert len(_named(calls, "scontrol")) == 1
    proc, calls = fake("slurm-study.sh", 20, STUB_SRUN_STATUS=4, **env)
    assert proc.returncode == 4 and len(_named(calls, "scontrol")) == 1
    proc, calls = fake("slurm-study.sh", STUB_SRUN_STATUS=2, **env)
    assert proc.returncode == 2 and len(_named(calls, "python-stub")) == 2


# ------------------------------------------------------------------ slurm-array.sh
def test_slurm_array(fake):
    env = dict(PNM_STUDY="s.toml", PNM_OUT="out/s")
    proc, calls = fake("slurm-array.sh", SLURM_ARRAY_TASK_ID=5, **env)
    assert proc.returncode == 0, proc.stderr
    assert _named(calls, "srun") == [["python-stub", "-m", "pnm_petsc", "study", "s.toml",
                                      "--only", "5", "--ranks-per-run", "4", "--out",
                                      "out/s"]]
    assert _named(calls, "scontrol") == []
    proc, calls = fake("slurm-array.sh", SLURM_ARRAY_TASK_ID=7, SLURM_ARRAY_JOB_ID=1200,
                       STUB_SRUN_STATUS=4, **env)
    assert proc.returncode == 4 and "requeueing run 7 (resubmission 1)" in proc.stdout
    assert _named(calls, "scontrol") == [["requeue", "1200_7"]]  # this task only
    assert _named(calls, "srun")[-1][_named(calls, "srun")[-1].index("--only") + 1] == "7"
    proc, calls = fake("slurm-array.sh", 20, SLURM_ARRAY_TASK_ID=7, STUB_SRUN_STATUS=4, **env)
    assert proc.returncode == 4 and len(_named(calls, "scontrol")) == 1
    assert "sbatch --array=7" in proc.stderr
    proc, calls = fake("slurm-array.sh", **env)  # not an array task
    assert proc.returncode == 2 and "sbatch --array=0-N" in proc.stderr
    assert len(_named(calls, "srun")) == 3


def test_slurm_array_range_comment():
    """The documented way to get N from --dry-run: the last index printed."""
    text = _text("slurm-array.sh")
    awk = re.search(r"awk '([^']+)'", text).group(1)
    dry = "# index run_id seed lam\n0 p000_r00 11 0.1\n1 p000_r01 12 0.1\n2 p001_r00 13 0.5\n"
    proc = subprocess.run(["awk", awk], input=dry, capture_output=True, text=True)
    assert proc.stdout.strip() == "2"


# ------------------------------------------------------------------ pbs-study.sh
def _pbs_env(fake, **extra):
    nodefile = fake.tmp / "nodefile"
    nodefile.write_text("n1\nn1\nn2\n")
    return dict(PBS_NODEFILE=nodefile, PBS_O_WORKDIR=fake.tmp / "work", PNM_STUDY="s.toml",
                PNM_OUT="out/s", PNM_JOB_SCRIPT="/jobs/p.sh", **extra)


def test_pbs_study(fake):
    proc, calls = fake("pbs-study.sh", **_pbs_env(fake))
    assert proc.returncode == 0, proc.stderr
    assert _named(calls, "mpiexec") == [["-n", "3", "python-stub", "-m", "pnm_petsc", "study",
                                         "s.toml", "--ranks-per-run", "1", "--out", "out/s"]]
    assert _named(calls, "qsub") == []
    assert _named(calls, "python-stub") == [["-m", "pnm_petsc", "aggregate", "out/s"]]
    proc, calls = fake("pbs-study.sh", **_pbs_env(fake, STUB_MPIEXEC_STATUS=4,
                                                  PNM_RESUBMIT=4))
    assert proc.returncode == 4
    assert _named(calls, "qsub") == [["-V", "-v", "PNM_RESUBMIT=5", "/jobs/p.sh"]]
    proc, calls = fake("pbs-study.sh", **_pbs_env(fake, STUB_MPIEXEC_STATUS=4,
                                                  PNM_RESUBMIT=20))
    assert proc.returncode == 4 and len(_named(calls, "qsub")) == 1
    proc, calls = fake("pbs-study.sh", **_pbs_env(fake, STUB_MPIEXEC_STATUS=1))
    assert proc.returncode == 1 and len(_named(calls, "qsub")) == 1  # no SIGTERM: a crash


def test_pbs_study_signals_before_the_wall_time(fake):
    """The script's timer sends SIGUSR1 to mpiexec WALLTIME_S - SIGNAL_LEAD_S in."""
    t0 = time.monotonic()
    proc, calls = fake("pbs-study.sh", **_pbs_env(fake, STUB_MPIEXEC_MODE="signal",
                                                  PNM_WALLTIME_S=3, PNM_SIGNAL_LEAD_S=2))
    assert proc.returncode == 4, proc.stdout + proc.stderr
    assert time.monotonic() - t0 < 10
    assert ["mpiexec got USR1"] in calls
    assert _named(calls, "qsub") == [["-V", "-v", "PNM_RESUBMIT=1", "/jobs/p.sh"]]


def test_pbs_study_sigterm_resubmits(fake):
    """PBS's SIGTERM to the job's processes: mpiexec returns 1 and the job resubmits."""
    proc = fake("pbs-study.sh", background=True,
                **_pbs_env(fake, STUB_MPIEXEC_MODE="signal", PNM_WALLTIME_S=3600))
    try:
        for _ in range(100):
            if _named(fake.calls(), "mpiexec"):
                break
            time.sleep(0.05)
        time.sleep(0.2)
        os.killpg(proc.pid, signal.SIGTERM)
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    calls = fake.calls()
    assert ["mpiexec got TERM"] in calls
    assert proc.returncode == 4, out + err
    assert "SIGTERM received" in out
    assert _named(calls, "qsub") == [["-V", "-v", "PNM_RESUBMIT=1", "/jobs/p.sh"]]
