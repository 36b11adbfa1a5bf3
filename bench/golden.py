"""Golden run files: freeze a set of runs, then check that a refactoring changes no bit.

    python bench/golden.py freeze DIR [CASE ...]   run the cases, keep their run files in DIR
    python bench/golden.py compare DIR [CASE ...]  run them again, compare with DIR (rtol = 0)

Every dataset and attribute of each run file is compared exactly, except what depends on
the wall clock or the machine (provenance, ``wall_s``, ``write_s``, ``rss_max_mb``,
``wall_before``). The cases cover both contact laws, 1 and 2 ranks, the default step window,
one pore a step, ``fill_batch > 1``, the iterative (GAMG) pressure path with its loose
solves, a soft solid that snaps (README model note 15), a soft solid whose loop stops the
run (its error text), a restart through a snap, an uncoupled run past percolation, an
inviscid one and one without trapping. Not part of ``make test``: about 4 minutes on 2
cores (the goldens of issue #26 were frozen from commit ebcfc29).
"""

import os
import shutil
import subprocess
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "tests"))
import h5py  # noqa: E402
from helpers import VOLATILE, runfile_diff  # noqa: E402  (the tests' exact comparison)

ENV = {"OMPI_ALLOW_RUN_AS_ROOT": "1", "OMPI_ALLOW_RUN_AS_ROOT_CONFIRM": "1",
       "OMPI_MCA_rmaps_base_oversubscribe": "1", "OMPI_MCA_mpi_yield_when_idle": "1",
       "OMP_NUM_THREADS": "1"}
A = ["run", "A", "--set", "snapshot_pv=0.1", "--set", "checkpoint_every_s=0"]
SNAP = ["run", "A", "--set", "Nx=16", "--set", "Ny=16", "--set", "seed=3",
        "--set", "E_star=15e3", "--set", "couple_anderson=10", "--set", "snapshot_pv=0"]

#: name -> (ranks, arguments after ``python -m pnm_petsc``, signal at step or None)
CASES = {
    "A24-r1": (1, [*A, "--set", "Nx=24", "--set", "Ny=24"], None),
    "A24-r2": (2, [*A, "--set", "Nx=24", "--set", "Ny=24"], None),
    "A20-onepore-r2": (2, [*A, "--set", "Nx=20", "--set", "Ny=20", "--set", "fill_tol=0",
                           "--set", "seed=5", "--set", "lam=0.5"], None),
    "A32-batch-r1": (1, [*A, "--set", "Nx=32", "--set", "Ny=32", "--set", "fill_batch=8",
                         "--set", "dt_max=1e6", "--set", "fill_tol=0"], None),
    "mindlin24-r1": (1, [*A, "--set", "Nx=24", "--set", "Ny=24", "--set", "contact=mindlin"],
                     None),
    "mindlin24-r2": (2, [*A, "--set", "Nx=24", "--set", "Ny=24", "--set", "contact=mindlin",
                         "--set", "E_star=100e3"], None),
    "gamg168-r2": (2, [*A, "--set", "Nx=168", "--set", "Ny=168", "--set", "fill_batch=16",
                       "--set", "dt_max=1e6", "--set", "max_steps=12"], None),
    "snap16-r1": (1, SNAP, None),
    "snap16-r2": (2, SNAP, None),
    "snap16-restart-r1": (1, SNAP, 10),
    "soft-stop16-r1": (1, [*SNAP[:-2], "--set", "fill_tol=0", "--set", "couple_newton=false",
                           "--set", "snapshot_pv=0"], None),
    # the plain loop: below 100 kPa Anderson mixing is the default since issue #29
    "soft25-plain-r1": (1, [*A, "--set", "Nx=16", "--set", "Ny=16", "--set", "seed=1",
                            "--set", "E_star=25e3", "--set", "couple_anderson=0"], None),
    "uncoupled-pv-r2": (2, [*A, "--set", "Nx=14", "--set", "Ny=14", "--set", "mechanics=false",
                            "--set", "stop=pv:1.5", "--set", "fill_tol=0"], None),
    "inviscid-r1": (1, [*A, "--set", "Nx=24", "--set", "Ny=24", "--set", "mu_in=0"], None),
    "notrap-low-q-r2": (2, [*A, "--set", "Nx=20", "--set", "Ny=20", "--set", "trapping=false",
                            "--set", "q=1e-9", "--set", "max_steps=150"], None),
}


def _run(name, out, signal_hook):
    ranks, args, signal_at = CASES[name]
    env = dict(os.environ, **ENV, PYTHONPATH=ROOT)
    cmd = ["mpiexec", "-n", str(ranks), sys.executable, "-m", "pnm_petsc", *args,
           "--progress", "0", "--out", out]
    if signal_at is not None:
        cmd = signal_hook(cmd, signal_at)
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True)
    if signal_at is not None:
        if proc.returncode != 4:
            raise SystemExit(f"{name}: expected a checkpoint (exit 4), got "
                             f"{proc.returncode}\n{proc.stderr}")
        cmd = ["mpiexec", "-n", str(ranks), sys.executable, "-m", "pnm_petsc", "--restart",
               out, "--progress", "0"]
        proc = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True)
    if proc.returncode not in (0, 3):
        raise SystemExit(f"{name}: exit {proc.returncode}\n{proc.stderr}")
    return time.perf_counter() - t0


def signal_hook(cmd, step):
    """The command that stops a run with a checkpoint after ``step`` (as SIGUSR1 would)."""
    py = cmd.index(sys.executable)
    return [*cmd[:py + 1], os.path.join(ROOT, "tests", "inject.py"), "--signal-at-step",
            str(step), "--", *cmd[py + 1:]]


def compare(a, b):
    """Keys whose values differ (or exist on one side only) between run files a and b,
    but for configuration keys and summary measures added since the goldens were frozen
    (``/config`` and ``/summary`` attributes the new file has and the golden has not)."""
    with h5py.File(b, "r") as f:
        known = {g: set(f[g].attrs) for g in ("config", "summary")}

    def added(k):
        group, _, name = k.partition("@")
        return group in known and name not in known[group]

    return [k for k in runfile_diff(a, b, VOLATILE) if not added(k)]


def main(argv):
    if len(argv) < 2 or argv[0] not in ("freeze", "compare"):
        print(__doc__)
        return 2
    what, d, names = argv[0], argv[1], argv[2:] or list(CASES)
    os.makedirs(d, exist_ok=True)
    failed = 0
    for name in names:
        gold = os.path.join(d, f"{name}.h5")
        out = gold if what == "freeze" else os.path.join(d, "new", f"{name}.h5")
        os.makedirs(os.path.dirname(out), exist_ok=True)
        for stale in (out, out + ".partial"):
            if os.path.exists(stale):
                os.remove(stale)
        wall = _run(name, out, signal_hook)
        if what == "freeze":
            print(f"{name}: frozen ({wall:.1f} s)", flush=True)
            continue
        bad = compare(out, gold)
        failed += bool(bad)
        print(f"{name}: {'IDENTICAL' if not bad else 'DIFFERS in ' + ', '.join(bad[:12])}"
              f" ({wall:.1f} s)", flush=True)
    if what == "compare" and not failed:
        shutil.rmtree(os.path.join(d, "new"), ignore_errors=True)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
