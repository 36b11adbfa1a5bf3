"""Check 8: the faster step rules of issue #27 against one pore a step (``fill_tol = 0``).

Two regimes, each on ``sz['seeds']`` realizations: case A coupled (stable displacement,
Mo = 28) on ``N x N``, and a soft solid (case A with E* = 50 kPa, where the coupling loop
contracts slowly) on ``N_soft x N_soft``. Every realization runs with one pore a step (the
reference, MODEL.md section 8) and with each candidate rule of ``RULES``:

- ``window``: the default before issue #27 (``fill_tol = 2``, docs/model-notes.md note 11);
- ``staggered``: the window with the staggered coupling (``couple_lag``, note 17): a
  step's first solid solve is accepted when it moves the radii by less than
  ``couple_lag rbar``, and the next step starts from it;
- ``front``: the front rule (``step_rule = "front"``, note 17), rounds of the window on the
  lagged fields of one solve with a local update, at ``front_eps``.

The criteria were fixed (by the issue) before the runs: overlap of the invaded patterns at
percolation >= 0.99, ``|dS_p| <= 2e-3``, ``|dP_avg| / P_avg <= 2e-3``, ``P_inj(PV)`` within
1 % (relative L2 over the common PV range) and ``u_max`` within 1 %, each realization on
its own. A rule passes a regime when every realization passes.
"""

import os

import numpy as np

from . import figures as F
from .measures import jaccard
from .report import CheckResult, fmt, md_table
from .runs import Task
from .sizes import estimate_s

NAME, TITLE = "faster", "The step rules of issue #27 against one pore a step"

OVERLAP_MIN = 0.99
DS_MAX = 2e-3
DP_AVG_MAX = 2e-3
CURVE_L2_MAX = 0.01
DU_MAX = 0.01

#: The candidate rules: the keys they set (one pore a step is the reference).
RULES = {
    "window": dict(fill_tol=2.0),
    "staggered": dict(fill_tol=2.0, couple_lag=0.01),
    "front": dict(fill_tol=2.0, step_rule="front", front_eps=0.003),
}
#: The regimes: (size key, the keys they set on case A).
REGIMES = {"caseA": ("N", {}), "soft50k": ("N_soft", dict(E_star=50e3))}


def _keep(res):
    f = res.pop("fields")
    return dict(mask=f["invaded"])


def plan(sz):
    """Every realization of every regime with one pore a step and with every rule."""
    tasks = []
    for tag, (size, keys) in REGIMES.items():
        N = sz[size]
        for seed in sz["seeds"]:
            for rule, extra in [("one", dict(fill_tol=0.0)), *RULES.items()]:
                cfg = dict(case="A", Nx=N, Ny=N, seed=seed, snapshot_pv=0.0, **keys, **extra)
                cost = estimate_s(N, 0.65, mechanics=True) / (1.0 if rule == "one" else 3.0)
                tasks.append(Task(f"{tag}-s{seed}-{rule}", cfg=cfg, fields=("invaded",),
                                  post=_keep, cost=cost, max_wall_s=max(1800.0, 6.0 * cost),
                                  series=("PV", "P_inj", "u_max", "volume_error")))
    return tasks


def curve_l2(a, b, n=4000):
    """``P_inj(PV)`` of run ``a`` against reference ``b``: relative L2 on the common range,
    each curve a step function of PV (the value of the step that ends at or after it)."""
    lo, hi = max(a["PV"][0], b["PV"][0]), min(a["PV"][-1], b["PV"][-1])
    x = np.linspace(lo, hi, n)

    def at(r):
        return r["P_inj"][np.searchsorted(r["PV"], x).clip(0, r["PV"].size - 1)]

    pa, pb = at(a), at(b)
    return float(np.sqrt(np.mean((pa - pb) ** 2) / np.mean(pb ** 2)))


def compare(run, ref):
    """The numbers of one run against its reference (both complete)."""
    s, s0 = run["summary"], ref["summary"]
    c = dict(steps=run["steps"], steps_ref=ref["steps"],
             saved=ref["steps"] / max(run["steps"], 1), wall_s=run["wall_s"],
             wall_ref_s=ref["wall_s"], overlap=jaccard(run["mask"], ref["mask"]),
             dS_p=abs(s["S_p"] - s0["S_p"]), dP_avg=abs(s["P_avg"] / s0["P_avg"] - 1.0),
             curve=curve_l2(run["series"], ref["series"]),
             du=abs(s["u_max"] / s0["u_max"] - 1.0) if s0["u_max"] > 0 else 0.0)
    c["passed"] = bool(c["overlap"] >= OVERLAP_MIN and c["dS_p"] <= DS_MAX
                       and c["dP_avg"] <= DP_AVG_MAX and c["curve"] <= CURVE_L2_MAX
                       and c["du"] <= DU_MAX)
    return c


def evaluate(results, sz, figdir):
    """Every rule against the reference, realization by realization."""
    chk = CheckResult(NAME, TITLE, setup=(
        f"case A coupled on {sz['N']} x {sz['N']} and E* = 50 kPa on {sz['N_soft']} x "
        f"{sz['N_soft']}, seeds {sz['seeds']}, to percolation, against fill_tol = 0 (one pore "
        f"a step); rules: " + "; ".join(f"{k}: " + ", ".join(f"{a} = {b}" for a, b in v.items())
                                          for k, v in RULES.items())))
    criteria = (f"overlap >= {OVERLAP_MIN}, |dS_p| <= {DS_MAX}, |dP_avg|/P_avg <= "
                f"{DP_AVG_MAX}, P(PV) L2 <= {CURVE_L2_MAX}, |du_max|/u_max <= {DU_MAX}")
    rows, numbers = [], {}
    for tag in REGIMES:
        for rule in RULES:
            verdicts, measured = [], []
            for seed in sz["seeds"]:
                ref, run = results.get(f"{tag}-s{seed}-one"), results.get(f"{tag}-s{seed}-{rule}")
                if not (ref and run and ref["status"] == run["status"] == "complete"):
                    st = [r["status"] if r else "missing" for r in (ref, run)]
                    verdicts.append(False)
                    measured.append(f"seed {seed}: reference {st[0]}, run {st[1]}")
                    continue
                c = numbers[f"{tag}-s{seed}-{rule}"] = compare(run, ref)
                verdicts.append(c["passed"])
                measured.append(f"seed {seed}: overlap {fmt(c['overlap'])}, |dS_p| "
                                f"{fmt(c['dS_p'])}, dP {fmt(c['dP_avg'])}, L2 {fmt(c['curve'])}"
                                f", du {fmt(c['du'])}, {fmt(c['saved'])}x fewer steps")
                rows.append([tag, rule, seed, c["steps_ref"], c["steps"], c["overlap"],
                             c["dS_p"], c["dP_avg"], c["curve"], c["du"], c["wall_ref_s"],
                             c["wall_s"], "pass" if c["passed"] else "FAIL"])
            chk.add(f"{tag}, {rule}", criteria, "; ".join(measured), all(verdicts))
    chk.numbers = dict(compare=numbers, rules=RULES)
    chk.text.append(md_table(["regime", "rule", "seed", "steps (one pore)", "steps", "overlap",
                              "|dS_p|", "|dP_avg|/P_avg", "P(PV) L2", "|du_max|", "wall ref (s)",
                              "wall (s)", "verdict"], rows))
    seed = sz["seeds"][0]
    runs = [(f"{tag}-s{seed}-{rule}", style, f"{tag}, {rule}") for tag in REGIMES
            for rule, style in (("one", "-"), ("staggered", "--"), ("front", ":"))]
    p = F.pinj_figure(results, runs, os.path.join(figdir, "faster.png"),
                      "Injection pressure: faster rules against one pore a step")
    if p:
        chk.figures.append((p, "P_inj against PV: one pore a step (solid), staggered "
                               "(dashed), front (dotted)"))
    return chk
