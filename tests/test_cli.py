"""The command line as a user runs it: the run file's layout, bad input, help."""

import h5py
import numpy as np
import pytest
from conftest import run_cli

SERIES = ("t", "volume", "PV", "P_inj", "S", "n_invaded", "n_open", "u_max", "coupling_its",
          "ksp_its", "snes_its", "volume_error")
SUMMARY = ("S_p", "P_p", "T_p", "PV_p", "P_avg", "P_std", "V", "Ca", "Mo", "Fs_Fsk", "Fc_Fsk",
           "n_haines", "percolated", "steps", "wall_s", "ranks", "version", "status")


def test_run_writes_the_documented_layout(tmp_path):
    out = tmp_path / "run.h5"
    proc = run_cli(["run", "runs/cases/small.toml", "--set", "Nx=12", "--set", "Ny=10",
                    "--set", "snapshot_pv=0.1", "--out", str(out)])
    assert "summary of small" in proc.stdout
    assert not (tmp_path / "run.h5.partial").exists()
    Nx, Ny = 12, 10
    with h5py.File(out, "r") as f:
        cfg = f["config"].attrs
        assert cfg["Nx"] == Nx and cfg["Ny"] == Ny and cfg["lam"] == 0.3
        assert f["network/r0_x"].shape == (Nx, Ny + 1)
        assert f["network/r0_y"].shape == (Nx + 1, Ny)
        assert f["network/inlet"][...].sum() == 4
        steps = f["summary"].attrs["steps"]
        for name in SERIES:
            assert f["timeseries"][name].shape == (steps,), name
        for name in SUMMARY:
            assert name in f["summary"].attrs, name
        assert f["summary"].attrs["status"] == "complete"
        assert bool(f["summary"].attrs["percolated"])
        t_inv = f["pores/t_invaded"][...]
        assert t_inv.shape == (Nx, Ny)
        assert np.isfinite(t_inv).sum() == f["timeseries/n_invaded"][-1]
        snaps = f["snapshots"]
        labels = [snaps[k].attrs["label"] for k in sorted(snaps)]
        assert "percolation" in labels and labels[-1] == "end"
        assert sum(lab.startswith("pv") for lab in labels) >= 2
        last = snaps[sorted(snaps)[-1]]
        for name, shape in (("s", (Nx, Ny)), ("p", (Nx, Ny)), ("trapped", (Nx, Ny)),
                            ("u", (Nx + 1, Ny + 1, 2)), ("r_x", (Nx, Ny + 1)),
                            ("open_x", (Nx, Ny + 1)), ("r_y", (Nx + 1, Ny)),
                            ("open_y", (Nx + 1, Ny))):
            if name in ("r_x", "r_y"):
                # float32 snapshots (the default) derive the radii from u on reading
                assert name not in last and name in last.attrs["derived"].split()
                continue
            assert last[name].shape == shape, name
        from pnm_petsc.post.reader import RunFile

        with RunFile(out) as run:
            r_x = run.snapshot(-1)["r_x"]
            assert r_x.shape == (Nx, Ny + 1)
            assert run.snapshot(-1)["r_y"].shape == (Nx + 1, Ny)
        # Volume balance every step, and the invaded pores are the full ones.
        assert np.max(f["timeseries/volume_error"][...]) < 1e-12
        s = last["s"][...]
        assert np.array_equal(s == 1.0, np.isfinite(t_inv))
        # The coupled run moved the solid and changed radii.
        assert np.abs(last["u"][...]).max() > 0
        assert not np.array_equal(r_x, f["network/r0_x"][...])


@pytest.mark.parametrize("args, field", [
    (["--set", "lam=1.2"], "lam"),
    (["--set", "Nx=81"], "Nx"),
    (["--set", "q=-1"], "q"),
    (["--set", "mu_def=0"], "mu_def"),
    (["--set", "h0=0.003"], "h0"),
    (["--set", "sigma=nan"], "sigma"),
    (["--set", "fill_batch=0"], "fill_batch"),
    (["--set", "mechanics=yes"], "mechanics"),
    (["--set", "stop=forever"], "stop"),
    (["--set", "lamda=0.3"], "lamda"),
    (["--set", "mu_in=0", "--set", "stop=pv:2"], "stop"),
    (["runs/cases/nonexistent.toml"], "nonexistent.toml"),
])
def test_bad_input_names_the_field_and_exits_2(args, field, tmp_path):
    out = tmp_path / "x.h5"
    proc = run_cli(["run", *args, "--out", str(out)], check=False, timeout=60)
    assert proc.returncode == 2, proc.stderr
    assert field in proc.stderr
    assert "error" in proc.stderr
    # Nothing ran: no PETSc banner, no run file.
    assert "summary" not in proc.stdout
    assert not out.exists() and not (tmp_path / "x.h5.partial").exists()


def test_bad_input_under_mpiexec_prints_once(tmp_path):
    proc = run_cli(["run", "--set", "lam=1.5", "--out", str(tmp_path / "x.h5")], np=2,
                   check=False, timeout=60)
    assert proc.returncode == 2
    assert proc.stderr.count("lam must be in") == 1


def test_help_lists_every_key_and_the_option_prefixes():
    proc = run_cli(["--help"], timeout=60)
    for key in ("Nx", "lam", "E_star", "mu_in", "fill_batch", "stop", "snapshot_pv"):
        assert f"\n  {key} " in proc.stdout
    assert "-pressure_" in proc.stdout and "-mech_" in proc.stdout


def test_petsc_options_reach_the_solvers(tmp_path):
    proc = run_cli(["run", "runs/cases/small.toml", "--set", "Nx=6", "--set", "Ny=6",
                    "--out", str(tmp_path / "o.h5"), "-pressure_ksp_type", "gmres",
                    "-pressure_pc_type", "jacobi", "-mech_snes_monitor",
                    "-pressure_ksp_view", "-log_view"])
    assert "type: gmres" in proc.stdout and "type: jacobi" in proc.stdout
    assert "SNES Function norm" in proc.stdout
    assert "Performance Summary" in proc.stdout


def test_info_reads_a_run_file(tmp_path):
    out = tmp_path / "r.h5"
    run_cli(["run", "runs/cases/small.toml", "--set", "Nx=6", "--set", "Ny=6", "--out",
             str(out)])
    proc = run_cli(["info", str(out)], timeout=60)
    assert "S_p" in proc.stdout and "status complete" in proc.stdout
    bad = tmp_path / "bad.h5"
    bad.write_bytes(b"not hdf5")
    proc = run_cli(["info", str(bad)], check=False, timeout=60)
    assert proc.returncode == 2 and "not a readable" in proc.stderr


def test_solver_failure_exits_3_and_records_it(tmp_path):
    out = tmp_path / "fail.h5"
    proc = run_cli(["run", "runs/cases/small.toml", "--set", "Nx=8", "--set", "Ny=8", "--out",
                    str(out), "-pressure_ksp_max_it", "1", "-pressure_pc_type", "jacobi"],
                   check=False)
    assert proc.returncode == 3, proc.stderr
    assert "pressure KSP did not converge: reason -3" in proc.stderr
    with h5py.File(out, "r") as f:
        assert f["summary"].attrs["status"] == "failed"
        assert "reason -3" in f["summary"].attrs["error"]


@pytest.mark.mpi
def test_an_exception_on_one_rank_ends_all_ranks(tmp_path):
    proc = run_cli(["run", "runs/cases/small.toml", "--set", "Nx=8", "--set", "Ny=8",
                    "--out", str(tmp_path / "f.h5")], np=2, check=False, timeout=60,
                   fault="1:3")
    assert proc.returncode != 0
    assert "injected fault on rank 1 at step 3" in proc.stderr
    assert not (tmp_path / "f.h5").exists()


def test_a_run_that_cannot_fit_on_the_disk_is_refused_before_it_starts(tmp_path):
    proc = run_cli(["run", "--set", "Nx=100000", "--set", "Ny=100000", "--set",
                    "snapshot_pv=0.001", "--out", str(tmp_path / "big.h5")], check=False,
                   timeout=60)
    assert proc.returncode == 2 and "GB free" in proc.stderr
    proc = run_cli(["run", "--out", "/proc/forbidden/x.h5"], check=False, timeout=60)
    # (as root every directory is writable: /proc is refused for having no space)
    assert proc.returncode == 2 and "--out" in proc.stderr


@pytest.mark.parametrize("extreme", [["mu_in=0"], ["sigma=0"], ["lam=0"], ["Nx=4", "Ny=4"],
                                     ["E_star=1e3"], ["E_star=1e12"], ["theta=1.5"]])
def test_valid_extremes_run_to_percolation(extreme, tmp_path):
    sets = [x for kv in extreme for x in ("--set", kv)]
    out = tmp_path / "x.h5"
    run_cli(["run", "runs/cases/small.toml", "--set", "Nx=8", "--set", "Ny=8", *sets,
             "--progress", "0", "--out", str(out)], timeout=120)
    with h5py.File(out, "r") as f:
        assert f["summary"].attrs["status"] == "complete"
        assert bool(f["summary"].attrs["percolated"])
        assert f["summary"].attrs["volume_error_max"] < 1e-12


def _closed_stdout(args):
    """Run ``python -m pnm_petsc ARGS`` with stdout a pipe whose reader is already gone
    (as in ``... | head`` once head has exited): every write raises EPIPE."""
    import os
    import subprocess
    import sys

    from conftest import MPI_ENV, ROOT

    read, write = os.pipe()
    os.close(read)
    env = dict(os.environ, **MPI_ENV)
    env["PYTHONPATH"] = ROOT + os.pathsep + env.get("PYTHONPATH", "")
    env.pop("PYTHONUNBUFFERED", None)  # as a user's shell has it: stdout block-buffered
    try:
        return subprocess.run([sys.executable, "-m", "pnm_petsc", *args], stdout=write,
                              stderr=subprocess.PIPE, text=True, cwd=ROOT, env=env,
                              timeout=120)
    finally:
        os.close(write)


@pytest.mark.parametrize("tool", ["info", "help", "dry-run"])
def test_a_closed_pipe_ends_a_command_quietly(tool, tmp_path):
    if tool == "info":
        out = tmp_path / "run.h5"
        run_cli(["run", "runs/cases/small.toml", "--set", "Nx=6", "--set", "Ny=6",
                 "--progress", "0", "--out", str(out)])
        args = ["info", str(out)]
    elif tool == "help":
        args = ["--help"]
    else:
        args = ["study", "runs/studies/disorder-small.toml", "--dry-run"]
    proc = _closed_stdout(args)
    assert "Traceback" not in proc.stderr and "BrokenPipe" not in proc.stderr, proc.stderr
    assert proc.returncode == 1  # not 0: the output did not reach its reader
