"""The pure pieces of the verification report (pnm_petsc.verify): measures, the
invasion-percolation reference, the classifier, the report writer, one farmed task."""

import collections
import itertools
import json

import numpy as np
import pytest

from pnm_petsc.post.patterns import classify_pattern
from pnm_petsc.verify import ipref
from pnm_petsc.verify.classify import agrees, lenormand_domain
from pnm_petsc.verify.measures import (
    boundary_fraction,
    fractal_dimension,
    ip_overlap,
    is_monotone,
    jaccard,
    linear_slope,
    pore_distance,
    value_at,
)
from pnm_petsc.verify.report import CheckResult, kept_checks, write_report


def disk(N, R):
    return pore_distance(N, N) <= R


def test_fractal_dimension_of_a_disk_is_two_and_of_a_line_one():
    D, r, M = fractal_dimension(disk(512, 200))
    assert D == pytest.approx(2.0, abs=0.05)
    assert np.all(np.diff(M) > 0) and r[0] == pytest.approx(0.02 * 512)
    line = np.zeros((512, 512), dtype=bool)
    line[:, 255] = True
    assert fractal_dimension(line)[0] == pytest.approx(1.0, abs=0.05)


def test_measures():
    a, b = disk(64, 10), disk(64, 20)
    assert jaccard(a, b) == pytest.approx(a.sum() / b.sum())
    assert jaccard(a, a) == 1.0
    assert boundary_fraction(disk(256, 100)) < 0.05
    line = np.zeros((64, 64), dtype=bool)
    line[:, 31] = True
    assert boundary_fraction(line) == 1.0
    x = np.linspace(0, 1, 11)
    assert linear_slope(x, 3 * x + 1, 0.1, 1.0) == pytest.approx(3.0)
    assert value_at(x, 2 * x, 0.5) == pytest.approx(1.0)
    assert is_monotone([1, 2, 2, 3]) and not is_monotone([1, 3, 2])
    assert is_monotone([3, 2, 2.005], increasing=False, tol=0.01)


def _radius(r_nodes, i, j, d):
    """Throat ``d`` (W, E, S, N) of pore ``(i, j)``: the node edge it crosses (MODEL.md 1)."""
    # Pore (i, j) sits between nodes i, i+1 and j, j+1: its west and east throats cross
    # the y-edges at nodes i and i+1, its south and north throats the x-edges at j and j+1.
    return (r_nodes[1, i, j], r_nodes[1, i + 1, j], r_nodes[0, i, j], r_nodes[0, i, j + 1])[d]


NEIGHBOURS = ((-1, 0), (1, 0), (0, -1), (0, 1))  # W, E, S, N


def _trapped_by_flood_fill(free):
    """Pores of ``free`` that no path of ``free`` pores joins to the outer ring (a BFS)."""
    Nx, Ny = free.shape
    reached = np.zeros_like(free)
    queue = collections.deque()
    for i, j in itertools.product(range(Nx), range(Ny)):
        if free[i, j] and (i in (0, Nx - 1) or j in (0, Ny - 1)):
            reached[i, j] = True
            queue.append((i, j))
    while queue:
        i, j = queue.popleft()
        for di, dj in NEIGHBOURS:
            ni, nj = i + di, j + dj
            if 0 <= ni < Nx and 0 <= nj < Ny and free[ni, nj] and not reached[ni, nj]:
                reached[ni, nj] = True
                queue.append((ni, nj))
    return free & ~reached


def _brute_force_ip(r_nodes, Nx, Ny, trapping):
    """IP without a heap or labelling: every step scans every front throat for the widest,
    and (with trapping) floods the defending fluid from the outer ring after every step."""
    inv = np.zeros((Nx, Ny), dtype=bool)
    inv[Nx // 2 - 1: Nx // 2 + 1, Ny // 2 - 1: Ny // 2 + 1] = True  # the inlet
    trapped = np.zeros_like(inv)
    order = []
    while True:
        best = None
        for i, j in itertools.product(range(Nx), range(Ny)):
            if not inv[i, j]:
                continue
            for d, (di, dj) in enumerate(NEIGHBOURS):
                ni, nj = i + di, j + dj
                if 0 <= ni < Nx and 0 <= nj < Ny and not inv[ni, nj] and not trapped[ni, nj]:
                    if best is None or _radius(r_nodes, i, j, d) > best[0]:
                        best = (_radius(r_nodes, i, j, d), ni, nj)
        _, i, j = best
        inv[i, j] = True
        order.append((i, j))
        if i in (0, Nx - 1) or j in (0, Ny - 1):
            return order
        if trapping:
            trapped |= _trapped_by_flood_fill(~inv & ~trapped)


def test_flood_fill_reference_on_a_hand_made_grid():
    # An invaded ring (x) around four defending pores: trapped; open the ring: none is.
    rows = ["......",
            ".xxxx.",
            ".x..x.",
            ".x..x.",
            ".xxxx.",
            "......"]
    invaded = np.array([[c == "x" for c in row] for row in rows])
    want = np.zeros_like(invaded)
    want[2:4, 2:4] = True
    np.testing.assert_array_equal(_trapped_by_flood_fill(~invaded), want)
    invaded[4, 2] = False  # a gap to the ring through (4, 2), (5, 2)
    assert not _trapped_by_flood_fill(~invaded).any()


@pytest.mark.parametrize("trapping", [True, False])
def test_ip_reference_against_brute_force(trapping):
    trapping_mattered = 0
    for seed in range(6):
        r = ipref.serial_radii(12, 12, seed, 0.9)
        got = ipref.invasion_percolation(r, 12, 12, trapping=trapping)
        assert got == _brute_force_ip(r, 12, 12, trapping)
        assert len(set(got)) == len(got)
        trapping_mattered += got != ipref.invasion_percolation(r, 12, 12,
                                                               trapping=not trapping)
    assert trapping_mattered  # some realization traps defending fluid on the way


def test_ip_trapping_on_a_constructed_network():
    # Wide throats lead the invader around pore (2, 5) (inlet: pores 3-4 x 3-4); once it is
    # enclosed its widest throat (0.5) is the widest left: invaded only without trapping.
    N = 8
    r = np.full((2, N + 1, N + 1), 0.1)
    ring = [(3, 5), (3, 6), (2, 6), (1, 6), (1, 5), (1, 4), (2, 4)]
    exit_ = [(2, 3), (2, 2), (2, 1), (2, 0)]
    prev = (3, 4)
    for k, p in enumerate(ring + exit_):
        rad = 0.9 - 0.01 * k if k < len(ring) else 0.4 - 0.01 * k
        (i0, j0), (i1, j1) = prev, p
        if i0 == i1:
            r[0, i0, max(j0, j1)] = rad
        else:
            r[1, max(i0, i1), j0] = rad
        prev = p
    r[0, 2, 5] = 0.5  # between (2, 4) and (2, 5)
    assert ipref.invasion_percolation(r, N, N, trapping=True) == ring + exit_
    assert ipref.invasion_percolation(r, N, N, trapping=False) == ring + [(2, 5)] + exit_


def test_serial_radii_are_the_simulator_realization(comm):
    from pnm_petsc.model.config import Config
    from pnm_petsc.solver.simulation import Simulation
    from pnm_petsc.verify.runs import _gather

    cfg = Config.from_dict(dict(Nx=8, Ny=6, lam=0.7, seed=5, mechanics=False))
    sim = Simulation(cfg, comm)
    try:
        # The whole network on every rank, whatever the number of ranks.
        r0 = comm.tompi4py().bcast(_gather(sim, ("r0",)))["r0"]
    finally:
        sim.destroy()
    np.testing.assert_array_equal(r0, ipref.serial_radii(8, 6, 5, 0.7, cfg.rbar))


def test_classifier_on_synthetic_patterns():
    N = 64
    r = ipref.serial_radii(N, N, 7, 0.3)
    ip = ipref.cluster_mask(ipref.invasion_percolation(r, N, N), N, N)
    fingers = np.zeros((N, N), dtype=bool)  # a straight cross: not where IP goes
    fingers[:, N // 2 - 1] = fingers[N // 2 - 1, :] = True
    compact = disk(N, 28)
    for mask, want in ((compact, "compact"), (ip, "capillary fingering"),
                       (fingers, "viscous fingering")):
        ind = dict(S_p=mask.mean(), boundary=boundary_fraction(mask),
                   ip_overlap=ip_overlap(mask, r))
        assert classify_pattern(ind) == want, (want, ind)
    assert classify_pattern(dict(S_p=0.2, boundary=0.3)) == "compact"
    # The verification's indicators decide over the run-file ones (docs/verification.md).
    assert classify_pattern(dict(S_p=0.2, ip_overlap=0.6, active_fraction=0.9)) == \
        "capillary fingering"
    assert classify_pattern(dict(S_p=0.2, ip_overlap=0.4, active_fraction=0.01, Ca=1e-8)) == \
        "viscous fingering"
    assert classify_pattern(dict(S_p=0.2, boundary=0.3, ip_overlap=0.9)) == "compact"
    # Without them the figures' rules apply (docs/figures.md).
    assert classify_pattern(dict(S_p=0.2, boundary=0.6, active_fraction=0.01)) == \
        "capillary fingering"
    assert lenormand_domain(-4, -3) == "viscous fingering"
    assert lenormand_domain(3, -2) == "stable displacement"
    assert lenormand_domain(0, -8) == "capillary fingering"
    assert lenormand_domain(0, -3) is None
    assert agrees("compact", "stable displacement") and agrees("compact", None) is None
    assert agrees("viscous fingering", "capillary fingering") is False


def test_report_has_a_pass_or_fail_line_per_check(tmp_path):
    good = CheckResult("a", "First check", wall_s=60.0)
    good.add("x", "x < 1", "0.5", True)
    good.add("note", "for the record", "|v| = 3", None)
    bad = CheckResult("b", "Second check", wall_s=1.0, numbers=dict(v=float("nan")))
    bad.add("y", "y > 1", "0.5", False)
    none = CheckResult("c", "Third check", error="boom")
    md, js = write_report(str(tmp_path), [good, bad, none], dict(mode="test", wall_s=61.0),
                          extra=dict(fill_batch=[dict(fill_batch=1, S_p=0.5)]))
    text = open(md).read()
    lines = [ln for ln in text.splitlines() if ln.startswith("| 1 |") or ln.startswith("| 2 |")
             or ln.startswith("| 3 |")]
    assert len(lines) == 3
    assert "**PASS**" in lines[0] and "x < 1 → 0.5" in lines[0]
    assert "**FAIL**" in lines[1] and "y > 1 → 0.5" in lines[1]
    assert "**FAIL**" in lines[2] and "boom" in lines[2]
    assert "\\|v\\| = 3" in text and "1 of 3 checks pass" in text
    data = json.load(open(js))
    assert [data["checks"][k]["passed"] for k in "abc"] == [True, False, False]
    assert data["checks"]["b"]["numbers"]["v"] is None
    assert data["fill_batch"][0]["S_p"] == 0.5


def test_only_rewrites_the_checks_it_reruns_and_keeps_the_others(tmp_path):
    # verify --only: the report keeps the checks not re-run, section and verdict as they
    # were, marked with the commit that made them; a quick report is never merged in
    out = str(tmp_path)
    a = CheckResult("a", "First check", wall_s=60.0)
    a.add("x", "x < 1", "0.5", True)
    b = CheckResult("b", "Second check", wall_s=120.0, setup="b on 8 x 8")
    b.add("y", "y > 1", "0.5", False)
    b.text.append("| run | y |\n|---|---|\n| r0 | 0.5 |")
    b.figures.append(("figures/b.png", "The b figure"))
    meta = dict(mode="full", wall_s=180.0, commit="aaaa", date="day 1")
    write_report(out, [a, b], meta, extra=dict(fill_batch=[1]))
    kept, extra = kept_checks(out, ["a"], "full")
    assert [c.name for c in kept] == ["b"] and extra == dict(fill_batch=[1])
    assert kept[0].passed is False and kept[0].wall_s == 120.0 and kept[0].commit == "aaaa"
    a2 = CheckResult("a", "First check", wall_s=30.0)
    a2.add("x", "x < 1", "2.0", False)
    md, js = write_report(out, [a2, *kept], dict(meta, commit="bbbb", date="day 2"), extra)
    text = open(md).read()
    assert "x < 1 → 2.0" in text and "x < 1 → 0.5" not in text
    assert "y > 1 → 0.5" in text and "| r0 | 0.5 |" in text and "![The b figure]" in text
    assert "b on 8 x 8" in text and "0 of 2 checks pass" in text
    assert text.count("kept from the report of commit `aaaa`, day 1") == 1
    data = json.load(open(js))
    assert data["checks"]["a"]["commit"] == "bbbb" and data["checks"]["b"]["commit"] == "aaaa"
    assert data["checks"]["b"]["kept"] and data["fill_batch"] == [1]
    # kept twice: still one marker, still the first commit
    again, _ = kept_checks(out, ["a"], "full")
    write_report(out, [a2, *again], dict(meta, commit="cccc", date="day 3"))
    text = open(md).read()
    assert text.count("*Not re-run: kept from") == 1 and "commit `aaaa`, day 1" in text
    assert "| r0 | 0.5 |" in text
    assert kept_checks(out, ["a"], "quick") == ([], {})
    assert kept_checks(str(tmp_path / "none"), ["a"]) == ([], {})


def test_one_task_runs_and_reports(comm):
    from pnm_petsc.verify.runs import Task, execute

    task = Task("t", cfg=dict(case="small", Nx=8, Ny=8, mechanics=False, snapshot_pv=0.0),
                fields=("invaded", "r", "t_invaded"))
    res = execute(task, comm)
    # Every rank checks every rank's result: the result on rank 0, None on the others.
    results = comm.tompi4py().allgather(res)
    assert all(r is None for r in results[1:])
    res = results[0]
    assert res is not None and res["status"] == "complete", res and res["error"]
    assert res["ranks"] == comm.getSize()
    assert res["fields"]["r"].shape == (2, 9, 9)
    assert res["fields"]["invaded"].sum() == np.isfinite(res["fields"]["t_invaded"]).sum()
    assert res["summary"]["percolated"] and res["series"]["volume_error"].max() < 1e-12


def _square(x):
    if x == 3:
        raise ValueError("three")
    return dict(y=x * x)


def test_run_tasks_farms_every_task_once(comm):
    from pnm_petsc.verify.farm import run_tasks
    from pnm_petsc.verify.runs import Task

    tasks = [Task(f"t{i}", fn=_square, args=dict(x=i), cost=float(i % 3)) for i in range(6)]
    tasks.append(Task("everyone", fn=_square, args=dict(x=10), ranks=0))
    out = comm.tompi4py().bcast(run_tasks(tasks, label="test", log=False))
    assert sorted(out) == sorted(t.key for t in tasks)
    assert out["everyone"]["y"] == 100 and out["everyone"]["ranks"] == comm.getSize()
    for i in (0, 1, 2, 4, 5):
        assert out[f"t{i}"]["status"] == "complete" and out[f"t{i}"]["y"] == i * i
        assert out[f"t{i}"]["ranks"] == 1  # a one-rank group
    # A failing task is recorded and the others go on.
    assert out["t3"]["status"] == "failed" and "three" in out["t3"]["error"]


def test_check_groups_cover_every_check_once_with_conservation_last():
    from pnm_petsc.verify.__main__ import CHECKS, GROUPS

    flat = [c for g in GROUPS for c in g]
    assert sorted(flat) == sorted(CHECKS)
    # conservation judges the volume balance of every other check's runs
    assert flat[-1] == "conservation"
