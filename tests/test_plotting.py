"""Figures: ``plot``, ``compare``, ``regimes`` (pnm_petsc.post.plotting) on small run files."""

import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

h5py = pytest.importorskip("h5py")
pytest.importorskip("matplotlib")
from PIL import Image  # noqa: E402 - after the skips (Pillow comes with matplotlib)

from pnm_petsc.post import plotting  # noqa: E402
from pnm_petsc.post.patterns import classify_pattern  # noqa: E402
from pnm_petsc.post.plotting_io import select_snapshot, spacing  # noqa: E402
from pnm_petsc.post.reader import RunFile  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BASE = ["run", "runs/cases/small.toml", "--set", "Nx=12", "--set", "Ny=12", "--progress", "0"]
# "pv": past percolation, on a soft solid (contacts open, then close again)
VARIANTS = {"base": [], "pv": ["--set", "stop=pv:0.8", "--set", "E_star=50e3"],
            "q9": ["--set", "q=1e-9"], "mu": ["--set", "mu_in=1e-5"]}


def _env():
    env = dict(os.environ, OMP_NUM_THREADS="1")
    env["PYTHONPATH"] = ROOT + os.pathsep + env.get("PYTHONPATH", "")
    return env


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Four 12 x 12 run files (a few seconds each) and a work directory."""
    d = tmp_path_factory.mktemp("plotting")
    out = {}
    for name, extra in VARIANTS.items():
        path = str(d / f"{name}.h5")
        proc = subprocess.run([sys.executable, "-m", "pnm_petsc", *BASE, *extra, "--out", path],
                              cwd=ROOT, env=_env(), capture_output=True, text=True, timeout=120)
        assert proc.returncode == 0, proc.stderr
        out[name] = path
    out["dir"] = d
    return out


def _pixels_std(path):
    return float(np.asarray(Image.open(path).convert("L"), dtype=float).std())


def _by_gid(fig, gid):
    return [a for ax in fig.axes for a in ax.get_children() if a.get_gid() == gid]


def _labels(fig):
    return {(ax.get_xlabel(), ax.get_ylabel()) for ax in fig.axes}


def _close(figs):
    import matplotlib.pyplot as plt

    for f in figs:
        plt.close(f)


def _copy_with_open_contacts(src, dst):
    """Copy of ``src`` whose percolation snapshot has 3 open contacts, plus extra groups."""
    shutil.copy(src, dst)
    with h5py.File(dst, "r+") as f:
        key = [k for k in f["snapshots"] if f["snapshots"][k].attrs["label"] == "percolation"][0]
        g = f["snapshots"][key]
        ox, oy = np.zeros_like(g["open_x"][...]), np.zeros_like(g["open_y"][...])
        ox[2, 3] = 1
        oy[5, 5] = oy[0, 1] = 1
        g["open_x"][...] = ox
        g["open_y"][...] = oy
        f.require_group("provenance").attrs["host"] = "x"
        f.require_group("checkpoint").create_dataset("junk", data=np.arange(3))
    return key


# ------------------------------------------------------------------ import
def test_import_needs_no_petsc_mpi_or_matplotlib():
    code = ("import sys, pnm_petsc.post.plotting; "
            "bad = [m for m in ('petsc4py', 'mpi4py', 'matplotlib') if m in sys.modules]; "
            "print(bad); sys.exit(1 if bad else 0)")
    proc = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=_env(),
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stdout + proc.stderr


# ------------------------------------------------------------------ plot
def test_plot_writes_three_legible_figures(runs, tmp_path):
    files, figs = plotting.plot_run(runs["base"], str(tmp_path / "f"), close=False)
    try:
        assert [os.path.basename(f) for f in files] == [
            "pattern-percolation.png", "displacement-percolation.png", "pressure.png"]
        for f in files:
            assert os.path.getsize(f) < 300_000
            assert _pixels_std(f) > 20.0, f  # not blank
        pattern, disp, pressure = figs
        assert ("x (mm)", "y (mm)") in _labels(pattern)
        assert any("saturation" in ax.get_ylabel() for ax in pattern.axes)  # colour bar
        assert any("|u| (µm)" in ax.get_ylabel() for ax in disp.axes)  # colour bar, unit
        assert ("x (mm)", "y (mm)") in _labels(disp)
        assert ("injected pore volumes PV", "injection pressure P_inj (Pa)") in _labels(pressure)
        assert ("normalized time t / T_p", "normalized pressure P_inj / P_p") in _labels(pressure)
        (polys,) = _by_gid(pattern, "pores")
        assert len(polys.get_paths()) == 12 * 12
        ax = pattern.axes[0]
        assert ax.get_aspect() == 1.0
        assert "small" in ax.get_title() and "λ = 0.3" in ax.get_title()
        assert "PV = " in ax.get_title() and "S = " in ax.get_title()
        assert f"magnified × {pattern.pnm_magnify:.0f}" in ax.get_title()
    finally:
        _close(figs)


def test_pattern_geometry_colours_and_default_magnification(runs):
    from pnm_petsc.post.plotting_maps import pattern_map

    with RunFile(runs["base"]) as run:
        key = run.snapshot("percolation")
        snap = key.fields()
        fig = pattern_map(run, key)
        try:
            (polys,) = _by_gid(fig, "pores")
            u, f, L = snap["u"], fig.pnm_magnify, spacing(run)
            u_max = np.hypot(u[..., 0], u[..., 1]).max()
            assert 0.12 <= f * u_max / L <= 0.75  # about 0.3 spacing, a nice factor
            i, j = 7, 4
            corners = polys.get_paths()[i * 12 + j].vertices[:4]
            want = [(L * a + f * u[a, b, 0], L * b + f * u[a, b, 1])
                    for a, b in ((i, j), (i + 1, j), (i + 1, j + 1), (i, j + 1))]
            assert np.allclose(corners, want)
            fc = polys.get_facecolors()
            s = snap["s"].ravel()
            inv, empty = np.flatnonzero(s >= 1)[0], np.flatnonzero(s == 0)[0]
            assert fc[inv][2] > fc[inv][0] + 0.3  # invaded: blue
            assert np.allclose(fc[empty][:3], 1.0)  # defending: white
        finally:
            _close([fig])
        fig = pattern_map(run, key, magnify=7.0)
        assert fig.pnm_magnify == 7.0 and "× 7" in fig.axes[0].get_title()
        _close([fig])


def test_open_contacts_are_red_segments_between_nodes(runs, tmp_path):
    from pnm_petsc.post.plotting_maps import OPEN_COLOUR, displacement_map, pattern_map

    path = str(tmp_path / "open.h5")
    key = _copy_with_open_contacts(runs["base"], path)
    with RunFile(path) as run:
        key = select_snapshot(run, key)  # the group name -> its Snapshot
        u = key["u"]
        fig = pattern_map(run, key)
        fig2 = displacement_map(run, key)
        try:
            (lines,) = _by_gid(fig, "open_contacts")
            segs = lines.get_segments()
            assert len(segs) == 3
            f, L = fig.pnm_magnify, spacing(run)
            node = lambda a, b: (L * a + f * u[a, b, 0], L * b + f * u[a, b, 1])  # noqa: E731
            assert np.allclose(segs[0], [node(2, 3), node(3, 3)])  # x-edge (2, 3)
            assert any(np.allclose(s, [node(5, 5), node(5, 6)]) for s in segs)  # y-edge (5, 5)
            from matplotlib.colors import to_rgba

            assert np.allclose(lines.get_colors()[0], to_rgba(OPEN_COLOUR))
            (lines2,) = _by_gid(fig2, "open_contacts")
            assert len(lines2.get_segments()) == 3
        finally:
            _close([fig, fig2])


def test_open_contacts_match_the_snapshot_counts(runs):
    from pnm_petsc.post.plotting_maps import pattern_map

    counts = []
    with RunFile(runs["pv"]) as run:
        for key in run.snapshots:
            snap = key.fields()
            fig = pattern_map(run, key)
            (lines,) = _by_gid(fig, "open_contacts")
            n = int(snap["open_x"].sum() + snap["open_y"].sum())
            assert len(lines.get_segments()) == n
            assert f"open contact ({n})" in [t.get_text() for t in fig.legends[0].get_texts()]
            counts.append(n)
            _close([fig])
    assert max(counts) > 0


def test_snapshot_choice_and_movie(runs, tmp_path, capsys):
    out = str(tmp_path / "m")
    assert plotting.plot_main([runs["pv"], "-o", out, "--snapshot", "end", "--movie"]) == 0
    printed = capsys.readouterr().out
    for name in ("pattern-end.png", "displacement-end.png", "pressure.png", "pattern.gif"):
        assert os.path.exists(os.path.join(out, name)) and name in printed
    with RunFile(runs["pv"]) as run:
        n_snap = len(run.snapshots)
        first_label = run.snapshots[1].label
    assert Image.open(os.path.join(out, "pattern.gif")).n_frames == n_snap
    assert plotting.plot_main([runs["pv"], "-o", out, "--snapshot", "1"]) == 0
    assert os.path.exists(os.path.join(out, f"pattern-{first_label}.png"))
    default = os.path.splitext(runs["q9"])[0] + "-figures"
    assert plotting.plot_main([runs["q9"]]) == 0
    assert os.path.exists(os.path.join(default, "pattern-percolation.png"))


def test_pressure_curve_marks_percolation_and_haines(runs):
    from pnm_petsc.post.plotting_curves import pressure_curves

    with RunFile(runs["q9"]) as run:
        n_haines = len(run.haines["step"])
        assert n_haines > 0  # slow injection: bursts
        fig = pressure_curves(run)
        ax = fig.axes[0]
        labels = [t.get_text() for t in ax.get_legend().get_texts()]
        assert any(lab.startswith("percolation (PV = ") for lab in labels)
        assert any(lab.startswith("Haines jump") and f", {n_haines})" in lab for lab in labels)
        marks = [ln for ln in ax.get_lines() if ln.get_marker() == "v"]
        assert len(marks[0].get_xdata()) == n_haines
        _close([fig])


# ------------------------------------------------------------------ compare
def test_compare_detects_the_differing_key(runs, tmp_path, capsys):
    out = str(tmp_path / "c")
    assert plotting.compare_main([runs["base"], runs["q9"], "-o", out]) == 0
    printed = capsys.readouterr().out
    assert printed.splitlines()[0] == "label: q"
    assert "| label | pattern | S_p" in printed and "q = 1e-09 m³/s" in printed
    rows = open(os.path.join(out, "compare.csv")).read().strip().splitlines()
    assert len(rows) == 1 + 2 and rows[0].startswith("label,file,pattern,S_p")
    assert _pixels_std(os.path.join(out, "compare-pressure.png")) > 20.0

    res = plotting.compare_runs([runs["base"], runs["mu"], runs["q9"]], out, close=False)
    assert res["keys"] == ["mu_in", "q"]
    assert len(res["rows"]) == 3
    ax = res["figure"].axes[0]
    assert ax.get_xlabel() == "injected pore volumes PV"
    assert [t.get_text() for t in ax.get_legend().get_texts()][:3] == res["labels"]
    _close([res["figure"]])
    res = plotting.compare_runs([runs["base"], runs["mu"]], out, label="lam")
    assert res["keys"] == ["lam"] and res["labels"][0].startswith("lam = 0.3 (")


# ------------------------------------------------------------------ regimes
def test_regimes_one_marker_per_run(runs, tmp_path):
    paths = [runs[k] for k in ("base", "pv", "q9", "mu")]
    res = plotting.regime_diagrams(paths, str(tmp_path / "r"), close=False)
    try:
        ca_mo, forces = res["figures"]
        for f in res["files"][:2]:
            assert _pixels_std(f) > 20.0 and os.path.getsize(f) < 300_000
        data_axes = [ax for ax in ca_mo.axes if ax.get_xlabel().startswith("log₁₀ M")]
        assert len(data_axes) == 2
        assert data_axes[0].get_ylabel().startswith("log₁₀ Ca")
        for ax in data_axes:
            cols = [c for c in ax.collections if c.get_gid() == "runs"]
            assert sum(len(c.get_offsets()) for c in cols) == 4
            assert len(ax.patches) == 3  # three regime domains
        (ax,) = [ax for ax in forces.axes if ax.get_xlabel().startswith("capillary")]
        cols = [c for c in ax.collections if c.get_gid() == "runs"]
        assert sum(len(c.get_offsets()) for c in cols) == 4
        assert ax.get_xscale() == "log" and ax.get_yscale() == "log"
        dashed_y = sorted(ln.get_ydata()[0] for ln in ax.get_lines()
                          if ln.get_linestyle() == "--" and ln.get_ydata()[0] == ln.get_ydata()[1])
        assert dashed_y == [1e-5, 1e-4]
        assert any(ln.get_linestyle() == "--" and ln.get_xdata()[0] == 0.1
                   for ln in ax.get_lines())
        assert any("u_max" in a.get_ylabel() for a in forces.axes)  # colour bar
        pts = {os.path.basename(p["path"]): p for p in res["points"]}
        assert pts["q9.h5"]["pattern"] == "capillary fingering"  # slow: one meniscus at a time
        # marker size grows with u_max
        sizes = {}
        for c in [c for c in data_axes[0].collections if c.get_gid() == "runs"]:
            n = len(c.get_offsets())
            for xy, size in zip(c.get_offsets(), np.broadcast_to(c.get_sizes(), (n,)),
                                strict=True):
                sizes[tuple(np.round(xy, 6))] = size
        lo, hi = min(res["points"], key=lambda p: p["u_max"]), max(res["points"],
                                                                   key=lambda p: p["u_max"])
        assert lo["u_max"] < hi["u_max"]
        at = lambda p: tuple(np.round([np.log10(p["Mo"]), np.log10(p["Ca"])], 6))  # noqa: E731
        assert sizes[at(lo)] < sizes[at(hi)]
        assert len(open(res["files"][2]).read().strip().splitlines()) == 1 + 4
    finally:
        _close(res["figures"])


# ------------------------------------------------------------------ classifier
@pytest.mark.parametrize("run, want", [
    (dict(S_p=0.62, percolated=True, active_fraction=0.01), "compact"),
    (dict(S_p=0.49, percolated=True, active_fraction=0.05), "capillary fingering"),
    (dict(S_p=0.30, percolated=True, active_fraction=0.60), "viscous fingering"),
    (dict(S_p=0.30, percolated=True, active_fraction=0.199), "capillary fingering"),
    (dict(S_p=0.30, percolated=True, active_fraction=0.20), "viscous fingering"),
    (dict(S_p=float("nan"), S_end=0.7, percolated=False), "compact"),
    (dict(S_p=0.7, S_end=0.2, percolated=False, Ca=1e-2), "viscous fingering"),
    (dict(S_p=0.2, percolated=True, Ca=1e-6), "capillary fingering"),
    (dict(S_p=0.2, percolated=True, Ca=1e-2, trapped_fraction=0.0), "viscous fingering"),
    (dict(S_p=0.2, percolated=True, Ca=1e-2, trapped_fraction=0.15), "capillary fingering"),
    (dict(S_p=0.2, percolated=True, Ca=1e-2, active_fraction=float("nan")),
     "viscous fingering"),
])
def test_classify_pattern(run, want):
    assert classify_pattern(run) == want


# ------------------------------------------------------------------ bad input
def _error_line(capsys):
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: "), err
    return err[0]


def test_bad_input_exits_2_with_one_line(runs, tmp_path, capsys):
    missing = str(tmp_path / "nope.h5")
    assert plotting.plot_main([missing]) == 2
    assert missing in _error_line(capsys)
    text = tmp_path / "text.h5"
    text.write_text("not hdf5")
    assert plotting.plot_main([str(text)]) == 2
    assert "not an HDF5 file" in _error_line(capsys)
    empty = str(tmp_path / "empty.h5")
    with h5py.File(empty, "w") as f:
        f.create_group("other")
    assert plotting.plot_main([empty]) == 2
    assert "not a pnm_petsc run file" in _error_line(capsys)
    assert plotting.plot_main([runs["base"], "--snapshot", "pv9.9", "-o", str(tmp_path)]) == 2
    line = _error_line(capsys)
    assert runs["base"] in line and "no snapshot 'pv9.9'" in line and "percolation" in line
    assert plotting.plot_main([runs["base"], "--magnify", "-1", "-o", str(tmp_path)]) == 2
    assert "--magnify" in _error_line(capsys)
    assert plotting.compare_main([runs["base"], missing]) == 2
    assert missing in _error_line(capsys)
    assert plotting.compare_main([runs["base"], runs["q9"], "--label", "nokey"]) == 2
    assert "nokey" in _error_line(capsys)
    assert plotting.regimes_main([str(text)]) == 2
    assert str(text) in _error_line(capsys)
    assert plotting.plot_main([]) == 2
    assert "required" in _error_line(capsys)


def test_bad_input_from_the_command_line_has_no_traceback(tmp_path):
    missing = str(tmp_path / "nope.h5")
    proc = subprocess.run([sys.executable, "-m", "pnm_petsc.post.plotting", "plot", missing],
                          cwd=ROOT, env=_env(), capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert proc.stderr.strip() == f"error: {missing}: no such file"
