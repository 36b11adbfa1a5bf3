"""RESULTS.md: the benchmark's Markdown tables from the case results and their analysis."""

import math
import subprocess
import sys
from pathlib import Path

from analysis import (
    FRONT_BETA_MAX,
    TOP,
    front_limit,
    front_rate,
    reference,
    split_fractions,
    steps_between,
)

#: The run of ``make bench-scale`` (runs/scale/run.sh, issue #15 item 1), if there is one.
SCALE_RUN = Path(__file__).resolve().parents[1] / "runs" / "scale" / "out" / "A1024-fb1024.h5"


def _f(x, fmt=".3g", none="-"):
    return none if x is None else format(x, fmt)


def _ms(x):
    return "-" if x is None else f"{1e3 * x:.3g}"


def _table(head, rows):
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    lines += ["| " + " | ".join(str(v) for v in r) + " |" for r in rows]
    return lines + [""]


def _header(info, cases):
    s = info["settings"]
    petsc = next((c["petsc"] for c in cases if "petsc" in c), "?")
    return [
        "# pnm_petsc benchmark", "",
        f"`{info['command']}` on {info['host']} ({info['cpus']} CPUs, PETSc {petsc}), commit "
        f"{info['commit'] or '?'}, started {info['start']}, {info.get('wall_s', 0):.0f} s "
        f"wall. Load average at start {info['load_start'][0]:.2f}, at end "
        f"{info.get('load_end', info['load_start'])[0]:.2f}"
        + (" (other processes competed for the cores: times are inflated, 2-rank ones most)."
           if max(info["load_start"][0], info.get("load_end", [0])[0]) > 0.5 else "."), "",
        f"Case A physics, coupled. `fill_batch = max(1, pores // {s['fill_pores']})` "
        f"(with `dt_max = 1e6 s` when it exceeds 1, so that it is not capped); step cap "
        f"{s['max_steps_large']} at the largest size, growing as 1/pores below it; sizes "
        f"whose cap would reach {s['full_limit']} steps run to percolation; a case steps "
        f"for at most {s['case_budget']:g} s and 3/4 of its share of what is left of the "
        f"{s['total_budget']:g} s total budget. Times per step are wall seconds of "
        "`sim.advance()` (slowest rank). PETSc options: "
        f"`{s['petsc_opts'] or '(none)'}`.", ""]


def _main_table(cases, a):
    rows = []
    for c in cases:
        if c["kind"] != "main":
            continue
        if "error" in c:
            rows.append([f"{c['nx']}x{c['ny']}", c["ranks"], c["fill_batch"],
                         f"FAILED: {c['error']}"] + [""] * 10)
            continue
        pc = a["per_case"][c["name"]]
        p, st = pc["percolation"], c["step_stats"]
        if not p["extrapolated"]:
            tp, steps_p = f"{p['T_p']:.4g}", str(c["steps"])
        elif p["T_p"] is None:
            tp, steps_p = "n/a (no percolated reference)", "?"
        else:
            tp = (f"~{p['T_p']:.4g} *extrapolated* (x{p['bias']:.2f} for later steps: "
                  f"~{p['T_p_corrected']:.4g})")
            steps_p = f"~{p['steps']:.0f} (est.)"
        stop = "percolation" if c["percolated"] else f"**capped** ({c['stopped_by']})"
        rows.append([f"{c['nx']}x{c['ny']}", c["ranks"], c["fill_batch"], c["pc_type"],
                     f"{c['steps']} ({stop})", _ms(st["median"]),
                     f"{_ms(st['p10'])} - {_ms(st['p90'])}", steps_p, tp,
                     f"{c['mem_mb']['loop']:.0f}", f"{100 * pc['petsc_fraction']:.0f} %",
                     f"{sum(c['series']['ksp_its']) / c['steps']:.0f} / "
                     f"{sum(c['series']['snes_its']) / c['steps']:.1f} / "
                     f"{sum(c['series']['coupling_its']) / c['steps']:.1f}",
                     f"{c['init_s']:.2f}", _f(c.get("load_before"), ".1f", "?")])
    head = ["size", "ranks", "fill_batch", "pressure PC", "steps run", "median ms/step",
            "p10 - p90 ms", "steps to percolation", "time to percolation (s)",
            "peak MB/rank", "in KSPSolve+SNESSolve", "ksp / snes / coupling its per step",
            "setup s", "load avg before"]
    return ["## Time per step and to percolation", ""] + _table(head, rows) + [
        "Time to percolation is the sum of the step times. For capped runs it is extrapolated:"
        " mean measured step time x expected steps. Those are `k S_p N / fill_batch` with "
        "`S_p` and the calibration `k` (actual steps over `S_p N / fill_batch`, about 1) of "
        "the reference run (the same network on the other rank count if it percolated, else "
        "the largest smaller one that did), plus the steps of the front-limited start: until "
        "the front has `fill_batch / k` flowing menisci a step fills all of them and no more, "
        "`a I^beta` pores at `I` invaded, `a` and `beta <= 0.5` fitted on the run's own steps "
        "(`analysis.expected_steps`). From 512 x 512 on that start is most of the run, and a "
        "fit on a few early steps (compact growth, `beta` near 0.5) underestimates it: the "
        "real 1024 x 1024 run (below) measured `beta` 0.31 over its steps 101-200, where its "
        "first 12 steps give 0.39. The cost of a "
        "step changes along a run (the cluster and its menisci grow); the factor in brackets "
        "is, on the reference run, its mean step time over its mean over the same leading "
        "fraction of steps, and the corrected value applies it. Peak memory is "
        "`ru_maxrss` at the end of the loop, max over ranks (before the standalone solves). "
        "The last column is the 1-minute load average when the case started: above 0 on an "
        "idle machine means other processes competed for the 2 cores (2-rank runs suffer "
        "most: a rank that loses its core stalls the other in every reduction).",
        ""]


def _alpha(a):
    rows = [[r, ", ".join(map(str, v["sizes"])), _f(v["T_p"], ".2f"),
             _f(v["T_p_corrected"], ".2f"), _f(v["step_median"], ".2f"),
             ", ".join(map(str, v["extrapolated"])) or "none"]
            for r, v in a["alpha"].items()]
    head = ["ranks", "sides", "alpha (T_p)", "alpha (T_p, bias-corrected)",
            "alpha (median step)", "extrapolated sides"]
    return ["## Cost growth: T_p ~ N^alpha (N pores, log-log least squares)", ""] + \
        _table(head, rows) + [
        "With `fill_batch` proportional to N the number of steps would be constant if every "
        "step filled its batch; it grows once the front-limited start (a step fills the "
        "whole front, fewer pores than the batch) is a large part of the run, from "
        "512 x 512 on, so alpha (T_p) exceeds the growth of the cost of one step (median "
        "step). At a fixed `fill_batch` (e.g. 1) the steps grow as N and the exponent is "
        "alpha + 1.", ""]


def _solves(cases, a):
    rows = []
    for c in cases:
        s = c.get("standalone")
        if c["kind"] != "main" or "error" in c or not s:
            continue
        cells = {m["name"]: (f"{_ms(m['setup_s'])} + {_ms(m['solve_s'])} ({m['its']})"
                             if "total_s" in m else "n/a") for m in s["methods"]}
        r = a["per_case"][c["name"]]["solve"]
        ev = c["events"]["bench-loop"]
        n = max(ev["KSPSolve"]["count"], 1)
        rows.append([f"{c['nx']}x{c['ny']}", c["ranks"], s["step"], s["loop_solves"],
                     f"{_ms(s['loop_per_solve_s'])} ({c['pc_type']}, "
                     f"{ev['PCApply']['count'] / n:.0f} its)",
                     f"{ev['PCSetUp']['count']}: {ev['PCSetUp']['time']:.3g} s",
                     cells.get("cg+gamg", "-"), cells.get("cg+boomeramg", "-"),
                     cells.get("cholesky (petsc, nd)", "-"), cells.get("cholesky (cholmod)", "-"),
                     r["best"] if r else "-", _f(r and r["vs_total"], ".2f"),
                     f"{r['vs_solve']:.2f} ({r['fastest_solve']})" if r else "-"])
    head = ["size", "ranks", "matrix of step", "loop KSPSolves", "loop ms per KSPSolve",
            "loop PCSetUps: total", "CG+GAMG ms setup + solve (its)", "CG+BoomerAMG",
            "Cholesky (PETSc, ND)", "Cholesky (CHOLMOD)", "best standalone",
            "loop / best (setup+solve)", "loop / fastest solve phase"]
    return ["## Pressure solve: in the loop against a standalone solve of the same matrix", ""] \
        + _table(head, rows) + [
        "The standalone solves take a copy of `sim.pressure.A` and `b_phi` at the step shown,"
        " a fresh KSP, zero initial guess and the loop's tolerances; BoomerAMG with HMIS, "
        "ext+i, P_max 4, agg_nl 1. Loop iterations are PCApply calls per KSPSolve; the "
        "loop's PCSetUp time is included in its KSPSolve time. The loop's KSPSolve reuses a "
        "lagged preconditioner and warm-starts, so a ratio < 1 against setup + solve is "
        "expected. The last column compares with the fastest solve phase alone (its "
        "preconditioner built once): what a solve could cost if the preconditioner were "
        "exact and rebuilt at every assembly, the setup then being the price per assembly "
        "(two KSPSolves).", ""]


def _scaling(a):
    out = ["## Scaling 1 -> 2 ranks", "", "Strong (same network; medians over the steps both "
           "runs made; efficiency = T1 / (2 T2)):", ""]
    out += _table(["size", "steps compared", "T1 ms/step", "T2 ms/step", "speedup",
                   "efficiency"],
                  [[f"{s['size']}x{s['size']}", s["steps"], _ms(s["t1"]), _ms(s["t2"]),
                    f"{s['speedup']:.2f}", f"{s['efficiency']:.2f}"] for s in a["strong"]])
    w = a["weak"]
    out += ["Weak (the same pores per rank; efficiency = T1 / T2, fill_batch doubled with the "
            "pores):", ""]
    out += _table(["1 rank", "2 ranks", "steps compared", "T1 ms/step", "T2 ms/step",
                   "efficiency"],
                  [[w["base"], w["case"], w["steps"], _ms(w["t1"]), _ms(w["t2"]),
                    f"{w['efficiency']:.2f}"]] if w else [])
    return out


def _splits(cases, a):
    rows = []
    for c in cases:
        if c["kind"] != "main" or "error" in c:
            continue
        sp = a["per_case"][c["name"]]["split"]
        rows.append([f"{c['nx']}x{c['ny']}", c["ranks"], _ms(c["loop_s"] / c["steps"])]
                    + ["-" if sp.get(k) is None else f"{100 * sp[k][1]:.0f}" for k in TOP])
    head = ["size", "ranks", "mean ms/step"] + [f"% {k}" for k in TOP]
    return ["## Where a step's time goes (% of the loop time)", ""] + _table(head, rows) + [
        "PETSc events (max over ranks) for the solves, Python timers around pnm_petsc methods "
        "for the rest: `pressure assembly` is `PressureProblem._assemble` (or, in older "
        "versions, `_assemble_and_solve` minus the pressure KSPSolve): numpy, "
        "setValuesLocalRCV, MatAssembly; `active set + P_inj` is the rest of "
        "`PressureProblem.solve` (KSPSolve and assembly taken out); SNESSolve includes the "
        "Python residual and Jacobian callbacks. `-`: the method is absent in this version.",
        ""]


def _profile(cases, a, out_dir):
    p = a["profile"]
    c = next((x for x in cases if x["name"] == p["split_case"]), None)
    if c is None:
        return []
    out = [f"## Profile of a step: {c['nx']}x{c['ny']}, {c['ranks']} rank ({c['name']})", ""]
    split = split_fractions(c)
    rows = [[k.replace("  ", "- ", 1) if k.startswith("  ") else k,
             "-" if v is None else _ms(v[0]), "-" if v is None else f"{100 * v[1]:.1f}"]
            for k, v in split.items()]
    out += _table(["component", "ms/step", "% of step"], rows)
    o = p["output"]
    if o and "error" not in o:
        out += [f"Output (profile case, one snapshot of the run file): {_ms(o['snapshot_s'])} "
                f"ms per snapshot, {_ms(o['finish_s'])} ms for the final results, "
                f"{_ms(o['open_s'])} ms to create the file; with `snapshot_pv = 0.05` a "
                "snapshot comes every 0.05 N / fill_batch steps (a small share of a step).", ""]
    elif o:
        out += [f"Output: not measured ({o['error']}).", ""]
    prof = next((x for x in cases if x["name"] == p["profile_case"]), None)
    path = Path(prof["profile_file"]) if prof and prof.get("profile_file") else None
    if path and path.exists():
        text = path.read_text().splitlines()
        out += [f"cProfile top 15 by cumulative time ({path.name}, {prof['steps']} steps):", "",
                "```"] + [ln[:140] for ln in text if ln.strip()][:24] + ["```", ""]
    return out


def _default_table(cases):
    rows, loop = [], {}
    for c in cases:
        if c["kind"] not in ("default", "default-ref"):
            continue
        tol = c.get("fill_tol", "-")
        if "error" in c:
            rows.append([c["ranks"], tol, f"FAILED: {c['error']}", "", "", "", "", ""])
            continue
        sp = c["split"]
        petsc = sp["pressure KSPSolve"] + sp["mech SNESSolve"]
        stop = "percolation" if c["percolated"] else "capped"
        if c["kind"] == "default" and c["percolated"]:
            loop[c["ranks"]] = c["loop_s"]
        rows.append([c["ranks"], tol, f"{c['steps']} ({stop})", f"{c.get('S_p', float('nan')):.5f}",
                     f"{c['loop_s']:.1f}", _ms(c["step_stats"]["median"]),
                     f"{100 * petsc / c['loop_s']:.0f} %", f"{c['mem_mb']['loop']:.0f}",
                     f"{c.get('load_before', float('nan')):.2f}"])
    if not rows:
        return []
    head = ["ranks", "fill_tol", "steps", "S_p", "time to percolation (s)", "median ms/step",
            "in KSPSolve+SNESSolve", "peak MB/rank", "load avg before"]
    out = ["## Default case (case A, 80 x 80, `make run`) to percolation", "",
           "Targets (issue #15 item 2): under 30 s on 2 ranks, and 2 ranks at least 1.3x "
           "faster than 1. The `fill_tol` 0 row is one pore a step (MODEL.md section 8 "
           "literally), for the record.", ""] + _table(head, rows)
    if 1 in loop and 2 in loop:
        out += [f"2 ranks against 1 (same run): {loop[1] / loop[2]:.2f}x.", ""]
    return out


#: Interconnect assumed for the projection (InfiniBand HDR class): point-to-point latency
#: (s, with MPI software), bandwidth (B/s) per rank, and software cost per reduction (s).
NET = dict(latency=2e-6, bandwidth=10e9, reduce_overhead=3e-6)
#: Per step and rank, from ``-log_view`` of 256 x 256 case A on 2 ranks (GAMG, fill_batch 64,
#: 6 steps, 2026-12-15): 7461 messages (both ranks: 3730 halo exchanges a rank), 1023 B
#: mean, 794 PETSc reductions; plus the Python allreduces of pnm_petsc (cProfile of the
#: default case: 47.5 a step). Used when a case carries no message counts.
LOGVIEW_256 = dict(exchanges=3730.0, mean_bytes=1023.0, reductions=794.0, side=256,
                   levels=4)
PY_REDUCTIONS = 47.5
#: The projected network and rank counts (issue #15 item 5).
PROJECT_SIDE, PROJECT_RANKS = 4096, (16, 64, 256)


def projection(cases):
    """Time per step of ``PROJECT_SIDE``^2 on ``PROJECT_RANKS`` ranks, on paper.

    Compute: the per-pore cost of a step of the largest 2-rank case (its median step over
    its pores per rank), times the pores per rank. Communication: per step, the halo
    exchanges of the 2-rank run, each now with 4 neighbours (a 2-D block decomposition,
    messages in flight together: one latency plus the longest message), scaled by the
    multigrid levels (one more per factor 4 in pores), and the reductions, each a
    recursive-doubling allreduce (``log2 P`` latencies plus a software overhead).

    Returns
    -------
    list of dict, or None without a 2-rank case
    """

    two = [c for c in cases if c.get("kind") == "main" and c.get("ranks") == 2
           and "error" not in c and c.get("step_stats")]
    if not two:
        return None
    ref = max(two, key=lambda c: c["n_pores"])
    per_pore = ref["step_stats"]["median"] / (ref["n_pores"] / 2)
    ev = ref.get("events", {}).get("bench-loop", {})
    ksp, snes = ev.get("KSPSolve", {}), ev.get("SNESSolve", {})
    steps = max(ref["steps"], 1)
    if "messages" in ksp:
        side = ref["nx"]
        exch = (ksp["messages"] + snes.get("messages", 0.0)) / steps
        mean_b = (ksp["msg_bytes"] + snes.get("msg_bytes", 0.0)) / max(
            ksp["messages"] + snes.get("messages", 0.0), 1.0)
        reds = (ksp["reductions"] + snes.get("reductions", 0.0)) / steps
        levels, source = max(2, round(math.log(side * side / 1e3, 4))), f"{ref['name']} events"
    else:
        lv = LOGVIEW_256
        exch, mean_b, reds, side, levels = (lv["exchanges"], lv["mean_bytes"],
                                            lv["reductions"], lv["side"], lv["levels"])
        source = "-log_view of 256x256 on 2 ranks"
    reds += PY_REDUCTIONS
    N = PROJECT_SIDE**2
    extra_levels = math.log(N / side**2, 4)
    rows = []
    for P in PROJECT_RANKS:
        compute = per_pore * N / P
        n_ex = exch * (levels + extra_levels) / levels
        # a halo message of the finest level is a block side of doubles; the mean scales
        # with it from the measured run (block side there: the network side)
        msg = mean_b * (PROJECT_SIDE / math.sqrt(P)) / side
        t_ex = n_ex * (NET["latency"] + msg / NET["bandwidth"])
        t_red = reds * (math.log2(P) * NET["latency"] + NET["reduce_overhead"])
        total = compute + t_ex + t_red
        rows.append(dict(ranks=P, pores_per_rank=N // P, compute_s=compute, halo_s=t_ex,
                         reductions_s=t_red, total_s=total, efficiency=compute / total,
                         exchanges=n_ex, reductions=reds, msg_bytes=msg, source=source,
                         per_pore_us=per_pore * 1e6, reference=ref["name"]))
    return rows


def scale_front(path=SCALE_RUN):
    """``(a, beta)`` of the front of the ``make bench-scale`` run (its later half of
    front-limited steps), or None without that run file."""
    if not path.exists():
        return None
    import h5py

    from pnm_petsc.post.front import front_growth

    with h5py.File(path, "r") as f:
        invaded = f["timeseries/n_invaded"][...]
        fill_batch = int(f["config"].attrs["fill_batch"])
    return front_growth(invaded, fill_batch, beta_max=FRONT_BETA_MAX)


def projected_steps(cases, side=PROJECT_SIDE, per_batch=1024):
    """Steps to percolation of case A on ``side x side`` at ``fill_batch = pores /
    per_batch``: the front-limited start and then the batches (``analysis.steps_between``),
    with the front rate of the largest capped case that measured one and ``S_p``, ``k`` of
    the largest percolated case. ``(steps, rate, reference name, share of the invaded
    pores invaded while the front limits the steps)``, or None."""
    main = [c for c in cases if c.get("kind") == "main" and "error" not in c
            and c.get("steps")]
    rates = [(c["n_pores"], front_rate(c)) for c in main if not c["percolated"]]
    rates = [r for r in rates if r[1]]
    measured = scale_front()  # the real run's front, longer than any capped case's
    if measured:
        rates.append((math.inf, measured))
    N = side * side
    ref = reference(main, 2, N)
    if not rates or ref is None or not ref["S_p"] > 0:
        return None
    a, beta = max(rates)[1]
    k = ref["steps"] / (ref["S_p"] * ref["n_pores"] / ref["fill_batch"])
    b = max(1, N // per_batch) / k
    steps = steps_between(4.0, ref["S_p"] * N, b, a, beta)
    share = min(1.0, front_limit(b, a, beta) / (ref["S_p"] * N))
    return steps, (a, beta), ref["name"], share


def _projection(cases):
    rows = projection(cases)
    if not rows:
        return []
    r0 = rows[0]
    proj = projected_steps(cases)
    n_steps = proj[0] if proj else 600.0
    head = ["ranks", "pores/rank", "compute s/step", "halo s/step", "reductions s/step",
            "total s/step", "compute share", f"to percolation at {n_steps:.0f} steps (min)"]
    body = [[r["ranks"], r["pores_per_rank"], f"{r['compute_s']:.3g}", f"{r['halo_s']:.3g}",
             f"{r['reductions_s']:.3g}", f"{r['total_s']:.3g}", f"{100 * r['efficiency']:.0f} %",
             f"{n_steps * r['total_s'] / 60:.0f}"] for r in rows]
    if proj:
        steps_text = (f"Steps at fill_batch = pores / 1024: about {proj[0]:.0f} to percolation "
                      f"(`projected_steps`: a step fills the whole flowing front, "
                      f"{proj[1][0]:.2f} I^{proj[1][1]:.2f} pores at I invaded (fitted on the "
                      f"later steps of the 1024 x 1024 run if there is one, else on the capped "
                      f"runs), until that reaches "
                      f"the batch, which here is {100 * proj[3]:.0f} % of the invasion; S_p of "
                      f"{proj[2]}). While the front limits them the steps grow as "
                      f"I^(1 - beta) (as the side for a compact front, beta = 0.5), and a "
                      f"larger fill_batch does not shorten them.")
    else:
        steps_text = "Steps: 600 assumed (no capped run measured its front)."
    ranks = ", ".join(map(str, PROJECT_RANKS))
    return [f"## Projection: {PROJECT_SIDE} x {PROJECT_SIDE} on {ranks} ranks (on paper, "
            "issue #15 item 5)", "",
            f"Interconnect assumed (InfiniBand HDR class): latency {NET['latency'] * 1e6:g} us "
            f"per message, {NET['bandwidth'] / 1e9:g} GB/s per rank, allreduce = log2(P) "
            f"latencies + {NET['reduce_overhead'] * 1e6:g} us. Compute per rank: "
            f"{r0['per_pore_us']:.1f} us per pore per step (median step of {r0['reference']} "
            f"over its pores per rank), times the pores per rank. Communication per step "
            f"({r0['source']}): {r0['exchanges']:.0f} halo exchanges with 4 neighbours "
            f"(scaled by the multigrid levels), {r0['reductions']:.0f} reductions (PETSc's "
            f"plus {PY_REDUCTIONS:g} of pnm_petsc's own), messages of "
            f"{r0['msg_bytes'] / 1e3:.1f} kB on average at {r0['ranks']} ranks. " + steps_text,
            ""] + _table(head, body)


def _scale_run(cases, a, path=SCALE_RUN):
    """The 1024 x 1024 run to percolation of ``make bench-scale`` (its table, from
    ``runs/scale/summary.py``) against this bench's extrapolation of the same case."""
    if not path.exists():
        return []
    proc = subprocess.run([sys.executable, str(path.parents[1] / "summary.py"), str(path)],
                          capture_output=True, text=True)
    if proc.returncode != 0:
        return ["## 1024 x 1024 to percolation, run for real (`make bench-scale`)", "",
                f"{path}: not readable ({proc.stderr.strip()[-200:]})", ""]
    out = ["## 1024 x 1024 to percolation, run for real (`make bench-scale`)", "",
           f"`{path.relative_to(path.parents[3])}` (`runs/scale/README.md`; a run in parts "
           "is summed over them):", ""] + proc.stdout.strip().splitlines() + [""]
    est = [(c, a["per_case"][c["name"]]["percolation"]) for c in cases
           if c.get("kind") == "main" and c.get("nx") == 1024 and c.get("ranks") == 2
           and c["name"] in a.get("per_case", {})]
    if est and est[0][1].get("steps"):
        c, p = est[0]
        out += [f"This bench's extrapolation of the same case ({c['name']}, {c['steps']} steps "
                f"measured): ~{p['steps']:.0f} steps, ~{p['T_p_corrected'] / 3600:.2f} h.", ""]
    return out


def markdown(info, cases, a, out_dir):
    """The whole RESULTS.md as a string."""
    lines = _header(info, cases) + _default_table(cases) + _main_table(cases, a)
    lines += _scale_run(cases, a)
    lines += _alpha(a) + _solves(cases, a)
    lines += _scaling(a) + _splits(cases, a) + _profile(cases, a, out_dir)
    lines += _projection(cases)
    failed = [c for c in cases if "error" in c]
    if failed:
        lines += ["## Failed cases", ""] + [f"- {c['name']}: {c['error']}" for c in failed]
    return "\n".join(lines) + "\n"
