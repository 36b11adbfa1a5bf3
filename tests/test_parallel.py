"""Results do not depend on the number of ranks (1, 2 and, oversubscribed, 3)."""

import re

import h5py
import numpy as np
import pytest
from conftest import run_cli, run_python

# Soft and slow enough that contacts open and defending fluid gets trapped on the way.
ARGS = ["run", "runs/cases/small.toml", "--set", "Nx=16", "--set", "Ny=14", "--set", "lam=0.4",
        "--set", "seed=5", "--set", "q=1e-8", "--set", "E_star=20e3", "--set", "snapshot_pv=0",
        # float64 snapshots: 1e-8 is below float32's rounding, and they store r_x r_y
        "--set", "snapshot_precision=float64", "--progress", "0"]
COMPARED = ("t", "PV", "P_inj", "S", "n_invaded", "n_trapped", "n_open", "u_max", "u_mean", "V",
            "coupling_its")


def _load(path):
    with h5py.File(path, "r") as f:
        ts = {k: f["timeseries"][k][...] for k in COMPARED}
        snaps = f["snapshots"]
        last = snaps[sorted(snaps)[-1]]
        fields = {k: last[k][...] for k in ("s", "p", "u", "r_x", "r_y", "trapped")}
        fields["t_invaded"] = f["pores/t_invaded"][...]
        fields["r0_x"] = f["network/r0_x"][...]
        fields["r0_y"] = f["network/r0_y"][...]
        return ts, fields, dict(f["summary"].attrs)


def _close(a, b, name):
    finite = np.isfinite(b)
    assert np.array_equal(finite, np.isfinite(a)), name
    scale = np.max(np.abs(b[finite])) if finite.any() else 1.0
    np.testing.assert_allclose(a[finite], b[finite], rtol=1e-8, atol=1e-8 * scale,
                               err_msg=name)


def _on_one_and_two_ranks(args, tmp_path):
    """``_load`` of the run of ``args`` on 1 and on 2 ranks."""
    out = []
    for n in (1, 2):
        path = tmp_path / f"n{n}.h5"
        run_cli([*args, "--out", str(path)], np=n)
        out.append(_load(path))
    return out


@pytest.fixture(scope="module")
def serial(tmp_path_factory):
    out = tmp_path_factory.mktemp("par") / "np1.h5"
    run_cli([*ARGS, "--out", str(out)], np=1)
    return _load(out)


@pytest.mark.mpi
@pytest.mark.parametrize("np_", [2, 3])
def test_same_answer_on_more_ranks(serial, np_, tmp_path):
    out = tmp_path / f"np{np_}.h5"
    run_cli([*ARGS, "--out", str(out)], np=np_)
    ts, fields, summary = _load(out)
    ts1, fields1, summary1 = serial
    assert ts1["n_trapped"][-1] > 0 and ts1["n_open"].max() > 0  # the test covers both
    assert summary["ranks"] == np_
    assert summary["steps"] == summary1["steps"]
    for k in COMPARED:
        _close(ts[k], ts1[k], k)
    for k in fields:
        _close(fields[k], fields1[k], k)
    for k in ("S_p", "P_p", "P_avg", "Ca", "D_mass", "trapped_fraction", "haines_dP_mean"):
        assert summary[k] == pytest.approx(summary1[k], rel=1e-8), k
    for k in ("M_p", "n_haines", "haines_pores_max", "open_clusters", "open_cluster_max"):
        assert summary[k] == summary1[k], k


@pytest.mark.mpi
def test_realization_is_the_same_on_4_ranks(serial, tmp_path):
    out = tmp_path / "np4.h5"
    run_cli([*ARGS, "--set", "max_steps=2", "--out", str(out)], np=4)
    with h5py.File(out, "r") as f:
        r0_x, r0_y = f["network/r0_x"][...], f["network/r0_y"][...]
        assert f["summary"].attrs["ranks"] == 4
    _, fields1, _ = serial
    assert np.array_equal(r0_x, fields1["r0_x"]) and np.array_equal(r0_y, fields1["r0_y"])


@pytest.mark.mpi
def test_anderson_coupling_same_answer_on_two_ranks(tmp_path):
    # The mixing coefficients come from global dot products: every rank takes the same step.
    args = [*ARGS, "--set", "couple_anderson=10"]
    run_cli([*args, "--out", str(tmp_path / "a1.h5")], np=1)
    run_cli([*args, "--out", str(tmp_path / "a2.h5")], np=2)
    (ts1, fields1, s1), (ts2, fields2, s2) = (_load(tmp_path / f"a{n}.h5") for n in (1, 2))
    assert s1["steps"] == s2["steps"] and ts1["n_open"].max() > 0
    for k in COMPARED:
        if k != "coupling_its":  # may differ by one where a test sits at the tolerance
            _close(ts2[k], ts1[k], k)
    for k in fields1:
        _close(fields2[k], fields1[k], k)


@pytest.mark.mpi
def test_coupled_newton_gives_the_same_answer_on_one_and_two_ranks(tmp_path):
    # couple_max_it = 1 hands every step to the coupled Newton (README model note 13):
    # matrix-free Newton, redundant Cholesky on 2 ranks; the same steps and pores, and the
    # state to within the Newton's tolerance.
    args = ["run", "runs/cases/small.toml", "--set", "Nx=12", "--set", "Ny=10", "--set",
            "E_star=50e3", "--set", "couple_max_it=1", "--set", "max_steps=8", "--set",
            "snapshot_pv=0", "--set", "snapshot_precision=float64", "--progress", "0"]
    (ts1, f1, s1), (ts2, f2, s2) = _on_one_and_two_ranks(args, tmp_path)
    assert s1["couple_newton"] == s2["couple_newton"] == s1["steps"] == s2["steps"] >= 8
    np.testing.assert_array_equal(ts1["n_invaded"], ts2["n_invaded"])
    np.testing.assert_array_equal(f1["t_invaded"] > 0, f2["t_invaded"] > 0)
    np.testing.assert_allclose(ts2["P_inj"], ts1["P_inj"], rtol=1e-7)
    np.testing.assert_allclose(f2["u"], f1["u"], rtol=0, atol=1e-7 * np.abs(f1["u"]).max())


@pytest.mark.mpi
def test_energy_line_search_same_answer_on_two_ranks(tmp_path):
    # The solid's energy (the line-search objective) is summed over ranks: the floating row
    # that needs it (test_mechanics) has the same equilibrium on 1 and 2 ranks.
    out = {}
    for n in (1, 2):
        path = tmp_path / f"n{n}.npz"
        run_python(["tests/mpi_floating_row.py", str(path)], np=n, timeout=120)
        out[n] = np.load(path)
    assert out[1]["retries"] >= 1 and out[2]["retries"] >= 1
    u1, u2 = out[1]["u"], out[2]["u"]
    np.testing.assert_allclose(u2, u1, rtol=0, atol=1e-9 * np.abs(u1).max())


@pytest.mark.mpi
def test_continuation_stops_at_the_same_place_on_two_ranks(tmp_path):
    # The soft network of test_coupling's stop (E* = 12 kPa, step 7): the continuation of
    # the coupled Newton ends at the same fraction of the load, at the same contact (with
    # the relaxation past that end, which would go on from there, switched off).
    args = ["run", "runs/cases/A.toml", "--set", "Nx=16", "--set", "Ny=16", "--set", "lam=0.3",
            "--set", "seed=7", "--set", "E_star=12e3", "--set", "couple_anderson=10",
            "--set", "snapshot_pv=0", "--progress", "0", "-couple_relax_max_it", "0"]
    where = {}
    for n in (1, 2):
        path = tmp_path / f"n{n}.h5"
        proc = run_cli([*args, "--out", str(path)], np=n, check=False)
        assert proc.returncode == 3, proc.stderr
        with h5py.File(path, "r") as f:
            error = str(f["summary"].attrs["error"])
        m = re.search(r"step (\d+):.*end at ([0-9.]+) of the way.*opens first along the path "
                      r"\(([0-9.e+-]+) further\) is on (\w) of node \((\d+), (\d+)\)", error)
        assert m, error
        where[n] = m.groups()
    assert where[1] == where[2]


@pytest.mark.mpi
def test_a_snap_past_the_end_of_the_path_is_the_same_on_two_ranks(tmp_path):
    # test_coupling's snap (E* = 15 kPa, seed 3): the relaxation past the end of the path
    # of equilibria lands on the same equilibrium on 1 and 2 ranks (model note 15).
    args = ["run", "runs/cases/A.toml", "--set", "Nx=16", "--set", "Ny=16", "--set", "lam=0.3",
            "--set", "seed=3", "--set", "E_star=15e3", "--set", "couple_anderson=10",
            "--set", "snapshot_pv=0", "--progress", "0"]
    out = {}
    for n in (1, 2):
        path = tmp_path / f"n{n}.h5"
        run_cli([*args, "--out", str(path)], np=n)
        with h5py.File(path, "r") as f:
            out[n] = (int(f["summary"].attrs["couple_snapped"]),
                      f["timeseries/P_inj"][...], f["checkpoint/u"][...])
    assert out[1][0] == out[2][0] == 1
    np.testing.assert_allclose(out[2][1], out[1][1], rtol=1e-8)
    np.testing.assert_allclose(out[2][2], out[1][2], rtol=0, atol=1e-8 * np.abs(out[1][2]).max())


@pytest.mark.mpi
def test_redundant_factors_are_the_ones_asked_for(tmp_path):
    # PETSc reads a redundant preconditioner's inner options only when it builds it, at the
    # first solve: the defaults must still be there then (they were removed at
    # setFromOptions, and both factors ran as LU), and the command line still wins.
    base = ["run", "runs/cases/small.toml", "--set", "Nx=12", "--set", "Ny=10", "--set",
            "max_steps=1", "--set", "snapshot_pv=0", "--progress", "0",
            "-pressure_ksp_view", "-mech_ksp_view"]

    def inner_factors(*extra):
        proc = run_cli([*base, "--out", str(tmp_path / "v.h5"), *extra], np=2)
        return set(re.findall(r"^\s+type: (lu|cholesky|icc)$", proc.stdout, re.M))

    assert inner_factors() == {"cholesky", "icc"}
    assert inner_factors("-pressure_redundant_pc_type", "lu",
                         "-mech_redundant_pc_type", "lu") == {"lu"}


@pytest.mark.mpi
def test_in_place_values_on_two_ranks_equal_setvalues():
    # On more than one rank the stencil values go straight into the two blocks of an MPIAIJ
    # made from split arrays: the same matrix as setValuesLocalRCV builds, for the pressure
    # stencil and the Mindlin solid's (2 dofs, 8 entries a row).
    proc = run_python(["tests/mpi_stencil_matrix.py"], np=2, timeout=120)
    m = re.search(r"max difference (\S+) shared (\w+)", proc.stdout)
    assert m, proc.stdout
    assert float(m.group(1)) <= 1e-14 and m.group(2) == "True"


@pytest.mark.mpi
def test_the_front_rule_and_the_staggered_coupling_are_the_same_on_two_ranks(tmp_path):
    # The rules of issue #27 (docs/model-notes.md, note 17): rounds of fills on lagged
    # fields with a local update, and steps that keep their first solid solve. Their
    # decisions are global reductions, so 1 and 2 ranks take the same steps.
    args = ["run", "runs/cases/A.toml", "--set", "Nx=24", "--set", "Ny=20", "--set", "seed=6",
            "--set", "snapshot_pv=0.1", "--set", "snapshot_precision=float64",
            "--set", "step_rule=front", "--set", "front_eps=0.003", "--set",
            "couple_lag=0.01", "--progress", "0"]
    (ts1, f1, s1), (ts2, f2, s2) = _on_one_and_two_ranks(args, tmp_path)
    assert s1["steps"] == s2["steps"] and s1["percolated"]
    for k in COMPARED:
        _close(ts2[k], ts1[k], k)
    for k in f1:
        _close(f2[k], f1[k], k)
    assert ts1["coupling_its"].min() == 1  # some steps kept their first solid solve
