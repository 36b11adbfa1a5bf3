"""Test set-up: PETSc for in-process tests, and mpiexec for the parallel ones."""

import os
import shutil
import subprocess
import sys

import petsc4py
import pytest

petsc4py.init(sys.argv[:1])

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

# OpenMPI as root (CI) and more ranks than cores need these; harmless elsewhere.
MPI_ENV = {
    "OMPI_ALLOW_RUN_AS_ROOT": "1",
    "OMPI_ALLOW_RUN_AS_ROOT_CONFIRM": "1",
    "OMPI_MCA_rmaps_base_oversubscribe": "1",
    # Oversubscribed ranks must yield the core instead of busy-polling.
    "OMPI_MCA_mpi_yield_when_idle": "1",
    "OMP_NUM_THREADS": "1",
}


def run_cli(args, np=None, timeout=300, check=True, **faults):
    """Run ``python -m pnm_petsc ARGS`` (under ``mpiexec -n np`` if given); ``faults``
    (``signal_at=N``, ``fault="RANK:STEP"``) go to ``tests/inject.py``."""
    return run_python(["-m", "pnm_petsc", *args], np, timeout, check, **faults)


def run_python(args, np=None, timeout=300, check=True, **faults):
    """Run ``python ARGS`` from the repository root (under ``mpiexec -n np`` if given),
    through the fault launcher ``tests/inject.py`` if ``faults`` are given."""
    from inject import command

    cmd = command(*args, **faults) if faults else [sys.executable, *args]
    if np is not None:
        mpiexec = shutil.which("mpiexec")
        if mpiexec is None:
            pytest.skip("mpiexec not found")
        cmd = [mpiexec, "-n", str(np), *cmd]
    env = dict(os.environ, **MPI_ENV)
    env["PYTHONPATH"] = ROOT + os.pathsep + env.get("PYTHONPATH", "")
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, cwd=ROOT,
                          env=env)
    if check and proc.returncode != 0:
        raise AssertionError(f"{' '.join(cmd)} exited {proc.returncode}\n"
                             f"stdout:\n{proc.stdout}\nstderr:\n{proc.stderr}")
    return proc


@pytest.fixture
def comm():
    from petsc4py import PETSc

    return PETSc.COMM_WORLD


def interrupt_run(args, sig, np_=2, wait_lines=2, progress=0.2):
    """Start ``python -m pnm_petsc ARGS`` under ``mpiexec -n np_`` and send ``sig`` to
    mpiexec once ``wait_lines`` progress lines show the run is stepping (an event, not a
    delay); returns ``(returncode, stderr)``."""
    env = dict(os.environ, **MPI_ENV)
    env["PYTHONPATH"] = ROOT + os.pathsep + env.get("PYTHONPATH", "")
    cmd = ["mpiexec", "-n", str(np_), sys.executable, "-m", "pnm_petsc", *args,
           "--progress", str(progress)]
    proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    seen = 0
    for line in proc.stdout:
        if line.strip().split(" ")[0].isdigit():
            seen += 1
            if seen == wait_lines:
                break
    proc.send_signal(sig)
    _, stderr = proc.communicate(timeout=120)
    return proc.returncode, stderr

