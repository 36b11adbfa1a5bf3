"""Check 7: the tolerance step rule (``fill_tol``, model note 11) against one pore a step.

Four regimes on one network (issue #15 item 3): case A with the invader made 100 times more
viscous than the defender (stable displacement, ``mu_in = 0.1 Pa s``, case A's
``q = 1e-6 m3/s``) and 1e4 times less viscous (viscous fingering, ``mu_in = 1e-7 Pa s`` at
``q = 1e-4 m3/s``, as in check 2), each with the solid coupled and rigid. Every regime runs
once with ``fill_tol = 0`` (one pore a step, the reference) and at each window of
``sz['tols']``, which includes the default ``FILL_TOL_STABLE``. The criteria were fixed
before the first run: where the rule is the default (``mu_in >= mu_def``) it must match the
reference within the tolerances below; in the fingering regime, where the default stays one
pore a step, the same numbers are reported (INFO), to show why.
"""

import os

import numpy as np

from ..model.config import FILL_TOL_STABLE
from . import figures as F
from .measures import jaccard
from .report import CheckResult, fmt, md_table
from .runs import Task
from .sizes import estimate_s

NAME, TITLE = "steprule", "Tolerance step rule against one pore a step"

#: Criteria (fixed before the runs) where the window is the default.
OVERLAP_MIN = 0.97  # pattern overlap |a & b| / |a | b| at percolation
DS_MAX = 0.01  # |S_p - S_p(ref)|
DP_AVG_MAX = 0.01  # |P_avg / P_avg(ref) - 1|
CURVE_L1_MAX = 0.01  # mean |P(PV) - P_ref(PV)| / mean P_ref over the common PV range

#: The regimes: (mu_in, q, mechanics); mu_def = 1e-3 Pa s, otherwise case A.
REGIMES = {
    "stable-coupled": (0.1, 1e-6, True),
    "stable-rigid": (0.1, 1e-6, False),
    "fingering-coupled": (1e-7, 1e-4, True),
    "fingering-rigid": (1e-7, 1e-4, False),
}


def _keep(res):
    f = res.pop("fields")
    return dict(mask=f["invaded"])


def plan(sz):
    """Every regime at ``fill_tol = 0`` and at every window of ``sz['tols']``."""
    N, tasks = sz["N"], []
    for tag, (mu_in, q, mech) in REGIMES.items():
        frac = 0.65 if tag.startswith("stable") else 0.15
        for tol in _tols(sz, with_zero=True):
            cfg = dict(case="A", Nx=N, Ny=N, seed=sz["seed"], mu_in=mu_in, q=q,
                       mechanics=mech, fill_tol=tol, snapshot_pv=0.0)
            # The window saves about 2-4x the steps on compact fronts (fewer on fingers).
            cost = estimate_s(N, frac, mechanics=mech) / (1.0 if tol == 0 else 2.5)
            tasks.append(Task(f"{tag}-tol{tol:g}", cfg=cfg, fields=("invaded",), post=_keep,
                              cost=cost, max_wall_s=max(900.0, 6.0 * cost),
                              series=("PV", "P_inj", "volume_error")))
    return tasks


def _tols(sz, with_zero=False):
    tols = sorted({float(t) for t in sz["tols"]} | {FILL_TOL_STABLE})
    return [0.0, *tols] if with_zero else tols


def curve_difference(a, b, n=2000):
    """Relative differences of two ``P_inj(PV)`` curves on their common PV range.

    ``P_inj`` of a step holds over the injection of that step, so each curve is read as a
    step function of PV (the value of the step that ends at or after each PV).

    Returns
    -------
    l1, max : float
        ``mean |Pa - Pb| / mean |Pb|`` and ``max |Pa - Pb| / max |Pb|`` (b the reference).
    """
    lo = max(a["PV"][0], b["PV"][0])
    hi = min(a["PV"][-1], b["PV"][-1])
    x = np.linspace(lo, hi, n)

    def at(r):
        i = np.searchsorted(r["PV"], x).clip(0, r["PV"].size - 1)
        return r["P_inj"][i]

    pa, pb = at(a), at(b)
    return (float(np.mean(np.abs(pa - pb)) / np.mean(np.abs(pb))),
            float(np.max(np.abs(pa - pb)) / np.max(np.abs(pb))))


def compare(run, ref):
    """The comparison numbers of one run against its reference (complete runs)."""
    s, s0 = run["summary"], ref["summary"]
    l1, mx = curve_difference(run["series"], ref["series"])
    return dict(steps=run["steps"], steps_ref=ref["steps"],
                saved=ref["steps"] / max(run["steps"], 1),
                wall_s=run["wall_s"], wall_ref_s=ref["wall_s"],
                overlap=jaccard(run["mask"], ref["mask"]), S_p=s["S_p"], S_p_ref=s0["S_p"],
                dS_p=abs(s["S_p"] - s0["S_p"]), P_avg=s["P_avg"],
                dP_avg_rel=abs(s["P_avg"] / s0["P_avg"] - 1.0),
                curve_l1=l1, curve_max=mx, volume_error_max=s["volume_error_max"])


def evaluate(results, sz, figdir):
    """Every regime against its reference; criteria where the window is the default."""
    N, tols, tol = sz["N"], _tols(sz), FILL_TOL_STABLE
    chk = CheckResult(NAME, TITLE, setup=(
        f"{N} x {N}, seed {sz['seed']}, case A otherwise; stable displacement mu_in = 0.1 "
        f"Pa s (Mo = 100) at q = 1e-6 m3/s, viscous fingering mu_in = 1e-7 Pa s (Mo = 1e-4) "
        f"at q = 1e-4 m3/s; mechanics on and off; fill_tol in {tols} (default for "
        f"mu_in >= mu_def: {tol:g}) against fill_tol = 0 (one pore a step), default "
        f"dt_max, to percolation. Curve: P_inj against PV on the common PV range."))
    rows, numbers = [], {}
    for tag in REGIMES:
        stable = tag.startswith("stable")
        ref = results.get(f"{tag}-tol0")
        for t in tols:
            run = results.get(f"{tag}-tol{t:g}")
            judged = stable and t == tol
            if not (ref and run and ref["status"] == run["status"] == "complete"):
                st = [r["status"] if r else "missing" for r in (ref, run)]
                chk.add(f"{tag}, fill_tol {t:g}", "both runs complete",
                        f"reference {st[0]}, fill_tol run {st[1]}", False if judged else None)
                continue
            c = numbers[f"{tag}-tol{t:g}"] = compare(run, ref)
            measured = (f"overlap {fmt(c['overlap'])}, |dS_p| {fmt(c['dS_p'])}, "
                        f"|dP_avg|/P_avg {fmt(c['dP_avg_rel'])}, P(PV) L1 "
                        f"{fmt(c['curve_l1'])} (max {fmt(c['curve_max'])}); steps "
                        f"{c['steps']} vs {c['steps_ref']} ({fmt(c['saved'])}x fewer)")
            if judged:
                chk.add(f"{tag}, fill_tol {t:g} (the default)", f"overlap >= {OVERLAP_MIN}, "
                        f"|dS_p| <= {DS_MAX}, |dP_avg|/P_avg <= {DP_AVG_MAX}, P(PV) L1 <= "
                        f"{CURVE_L1_MAX}", measured,
                        c["overlap"] >= OVERLAP_MIN and c["dS_p"] <= DS_MAX
                        and c["dP_avg_rel"] <= DP_AVG_MAX and c["curve_l1"] <= CURVE_L1_MAX)
            else:
                why = "" if stable else " (default here: one pore a step)"
                chk.add(f"{tag}, fill_tol {t:g}{why}", "for the record", measured, None)
            rows.append([tag, t, c["steps_ref"], c["steps"], c["saved"], c["overlap"],
                         c["S_p_ref"], c["dS_p"], c["dP_avg_rel"], c["curve_l1"],
                         c["curve_max"], c["wall_ref_s"], c["wall_s"]])
    chk.numbers = dict(tol=tol, tols=tols, compare=numbers)
    chk.text.append(md_table(["regime", "fill_tol", "steps (fill_tol 0)", "steps", "saved",
                              "overlap", "S_p (ref)", "|dS_p|", "|dP_avg|/P_avg", "P(PV) L1",
                              "P(PV) max", "wall ref (s)", "wall (s)"], rows))
    runs = [(f"{tag}-tol{t:g}", style, f"{tag}, fill_tol {t:g}")
            for tag in REGIMES for t, style in ((0.0, "-"), (tol, "--"))]
    p = F.pinj_figure(results, runs, os.path.join(figdir, "steprule.png"),
                      f"Injection pressure: fill_tol = {tol:g} against 0")
    if p:
        chk.figures.append((p, "P_inj against PV, one pore a step (solid) and the default "
                               "window (dashed)"))
    return chk
