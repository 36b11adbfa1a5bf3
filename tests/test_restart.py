"""Run files that survive clusters: collective writes, checkpoints, restarts, kills."""

import os
import signal
import subprocess
import sys
import time

import h5py
import numpy as np
import pytest
from conftest import MPI_ENV, ROOT, interrupt_run, run_cli

CASE = ["run", "runs/cases/small.toml", "--set", "Nx=24", "--set", "Ny=24", "--set", "lam=0.4",
        "--set", "seed=9", "--set", "snapshot_pv=0.1", "--set", "checkpoint_every_s=0",
        # one pore a step: long enough for the signals to arrive mid-run
        "--set", "fill_tol=0"]
SKIP_SERIES = ("ksp_its", "snes_its")  # solver work differs between rank counts


def _walk(f):
    """Every dataset and attribute of a run file, for exact comparison."""
    out = {}

    def visit(name, obj):
        if isinstance(obj, h5py.Dataset):
            out[name] = obj[...]
        for k, v in obj.attrs.items():
            out[f"{name}@{k}"] = v

    f.visititems(visit)
    return out


def _compare(a, b, rtol, skip=()):
    with h5py.File(a, "r") as fa, h5py.File(b, "r") as fb:
        da, db = _walk(fa), _walk(fb)
    volatile = ("provenance", "wall_s", "wall_before", "write_s", "rss_max_mb", "@ranks")
    keys = [k for k in da if not any(v in k for v in volatile) and
            not any(k.endswith(s) for s in skip)]
    assert set(keys) <= set(db), set(keys) - set(db)
    for k in keys:
        x, y = np.asarray(da[k]), np.asarray(db[k])
        if x.dtype.kind in "fc" and rtol > 0:
            fin = np.isfinite(y)
            assert np.array_equal(fin, np.isfinite(x)), k
            scale = np.max(np.abs(y[fin])) if fin.any() else 1.0
            np.testing.assert_allclose(x[fin], y[fin], rtol=rtol, atol=rtol * scale, err_msg=k)
        else:  # exactly, nan equal to nan (a summary measure undefined on both sides)
            assert np.array_equal(x, y, equal_nan=x.dtype.kind in "fc"), k


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    out = tmp_path_factory.mktemp("ref") / "ref.h5"
    run_cli([*CASE, "--progress", "0", "--out", str(out)], np=2)
    return out


def _interrupt(out, sig, np_=2, wait_lines=2):
    """Start the case under mpiexec, send ``sig`` to mpiexec once it is running."""
    return interrupt_run([*CASE, "--out", str(out)], sig, np_, wait_lines)


@pytest.mark.mpi
def test_parallel_and_gathered_writes_give_the_same_file(reference, tmp_path):
    with h5py.File(reference, "r") as f:
        assert f["provenance"].attrs["ranks"] == 2
    out = tmp_path / "gathered.h5"
    proc = subprocess.run(
        ["mpiexec", "-n", "2", sys.executable, "-m", "pnm_petsc", *CASE, "--progress", "0",
         "--out", str(out)], cwd=ROOT, capture_output=True, text=True, timeout=300,
        env=dict(os.environ, **MPI_ENV, PNM_PETSC_H5_PARALLEL="0",
                 PYTHONPATH=ROOT))
    assert proc.returncode == 0, proc.stderr
    _compare(out, reference, rtol=0)


@pytest.mark.mpi
def test_sigusr1_checkpoints_and_restart_equals_uninterrupted(reference, tmp_path):
    out = tmp_path / "run.h5"
    rc, stderr = _interrupt(out, signal.SIGUSR1)
    assert rc == 4, stderr
    assert "checkpoint written" in stderr and f"--restart {out}" in stderr
    with h5py.File(out, "r") as f:
        assert f["summary"].attrs["status"] == "checkpoint"
        stopped = int(f["checkpoint"].attrs["step"])
    with h5py.File(reference, "r") as f:
        assert 0 < stopped < f["summary"].attrs["steps"]
    assert not os.path.exists(str(out) + ".partial")
    saved = tmp_path / "saved.h5"
    saved.write_bytes(out.read_bytes())
    # Same rank count: the continuation is exact.
    run_cli(["--restart", str(out), "--progress", "0"], np=2)
    _compare(out, reference, rtol=1e-10, skip=SKIP_SERIES)
    with h5py.File(out, "r") as f:
        assert f["summary"].attrs["status"] == "complete"
        assert f["provenance"].attrs["restarts"] == 1
        assert "--restart" in f["provenance"].attrs["restart1_command"]
    # Another rank count: the same run to solver tolerance.
    other = tmp_path / "other.h5"
    run_cli(["--restart", str(saved), "--out", str(other), "--progress", "0"], np=1)
    _compare(other, reference, rtol=1e-7,
             skip=SKIP_SERIES + ("dt", "volume_error", "volume_error_max", "flux_error"))


@pytest.mark.mpi
def test_sigterm_to_mpiexec_leaves_a_checkpoint(reference, tmp_path):
    out = tmp_path / "run.h5"
    rc, stderr = _interrupt(out, signal.SIGTERM)
    assert rc != 0
    assert "resume with" in stderr
    run_cli(["--restart", str(out), "--progress", "0"], np=2)
    _compare(out, reference, rtol=1e-10, skip=SKIP_SERIES)


def _wait_until(condition, deadline, what):
    """Poll ``condition()`` until it gives something true; fail once ``deadline`` passes.

    Only how soon the event comes depends on the machine's speed, never the verdict.
    """
    while True:
        value = condition()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.002)


def _published_checkpoint_step(out):
    """Step of the checkpoint published as ``out`` (None while there is none)."""
    try:
        with h5py.File(out, "r") as f:
            if f["summary"].attrs["status"] != "checkpoint":
                return None
            return int(f["checkpoint"].attrs["step"])
    except (OSError, KeyError):
        return None


def _kill_9_while_checkpointing(out, n_published, log):
    """Run the case, kill -9 it while it writes the checkpoint after the n-th published one.

    Returns the step of the last checkpoint seen published before the kill.
    """
    env = dict(os.environ, **MPI_ENV, PYTHONPATH=ROOT)
    ckpt_tmp = str(out) + ".ckpt"  # the next checkpoint while it is written
    with open(log, "w") as err:
        # Checkpoints as often as they can be (every 10 steps), snapshots every 0.02 PV:
        # mostly writing.
        proc = subprocess.Popen(
            [sys.executable, "-m", "pnm_petsc", *CASE, "--set", "checkpoint_every_s=1e-6",
             "--set", "snapshot_pv=0.02", "--progress", "0", "--out", str(out)], cwd=ROOT,
            env=env, stdout=subprocess.DEVNULL, stderr=err)
    try:
        deadline = time.monotonic() + 300
        running = lambda: proc.poll() is None  # noqa: E731
        _wait_until(lambda: not running() or
                    (_published_checkpoint_step(out) or 0) >= 10 * n_published,
                    deadline, f"checkpoint {n_published} of {out}")
        step = _published_checkpoint_step(out)
        _wait_until(lambda: not running() or os.path.exists(ckpt_tmp), deadline,
                    f"the checkpoint after step {step} of {out}")
        assert running(), f"the run ended before the kill:\n{open(log).read()}"
        proc.kill()
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait()
    return step


def test_kill_9_during_output_keeps_the_last_checkpoint(tmp_path):
    for n_published in (1, 3, 5):
        out = tmp_path / f"k{n_published}.h5"
        step = _kill_9_while_checkpointing(out, n_published, tmp_path / f"k{n_published}.log")
        with h5py.File(out, "r") as f:  # opens: the published file is never half-written
            assert f["summary"].attrs["status"] == "checkpoint"
            assert int(f["checkpoint"].attrs["step"]) >= step >= 10 * n_published
        run_cli(["--restart", str(out), "--progress", "0"])
        with h5py.File(out, "r") as f:
            assert f["summary"].attrs["status"] == "complete"


def test_restart_refuses_physics_changes_and_files_without_checkpoint(reference, tmp_path):
    proc = run_cli(["--restart", str(reference), "--set", "lam=0.5"], check=False)
    assert proc.returncode == 2 and "lam cannot change on restart" in proc.stderr
    bad = tmp_path / "x.h5"
    with h5py.File(bad, "w") as f:
        f.create_group("config")
    proc = run_cli(["--restart", str(bad)], check=False)
    assert proc.returncode == 2 and "holds no checkpoint" in proc.stderr
    proc = run_cli(["--restart", str(tmp_path / "missing.h5")], check=False)
    assert proc.returncode == 2 and "cannot read" in proc.stderr


def test_restart_extends_a_complete_run(reference, tmp_path):
    out = tmp_path / "more.h5"
    run_cli(["--restart", str(reference), "--set", "stop=pv:1.0", "--out", str(out),
             "--progress", "0"], np=2)
    with h5py.File(reference, "r") as f0, h5py.File(out, "r") as f1:
        n0 = f0["summary"].attrs["steps"]
        assert f1["summary"].attrs["steps"] > n0
        assert f1["timeseries/PV"][-1] == pytest.approx(1.0, rel=1e-9)
        np.testing.assert_array_equal(f1["timeseries/P_inj"][:n0], f0["timeseries/P_inj"][...])


def test_provenance(reference):
    with h5py.File(reference, "r") as f:
        p = dict(f["provenance"].attrs)
    for key in ("version", "git_commit", "petsc", "petsc4py", "mpi4py", "h5py", "numpy",
                "command", "petsc_options", "ranks", "hosts", "start", "end"):
        assert key in p, key
    assert p["petsc"].startswith("3.") and "pnm_petsc" in p["command"]


def test_restart_from_a_truncated_file_is_refused(reference, tmp_path):
    cut = tmp_path / "cut.h5"
    data = reference.read_bytes()
    cut.write_bytes(data[: len(data) // 2])
    proc = run_cli(["--restart", str(cut)], check=False)
    assert proc.returncode == 2 and "cut.h5" in proc.stderr
    assert "Traceback" not in proc.stderr


def test_a_full_disk_mid_run_fails_cleanly_with_the_last_checkpoint_intact(tmp_path):
    mnt = tmp_path / "small"
    mnt.mkdir()
    if os.geteuid() != 0 or subprocess.run(
            ["mount", "-t", "tmpfs", "-o", "size=2m", "tmpfs", str(mnt)],
            capture_output=True).returncode != 0:
        pytest.skip("needs root and tmpfs to make a small disk")
    try:
        out = mnt / "run.h5"
        env = dict(os.environ, **MPI_ENV, PYTHONPATH=ROOT)
        proc = subprocess.Popen(
            [sys.executable, "-m", "pnm_petsc", *CASE, "--set", "checkpoint_every_s=1e-6",
             "--set", "snapshot_pv=0", "--set", "stop=pv:3", "--progress", "0",
             "--out", str(out)], cwd=ROOT, env=env, stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE, text=True)
        _wait_until(lambda: proc.poll() is not None
                    or _published_checkpoint_step(out) is not None,
                    time.monotonic() + 300, "the first published checkpoint")
        assert proc.poll() is None, f"the run ended first: {proc.stderr.read()}"
        # Now the disk fills up (another job, say).
        filler = mnt / "filler"
        try:
            with open(filler, "wb") as fh:
                while True:
                    fh.write(b"\0" * 65536)
        except OSError:
            pass  # full (the run may have filled the last blocks itself, on a fast run)
        _, stderr = proc.communicate(timeout=300)
        assert proc.returncode != 0
        assert "No space left on device" in stderr
        with h5py.File(out, "r") as f:  # the last checkpoint is intact
            assert f["summary"].attrs["status"] == "checkpoint"
            step = int(f["checkpoint"].attrs["step"])
        assert step > 0
        filler.unlink(missing_ok=True)
        for leftover in mnt.glob("run.h5.*"):
            leftover.unlink()
        run_cli(["--restart", str(out), "--progress", "0"])
        with h5py.File(out, "r") as f:
            assert f["summary"].attrs["status"] == "complete"
    finally:
        # lazy: a handle the in-process restart may still hold must not leave it mounted
        subprocess.run(["umount", "-l", str(mnt)], capture_output=True)


def test_the_resume_line_names_the_launcher_the_run_ran_under():
    from pnm_petsc.running.runner import resume_command

    assert resume_command("A.h5", 2, {}) == "mpiexec -n 2 python -m pnm_petsc --restart A.h5"
    slurm = resume_command("A.h5", 4, {"SLURM_JOB_ID": "17"})
    assert slurm.startswith("srun -n 4 python -m pnm_petsc --restart A.h5")
    assert "slurm-run.sh" in slurm and "mpiexec" not in slurm
