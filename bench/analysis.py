"""Derived benchmark figures from the case results (pure Python + numpy, no PETSc).

``analyse(cases, weak_base, profile_size)`` gives, per main case, the time to percolation
(measured, or extrapolated for capped runs), the cost-growth exponents, strong and weak
scaling, the loop-vs-standalone pressure-solve ratios and the time split per step.
"""

import math

import numpy as np

from pnm_petsc.post.front import front_growth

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


#: The fastest the flowing front can grow, as a compact cluster's perimeter: ``I^0.5``.
FRONT_BETA_MAX = 0.5


def front_rate(c):
    """``(a, beta)`` of ``dI = a I^beta``: pores a step while every filling pore completes in
    the step, or None.

    Until the front has about ``fill_batch`` flowing menisci a step fills all of them (the
    rest of the batch has nothing to fill, README model note 3). A compact cluster's front
    grows as the square root of its size ``I``; at low capillary number fewer of its menisci
    flow: the 1024 x 1024 run measured ``beta`` 0.27-0.40 over 40-step windows and 0.31 over
    steps 101-200 (241 flowing menisci at 28 600 invaded pores). Fitted (log-log least
    squares, ``beta`` at most ``FRONT_BETA_MAX``) on the second half of a capped run's steps
    if they are all such steps.
    """
    I = np.asarray(c["series"]["S"], dtype=float) * c["n_pores"]
    if I.size < 4:
        return None
    return front_growth(I, c["fill_batch"], beta_max=FRONT_BETA_MAX,
                        steps=np.arange(I.size) >= I.size // 2)


def expected_steps(c, ref):
    """Steps to percolation of a capped case: a front-limited phase, then the batches.

    With ``b = fill_batch / k`` pores a step once the batch is the limit (``k`` the
    reference's steps over ``S_p N / fill_batch``), steps fill ``a I^beta`` pores
    (:func:`front_rate`) until that reaches ``b``, and ``b`` pores from there to
    ``I_p = S_p N`` (``S_p`` of the reference; see :func:`steps_between`). Without a
    front-limited phase (its steps fill their batch) it is ``I_p / b``.

    Returns
    -------
    steps, k, rate : float, float, (a, beta) or None
    """
    k = ref["steps"] / (ref["S_p"] * ref["n_pores"] / ref["fill_batch"])
    I_p = ref["S_p"] * c["n_pores"]
    rate = front_rate(c)
    if rate is None:
        return I_p / (c["fill_batch"] / k), k, None
    I_n = float(c["series"]["S"][-1]) * c["n_pores"]
    return c["steps"] + steps_between(I_n, I_p, c["fill_batch"] / k, *rate), k, rate


def front_limit(b, a, beta):
    """Invaded pores ``I_b`` at which a front of ``a I^beta`` flowing menisci reaches the
    batch ``b`` (infinite if it never does)."""
    if a >= b:
        return 0.0
    if beta <= 1e-9:
        return math.inf
    log_I_b = math.log(b / a) / beta
    return math.exp(log_I_b) if log_I_b < 700.0 else math.inf


def steps_between(I_from, I_to, b, a, beta=0.5):
    """Steps from ``I_from`` to ``I_to`` invaded pores at ``min(a I^beta, b)`` pores a step
    (the continuum of that recurrence: ``dn = dI / (a I^beta)``)."""
    I_b = front_limit(b, a, beta)
    lo, hi = min(I_from, I_b), min(I_to, I_b)
    front = max(0.0, hi ** (1 - beta) - lo ** (1 - beta)) / (a * (1 - beta))
    return front + max(0.0, I_to - max(I_b, I_from)) / b


def percolation_time(c, cases):
    """``dict(T_p, steps, extrapolated, ...)`` for one main case (None entries if unknown).

    A capped run's steps to percolation come from :func:`expected_steps`, with ``S_p`` and
    the calibration ``k`` of the reference run (see `reference`); the time is the measured
    mean step time times that. The reference's own step times give ``bias``: its mean over
    all steps divided by its mean over the same leading fraction of steps the capped run
    covered (later steps cost more, the cluster having grown), and
    ``T_p_corrected = T_p * bias``.
    """
    if c["percolated"]:
        return dict(T_p=c["loop_s"], steps=c["steps"], extrapolated=False)
    ref = reference(cases, c["ranks"], c["n_pores"])
    if ref is None or not ref["S_p"] > 0:
        return dict(T_p=None, steps=None, extrapolated=True, reference=None)
    steps, k, rate = expected_steps(c, ref)
    T_p = _mean_step(c) * steps
    frac = min(1.0, c["steps"] / steps)
    lead = ref["step_times"][: max(1, math.ceil(frac * ref["steps"]))]
    bias = _mean_step(ref) / float(np.mean(lead))
    return dict(T_p=T_p, steps=steps, extrapolated=True, reference=ref["name"],
                S_p_ref=ref["S_p"], k_ref=k, front_rate=rate, fraction_run=frac, bias=bias,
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
