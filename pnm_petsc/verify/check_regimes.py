"""Check 3: a regime map over the rate (hence Ca) and the viscosity ratio Mo.

Each run's pattern is classified from measured indicators
(:func:`pnm_petsc.post.patterns.classify_pattern`: saturation at percolation, boundary
fraction and overlap with the invasion-percolation cluster of the same network) and
compared, cell by cell, with the Lenormand et al. (1988) domain in which its measured
``(log Mo, log Ca)`` falls (the approximate polygons of
:mod:`pnm_petsc.post.plotting_regimes`). ``Ca`` is the simulator's (MODEL.md section 9).
"""

import math
import os

import numpy as np

from ..post.patterns import classify_pattern
from ..post.plotting_regimes import CLASS_COLOURS, LENORMAND_1988, MARKERS, REGIME_COLOURS
from . import figures as F
from .classify import agrees, lenormand_domain
from .measures import boundary_fraction, ip_overlap, order_distance_correlation
from .report import CheckResult, fmt, md_table
from .runs import Task
from .sizes import estimate_s

NAME, TITLE = "regimes", "Regime map (log Ca - log Mo)"
MU_DEF, AGREE_MIN = 1e-3, 0.75
#: Decades by which the simulator's Ca sits above the experimental scale (the issue).
CA_OFFSET = 2.5


def _indicators(res):
    f = res.pop("fields")
    mask = f["invaded"]
    ind = dict(S_p=res["summary"]["S_p"], ip_overlap=ip_overlap(mask, f["r"], trapping=True),
               boundary=boundary_fraction(mask),
               rho_dist=order_distance_correlation(f["t_invaded"]))
    return dict(ind, mask=mask, pattern=classify_pattern(ind))


def plan(sz):
    """The runs of this check: one network, every (Mo, q)."""
    N, tasks = sz["N"], []
    for i, mo in enumerate(sz["mo"]):
        for j, q in enumerate(sz["q"]):
            cfg = dict(Nx=N, Ny=N, lam=0.3, seed=4000, mu_in=mo * MU_DEF, mu_def=MU_DEF, q=q,
                       sigma=45e-3, mechanics=False, snapshot_pv=0.0)
            tasks.append(Task(f"mo{i}-q{j}", cfg=cfg, fields=("invaded", "t_invaded", "r"),
                              post=_indicators, cost=estimate_s(N, 0.7 if mo > 1 else 0.2),
                              series=("volume_error",)))
    return tasks


def evaluate(results, sz, figdir):
    """The table, the agreement, the diagram and the patterns."""
    chk = CheckResult(NAME, TITLE, setup=(
        f"{sz['N']} x {sz['N']}, one realization (seed 4000) for every cell, lam = 0.3, "
        f"sigma = 45 mN/m, mu_def = 1 mPa s, mu_in = Mo mu_def, mechanics off, fill_batch = 1; "
        f"q in {', '.join(f'{q:g}' for q in sz['q'])} m3/s, Mo in "
        f"{', '.join(f'{m:g}' for m in sz['mo'])}. Classes: compact if S_p > 0.5 or fewer "
        "than half the invaded pores are on the front (boundary fraction < 0.5), else "
        "capillary fingering if the overlap with the invasion-percolation (trapping) cluster "
        "of the same network is >= 0.5, else viscous fingering."))
    rows, cells = [], []
    for i, mo in enumerate(sz["mo"]):
        for j, q in enumerate(sz["q"]):
            r = results.get(f"mo{i}-q{j}")
            if not r or r["status"] != "complete":
                rows.append([fmt(mo), fmt(q), "", "", "", "", "", r["status"] if r else "missing",
                             "", ""])
                continue
            ca = r["summary"]["Ca"]
            lca = math.log10(ca) if ca > 0 else float("nan")
            dom = lenormand_domain(math.log10(mo), lca)
            shifted = lenormand_domain(math.log10(mo), lca - CA_OFFSET)
            cell = dict(i=i, j=j, mo=mo, q=q, Ca=ca, log_Ca=lca, pattern=r["pattern"],
                        domain=dom, agree=agrees(r["pattern"], dom), domain_shifted=shifted,
                        agree_shifted=agrees(r["pattern"], shifted),
                        **{k: r[k] for k in ("S_p", "ip_overlap", "boundary", "rho_dist")})
            cells.append(cell)
            rows.append([fmt(mo), fmt(q), fmt(lca), r["S_p"], r["ip_overlap"], r["boundary"],
                         r["rho_dist"], r["pattern"], dom or "(transition)",
                         {True: "yes", False: "**no**", None: "-"}[cell["agree"]]])
    judged = [c for c in cells if c["agree"] is not None]
    n_ok = sum(c["agree"] for c in judged)
    frac = n_ok / len(judged) if judged else float("nan")
    n_all = len(sz["mo"]) * len(sz["q"])
    chk.add("agreement with Lenormand (1988)", f">= {AGREE_MIN:.0%} of the cells inside a "
            "domain show that domain's pattern (simulator Ca as measured)",
            f"{n_ok} of {len(judged)} ({fmt(100 * frac, 2)} %); {len(cells) - len(judged)} "
            f"cell(s) in transition zones; {n_all - len(cells)} failed",
            bool(judged) and frac >= AGREE_MIN and len(cells) == n_all)
    sj = [c for c in cells if c["agree_shifted"] is not None]
    chk.add("with Ca lowered by the known offset", f"the same with log Ca - {CA_OFFSET} "
            "(information only: the simulator's Ca sits 2-3 decades above the experiments')",
            f"{sum(c['agree_shifted'] for c in sj)} of {len(sj)} agree", None)
    lcas = [c["log_Ca"] for c in cells if math.isfinite(c["log_Ca"])]
    chk.add("Ca range", "simulator log10 Ca over the grid",
            f"{fmt(min(lcas))} to {fmt(max(lcas))}" if lcas else "n/a", None)
    chk.numbers = dict(cells=cells, agreement=frac)
    chk.text.append(md_table(["Mo", "q (m3/s)", "log Ca", "S_p", "IP overlap",
                              "boundary fraction", "rho(t, r)", "pattern", "Lenormand domain",
                              "agrees"], rows))
    if cells:
        chk.figures.append((_diagram(cells, os.path.join(figdir, "regimes_diagram.png")),
                            "Runs on the Lenormand et al. (1988) diagram (approximate "
                            "domains); marker: measured class; edge: green agrees, red not"))
        chk.figures.append((_grid(results, sz, cells, os.path.join(figdir,
                                                                    "regimes_patterns.png")),
                            "Patterns at percolation (rows: Mo, columns: q)"))
    return chk


def _diagram(cells, path):
    from matplotlib.patches import Polygon

    fig, ax = F.plt().subplots(figsize=(F.WIDTH_IN, 4.6))
    for name, poly in LENORMAND_1988.items():
        ax.add_patch(Polygon(poly, closed=True, fc=REGIME_COLOURS[name], ec="#555555", lw=0.8,
                             ls="--", alpha=0.5))
        xy = np.mean(np.asarray(poly), axis=0)
        ax.text(xy[0], xy[1], name, fontsize=7, ha="center", style="italic")
    for c in cells:
        if not math.isfinite(c["log_Ca"]):
            continue
        edge = {True: "#1a9641", False: "#d7191c", None: "#777777"}[c["agree"]]
        ax.scatter([math.log10(c["mo"])], [c["log_Ca"]], marker=MARKERS[c["pattern"]], s=70,
                   c=CLASS_COLOURS[c["pattern"]], edgecolors=edge, linewidths=2.0, zorder=5)
    for cls, m in MARKERS.items():
        ax.scatter([], [], marker=m, c=CLASS_COLOURS[cls], label=cls)
    ax.set_xlim(-5, 5)
    ax.set_ylim(-10, 1)
    ax.set_xlabel("log10 Mo (mu_in / mu_def)", fontsize=8)
    ax.set_ylabel("log10 Ca (simulator, MODEL.md section 9)", fontsize=8)
    ax.legend(fontsize=7, loc="lower right")
    ax.tick_params(labelsize=7)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return F.save(fig, path)


def _grid(results, sz, cells, path):
    by = {(c["i"], c["j"]): c for c in cells}
    order = list(range(len(sz["mo"])))[::-1]
    masks, colours = [], []
    for i in order:
        masks.append([results.get(f"mo{i}-q{j}", {}).get("mask") for j in range(len(sz["q"]))])
        colours.append([{True: "#1a9641", False: "#d7191c", None: "#777777"}[
            by[(i, j)]["agree"]] if (i, j) in by else None for j in range(len(sz["q"]))])
    return F.pattern_grid(masks, [f"Mo = {sz['mo'][i]:g}" for i in order],
                          [f"q = {q:g}" for q in sz["q"]], path,
                          "Patterns (frame: green agrees with Lenormand, red not, grey: "
                          "transition zone)", colours)
