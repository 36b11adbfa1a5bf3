"""The benchmark's extrapolation of capped runs to percolation (bench/analysis.py)."""

import math
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
import analysis  # noqa: E402

pytestmark = pytest.mark.unit


def _grow(n_pores, fill_batch, rate, per_batch, until, beta=0.5):
    """Invaded pores after each step of the recurrence the estimate integrates: a step
    fills the whole flowing front (``rate I^beta`` pores) while that is below the batch."""
    I, out = 4.0, []
    while I < until:
        I += min(rate * I**beta, per_batch)
        out.append(I)
    return np.array(out)


def _case(name, n_pores, fill_batch, I, percolated, S_p=float("nan")):
    steps = I.size
    return dict(name=name, kind="main", n_pores=n_pores, ranks=2, fill_batch=fill_batch,
                steps=steps, percolated=percolated, S_p=S_p, loop_s=float(steps),
                step_times=[1.0] * steps, series=dict(S=list(I / n_pores)))


@pytest.mark.parametrize(("fill_batch", "beta"), [(64, 0.5), (1024, 0.5), (8192, 0.5),
                                              (1024, 0.3), (1024, 0.0)])
def test_front_limited_start_and_batches_give_the_steps_of_the_recurrence(fill_batch, beta):
    # reference: a small network that percolates at S_p = 0.6, batches of fill_batch / k
    a, N = 2.3 * 6.0 ** (0.5 - beta), 1024 * 1024
    ref = _case("ref", 128 * 128, 16, _grow(128 * 128, 16, 50.0, 16 / 0.875, 0.6 * 128 * 128),
                True, S_p=0.6)
    k_ref = ref["steps"] / (0.6 * 128 * 128 / 16)
    full = _grow(N, fill_batch, a, fill_batch / k_ref, 0.6 * N, beta)
    # fitted on the second half of 24 steps, from 4 pores on: past the first few steps
    capped = _case("big", N, fill_batch, full[:24], False)
    p = analysis.percolation_time(capped, [ref, capped])
    if fill_batch == 64:
        # the front reaches the batch within those steps: the batches extrapolate it
        assert p["front_rate"] is None
    else:
        assert p["front_rate"][1] == pytest.approx(beta, abs=0.03)
    # the continuum estimate of the discrete recurrence, within 3 %
    assert p["steps"] == pytest.approx(full.size, rel=0.03)
    if fill_batch == 8192:
        # the front never reaches the batch: the steps do not depend on it
        assert p["steps"] == pytest.approx(2 * math.sqrt(0.6 * N) / a, rel=0.03)


def test_a_run_that_fills_its_batches_is_extrapolated_by_the_batches():
    ref = _case("ref", 128 * 128, 16, _grow(128 * 128, 16, 50.0, 16, 0.6 * 128 * 128), True,
                S_p=0.6)
    I = 4.0 + 256.0 * np.arange(1, 13)  # every step fills its batch of 256
    capped = _case("big", 512 * 512, 256, I, False)
    p = analysis.percolation_time(capped, [ref, capped])
    assert p["front_rate"] is None
    assert p["steps"] == pytest.approx(p["k_ref"] * 0.6 * 512 * 512 / 256)


def test_the_bench_report_shows_the_scale_run_against_its_extrapolation(tmp_path):
    import report
    from conftest import run_cli

    path = tmp_path / "scale" / "out" / "A16.h5"
    path.parent.mkdir(parents=True)
    (tmp_path / "scale" / "summary.py").write_text(
        (Path(report.__file__).parents[1] / "runs" / "scale" / "summary.py").read_text())
    run_cli(["run", "runs/cases/A.toml", "--set", "Nx=16", "--set", "Ny=16", "--set",
             "fill_batch=4", "--set", "dt_max=1e6", "--out", str(path), "--progress", "0"])
    big = _case("1024x1024-np2", 1024 * 1024, 1024, _grow(1024**2, 1024, 2.3, 1170, 1e4)[:12],
                False)  # (its extrapolation is given)
    big.update(nx=1024, ranks=2)
    a = {"per_case": {big["name"]: {"percolation": dict(steps=750.0, T_p_corrected=9000.0)}}}
    lines = "\n".join(report._scale_run([big], a, path=path))
    assert "| A | complete | 1 | 4 |" in lines
    assert "~750 steps, ~2.50 h" in lines
    assert report._scale_run([big], a, path=tmp_path / "none.h5") == []


def test_the_projection_takes_the_front_of_the_scale_run(tmp_path):
    import h5py
    import report

    path = tmp_path / "A1024-fb1024.h5"
    with h5py.File(path, "w") as f:
        f["timeseries/n_invaded"] = _grow(1024**2, 1024, 7.0, 1170, 5e4, beta=0.3)
        f.create_group("config").attrs["fill_batch"] = 1024
    a, beta = report.scale_front(path)
    assert beta == pytest.approx(0.3, abs=0.02) and a == pytest.approx(7.0, rel=0.2)
    assert report.scale_front(tmp_path / "none.h5") is None
