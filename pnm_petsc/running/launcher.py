"""Fault-isolated studies: every run its own MPI job (``study --launcher mpiexec|srun``).

The MPI task farm (:func:`pnm_petsc.running.study.farm`) runs all groups in one MPI job, so a
rank that dies (``kill -9``, a segfault) or hangs in a collective takes the whole study with
it. Here one plain Python process (no MPI, no PETSc) starts each run as its own job, ``R``
ranks by the launcher, ``jobs`` of them at a time, longest first::

    mpiexec -n R python -m pnm_petsc study STUDY.toml --only K --out DIR
    srun --ntasks=R --exact --kill-on-bad-exit=1 python -m pnm_petsc study ... --only K

(the job-array form of a study, which writes one run file and no index). A job that dies
takes only its run: the run file is marked ``failed`` with what happened (the exit code or
the signal, or the per-run time limit for a hung one), and the other runs go on. At the end
this process writes ``index.csv`` and ``study.h5`` as the farm does. SIGTERM or SIGUSR1 are
passed on to the running jobs (each checkpoints, as a single run does), no new job starts,
and the study exits 4; a job that checkpointed on a signal of its own (SLURM's ``--signal``
goes to the job steps) stops the study the same way. Rerunning the command continues.

Every job's output goes to ``DIR/runs/<run_id>.log``.
"""

import os
import queue
import shlex
import signal
import subprocess
import sys
import threading
import time

from ..model.errors import EXIT_CHECKPOINTED, EXIT_OK, EXIT_RUN_FAILED

__all__ = ["LAUNCHERS", "GRACE_S", "JOB_ENV", "launcher_command", "default_jobs", "launch_study"]

#: Launcher templates by name (``{ranks}`` is the ranks of a run); any other value of
#: ``--launcher`` is taken as a command template itself, e.g. ``"mpirun -np {ranks}"``.
LAUNCHERS = {
    "mpiexec": "mpiexec -n {ranks}",
    # --exact: the step takes only its own tasks' CPUs, so that steps run side by side;
    # --kill-on-bad-exit: a task that dies ends its step at once.
    "srun": "srun --ntasks={ranks} --exact --kill-on-bad-exit=1",
}
#: Seconds between SIGTERM and SIGKILL for a job past its time limit.
GRACE_S = 10.0
#: Set in every job's environment unless the user set them: Open MPI binds a job's ranks to
#: the first cores, so that two 1-rank jobs side by side shared one core (each run took
#: twice its time: 54.8 s against 24.6 s, load about 2 from the runs themselves). Other
#: MPIs ignore the variable.
JOB_ENV = {"OMPI_MCA_hwloc_base_binding_policy": "none"}


def launcher_command(launcher, ranks):
    """The argument list that starts ``ranks`` ranks (``launcher``: a name of
    :data:`LAUNCHERS` or a template with ``{ranks}``)."""
    template = LAUNCHERS.get(launcher, launcher)
    return shlex.split(template.format(ranks=int(ranks)))


def default_jobs(ranks):
    """Jobs at a time: the allocation's tasks (``SLURM_NTASKS``) or this machine's cores,
    over the ranks of a run (at least 1)."""
    slots = os.environ.get("SLURM_NTASKS") or os.cpu_count() or 1
    try:
        slots = int(slots)
    except ValueError:
        slots = os.cpu_count() or 1
    return max(1, slots // int(ranks))


def _session(sid):
    """Pids of the processes of session ``sid`` (Linux ``/proc``; empty elsewhere)."""
    out = []
    try:
        names = os.listdir("/proc")
    except OSError:
        return out
    for d in names:
        if d.isdigit() and int(d) != sid:
            try:
                with open(f"/proc/{d}/stat") as fh:
                    fields = fh.read().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[3]) == sid:  # after the name: state, ppid, pgrp, session
                out.append(int(d))
    return out


def _describe(rc):
    if rc is None:
        return "did not start"
    if rc < 0:
        try:
            return f"killed by {signal.Signals(-rc).name}"
        except ValueError:
            return f"killed by signal {-rc}"
    return f"exit status {rc}"


class _Job:
    """One run's job: the process (its own session, so that its ranks go with it) and the
    thread that waits for it, with the per-run time limit."""

    def __init__(self, run, cmd, log_path, time_limit, done):
        self.run, self.timed_out, self.rc = run, False, None
        self.log = open(log_path, "ab")  # noqa: SIM115 - closed when the job ends
        self.log.write(f"\n$ {shlex.join(cmd)}\n".encode())
        self.log.flush()
        env = {**JOB_ENV, **os.environ}
        self.proc = subprocess.Popen(cmd, stdout=self.log, stderr=subprocess.STDOUT,
                                     stdin=subprocess.DEVNULL, start_new_session=True,
                                     env=env)
        self.t0 = time.perf_counter()
        threading.Thread(target=self._wait, args=(time_limit, done), daemon=True).start()

    def _wait(self, time_limit, done):
        try:
            self.rc = self.proc.wait(timeout=time_limit or None)
        except subprocess.TimeoutExpired:
            self.timed_out = True
            self.forward(signal.SIGTERM)  # the launcher ends its ranks its own way
            try:
                self.rc = self.proc.wait(timeout=GRACE_S)
            except subprocess.TimeoutExpired:
                self.kill_group(signal.SIGKILL)
                self.rc = self.proc.wait()
        # Whatever the launcher left of the job (a rank that outlived it) goes too.
        self.kill_group(signal.SIGKILL)
        self.log.close()
        done.put(self)

    def kill_group(self, sig):
        """``sig`` to every process of the job's session: the launcher and its ranks (Open
        MPI gives each rank a process group of its own, but they keep the session)."""
        for pid in {self.proc.pid, *_session(self.proc.pid)}:
            try:
                os.kill(pid, sig)
            except (ProcessLookupError, PermissionError):
                pass

    def forward(self, sig):
        """Pass a stop signal to the launcher, which passes it to the ranks."""
        try:
            self.proc.send_signal(sig)
        except ProcessLookupError:
            pass


def launch_study(study, out_dir, ranks, launcher, jobs=None, time_limit=0.0, petsc_args=()):
    """Run every pending run of ``study``, each as its own job; returns the exit status.

    Parameters
    ----------
    study : Study
    out_dir : str
    ranks : int
        Ranks of each run.
    launcher : str
        ``"mpiexec"``, ``"srun"`` or a command template with ``{ranks}``.
    jobs : int, optional
        Runs at a time (default :func:`default_jobs`).
    time_limit : float, optional
        Seconds a run may take before it is ended as hung (0: no limit).
    petsc_args : sequence of str
        PETSc options for every run.
    """
    from .study import _aggregate, _file_status, _record_failure, _summary_row, write_index

    jobs = jobs or default_jobs(ranks)
    run_dir = os.path.join(out_dir, "runs")
    os.makedirs(run_dir, exist_ok=True)
    prefix = launcher_command(launcher, ranks)
    me = [sys.executable, "-m", "pnm_petsc", "study", study.path, "--out", out_dir,
          "--ranks-per-run", str(ranks)]
    results, pending, t0 = {}, [], time.perf_counter()
    for run in sorted(study.runs, key=lambda r: -r.cost):  # longest first, as the farm
        path = os.path.join(run_dir, f"{run.run_id}.h5")
        if _file_status(path) in ("complete", "failed"):
            results[run.index] = _summary_row(path)
        else:
            pending.append(run)
    total, stopping, running, done = len(study.runs), [], {}, queue.Queue()

    def on_signal(signum, frame):
        stopping.append(signum)
        for job in list(running.values()):
            job.forward(signal.SIGUSR1)  # the runs' own checkpoint-and-stop signal

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGTERM, signal.SIGUSR1)}
    print(f"study {study.name}: {len(pending)} of {total} runs to do, {jobs} at a time, "
          f"{ranks} rank(s) each by {shlex.join(prefix)}", flush=True)
    n_failed = sum(r.get("status") == "failed" for r in results.values())
    try:
        while pending or running:
            while pending and len(running) < jobs and not stopping:
                run = pending.pop(0)
                cmd = [*prefix, *me, "--only", str(run.index), *petsc_args]
                job = _Job(run, cmd, os.path.join(run_dir, f"{run.run_id}.log"), time_limit,
                           done)
                running[run.index] = job
                print(f"{run.run_id} started (pid {job.proc.pid})", flush=True)
            if not running:
                break
            job = done.get()
            del running[job.run.index]
            run, path = job.run, os.path.join(run_dir, f"{job.run.run_id}.h5")
            status = _file_status(path)
            if job.timed_out:
                what = (f"ended: past the per-run time limit of {time_limit:g} s (a hung "
                        f"rank or collective), {_describe(job.rc)}")
                _record_failure(path, run, what)
            elif job.rc not in (EXIT_OK, EXIT_RUN_FAILED, EXIT_CHECKPOINTED) or \
                    status not in ("complete", "failed", "checkpoint"):
                what = f"crashed: its job ended with {_describe(job.rc)} (log: {run.run_id}.log)"
                _record_failure(path, run, what)
            elif job.rc == EXIT_CHECKPOINTED:
                what = "checkpointed"
                if not stopping:  # its ranks were signalled (SLURM's --signal): stop too
                    on_signal(signal.SIGUSR1, None)
            else:
                what = "complete" if status == "complete" else "failed"
            row = _summary_row(path)
            if what.startswith(("ended", "crashed")) and row.get("status") != "failed":
                row = {"status": "failed", "error": what}  # the file could not be marked
            results[run.index] = row
            failed = row.get("status") == "failed"
            n_failed += failed
            left = len(pending) + len(running)
            if failed:
                what = f"failed: {results[run.index].get('error', '')}"
            print(f"{run.run_id} {what} after {time.perf_counter() - job.t0:.1f} s; "
                  f"{total - left}/{total} done, {n_failed} failed", flush=True)
    finally:
        for s, h in old.items():
            signal.signal(s, h)
    rows = write_index(study, out_dir, results)
    n_done = sum(r["status"] == "complete" for r in rows)
    n_failed = sum(r["status"] == "failed" for r in rows)
    print(f"study {study.name}: {n_done}/{len(rows)} complete, {n_failed} failed, "
          f"{time.perf_counter() - t0:.1f} s, {jobs} job(s) of {ranks} at a time; index: "
          f"{os.path.join(out_dir, 'index.csv')}", flush=True)
    if n_done:
        _aggregate(out_dir)
    if stopping:
        return EXIT_CHECKPOINTED
    return EXIT_RUN_FAILED if n_failed else EXIT_OK
