"""Check 6: volume balance, the same results on 1 and N ranks, and fill_batch convergence.

The volume balance is judged over every run of this verification (``volume_error`` of
every step, MODEL.md section 8). The rank comparison runs case A once on a one-rank group
and once on all ranks of ``COMM_WORLD``. The fill_batch study runs the uncoupled case A
(mechanics off, to keep fill_batch = 1 affordable) on one network for each fill_batch;
its table also goes to ``results.json`` under ``fill_batch``.
"""

import os

import numpy as np

from ..model.config import DT_MAX_UNCAPPED, FILL_TOL_STABLE
from . import figures as F
from .ipref import order_from_times
from .measures import is_monotone, jaccard
from .report import CheckResult, fmt, md_table
from .runs import Task
from .sizes import estimate_s

NAME, TITLE = "conservation", "Conservation and consistency"
VOLUME_MAX, RANKS_MAX, OVERLAP_FB2, DS_FB2, OVERLAP_TOL = 1e-12, 1e-8, 0.9, 0.02, 0.01
#: The default window (model note 11) against fill_batch = 1, as in check 7.
OVERLAP_WINDOW, DS_WINDOW = 0.97, 0.01


def _world_size():
    from mpi4py import MPI

    return MPI.COMM_WORLD.size


def _mask(res):
    return dict(mask=res.pop("fields")["invaded"])


def plan(sz):
    """The rank pair and the fill_batch runs."""
    n = sz["N_ranks"]
    base = dict(case="A", Nx=n, Ny=n, snapshot_pv=0.0)
    cost = estimate_s(n, 0.65, mechanics=True)
    tasks = [Task("ranks-1", cfg=base, fields=("s", "t_invaded"), cost=cost,
                  series=("P_inj", "volume_error"))]
    if _world_size() > 1:
        tasks.append(Task("ranks-N", cfg=base, fields=("s", "t_invaded"), ranks=0, cost=cost,
                          series=("P_inj", "volume_error")))
    N = sz["N_fb"]
    for fb in sz["fbs"]:
        # fill_tol = 0: fill_batch alone decides the step (the window's default is not 0
        # for this viscous invader).
        cfg = dict(case="uncoupled", Nx=N, Ny=N, fill_batch=fb, fill_tol=0.0, snapshot_pv=0.0,
                   dt_max=DT_MAX_UNCAPPED)
        tasks.append(Task(f"fb{fb}", cfg=cfg, fields=("invaded",), post=_mask,
                          cost=estimate_s(N, 0.65, fill_batch=fb),
                          series=("P_inj", "volume_error")))
    for tol in _tols(sz):
        # The tolerance rule at the default dt_max, as a user gets it.
        cfg = dict(case="uncoupled", Nx=N, Ny=N, fill_tol=tol, snapshot_pv=0.0)
        tasks.append(Task(f"tol{tol:g}", cfg=cfg, fields=("invaded",), post=_mask,
                          cost=estimate_s(N, 0.65, fill_batch=max(1.0, 2 * tol)),
                          series=("P_inj", "volume_error")))
    return tasks


def _tols(sz):
    return sorted({float(t) for t in sz.get("tols", [])} | {FILL_TOL_STABLE})


def evaluate(results, sz, figdir):
    """The three parts; ``sz['volume_errors']`` lists ``(check, key, max error)``."""
    chk = CheckResult(NAME, TITLE, setup=(
        f"Volume balance over every run of this report; case A (coupled) on "
        f"{sz['N_ranks']} x {sz['N_ranks']} on 1 rank and on {_world_size()}; fill_batch in "
        f"{sz['fbs']} on the uncoupled case A (**mechanics off**), {sz['N_fb']} x "
        f"{sz['N_fb']}, seed 0, to percolation."))
    errs = sz.get("volume_errors", [])
    worst = max(errs, key=lambda e: e[2], default=None)
    chk.add("volume balance", f"max volume_error over every step of every run < {VOLUME_MAX:g}",
            f"{fmt(worst[2])} ({worst[0]}/{worst[1]}) over {len(errs)} runs" if worst
            else "no runs", worst is not None and worst[2] < VOLUME_MAX)
    _ranks(chk, results)
    rows = _fill_batch(chk, results, sz, figdir)
    chk.numbers.update(volume_error_max=worst[2] if worst else None, fill_batch=rows)
    return chk


def _ranks(chk, results):
    a, b = results.get("ranks-1"), results.get("ranks-N")
    if not (a and b and a["status"] == b["status"] == "complete"):
        chk.add("1 vs N ranks", "both runs complete", "not run on more than one rank (use "
                "mpiexec -n 2)" if not b else f"{a and a['status']}, {b['status']}", False)
        return
    Pa, Pb = a["series"]["P_inj"], b["series"]["P_inj"]
    same_len = Pa.size == Pb.size
    dP = float(np.max(np.abs(Pa - Pb) / np.abs(Pa))) if same_len else float("inf")
    ds = float(np.max(np.abs(a["fields"]["s"] - b["fields"]["s"])))
    same_order = (order_from_times(a["fields"]["t_invaded"])
                  == order_from_times(b["fields"]["t_invaded"]))
    chk.add(f"1 vs {b['ranks']} ranks", f"same steps and order; max relative difference of "
            f"P_inj and max |s difference| < {RANKS_MAX:g}", f"steps {Pa.size} vs {Pb.size}, "
            f"order {'identical' if same_order else 'differs'}, dP/P {fmt(dP)}, ds {fmt(ds)}; "
            f"wall {fmt(a['wall_s'])} s vs {fmt(b['wall_s'])} s",
            same_len and same_order and dP < RANKS_MAX and ds < RANKS_MAX)
    chk.numbers["ranks"] = dict(steps=[int(Pa.size), int(Pb.size)], dP_rel=dP, ds=ds,
                                same_order=same_order, ranks=b["ranks"],
                                wall_s=[a["wall_s"], b["wall_s"]])


def _fill_batch(chk, results, sz, figdir):
    ref = results.get("fb1")
    if not ref or ref["status"] != "complete":
        chk.add("fill_batch", "the fill_batch = 1 run completes", "it did not", False)
        return []
    s1 = ref["summary"]
    rows = []
    for fb in sz["fbs"]:
        r = results.get(f"fb{fb}")
        if not r or r["status"] != "complete":
            rows.append(dict(fill_batch=fb, status=r["status"] if r else "missing"))
            continue
        s = r["summary"]
        rows.append(dict(fill_batch=fb, fill_tol=0.0, status="complete", steps=r["steps"],
                         wall_s=r["wall_s"],
                         S_p=s["S_p"], dS_p=abs(s["S_p"] - s1["S_p"]), P_avg=s["P_avg"],
                         dP_avg_rel=abs(s["P_avg"] / s1["P_avg"] - 1), P_p=s["P_p"],
                         overlap=jaccard(r["mask"], ref["mask"]),
                         volume_error_max=s["volume_error_max"]))
    ok = [x for x in rows if x["status"] == "complete"]
    fb2 = next((x for x in ok if x["fill_batch"] == 2), None)
    falls = is_monotone([x["overlap"] for x in ok], increasing=False, tol=OVERLAP_TOL)
    chk.add("fill_batch convergence", f"fill_batch = 2: overlap with fill_batch = 1 >= "
            f"{OVERLAP_FB2} and |dS_p| <= {DS_FB2}; the overlap does not grow with fill_batch "
            f"(by more than {OVERLAP_TOL})", (f"fill_batch 2: overlap {fmt(fb2['overlap'])}, "
                                             f"|dS_p| {fmt(fb2['dS_p'])}; overlaps "
                                             + ", ".join(fmt(x["overlap"]) for x in ok))
            if fb2 else "n/a", bool(fb2) and fb2["overlap"] >= OVERLAP_FB2
            and fb2["dS_p"] <= DS_FB2 and falls and len(ok) == len(rows))
    win = []
    for tol in _tols(sz):
        r = results.get(f"tol{tol:g}")
        if not r or r["status"] != "complete":
            win.append(dict(fill_batch=1, fill_tol=tol, status=r["status"] if r else "missing"))
            continue
        s = r["summary"]
        win.append(dict(fill_batch=1, fill_tol=tol, status="complete", steps=r["steps"],
                        wall_s=r["wall_s"], S_p=s["S_p"], dS_p=abs(s["S_p"] - s1["S_p"]),
                        P_avg=s["P_avg"], dP_avg_rel=abs(s["P_avg"] / s1["P_avg"] - 1),
                        P_p=s["P_p"], overlap=jaccard(r["mask"], ref["mask"]),
                        volume_error_max=s["volume_error_max"]))
    dflt = next((x for x in win if x["fill_tol"] == FILL_TOL_STABLE
                 and x["status"] == "complete"), None)
    chk.add("fill_tol window", f"fill_tol = {FILL_TOL_STABLE:g} (the default here): overlap "
            f"with fill_batch = 1 >= {OVERLAP_WINDOW} and |dS_p| <= {DS_WINDOW}",
            (f"overlap {fmt(dflt['overlap'])}, |dS_p| {fmt(dflt['dS_p'])}, steps "
             f"{dflt['steps']} against {s1['steps']}") if dflt else "n/a",
            bool(dflt) and dflt["overlap"] >= OVERLAP_WINDOW and dflt["dS_p"] <= DS_WINDOW)
    rows += win
    chk.text.append(f"fill_batch study ({sz['N_fb']} x {sz['N_fb']}, uncoupled case A; "
                    "fill_tol rows at the default dt_max):\n\n"
                    + md_table(["fill_batch", "fill_tol", "steps", "wall (s)", "S_p", "|dS_p|",
                                "P_avg (Pa)", "|dP_avg|/P_avg", "P_p (Pa)", "overlap"],
                               [[x["fill_batch"], x.get("fill_tol"), x.get("steps"),
                                 x.get("wall_s"),
                                 x.get("S_p"), x.get("dS_p"), x.get("P_avg"),
                                 x.get("dP_avg_rel"), x.get("P_p"), x.get("overlap")]
                                for x in rows]))
    if len(ok) > 1:
        curves = [dict(x=[x["fill_batch"] for x in ok[1:]], y=[x[q] for x in ok[1:]],
                       style="o-", label=lab)
                  for q, lab in (("dS_p", "|S_p - S_p(1)|"),
                                 ("dP_avg_rel", "|P_avg / P_avg(1) - 1|"),
                                 ("overlap", "1 - overlap"))]
        curves[2]["y"] = [1 - y for y in curves[2]["y"]]
        for c in curves:
            c["y"] = [max(y, 1e-6) for y in c["y"]]
        p = F.xy_plot(curves, os.path.join(figdir, "fill_batch.png"), "fill_batch",
                      "difference from fill_batch = 1", "Convergence as fill_batch -> 1 "
                      "(zeros drawn at 1e-6)", logx=True, logy=True,
                      xticks=[x["fill_batch"] for x in ok[1:]])
        chk.figures.append((p, "fill_batch study: differences from fill_batch = 1"))
    return rows
