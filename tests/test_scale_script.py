"""``runs/scale/run.sh`` (issue #15 item 1, ``make bench-scale``): a run of hours done in
parts, each part continuing the checkpoint the last one left, then its table."""

import os
import shutil
import subprocess
import sys

import h5py
import inject
import numpy as np
import pytest
from conftest import MPI_ENV, ROOT, run_cli

SCRIPT = os.path.join(ROOT, "runs", "scale", "run.sh")


def _script(out, signal_at=None):
    mpiexec = shutil.which("mpiexec")
    if mpiexec is None:
        pytest.skip("mpiexec not found")
    py = sys.executable
    if signal_at is not None:
        # the script's Python, through the fault launcher (tests/inject.py)
        py = str(out / "python-signalled")
        with open(py, "w") as f:
            f.write("#!/bin/sh\nexec " + " ".join(inject.command(signal_at=signal_at)) +
                    ' "$@"\n')
        os.chmod(py, 0o755)
    full = dict(os.environ, **MPI_ENV, SIDE="32", FB="1", OUT=str(out), PY=py,
                MPIEXEC=mpiexec)
    full["PYTHONPATH"] = ROOT + os.pathsep + full.get("PYTHONPATH", "")
    return subprocess.run(["bash", SCRIPT, "1"], capture_output=True, text=True, env=full,
                          timeout=300)


def test_a_run_in_parts_ends_as_one_run_and_is_then_only_summarised(tmp_path):
    path = tmp_path / "A32-fb1.h5"
    first = _script(tmp_path, signal_at=10)  # as if killed after step 10
    assert first.returncode == 4, first.stdout + first.stderr
    assert "the same command continues the run" in first.stdout
    with h5py.File(path, "r") as f:
        assert f["summary"].attrs["status"] == "checkpoint"
        assert int(f["checkpoint"].attrs["step"]) == 10
    second = _script(tmp_path)
    assert second.returncode == 0, second.stdout + second.stderr
    assert "| A32-fb1 | complete | 1 | 1 |" in second.stdout
    # the same as one uninterrupted run of the same settings
    ref = tmp_path / "ref.h5"
    run_cli(["run", "runs/cases/A.toml", "--set", "Nx=32", "--set", "Ny=32", "--set",
             "fill_batch=1", "--set", "dt_max=1e6", "--set", "name=A32-fb1", "--out", str(ref),
             "--progress", "0"])
    with h5py.File(path, "r") as f, h5py.File(ref, "r") as g:
        assert f["summary"].attrs["steps"] == g["summary"].attrs["steps"] > 10
        for k in ("t", "P_inj", "S", "u_max"):
            np.testing.assert_allclose(f["timeseries"][k][...], g["timeseries"][k][...],
                                       rtol=1e-10, err_msg=k)
        assert f["summary"].attrs["rss_max_mb"] > 0
    # complete: a third call runs nothing and prints the table again
    log = (tmp_path / "A32-fb1.log").read_text()
    third = _script(tmp_path)
    assert third.returncode == 0 and "| A32-fb1 | complete |" in third.stdout
    new = (tmp_path / "A32-fb1.log").read_text()[len(log):]
    assert "is 'complete'" in new and "pnm_petsc:" not in new
