"""``python -m pnm_petsc aggregate``: statistics of a study output directory.

The study directory is fabricated here as the farm writes it (README "Studies"): real
10 x 10 run files in ``DIR/runs``, ``index.csv`` with their summary values (read back with
``RunFile``) plus a failed and a pending row, and ``study.h5``.
"""

import csv
import json
import math
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

from pnm_petsc.post.aggregate import (
    LOG_SPAN,
    OPTIONAL,
    QUANTITIES,
    aggregate_main,
    aggregate_rows,
    quantity_figure,
    summary_figure,
)
from pnm_petsc.post.reader import RunFile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SWEPT = ("lam",)
HEADER = ["run_id", "point", "realization", "seed", *SWEPT, "status", "error", "steps", "S_p",
          "P_p", "P_avg", "P_std", "u_max", "n_open_max", "Ca", "Fs_Fsk", "Fc_Fsk", "wall_s",
          "file", *OPTIONAL]
SUMMARY_COLS = ["steps", "S_p", "P_p", "P_avg", "P_std", "u_max", "n_open_max", "Ca", "Fs_Fsk",
                "Fc_Fsk", "wall_s", *OPTIONAL]
#: The index a study wrote before the per-run measures (2026-12-21).
OLD_HEADER = [c for c in HEADER if c not in OPTIONAL]
LAMS = (0.1, 0.3, 0.6)
REALIZATIONS = 3
# (point, realization) -> status that is not "complete" (no run file is made for these)
NOT_COMPLETE = {(1, 2): "pending", (2, 2): "failed"}


def _env():
    return dict(os.environ, PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""),
                OMP_NUM_THREADS="1")


def _run_cmd(lam, seed, out):
    return [sys.executable, "-m", "pnm_petsc", "run", "runs/cases/small.toml", "--set", "Nx=10",
            "--set", "Ny=10", "--set", f"lam={lam}", "--set", f"seed={seed}", "--progress", "0",
            "--out", out]


def make_study(directory):
    """A study directory with ``len(LAMS) x REALIZATIONS`` rows, 7 of them real runs."""
    os.makedirs(os.path.join(directory, "runs"), exist_ok=True)
    plan, procs = [], []
    for p, lam in enumerate(LAMS):
        for r in range(REALIZATIONS):
            run_id = f"p{p:03d}_r{r:02d}"
            seed = 1000 + 10 * p + r
            plan.append((run_id, p, r, seed, lam, NOT_COMPLETE.get((p, r), "complete")))
    todo = [x for x in plan if x[5] == "complete"]
    for k in range(0, len(todo), 2):  # two at a time: the machine has 2 cores
        procs = [subprocess.Popen(_run_cmd(lam, seed, os.path.join(directory, "runs",
                                                                   f"{rid}.h5")),
                                  cwd=ROOT, env=_env(), stdout=subprocess.PIPE,
                                  stderr=subprocess.STDOUT, text=True)
                 for rid, _, _, seed, lam, _ in todo[k:k + 2]]
        for proc in procs:
            out, _ = proc.communicate(timeout=120)
            assert proc.returncode == 0, out
    rows = []
    for run_id, p, r, seed, lam, status in plan:
        row = {"run_id": run_id, "point": p, "realization": r, "seed": seed, "lam": lam,
               "status": status, "error": "", "file": f"runs/{run_id}.h5"}
        if status == "complete":
            with RunFile(os.path.join(directory, row["file"])) as run:
                assert run.status == "complete"
                row.update({c: run.summary[c] for c in SUMMARY_COLS})
        else:
            row.update({c: "" for c in SUMMARY_COLS})
            if status == "failed":
                row["error"] = "ConvergenceError: pressure KSP diverged at step 12"
        rows.append(row)
    write_index(directory, rows)
    import h5py

    with h5py.File(os.path.join(directory, "study.h5"), "w") as f:
        f.attrs.update(name="disorder-test", base="runs/cases/small.toml",
                       grid=json.dumps({"lam": list(LAMS)}), realizations=REALIZATIONS,
                       study_seed=1000)
        g = f.create_group("runs")
        for col in HEADER:
            vals = [row[col] for row in rows]
            if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in vals):
                g[col] = np.asarray(vals)
            else:
                g.create_dataset(col, data=[str(v) for v in vals],
                                 dtype=h5py.string_dtype("utf-8"))
    return rows


def write_index(directory, rows, header=HEADER):
    with open(os.path.join(directory, "index.csv"), "w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, header, extrasaction="ignore")
        w.writeheader()
        for row in rows:
            w.writerow({k: (repr(v) if isinstance(v, float) else v) for k, v in row.items()})


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    directory = str(tmp_path_factory.mktemp("study"))
    rows = make_study(directory)
    return directory, rows


def _read_csv(path):
    with open(path, newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


# ------------------------------------------------------------------ the pure function
def _by_hand(values):
    """n, mean, std (ddof 1), sem without numpy's std: sums written out."""
    n = len(values)
    mean = sum(values) / n
    std = math.sqrt(sum((v - mean) ** 2 for v in values) / (n - 1)) if n > 1 else math.nan
    return n, mean, std, std / math.sqrt(n) if n > 1 else math.nan


def test_aggregate_rows_statistics_by_hand():
    rng = np.random.default_rng(7)
    data = {0.1: rng.normal(0.5, 0.05, 5), 0.6: rng.normal(0.7, 0.1, 4)}
    rows = []
    for lam, vals in data.items():
        for k, v in enumerate(vals):
            rows.append({"point": str(int(lam * 10)), "lam": str(lam), "status": "complete",
                         "S_p": repr(float(v)), "P_avg": repr(1000.0 + k), "P_std": "",
                         "u_max": "1e-5", "n_open_max": "0", "Ca": "0.06", "Fs_Fsk": "0.003"})
    # runs that must not count: failed and pending with values, checkpoint without
    rows.append(dict(rows[0], status="failed", S_p="99"))
    rows.append(dict(rows[0], status="pending", S_p="-99"))
    rows.append({"point": "1", "lam": "0.1", "status": "checkpoint", "S_p": ""})
    groups = aggregate_rows(rows, "lam")
    assert [g["lam"] for g in groups] == [0.1, 0.6]
    for g, vals in zip(groups, data.values(), strict=True):
        n, mean, std, sem = _by_hand([float(v) for v in vals])
        assert g["S_p_n"] == n
        assert g["S_p_mean"] == pytest.approx(mean, rel=1e-13)
        assert g["S_p_std"] == pytest.approx(std, rel=1e-12)
        assert g["S_p_sem"] == pytest.approx(sem, rel=1e-12)
        assert g["S_p_std"] == pytest.approx(np.std(vals, ddof=1), rel=1e-12)
        assert g["P_avg_mean"] == pytest.approx(1000.0 + (n - 1) / 2)
        # empty cells are no values: n = 0, all nan
        assert g["P_std_n"] == 0 and math.isnan(g["P_std_mean"]) and math.isnan(g["P_std_sem"])
        assert g["Ca_std"] == pytest.approx(0.0, abs=1e-18)
    assert (groups[0]["n_runs"], groups[0]["n_complete"], groups[0]["n_failed"],
            groups[0]["n_missing"]) == (8, 5, 1, 2)
    assert (groups[1]["n_failed"], groups[1]["n_missing"]) == (0, 0)


def test_aggregate_rows_single_value_and_number_forms():
    rows = [{"mu_in": "1e-3", "status": "complete", "S_p": "0.4"},
            {"mu_in": "0.001", "status": "complete", "S_p": 0.6},
            {"mu_in": "1e-2", "status": "complete", "S_p": "0.5"}]
    g1, g2 = aggregate_rows(rows, ["mu_in"])
    assert (g1["mu_in"], g1["S_p_n"], g1["S_p_mean"]) == (1e-3, 2, pytest.approx(0.5))
    assert g2["mu_in"] == 1e-2 and g2["S_p_n"] == 1 and g2["S_p_mean"] == 0.5
    assert math.isnan(g2["S_p_std"]) and math.isnan(g2["S_p_sem"])  # n < 2


def test_aggregate_rows_two_keys_and_pooling():
    rows = []
    for lam in ("0.1", "0.5"):
        for q in ("1e-7", "1e-6"):
            for r in range(3):
                rows.append({"point": f"{lam}/{q}", "lam": lam, "q": q, "status": "complete",
                             "S_p": str(float(lam) + float(q) * 1e5 + r)})
    by_point = aggregate_rows(rows, ("lam", "q"))
    assert [(g["lam"], g["q"]) for g in by_point] == [(0.1, 1e-7), (0.1, 1e-6), (0.5, 1e-7),
                                                      (0.5, 1e-6)]
    assert all(g["S_p_n"] == 3 and g["n_points"] == 1 for g in by_point)
    assert by_point[1]["S_p_mean"] == pytest.approx(0.1 + 0.1 + 1.0)
    pooled = aggregate_rows(rows, "lam")
    assert [g["lam"] for g in pooled] == [0.1, 0.5]
    assert pooled[0]["S_p_n"] == 6 and pooled[0]["n_points"] == 2
    vals = [float(r["S_p"]) for r in rows if r["lam"] == "0.1"]
    assert pooled[0]["S_p_std"] == pytest.approx(_by_hand(vals)[2], rel=1e-12)
    # 3 realizations expected per point, one row absent -> missing
    short = rows[:-1]  # the last row: lam = 0.5, q = 1e-6, realization 2
    assert len(short) == len(rows) - 1
    g = aggregate_rows(short, ("lam", "q"), expected=3)
    assert [x["n_missing"] for x in g] == [0, 0, 0, 1]
    assert aggregate_rows(short, "lam", expected=3)[1]["n_missing"] == 1


# ------------------------------------------------------------------ figures
def _groups(key, values):
    rows = [{key: repr(v), "status": "complete", **{q: repr(v * (1 + 0.1 * r)) for q in
                                                     QUANTITIES}}
            for v in values for r in range(3)]
    return aggregate_rows(rows, key)


def test_log_axis_when_values_span_more_than_a_factor_100():
    fig = quantity_figure(_groups("mu_in", [1e-4, 1e-3, 1e-2, 1e-1]), "P_avg", "mu_in")
    ax = fig.axes[0]
    assert ax.get_xscale() == "log"
    assert ax.get_xlabel() == "mu_in (Pa s)" and ax.get_ylabel() == "P_avg (Pa)"
    assert len(ax.containers) == 1  # one errorbar series
    fig = quantity_figure(_groups("lam", [0.1, 0.3, 0.6]), "S_p", "lam")
    assert fig.axes[0].get_xscale() == "linear" and fig.axes[0].get_ylabel() == "S_p (-)"
    assert LOG_SPAN == 100.0
    # exactly a factor 100 is not more than 100
    assert quantity_figure(_groups("q", [1e-8, 1e-6]), "u_max", "q").axes[0].get_xscale() \
        == "linear"
    fig = summary_figure(_groups("E_star", [1e4, 1e5, 1e6, 1e7]), "E_star")
    assert [a.get_ylabel() for a in fig.axes] == ["S_p (-)", "P_avg (Pa)", "P_std (Pa)",
                                                  "u_max (m)"]
    assert all(a.get_xscale() == "log" for a in fig.axes)


def test_error_bars_are_standard_errors_and_one_series_per_other_key():
    rows = [{"lam": lam, "q": q, "status": "complete", "S_p": repr(s), **{
        k: "1" for k in QUANTITIES if k != "S_p"}}
        for lam in ("0.1", "0.5") for q in ("1e-7", "1e-6") for s in (0.2, 0.4, 0.9)]
    groups = aggregate_rows(rows, ("lam", "q"))
    fig = quantity_figure(groups, "S_p", "lam")
    ax = fig.axes[0]
    assert len(ax.containers) == 2  # q = 1e-7 and q = 1e-6
    assert sorted(t.get_text() for t in ax.get_legend().get_texts()) == ["q = 1e-06",
                                                                          "q = 1e-07"]
    line, caps, (bars,) = ax.containers[0]
    seg = bars.get_segments()[0]
    assert seg[1][1] - seg[0][1] == pytest.approx(2 * _by_hand([0.2, 0.4, 0.9])[3])


# ------------------------------------------------------------------ the command
def test_aggregate_study_directory(study, tmp_path, capsys):
    directory, rows = study
    out = str(tmp_path / "agg")
    assert aggregate_main([directory, "-o", out]) == 0
    text = capsys.readouterr().out
    # Markdown table: header, separator, one line per lam
    lines = text.splitlines()
    first = lines.index(next(ln for ln in lines if ln.startswith("|")))
    table = [ln for ln in lines[first:first + 2 + len(LAMS) + 1] if ln.startswith("|")]
    assert table[0].startswith("| lam | runs | complete | failed | missing | S_p |")
    assert len(table) == 2 + len(LAMS)
    assert "7 complete, 1 failed, 0 checkpoint, 1 pending" in text
    assert "lam = 0.3: 0 failed, 1 missing (of 3)" in text
    assert "lam = 0.6: 1 failed, 0 missing (of 3)" in text
    agg = _read_csv(os.path.join(out, "aggregate.csv"))
    assert [float(g["lam"]) for g in agg] == list(LAMS)
    assert [(g["n_complete"], g["n_failed"], g["n_missing"]) for g in agg] == \
        [("3", "0", "0"), ("2", "0", "1"), ("2", "1", "0")]
    # independent path: the run files themselves
    for p, g in enumerate(agg):
        files = sorted(f for f in os.listdir(os.path.join(directory, "runs"))
                       if f.startswith(f"p{p:03d}_") and f.endswith(".h5"))
        assert len(files) == int(g["n_complete"])
        for q in QUANTITIES:
            vals = []
            for f in files:
                with RunFile(os.path.join(directory, "runs", f)) as run:
                    vals.append(float(run.summary[q]))
            vals = [v for v in vals if math.isfinite(v)]  # undefined (no burst): left out
            assert int(g[f"{q}_n"]) == len(vals)
            if not vals:
                continue
            n, mean, std, sem = _by_hand(vals)
            assert float(g[f"{q}_mean"]) == pytest.approx(mean, rel=1e-12, abs=1e-300)
            assert float(g[f"{q}_std"]) == pytest.approx(std, rel=1e-9, abs=1e-300)
            assert float(g[f"{q}_sem"]) == pytest.approx(sem, rel=1e-9, abs=1e-300)
    # S_p differs between realizations (disorder): a real spread
    assert all(float(g["S_p_std"]) > 0 for g in agg)
    drawn = [q for q in QUANTITIES if any(int(g[f"{q}_n"]) for g in agg)]
    assert set(QUANTITIES) - set(drawn) <= set(OPTIONAL)
    assert not os.path.exists(os.path.join(out, "aggregate-haines_pores_mean.png")) or \
        "haines_pores_mean" in drawn
    for name in ["aggregate.png", *(f"aggregate-{q}.png" for q in drawn)]:
        path = os.path.join(out, name)
        with open(path, "rb") as fh:
            assert fh.read(8) == b"\x89PNG\r\n\x1a\n", name
        assert os.path.getsize(path) > 10_000, name
        assert f"wrote {path}" in text
    assert not os.path.exists(os.path.join(directory, "aggregate.csv"))  # -o respected


def test_aggregate_defaults_to_the_study_directory(study, tmp_path):
    directory, rows = study
    copy = tmp_path / "copy"
    copy.mkdir()
    write_index(str(copy), rows)  # no study.h5: nothing is known about absent rows
    proc = subprocess.run([sys.executable, "-m", "pnm_petsc.post.aggregate", str(copy),
                           "--no-plots"], capture_output=True, text=True, cwd=ROOT, env=_env(),
                          timeout=60)
    assert proc.returncode == 0, proc.stderr
    agg = _read_csv(str(copy / "aggregate.csv"))
    assert [g["n_missing"] for g in agg] == ["0", "1", "0"]
    assert not list(copy.glob("*.png"))


def test_aggregate_writes_the_disorder_statistics(study, tmp_path, capsys):
    """Ensemble curves, bursts and their fits from the run files (docs/studies.md)."""
    directory, _ = study
    out = str(tmp_path / "agg")
    assert aggregate_main([directory, "-o", out]) == 0
    text = capsys.readouterr().out
    assert "Burst sizes (pores per Haines jump), pooled per group" in text
    ens = _read_csv(os.path.join(out, "ensemble.csv"))
    groups = sorted({r["group"] for r in ens})
    assert groups == [f"lam = {lam:g}" for lam in LAMS]
    first = [r for r in ens if r["group"] == "lam = 0.1"]
    assert first[0]["n"] == "3" and float(first[0]["PV"]) == 0.0
    # the mean curve of P_inj against the runs' own series at one PV of the grid
    pv = float(first[len(first) // 2]["PV"])
    vals = []
    for r in range(REALIZATIONS):
        with RunFile(os.path.join(directory, "runs", f"p000_r{r:02d}.h5")) as run:
            ts = run.timeseries
            k = int(np.searchsorted(ts["PV"], pv, side="left"))
            vals.append(ts["P_inj"][min(k, ts["PV"].size - 1)])
    assert float(first[len(first) // 2]["P_inj_mean"]) == pytest.approx(np.mean(vals), rel=1e-12)
    assert len(_read_csv(os.path.join(out, "bursts.csv"))) == len(LAMS)
    for name in ("ensemble.png", "bursts.png", *(f"ensemble-lam=0.{d}.png" for d in (1, 3, 6))):
        with open(os.path.join(out, name), "rb") as fh:
            assert fh.read(8) == b"\x89PNG\r\n\x1a\n", name
    assert not os.path.exists(os.path.join(out, "scaling.csv"))  # not grouped by Nx


def test_identical_runs_have_a_zero_band(study, tmp_path):
    directory, rows = study
    copy = tmp_path / "same"
    (copy / "runs").mkdir(parents=True)
    same = [dict(r) for r in rows if r["status"] == "complete" and r["point"] == 0]
    for r in same:  # three realizations that are one run
        shutil.copyfile(os.path.join(directory, same[0]["file"]), copy / r["file"])
        r.update({c: same[0][c] for c in SUMMARY_COLS})
    write_index(str(copy), same)
    assert aggregate_main([str(copy), "--no-plots"]) == 0
    ens = _read_csv(str(copy / "ensemble.csv"))
    assert len(ens) > 100
    for row in ens:
        for q in ("P_inj", "S", "u_max", "n_open"):
            assert float(row[f"{q}_sem"]) == 0.0
            assert float(row[f"{q}_q10"]) == float(row[f"{q}_q90"]) == float(row[f"{q}_mean"])


def test_an_index_from_before_the_per_run_measures(study, tmp_path, capsys):
    directory, rows = study
    copy = tmp_path / "old"
    copy.mkdir()
    write_index(str(copy), rows, header=OLD_HEADER)
    assert aggregate_main([str(copy), "--no-curves"]) == 0
    text = capsys.readouterr().out
    assert "D_mass" not in text and "Burst" not in text
    assert not (copy / "aggregate-D_mass.png").exists()
    assert (copy / "aggregate-S_p.png").exists()


def test_by_chooses_one_key_of_several(tmp_path, capsys):
    header = ["run_id", "point", "realization", "seed", "lam", "mu_in", *HEADER[5:]]
    rows = []
    for p, (lam, mu) in enumerate([(lam, mu) for lam in (0.1, 0.5) for mu in (1e-4, 1e-1)]):
        for r in range(2):
            rows.append({"run_id": f"p{p:03d}_r{r:02d}", "point": p, "realization": r,
                         "seed": r, "lam": lam, "mu_in": mu, "status": "complete",
                         "error": "", "file": "", **{c: 1.0 + p + r for c in SUMMARY_COLS}})
    write_index(str(tmp_path), rows, header)
    assert aggregate_main([str(tmp_path), "--no-plots"]) == 0
    assert len(_read_csv(str(tmp_path / "aggregate.csv"))) == 4
    assert aggregate_main([str(tmp_path), "--by", "mu_in"]) == 0
    agg = _read_csv(str(tmp_path / "aggregate.csv"))
    assert [float(g["mu_in"]) for g in agg] == [1e-4, 1e-1] and "lam" not in agg[0]
    assert [g["S_p_n"] for g in agg] == ["4", "4"]
    assert "grouped by mu_in" in capsys.readouterr().out
    assert (tmp_path / "aggregate-Ca.png").exists()


def _bad(args, capsys):
    code = aggregate_main(args)
    err = capsys.readouterr().err
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    assert "Traceback" not in err
    return lines[0]


def test_bad_input(study, tmp_path, capsys):
    directory, rows = study
    missing = str(tmp_path / "nope")
    assert missing in _bad([missing], capsys) and "no such directory" in _bad([missing], capsys)
    empty = tmp_path / "empty"
    empty.mkdir()
    msg = _bad([str(empty)], capsys)
    assert str(empty / "index.csv") in msg and "no such file" in msg

    def bad_csv(text):
        d = tmp_path / f"bad{len(list(tmp_path.iterdir()))}"
        d.mkdir()
        (d / "index.csv").write_text(text, encoding="utf-8")
        msg = _bad([str(d)], capsys)
        assert str(d / "index.csv") in msg
        return msg

    good = (tmp_path / "good")
    good.mkdir()
    write_index(str(good), rows)
    lines = (good / "index.csv").read_text().splitlines()
    assert "malformed CSV: empty file" in bad_csv("")
    assert "lacks column(s) S_p" in bad_csv("\n".join([lines[0].replace(",S_p,", ",Sp,"),
                                                       *lines[1:]]))
    assert "line 3 has" in bad_csv("\n".join([lines[0], lines[1], lines[2] + ",x", *lines[3:]]))
    assert "line 2: status 'done'" in bad_csv("\n".join([lines[0],
                                                         lines[1].replace("complete", "done"),
                                                         *lines[2:]]))
    assert "is not a number" in bad_csv("\n".join([lines[0], lines[1].replace(
        f"{rows[0]['S_p']!r}", "abc"), *lines[2:]]))
    assert "repeated" in bad_csv("\n".join([lines[0], lines[1], lines[1]]))
    assert "malformed CSV" in bad_csv(lines[0] + '\np000_r00,0,0,1,0.1,"complete')
    # no complete runs
    msg = bad_csv("\n".join([lines[0], *(ln for ln in lines[1:] if ",complete," not in ln)]))
    assert "no complete runs (1 failed, 1 pending)" in msg
    msg = _bad([str(good), "--by", "mu"], capsys)
    assert "--by mu" in msg and "swept: lam" in msg
    # not a directory, and the same through the command line
    proc = subprocess.run([sys.executable, "-m", "pnm_petsc.post.aggregate",
                           str(good / "index.csv")], capture_output=True, text=True, cwd=ROOT,
                          env=_env(), timeout=60)
    assert proc.returncode == 2 and proc.stderr.startswith("error: ") \
        and "not a directory" in proc.stderr and "Traceback" not in proc.stderr
