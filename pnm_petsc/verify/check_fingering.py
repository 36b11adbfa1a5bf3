"""Check 2: viscous fingering (``Mo = 1e-4``) and stable displacement (``Mo = 100``).

Mechanics off (rigid solid), ``lam = 0.3``, ``sigma = 45 mN/m``, ``mu_def = 1 mPa s``
and a high rate (``q = 1e-4 m3/s``: the viscous pressure drop in the displaced fluid is
tens of times the spread of entry pressures). ``fill_batch`` > 1 keeps the big networks
affordable; a probe on a small network compares it with ``fill_batch = 1``.
"""

import os

from ..model.config import DT_MAX_UNCAPPED, FILL_TOL_STABLE
from . import figures as F
from .measures import INNER, boundary_fraction, fractal_dimension, jaccard, mean_std
from .report import CheckResult, fmt, md_table
from .runs import Task
from .sizes import estimate_s

NAME, TITLE = "fingering", "Viscous fingering and stable displacement"
D_RANGE, S_VF_MAX, S_COMPACT_MIN = (1.5, 1.85), 0.2, 0.6
MU_DEF = 1e-3
CASES = {"vf": 1e-4, "compact": 1e2}  # Mo = mu_in / mu_def


def _measure(res):
    f = res.pop("fields")
    mask = f["invaded"]
    D = fractal_dimension(mask)[0]
    return dict(mask=mask, D=D, boundary=boundary_fraction(mask))


def _cfg(N, mo, q, seed, fb, tol=0.0):
    # The default dt_max would hold the compact runs' fill_batch of 128 to ~10 pores a step.
    # fill_tol = 0 unless asked: fill_batch alone sets the step (model note 11).
    return dict(Nx=N, Ny=N, lam=0.3, seed=seed, mu_in=mo * MU_DEF, mu_def=MU_DEF, q=q,
                sigma=45e-3, mechanics=False, fill_batch=fb, fill_tol=tol, snapshot_pv=0.0,
                dt_max=DT_MAX_UNCAPPED)


def plan(sz):
    """The runs of this check."""
    N, tasks = sz["N"], []
    for tag, mo in CASES.items():
        fb = sz["fb_vf"] if tag == "vf" else sz["fb_compact"]
        frac = 0.12 if tag == "vf" else 0.75
        for k in range(sz["realizations"]):
            tasks.append(Task(f"{tag}-{k}", cfg=_cfg(N, mo, sz["q"], 3000 + k, fb),
                              fields=("invaded",), post=_measure,
                              cost=estimate_s(N, frac, fill_batch=fb),
                              series=("volume_error",)))
    n = sz["probe_N"]
    for k in range(sz["probe_realizations"]):
        for fb in sorted({1, sz["fb_vf"]}):
            tasks.append(Task(f"probe-fb{fb}-{k}", cfg=_cfg(n, CASES["vf"], sz["q"], 3100 + k, fb),
                              fields=("invaded",), post=_measure,
                              cost=estimate_s(n, 0.15, fill_batch=fb), series=("volume_error",)))
        # The tolerance window of the stable default, on these fingers (not their default).
        tasks.append(Task(f"probe-tol-{k}", cfg=_cfg(n, CASES["vf"], sz["q"], 3100 + k, 1,
                                                    FILL_TOL_STABLE),
                          fields=("invaded",), post=_measure, cost=estimate_s(n, 0.15),
                          series=("volume_error",)))
    return tasks


def evaluate(results, sz, figdir):
    """Dimensions and saturations against the criteria; the patterns."""
    N = sz["N"]
    chk = CheckResult(NAME, TITLE, setup=(
        f"{N} x {N}, {sz['realizations']} realization(s) each, lam = 0.3, sigma = 45 mN/m, "
        f"mu_def = 1 mPa s, q = {sz['q']:g} m3/s, **mechanics off** (rigid solid); viscous "
        f"fingering: mu_in = 1e-7 Pa s (Mo = 1e-4), fill_batch = {sz['fb_vf']}; stable "
        f"displacement: mu_in = 0.1 Pa s (Mo = 100), fill_batch = {sz['fb_compact']}. "
        f"Inner-region dimension as in check 1 (r in [{INNER[0]}, {INNER[1]}] x size)."))
    rows, stats = [], {}
    for tag in CASES:
        runs = [v for k, v in sorted(results.items()) if k.startswith(f"{tag}-")]
        ok = [r for r in runs if r["status"] == "complete"]
        for r in runs:
            s = r.get("summary", {})
            rows.append([r["key"], f"{CASES[tag]:g}", r["status"], r.get("steps"),
                         s.get("S_p"), r.get("D"), r.get("boundary"), s.get("Ca"),
                         s.get("P_avg"), r.get("wall_s")])
        stats[tag] = dict(S_p=mean_std([r["summary"]["S_p"] for r in ok]),
                          D=mean_std([r.get("D") for r in ok]),
                          S_max=max((r["summary"]["S_p"] for r in ok), default=float("nan")),
                          S_min=min((r["summary"]["S_p"] for r in ok), default=float("nan")),
                          Ca=mean_std([r["summary"]["Ca"] for r in ok]), n=len(ok),
                          n_runs=len(runs))
    vf, cp = stats["vf"], stats["compact"]
    m, s, n = vf["D"]
    chk.add("viscous fingering: dimension", f"inner-region D in [{D_RANGE[0]}, {D_RANGE[1]}] "
            "(DLA about 1.71), mean over realizations", f"D = {fmt(m)} +- {fmt(s)} (n = {n})",
            n == vf["n_runs"] and n > 0 and D_RANGE[0] <= m <= D_RANGE[1])
    chk.add("viscous fingering: saturation", f"S_p < {S_VF_MAX} in every realization",
            f"S_p = {fmt(vf['S_p'][0])} +- {fmt(vf['S_p'][1])}, max {fmt(vf['S_max'])}",
            vf["n"] == vf["n_runs"] and vf["n"] > 0 and vf["S_max"] < S_VF_MAX)
    chk.add("stable displacement: saturation", f"S_p > {S_COMPACT_MIN} in every realization",
            f"S_p = {fmt(cp['S_p'][0])} +- {fmt(cp['S_p'][1])}, min {fmt(cp['S_min'])}",
            cp["n"] == cp["n_runs"] and cp["n"] > 0 and cp["S_min"] > S_COMPACT_MIN)
    chk.add("capillary numbers", "simulator Ca (MODEL.md section 9), for the record",
            f"VF Ca = {fmt(vf['Ca'][0])}, compact Ca = {fmt(cp['Ca'][0])}", None)
    probe = _probe(results, sz)
    if probe:
        chk.add("fill_batch probe", f"VF on {sz['probe_N']} x {sz['probe_N']}: fill_batch "
                f"{sz['fb_vf']} against 1 (same networks)", probe["text"], None)
    chk.numbers = dict(stats=stats, probe=probe)
    chk.text.append(md_table(["run", "Mo", "status", "steps", "S_p", "D", "boundary fraction",
                              "Ca", "P_avg (Pa)", "wall (s)"], rows))
    masks, titles = [], []
    for tag, name in (("vf", "Mo = 1e-4"), ("compact", "Mo = 100")):
        for k in range(min(2, sz["realizations"])):
            r = results.get(f"{tag}-{k}", {})
            if r.get("mask") is not None:
                masks.append(r["mask"])
                titles.append(f"{name}, #{k}\nS_p = {fmt(r['summary']['S_p'])}, "
                              f"D = {fmt(r.get('D'))}")
    if masks:
        p = F.pattern_row(masks, titles, os.path.join(figdir, "fingering_patterns.png"),
                          f"Patterns at percolation, {N} x {N}, mechanics off")
        chk.figures.append((p, "Viscous fingering (Mo = 1e-4) and stable displacement (Mo = 100)"))
    return chk


def _probe(results, sz):
    fb = sz["fb_vf"]
    pairs = []
    for k in range(sz["probe_realizations"]):
        a, b = results.get(f"probe-fb1-{k}"), results.get(f"probe-fb{fb}-{k}")
        if a and b and a["status"] == b["status"] == "complete":
            pairs.append((a["summary"]["S_p"], b["summary"]["S_p"], a.get("D"), b.get("D"),
                          jaccard(a["mask"], b["mask"])))
    if not pairs or fb == 1:
        return {}
    s1, sk, d1, dk, ov = (mean_std([p[i] for p in pairs])[0] for i in range(5))
    out = dict(S_p_fb1=s1, S_p_fbk=sk, D_fb1=d1, D_fbk=dk, overlap=ov, n=len(pairs),
               text=f"S_p {fmt(s1)} (1) vs {fmt(sk)} ({fb}); D {fmt(d1)} vs {fmt(dk)}; "
                    f"pattern overlap {fmt(ov)} (n = {len(pairs)})")
    win = []
    for k in range(sz["probe_realizations"]):
        a, b = results.get(f"probe-fb1-{k}"), results.get(f"probe-tol-{k}")
        if a and b and a["status"] == b["status"] == "complete":
            win.append((b["summary"]["S_p"], jaccard(a["mask"], b["mask"]),
                        a["steps"] / max(b["steps"], 1)))
    if win:
        sw, ow, saved = (mean_std([w[i] for w in win])[0] for i in range(3))
        out.update(S_p_tol=sw, overlap_tol=ow, steps_saved_tol=saved,
                   text=out["text"] + f"; fill_tol = {FILL_TOL_STABLE:g} (not the default "
                   f"here): S_p {fmt(sw)}, overlap {fmt(ow)}, {fmt(saved)}x fewer steps")
    return out
