"""Derived benchmark figures from the case results (pure Python + numpy, no PETSc).

``analyse(cases, weak_base, profile_size)`` gives, per main case, the time to percolation
(measured, or extrapolated for capped runs), the cost-growth exponents, strong and weak
scaling, the loop-vs-standalone pressure-solve ratios and the time split per step.
"""

import math

import numpy as np

#: Top-level (exclusive) components of a step, in the order of the tables.
TOP = ("pressure KSPSolve", "mech SNESSolve", "pressure assembly",
       "pressure active set + P_inj", "mech forces + radii", "state/ghost updates",
       "trapping", "record", "other Python glue")


def _ok(c):
    return "error" not in c and c.get("steps", 0) > 0


def _mean_step(c):
    return c["loop_s"] / c["steps"]


def reference(cases, ranks, n_pores):
    """The percolated main case to extrapolate a capped one from.

    The same network on another rank count if it percolated (the realization does not
    depend on the ranks: the same steps), else the largest smaller one, same ranks first.
    """
    done = [c for c in cases if c["kind"] == "main" and _ok(c) and c["percolated"]]
    same = [c for c in done if c["n_pores"] == n_pores]
    if same:
        return same[0]
    done = [c for c in done if c["n_pores"] < n_pores]
    pool = [c for c in done if c["ranks"] == ranks] or done
    return max(pool, key=lambda c: c["n_pores"]) if pool else None


def percolation_time(c, cases):
    """``dict(T_p, steps, extrapolated, ...)`` for one main case (None entries if unknown).

    A capped run's steps to percolation are ``k * S_p * N / fill_batch`` with ``S_p`` and the
    calibration ``k = steps_p / (S_p N_ref / fill_batch_ref)`` of the reference run (see
    `reference`); the time is the measured mean step time times that. The
    reference's own step times give ``bias``: its mean over all steps divided by its mean
    over the same leading fraction of steps the capped run covered (later steps cost more,
    the cluster having grown), and ``T_p_corrected = T_p * bias``.
    """
    if c["percolated"]:
        return dict(T_p=c["loop_s"], steps=c["steps"], extrapolated=False)
    ref = reference(cases, c["ranks"], c["n_pores"])
    if ref is None or not ref["S_p"] > 0:
        return dict(T_p=None, steps=None, extrapolated=True, reference=None)
    k = ref["steps"] / (ref["S_p"] * ref["n_pores"] / ref["fill_batch"])
    steps = k * ref["S_p"] * c["n_pores"] / c["fill_batch"]
    T_p = _mean_step(c) * steps
    frac = min(1.0, c["steps"] / steps)
    lead = ref["step_times"][: max(1, math.ceil(frac * ref["steps"]))]
    bias = _mean_step(ref) / float(np.mean(lead))
    return dict(T_p=T_p, steps=steps, extrapolated=True, reference=ref["name"],
                S_p_ref=ref["S_p"], k_ref=k, fraction_run=frac, bias=bias,
                T_p_corrected=T_p * bias)


def fit_exponent(n, t):
    """Least-squares slope of ``log t`` against ``log n`` (None with fewer than 2 points)."""
    pts = [(a, b) for a, b in zip(n, t, strict=True) if a and b and b > 0]
    if len(pts) < 2:
        return None
    x, y = np.log([p[0] for p in pts]), np.log([p[1] for p in pts])
    return float(np.polyfit(x, y, 1)[0])


def _common_median(a, b):
    n = min(a["steps"], b["steps"])
    return n, float(np.median(a["step_times"][:n])), float(np.median(b["step_times"][:n]))


def scaling(cases, weak_base):
    """Strong (1 -> 2 ranks, every size) and weak (base^2 on 1 vs base x 2 base on 2)."""
    main = {(c["nx"], c["ranks"]): c for c in cases if c["kind"] == "main" and _ok(c)}
    strong = []
    for (n, r), c1 in sorted(main.items()):
        c2 = main.get((n, 2))
        if r != 1 or c2 is None:
            continue
        k, t1, t2 = _common_median(c1, c2)
        strong.append(dict(size=n, steps=k, t1=t1, t2=t2, speedup=t1 / t2,
                           efficiency=t1 / (2 * t2)))
    weak = None
    w = next((c for c in cases if c["kind"] == "weak" and _ok(c)), None)
    b = main.get((weak_base, 1))
    if w and b:
        k, t1, t2 = _common_median(b, w)
        weak = dict(base=b["name"], case=w["name"], steps=k, t1=t1, t2=t2, efficiency=t1 / t2)
    return strong, weak


def solve_ratio(c):
    """In-loop seconds per pressure KSPSolve against the standalone solves: the best by
    setup + solve, and the fastest solve phase alone (the preconditioner already built)."""
    s = c.get("standalone")
    if not s or not s.get("loop_per_solve_s") or not s.get("best"):
        return None
    best = s["best"]
    ok = [m for m in s["methods"] if "solve_s" in m and m.get("reason", 1) > 0]
    fastest = min(ok, key=lambda m: m["solve_s"])
    return dict(loop=s["loop_per_solve_s"], best=best["name"], best_total=best["total_s"],
                vs_total=s["loop_per_solve_s"] / best["total_s"],
                fastest_solve=fastest["name"], fastest_solve_s=fastest["solve_s"],
                vs_solve=s["loop_per_solve_s"] / max(fastest["solve_s"], 1e-12))


def split_fractions(c):
    """``{component: (seconds per step, fraction of loop time)}`` incl. sub-items."""
    out = {}
    for k, v in c["split"].items():
        out[k] = None if v is None else (v / c["steps"], v / c["loop_s"])
    return out


def analyse(cases, weak_base, profile_size):
    """All derived figures (see the module docstring), JSON-ready."""
    good = [c for c in cases if _ok(c)]
    main = [c for c in good if c["kind"] == "main"]
    per_case = {}
    for c in main:
        sp = c["split"]
        petsc = sp["pressure KSPSolve"] + sp["mech SNESSolve"]
        per_case[c["name"]] = dict(
            percolation=percolation_time(c, main), mean_step=_mean_step(c),
            petsc_fraction=petsc / c["loop_s"], solve=solve_ratio(c),
            split=split_fractions(c))
    alpha = {}
    for r in sorted({c["ranks"] for c in main}):
        rows = sorted((c for c in main if c["ranks"] == r), key=lambda c: c["n_pores"])
        n = [c["n_pores"] for c in rows]
        tp = [per_case[c["name"]]["percolation"]["T_p"] for c in rows]
        tpc = [per_case[c["name"]]["percolation"].get("T_p_corrected", t)
               for c, t in zip(rows, tp, strict=True)]
        alpha[r] = dict(T_p=fit_exponent(n, tp), T_p_corrected=fit_exponent(n, tpc),
                        step_median=fit_exponent(n, [c["step_stats"]["median"] for c in rows]),
                        sizes=[c["nx"] for c in rows],
                        extrapolated=[c["nx"] for c in rows
                                      if per_case[c["name"]]["percolation"]["extrapolated"]])
    strong, weak = scaling(cases, weak_base)
    prof = next((c for c in good if c["kind"] == "profile"), None)
    split_case = next((c for c in main if c["nx"] == profile_size and c["ranks"] == 1), prof)
    return dict(per_case=per_case, alpha=alpha, strong=strong, weak=weak,
                profile=dict(split_case=split_case["name"] if split_case else None,
                             profile_case=prof["name"] if prof else None,
                             output=prof.get("output") if prof else None))
