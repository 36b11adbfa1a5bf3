"""The pure pieces of the verification report (pnm_petsc.verify): measures, the
invasion-percolation reference, the classifier, the report writer, one farmed task."""

import itertools
import json

import numpy as np
import pytest

from pnm_petsc.verify import ipref
from pnm_petsc.verify.classify import agrees, classify, lenormand_domain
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
from pnm_petsc.verify.report import CheckResult, write_report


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


def _brute_force_ip(r_nodes, Nx, Ny, trapping):
    """IP without a heap: every step scans every front throat for the widest."""
    R = ipref.pore_throats(r_nodes)
    inv = ipref.cluster_mask([], Nx, Ny)
    trapped = np.zeros_like(inv)
    ring = np.zeros_like(inv)
    ring[[0, -1], :] = ring[:, [0, -1]] = True
    order = []
    while True:
        best = None
        for i, j in itertools.product(range(Nx), range(Ny)):
            if not inv[i, j]:
                continue
            for d, (di, dj) in enumerate(ipref.DIRS):
                ni, nj = i + di, j + dj
                if 0 <= ni < Nx and 0 <= nj < Ny and not inv[ni, nj] and not trapped[ni, nj]:
                    if best is None or R[d, i, j] > best[0]:
                        best = (R[d, i, j], ni, nj)
        _, i, j = best
        inv[i, j] = True
        order.append((i, j))
        if ring[i, j]:
            return order
        if trapping:
            trapped |= ipref._enclosed(~inv & ~trapped, ring)


@pytest.mark.parametrize("trapping", [True, False])
def test_ip_reference_against_brute_force(trapping):
    for seed in range(3):
        r = ipref.serial_radii(12, 12, seed, 0.9)
        got = ipref.invasion_percolation(r, 12, 12, trapping=trapping)
        assert got == _brute_force_ip(r, 12, 12, trapping)
        assert len(set(got)) == len(got)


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

    cfg = Config.from_dict(dict(Nx=8, Ny=6, lam=0.7, seed=5, mechanics=False))
    sim = Simulation(cfg, comm)
    try:
        if comm.getSize() == 1:
            np.testing.assert_array_equal(sim.r0, ipref.serial_radii(8, 6, 5, 0.7, cfg.rbar))
    finally:
        sim.destroy()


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
        assert classify(ind) == want, (want, ind)
    assert classify(dict(S_p=0.2, boundary=0.3)) == "compact"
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


def test_one_task_runs_and_reports(comm):
    from pnm_petsc.verify.runs import Task, execute

    task = Task("t", cfg=dict(case="small", Nx=8, Ny=8, mechanics=False, snapshot_pv=0.0),
                fields=("invaded", "r", "t_invaded"))
    res = execute(task, comm)
    if comm.getRank() == 0:
        assert res["status"] == "complete", res["error"]
        assert res["fields"]["r"].shape == (2, 9, 9)
        assert res["fields"]["invaded"].sum() == np.isfinite(res["fields"]["t_invaded"]).sum()
        assert res["summary"]["percolated"] and res["series"]["volume_error"].max() < 1e-12


def test_check_groups_cover_every_check_once_with_conservation_last():
    from pnm_petsc.verify.__main__ import CHECKS, GROUPS

    flat = [c for g in GROUPS for c in g]
    assert sorted(flat) == sorted(CHECKS)
    # conservation judges the volume balance of every other check's runs
    assert flat[-1] == "conservation"
