"""pnm_petsc.post.reader.RunFile (and ``info``) against h5py reads of real run files."""

import shutil
import subprocess
import sys

import h5py
import numpy as np
import pytest
from conftest import ROOT, run_cli

from pnm_petsc.post.info import print_info
from pnm_petsc.post.reader import RunFile, RunFileError, Snapshot

# Past percolation (so 'percolation' and 'end' differ), with a few Haines jumps recorded
# (one pore a step: the default window smooths these small P_inj falls away at this rate).
CASE = ["run", "runs/cases/small.toml", "--set", "Nx=12", "--set", "Ny=10", "--set",
        "haines_drop=0.001", "--set", "stop=pv:0.6", "--set", "fill_tol=0", "--progress", "0"]
# Solver diagnostics: legitimately differ with the rank count (another preconditioner).
DIAGNOSTICS = {"ksp_its", "snes_its", "coupling_its", "flux_error", "volume_error"}
RANK_DEPENDENT_SUMMARY = {"wall_s", "write_s", "rss_max_mb", "ranks", "volume_error_max"}


@pytest.fixture(scope="module")
def run1(tmp_path_factory):
    out = tmp_path_factory.mktemp("io1") / "r.h5"
    run_cli([*CASE, "--out", str(out)])
    return out


@pytest.fixture(scope="module")
def run2(tmp_path_factory):
    out = tmp_path_factory.mktemp("io2") / "r.h5"
    run_cli([*CASE, "--out", str(out)], np=2)
    return out


def _copy(src, dst, edit=None):
    shutil.copy(src, dst)
    if edit is not None:
        with h5py.File(dst, "r+") as f:
            edit(f)
    return dst


def _plain(d):
    out = {}
    for k, v in d.items():
        if isinstance(v, bytes):
            v = v.decode()
        if isinstance(v, np.generic):
            v = v.item()
        out[k] = None if v == "none" else v
    return out


# ---------------------------------------------------------------------------- accessors
def test_config_summary_and_provenance_are_plain_dicts_equal_to_the_attributes(run1):
    with h5py.File(run1, "r") as f:
        config, summary = _plain(f["config"].attrs), _plain(f["summary"].attrs)
        prov = _plain(f["provenance"].attrs) if "provenance" in f else {}
    with RunFile(run1) as run:
        assert run.config == config
        assert run.summary == summary
        assert run.provenance == prov
        for d in (run.config, run.summary):
            assert all(v is None or type(v) in (int, float, bool, str) for v in d.values()), d
        # The writer stores None as "none": E and nu are unset in this case.
        assert run.config["E"] is None and run.config["nu"] is None
        assert type(run.config["Nx"]) is int and type(run.config["mechanics"]) is bool
        assert (run.Nx, run.Ny) == (12, 10)
        assert run.status == "complete" and run.summary["percolated"] is True


def test_provenance_present_or_absent(run1, tmp_path):
    def add(f):
        if "provenance" in f:
            del f["provenance"]
        g = f.create_group("provenance")
        g.attrs.update(git_commit="abc123", ranks=np.int64(3), numpy="1.24.2", extra="none")
        f.require_group("checkpoint")["test_state"] = np.arange(5.0)

    def remove(f):
        if "provenance" in f:
            del f["provenance"]

    with RunFile(_copy(run1, tmp_path / "p.h5", add)) as run:
        assert run.provenance == {"git_commit": "abc123", "ranks": 3, "numpy": "1.24.2",
                                  "extra": None}
        assert type(run.provenance["ranks"]) is int
        assert run.status == "complete" and len(run.snapshots) > 0  # /checkpoint ignored
    with RunFile(_copy(run1, tmp_path / "n.h5", remove)) as run:
        assert run.provenance == {}


def test_timeseries_haines_network_t_invaded_equal_h5py(run1):
    with h5py.File(run1, "r") as f, RunFile(run1) as run:
        ts = run.timeseries
        assert sorted(ts.keys()) == sorted(f["timeseries"]) and len(ts) == len(f["timeseries"])
        assert "P_inj" in ts and "nope" not in ts
        for k in f["timeseries"]:
            ref = f["timeseries"][k][()]
            np.testing.assert_array_equal(ts[k], ref, err_msg=k)
            assert ts[k].dtype == ref.dtype and ts.shape(k) == ref.shape
        assert ts.P_inj is ts["P_inj"]  # attribute access, cached
        with pytest.raises(KeyError, match="nope"):
            ts["nope"]
        assert sorted(run.haines) == ["P_after", "P_before", "drop", "step", "t"]
        for k in run.haines:
            np.testing.assert_array_equal(run.haines[k], f["haines"][k][()], err_msg=k)
        assert len(run.haines["step"]) == run.summary["n_haines"] > 0
        net = run.network
        assert sorted(net.keys()) == ["inlet", "r0_x", "r0_y"]
        for k in ("r0_x", "r0_y", "inlet"):
            np.testing.assert_array_equal(getattr(net, k), f["network"][k][()])
            np.testing.assert_array_equal(net[k], f["network"][k][()])
        assert net.r0_x.shape == (12, 11) and net.r0_y.shape == (13, 10)
        assert net.inlet.sum() == 4
        np.testing.assert_array_equal(run.t_invaded, f["pores/t_invaded"][()])
        assert np.isinf(run.t_invaded).any() and (run.t_invaded == 0).sum() == 4


def test_snapshots_in_time_order_with_attributes_and_fields(run1):
    with h5py.File(run1, "r") as f, RunFile(run1) as run:
        names = sorted(f["snapshots"], key=int)
        snaps = run.snapshots
        assert [s.name for s in snaps] == names and len(names) > 5
        assert all(isinstance(s, Snapshot) for s in snaps)
        assert [s.index for s in snaps] == list(range(len(names)))
        for s, n in zip(snaps, names, strict=True):
            g = f["snapshots"][n]
            assert (s.t, s.PV, s.step, s.label) == tuple(
                _plain(g.attrs)[k] for k in ("t", "PV", "step", "label"))
            assert type(s.step) is int and type(s.t) is float and type(s.label) is str
            stored_and_derived = sorted([*g, *(k for k in s.derived if k not in g)])
            assert sorted(s.keys()) == stored_and_derived
            assert s.derived == ("r_x", "r_y") and "r_x" not in g  # float32 default
            fields = s.fields()
            assert sorted(fields) == stored_and_derived
            for k in g:
                np.testing.assert_array_equal(s[k], g[k][()], err_msg=f"{n}/{k}")
                np.testing.assert_array_equal(fields[k], g[k][()])
        t = [s.t for s in snaps]
        assert t == sorted(t) and [s.step for s in snaps] == sorted(s.step for s in snaps)
        assert snaps[-1]["u"].shape == (13, 11, 2) and snaps[-1]["s"].shape == (12, 10)


def test_snapshot_lookup_by_label_and_index(run1):
    with RunFile(run1) as run:
        snaps = run.snapshots
        perc = run.snapshot("percolation")
        assert perc.label == "percolation" and perc.step < run.snapshot("end").step
        assert perc.t == pytest.approx(run.summary["T_p"])
        assert run.snapshot("end") is snaps[-1] and snaps[-1].label == "end"
        assert run.snapshot(0) is snaps[0] and run.snapshot(-1) is snaps[-1]
        assert run.snapshot(np.int64(2)) is snaps[2]
        assert run.snapshot("pv0.1").PV >= 0.1
        with pytest.raises(KeyError, match="percolation"):  # lists the labels
            run.snapshot("nope")
        with pytest.raises(IndexError):
            run.snapshot(len(snaps))


def test_node_xy_is_reference_plus_u(run1):
    with h5py.File(run1, "r") as f, RunFile(run1) as run:
        a = float(f["config"].attrs["a"])
        snap = run.snapshot("end")
        u = f[f"snapshots/{snap.name}/u"][()]
        assert np.abs(u).max() > 0
        xy = snap.node_xy()
        assert xy.shape == (13, 11, 2)
        for i, j in ((0, 0), (3, 7), (12, 10), (12, 0)):
            assert xy[i, j, 0] == pytest.approx(2 * a * i + u[i, j, 0], abs=1e-15)
            assert xy[i, j, 1] == pytest.approx(2 * a * j + u[i, j, 1], abs=1e-15)
        np.testing.assert_allclose(snap.node_xy(a=2 * a) - xy,
                                   snap.node_xy(a=a) - snap.node_xy(a=0.0), atol=1e-15)


def test_status_failed_and_incomplete(run1, tmp_path):
    def failed(f):
        f["summary"].attrs["status"] = "failed"
        f["summary"].attrs["error"] = "mechanics did not converge"

    def partial(f):
        for g in ("summary", "timeseries", "haines", "pores"):
            del f[g]

    with RunFile(_copy(run1, tmp_path / "f.h5", failed)) as run:
        assert run.status == "failed" and run.summary["error"].startswith("mechanics")
    with RunFile(_copy(run1, tmp_path / "r.h5.partial", partial)) as run:
        assert run.status == "incomplete" and run.summary == {}
        assert len(run.timeseries) == 0 and list(run.timeseries.keys()) == []
        assert run.haines == {} and run.t_invaded is None
        assert len(run.snapshots) > 0 and run.snapshot(-1)["s"].shape == (12, 10)
        assert run.network.r0_x.shape == (12, 11)


def test_reads_a_file_still_open_for_writing(run1, tmp_path):
    # A live run holds its .partial file open for writing (HDF5 locks it).
    live = _copy(run1, tmp_path / "live.h5.partial")
    code = ("import sys; from pnm_petsc.post.reader import RunFile; "
            f"r = RunFile({str(live)!r}); print(len(r.snapshots), r.snapshot(-1)['s'].shape)")
    plain = f"import h5py; h5py.File({str(live)!r}, 'r')"
    env = {"PYTHONPATH": ROOT, "PATH": "/usr/bin"}
    with h5py.File(live, "r+") as f:
        f.flush()
        locked = subprocess.run([sys.executable, "-c", plain], capture_output=True, text=True,
                                timeout=60, env=env)
        if locked.returncode == 0:
            pytest.skip("HDF5 file locking is off here")
        assert "lock" in locked.stderr
        proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                              timeout=60, env=env)
    assert proc.returncode == 0, proc.stderr
    with h5py.File(run1, "r") as f:
        assert proc.stdout.split()[0] == str(len(f["snapshots"]))


def test_context_manager_and_plain_close(run1):
    with RunFile(run1) as run:
        s = run.snapshot(0)["s"]
        assert not run.closed
    assert run.closed and s.shape == (12, 10)  # arrays read stay valid
    assert run.snapshot(0)["s"] is s  # cached
    with pytest.raises(RunFileError, match="closed"):
        run.snapshot(1)["s"]
    run = RunFile(run1)
    assert run.status == "complete"
    run.close()
    run.close()  # idempotent
    assert run.closed
    with pytest.raises(RunFileError, match="closed"):
        run.timeseries["t"]


# ---------------------------------------------------------------------------- laziness
@pytest.fixture
def reads(monkeypatch):
    """Names of the datasets read through h5py (any of its read paths)."""
    seen = []
    for meth in ("__getitem__", "read_direct", "__array__"):
        orig = getattr(h5py.Dataset, meth)

        def spy(self, *args, _orig=orig, **kw):
            seen.append(self.name)
            return _orig(self, *args, **kw)

        monkeypatch.setattr(h5py.Dataset, meth, spy)
    return seen


def test_only_what_is_asked_is_read(run1, reads):
    with RunFile(run1) as run:
        _ = run.config, run.summary, run.provenance, run.status, run.Nx, run.Ny
        snaps = run.snapshots
        [(s.t, s.PV, s.step, s.label, s.keys()) for s in snaps]
        run.timeseries.keys(), run.network.keys(), run.timeseries.shape("t")
        assert reads == []
        snaps[3]["s"]
        assert reads == [f"/snapshots/{snaps[3].name}/s"]
        snaps[3]["s"], run.snapshot(3)["s"]
        assert len(reads) == 1  # cached
        run.timeseries["P_inj"]
        _ = run.network.r0_x
        assert reads[1:] == ["/timeseries/P_inj", "/network/r0_x"]
        snaps[0].node_xy()
        assert reads[3:] == [f"/snapshots/{snaps[0].name}/u"]


def test_the_spy_sees_eager_reads(run1, reads):
    # The laziness test's instrument does catch a plain h5py read.
    with h5py.File(run1, "r") as f:
        f["snapshots/0000/s"][()]
        np.asarray(f["snapshots/0000/p"])
    assert reads[:1] == ["/snapshots/0000/s"] and "/snapshots/0000/p" in reads


def test_io_and_info_import_neither_petsc_nor_mpi(run1):
    code = ("import sys; from pnm_petsc.post.reader import RunFile; "
            "from pnm_petsc.post.info import print_info; "
            f"r = RunFile({str(run1)!r}); r.snapshot(-1).fields(); r.timeseries['t']; "
            f"print_info({str(run1)!r}); "
            "bad = [m for m in ('petsc4py', 'mpi4py') if m in sys.modules]; "
            "assert not bad, bad")
    proc = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                          text=True, timeout=60, env={"PYTHONPATH": ROOT, "PATH": "/usr/bin"})
    assert proc.returncode == 0, proc.stderr


# ---------------------------------------------------------------------------- ranks
def _close(a, b, name, rtol=1e-8):
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    assert a.shape == b.shape, name
    finite = np.isfinite(a)
    assert np.array_equal(finite, np.isfinite(b)) and np.array_equal(a[~finite], b[~finite]), \
        name
    scale = np.max(np.abs(a[finite]), initial=0.0)
    np.testing.assert_allclose(b[finite], a[finite], rtol=rtol, atol=rtol * scale,
                               err_msg=name)


def _rtol(snap, name):
    """Values that agree to 1e-8 may round to neighbouring float32s: allow one ulp."""
    return 1e-8 if snap.dtype(name).itemsize == 8 else 1e-8 + 2.0 ** -23


def test_peak_memory_of_the_largest_rank_is_recorded(run1, run2):
    # What a job script must request, in MB: a PETSc + numpy process on a small network
    # takes tens of MB (KiB or bytes unconverted would be far outside).
    with RunFile(run1) as r1, RunFile(run2) as r2:
        for r in (r1, r2):
            assert 20.0 < r.summary["rss_max_mb"] < 4096.0


def test_one_and_two_ranks_read_the_same(run1, run2):
    with RunFile(run1) as r1, RunFile(run2) as r2:
        assert r1.config == r2.config
        assert (r1.summary["ranks"], r2.summary["ranks"]) == (1, 2)
        for k, v in r1.summary.items():
            if k not in RANK_DEPENDENT_SUMMARY:
                if isinstance(v, float):
                    _close(v, r2.summary[k], k)
                else:
                    assert r2.summary[k] == v, k
        assert sorted(r1.timeseries) == sorted(r2.timeseries)
        for k in r1.timeseries:
            if k not in DIAGNOSTICS:
                _close(r1.timeseries[k], r2.timeseries[k], k)
        assert sorted(r1.haines) == sorted(r2.haines)
        for k in r1.haines:
            _close(r1.haines[k], r2.haines[k], f"haines/{k}")
        for k in r1.network:
            np.testing.assert_array_equal(r1.network[k], r2.network[k])
        _close(r1.t_invaded, r2.t_invaded, "t_invaded")
        assert [(s.label, s.step) for s in r1.snapshots] == \
            [(s.label, s.step) for s in r2.snapshots]
        for s1, s2 in zip(r1.snapshots, r2.snapshots, strict=True):
            _close(s1.t, s2.t, "t")
            _close(s1.PV, s2.PV, "PV")
            f1, f2 = s1.fields(), s2.fields()
            assert sorted(f1) == sorted(f2)
            for k in f1:
                _close(f1[k], f2[k], f"{s1.name}/{k}", _rtol(s1, k))
            _close(s1.node_xy(), s2.node_xy(), f"{s1.name} node_xy", _rtol(s1, "u"))


# ---------------------------------------------------------------------------- errors
def _bad_files(run1, tmp_path):
    garbage = tmp_path / "garbage.h5"
    garbage.write_bytes(b"this is not an HDF5 file\n" * 40)
    truncated = tmp_path / "truncated.h5"
    data = run1.read_bytes()
    truncated.write_bytes(data[: len(data) // 2])
    stub = tmp_path / "stub.h5"
    stub.write_bytes(data[:5])
    foreign = tmp_path / "foreign.h5"
    with h5py.File(foreign, "w") as f:
        f["data"] = np.arange(3)
        f.create_group("summary").attrs["status"] = "complete"
    return {"missing": (tmp_path / "missing.h5", "no such"),
            "garbage": (garbage, "not an HDF5 file"),
            "truncated": (truncated, "truncated"),
            "stub": (stub, "truncated"),
            "foreign": (foreign, "without a /config"),
            "directory": (tmp_path, "directory")}


@pytest.mark.parametrize("kind", ["missing", "garbage", "truncated", "stub", "foreign",
                                  "directory"])
def test_bad_files_raise_run_file_error(run1, tmp_path, kind):
    path, why = _bad_files(run1, tmp_path)[kind]
    with pytest.raises(RunFileError) as err:
        RunFile(path)
    assert isinstance(err.value, ValueError)
    assert str(path) in str(err.value) and why in str(err.value), str(err.value)


# ---------------------------------------------------------------------------- info
def test_info_prints_config_summary_and_the_snapshot_list(run1, capsys):
    assert print_info(str(run1)) == 0
    out = capsys.readouterr().out
    assert "status complete" in out and "[config]" in out and "[summary]" in out
    assert "  Nx = 12" in out and "  S_p = " in out
    rows = out.split("[snapshots]\n", 1)[1].splitlines()
    assert rows[0].split() == ["index", "label", "step", "t", "(s)", "PV"]
    with RunFile(run1) as run:
        snaps = run.snapshots
        assert f"{run.summary['steps']} steps, {len(snaps)} snapshots" in out
    assert len(rows) == 1 + len(snaps)
    for row, s in zip(rows[1:], snaps, strict=True):
        index, label, step, t, pv = row.split()
        assert (int(index), label, int(step)) == (s.index, s.label, s.step)
        assert float(t) == pytest.approx(s.t, rel=1e-5)
        assert float(pv) == pytest.approx(s.PV, rel=1e-5)


def test_info_on_an_incomplete_run(run1, tmp_path, capsys):
    def partial(f):
        for g in ("summary", "timeseries", "haines", "pores"):
            del f[g]

    path = _copy(run1, tmp_path / "r.h5.partial", partial)
    assert print_info(str(path)) == 0
    out = capsys.readouterr().out
    assert "status incomplete" in out and "pv0.05" in out


def test_info_exits_2_with_one_line_on_bad_files(run1, tmp_path):
    for kind, (path, why) in _bad_files(run1, tmp_path).items():
        proc = run_cli(["info", str(path)], check=False, timeout=60)
        assert proc.returncode == 2, (kind, proc.stdout, proc.stderr)
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1 and why in lines[0] and "not a readable" in lines[0], \
            (kind, proc.stderr)
        assert proc.stdout == ""
    proc = run_cli(["info", str(run1)], timeout=60)
    assert "[snapshots]" in proc.stdout and " percolation " in proc.stdout


def test_print_info_without_a_path(capsys):
    assert print_info(None) == 2
    assert "needs a run file" in capsys.readouterr().err
