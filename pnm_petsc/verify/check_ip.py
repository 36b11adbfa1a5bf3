"""Check 1: the invasion-percolation limit (MODEL.md sections 4, 5 and 11).

Mechanics off, inviscid invader (``mu_in = 0``: the invaded cluster is held at
``P_inj``), ``lam = 0.9`` and a rate small enough that the pressure sits at the entry
pressures: the order of invasion must equal the heap reference of :mod:`.ipref` pore for
pore, with and without trapping. The smallness that counts is ``q mu_def``: the viscous
pressure differences in the defender must stay below the gaps between the entry pressures
competing at the front (on 128 x 128 at ``lam = 0.9`` they came as close as 3e-5
relative), and the drive of the flowing meniscus above what the pressure solve resolves
(about ``rtol P_inj``). The check runs at ``q = 1e-15`` with ``-pressure_ksp_rtol 1e-12``;
the same networks at ``q = 1e-13`` with the default ``rtol = 1e-10`` are reported as
information (finite-rate departures). The mass-radius fractal dimension is
fitted over the inner region (0.02 - 0.1 of the size) of the simulator's clusters and of
larger reference clusters.
"""

import os

import numpy as np

from . import figures as F
from . import ipref
from .measures import INNER, fractal_dimension, mean_std
from .report import CheckResult, fmt, md_table
from .runs import Task
from .sizes import estimate_s

NAME, TITLE = "ip", "Invasion-percolation limit"
#: Reference values (the issue): heap IP at 512 x 512 without trapping over 6
#: realizations, and the theory (Wilkinson & Willemsen 1983; about 1.82 with trapping).
D_REF_NOTRAP, D_REF_TOL, D_THEORY_NOTRAP, D_THEORY_TRAP = 1.84, 0.05, 1.896, 1.82


def _compare(res, trapping):
    f = res.pop("fields")
    N = f["t_invaded"].shape[0]
    got = ipref.order_from_times(f["t_invaded"])
    ref = ipref.invasion_percolation(f["r"], N, N, trapping=trapping)
    pairs = enumerate(zip(got, ref, strict=False))
    k = next((n for n, (x, y) in pairs if x != y), min(len(got), len(ref)))
    mask = np.isfinite(f["t_invaded"])
    D, r, M = fractal_dimension(mask)
    return dict(identical=got == ref, n_sim=len(got), n_ref=len(ref), first_mismatch=k,
                D=D, r=r, M=M, mask=mask)


def _d(m, s, n):
    se = s / np.sqrt(n) if n > 1 else float("nan")
    return f"D = {fmt(m)}, std {fmt(s)}, s.e. {fmt(se)} (n = {n})"


def reference(N, seed, trapping, lam=0.9, keep_mask=False):
    """Fractal dimension of a heap-reference cluster (a function task)."""
    order = ipref.invasion_percolation(ipref.serial_radii(N, N, seed, lam), N, N, trapping)
    mask = ipref.cluster_mask(order, N, N)
    D, r, M = fractal_dimension(mask)
    return dict(D=D, r=r, M=M, n=len(order), mask=mask if keep_mask else None)


def plan(sz):
    """The runs of this check."""
    N, tasks = sz["N"], []
    for prefix, q, opts, reals in (
            ("sim", sz["q"], {"pressure_ksp_rtol": sz["rtol"]}, sz["realizations"]),
            ("rate", sz["q_finite"], {}, sz.get("finite_realizations", sz["realizations"]))):
        for trap in (True, False):
            for k in range(reals):
                cfg = dict(Nx=N, Ny=N, lam=0.9, seed=1000 + k, mu_in=0.0, mu_def=1e-3, q=q,
                           sigma=45e-3, mechanics=False, trapping=trap, snapshot_pv=0.0)
                tasks.append(Task(f"{prefix}-{'trap' if trap else 'free'}-{k}", cfg=cfg,
                                  fields=("t_invaded", "r"), post=_compare, opts=opts,
                                  args=dict(trapping=trap), cost=estimate_s(N, 0.08) * 1.5,
                                  series=("volume_error",)))
    for tag, n_ref, reals, trap in (("free", sz["ref_N"], sz["ref_realizations"], False),
                                    ("trap", sz["ref_trap_N"], sz["ref_trap_realizations"],
                                     True)):
        for k in range(reals):
            tasks.append(Task(f"ref-{tag}-{k}", fn=reference,
                              args=dict(N=n_ref, seed=2000 + k, trapping=trap,
                                        keep_mask=k == 0),
                              cost=(1.6e-9 * n_ref ** 4 if trap else 1e-6 * n_ref ** 2)))
    return tasks


def evaluate(results, sz, figdir):
    """Compare orders, fit dimensions, draw the figures."""
    N = sz["N"]
    chk = CheckResult(NAME, TITLE, setup=(
        f"{N} x {N}, lam = 0.9, mu_in = 0, mu_def = 1e-3 Pa s, q = {sz['q']:g} m3/s "
        f"with -pressure_ksp_rtol {sz['rtol']} (and, as information, q = "
        f"{sz['q_finite']:g} m3/s with the default rtol 1e-10), mechanics off, "
        f"fill_batch = 1, {sz['realizations']} realization(s) with and without "
        f"trapping; references: heap IP at {sz['ref_N']} x {sz['ref_N']} without trapping "
        f"({sz['ref_realizations']} realizations) and {sz['ref_trap_N']} x {sz['ref_trap_N']} "
        f"with trapping ({sz['ref_trap_realizations']}). Fractal dimension: least-squares "
        f"slope of log M(r) vs log r, M(r) = invaded pores within r of the inlet centre, "
        f"r in [{INNER[0]}, {INNER[1]}] x size (at least 1.5 - 3 pore spacings on small "
        f"networks)."))
    rows, D, nums = [], {}, {}
    for tag, trap in (("trap", True), ("free", False)):
        runs = [v for k, v in sorted(results.items()) if k.startswith(f"sim-{tag}-")]
        ok = [r for r in runs if r["status"] == "complete"]
        same = sum(bool(r.get("identical")) for r in ok)
        chk.add(f"order, trapping {'on' if trap else 'off'}",
                "invasion order identical to the heap reference in every run",
                f"{same} of {len(runs)} runs identical"
                + "".join(f"; {r['key']}: {r['status']} {r['error']}" for r in runs
                          if r["status"] != "complete"),
                len(runs) > 0 and same == len(runs))
        for r in runs:
            rows.append([r["key"], "on" if trap else "off", r.get("steps"), r.get("n_sim"),
                         r.get("n_ref"), r.get("identical"),
                         "-" if r.get("identical") else r.get("first_mismatch"),
                         r.get("D"), fmt(r["summary"].get("volume_error_max"))])
        D[f"sim_{tag}"] = mean_std([r.get("D") for r in ok])
        nums[f"sim_{tag}"] = [dict(key=r["key"], identical=r.get("identical"),
                                   n=r.get("n_sim"), first_mismatch=r.get("first_mismatch"),
                                   D=r.get("D"), steps=r.get("steps")) for r in runs]
    for tag, trap in (("trap", True), ("free", False)):
        runs = [v for k, v in sorted(results.items()) if k.startswith(f"rate-{tag}-")]
        ok = [r for r in runs if r["status"] == "complete"]
        where = ", ".join(f"{r['key']} at pore {r.get('first_mismatch')}" for r in ok
                          if not r.get("identical"))
        chk.add(f"finite rate q = {sz['q_finite']:g}, trapping {'on' if trap else 'off'}",
                "order against the heap reference (viscous pressure differences in the "
                "defender can reorder nearly equal entry pressures)",
                f"{sum(bool(r.get('identical')) for r in ok)} of {len(runs)} identical"
                + (f"; first departures: {where}" if where else ""), None)
        nums[f"rate_{tag}"] = [dict(key=r["key"], identical=r.get("identical"),
                                    first_mismatch=r.get("first_mismatch")) for r in runs]
    for tag in ("free", "trap"):
        refs = [v for k, v in sorted(results.items()) if k.startswith(f"ref-{tag}-")]
        D[f"ref_{tag}"] = mean_std([r.get("D") for r in refs if r["status"] == "complete"])
        nums[f"ref_{tag}"] = [dict(D=r.get("D"), n=r.get("n")) for r in refs]
    m, s, n = D["ref_free"]
    chk.add("fractal dimension, reference", f"heap IP without trapping at {sz['ref_N']}: "
            f"mean D within 0.1 of {D_REF_NOTRAP} +- {D_REF_TOL} (issue, 512 x 512, 6 "
            f"realizations; theory {D_THEORY_NOTRAP})", _d(m, s, n),
            n > 0 and abs(m - D_REF_NOTRAP) <= 0.1)
    chk.add("fractal dimension, reference with trapping",
            f"heap IP with trapping at {sz['ref_trap_N']} (theory about {D_THEORY_TRAP})",
            _d(*D["ref_trap"]), None)
    for tag, what in (("trap", "with"), ("free", "without")):
        chk.add(f"fractal dimension, simulator {what} trapping",
                f"simulator clusters at {N} x {N} (inner region "
                f"{fmt(INNER[0] * N)} - {fmt(INNER[1] * N)} pore spacings: short)",
                _d(*D[f"sim_{tag}"]), None)
    chk.numbers = dict(runs=nums, D={k: dict(mean=v[0], std=v[1], n=v[2]) for k, v in D.items()})
    chk.text.append(md_table(["run", "trapping", "steps", "invaded (sim)", "invaded (ref)",
                              "identical", "first mismatch", "D", "max volume error"], rows))
    _figures(chk, results, figdir, sz)
    return chk


def _figures(chk, results, figdir, sz):
    masks, titles, curves = [], [], []
    for key, title in (("sim-trap-0", f"simulator {sz['N']}², trapping"),
                       ("sim-free-0", f"simulator {sz['N']}², no trapping"),
                       ("ref-free-0", f"reference {sz['ref_N']}², no trapping"),
                       ("ref-trap-0", f"reference {sz['ref_trap_N']}², trapping")):
        r = results.get(key, {})
        if r.get("mask") is not None:
            masks.append(r["mask"])
            titles.append(f"{title}\nD = {fmt(r.get('D'))}")
        if r.get("M") is not None:
            L = r["mask"].shape[0] if r.get("mask") is not None else 1
            curves.append(dict(x=np.asarray(r["r"]) / L, y=np.asarray(r["M"]), style="o-",
                               label=f"{title}: D = {fmt(r.get('D'))}"))
    if masks:
        p = F.pattern_row(masks, titles, os.path.join(figdir, "ip_patterns.png"),
                          "Invasion-percolation clusters at percolation (blue: invaded)")
        chk.figures.append((p, "Clusters at percolation: simulator and heap reference"))
    if curves:
        p = F.xy_plot(curves, os.path.join(figdir, "ip_mass_radius.png"), "r / network size",
                      "M(r): invaded pores within r", "Mass-radius relation (fit range "
                      f"{INNER[0]}-{INNER[1]} of the size)", logx=True, logy=True,
                      vlines=[(INNER[0], ""), (INNER[1], "")])
        chk.figures.append((p, "Mass-radius relation of the first realization of each kind"))
