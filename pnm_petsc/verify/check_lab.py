"""Check 5: the laboratory cell (MODEL.md section 10), water and mineral oil into water.

The publication's cell: ``P/P_p`` against ``t/T_p`` nearly flat for water into water,
gradually rising for oil into water, and deformation near the inlet for oil only. The
patterns are compared at 48 mm from the inlet: at ``2a = 1.18 mm`` a side of 80 pores is
94.4 mm, so the outer ring (47.2 mm from the centre) is reached first and the pattern
at percolation is the one shown; deformation is measured within 48 mm of the inlet.

Both again with ``pore_volume = "deformed"`` (docs/model-notes.md note 18), and oil on a
rigid solid (E* = 50 MPa) with both options: the publication's limitation ("a sharp
pressure drop is observed in the experiment ... not captured in the simulation") put to
the test. The criteria were written down before the runs: volume balance to 1e-10 with
deformed pores; on the rigid solid no early drop beyond the fixed pores' own and
``P_inj(PV)`` within 1 %; on the soft one the largest early drop of each option (its size,
``t/T_p`` and ``PV``) is reported, not judged.
"""

import os

import numpy as np

from . import figures as F
from .measures import (
    early_drop,
    linear_slope,
    node_distance,
    pore_distance,
    relative_l2,
    value_at,
)
from .report import CheckResult, fmt
from .runs import Task
from .sizes import estimate_s

NAME, TITLE = "lab", "Laboratory cell: water and mineral oil into water"
RADIUS_M = 48e-3
FLAT_MAX, RISE_MIN, DEFORM_RATIO = 0.1, 0.2, 10.0
CASES = {"water": "validation-water", "oil": "validation-oil"}
#: Deformed pores (model note 18): the runs and what they are judged by.
BALANCE_MAX = 1e-10  # max volume_error of a deformed run
EARLY = 0.2  # an early drop: within t <= EARLY T_p
RIGID_E, RIGID_DROP, RIGID_L2 = 50e6, 0.01, 0.01
DEFORMED = {"water-deformed": ("validation-water", {}),
            "oil-deformed": ("validation-oil", {}),
            "oil-rigid": ("validation-oil", {"E_star": RIGID_E, "pore_volume": "fixed"}),
            "oil-rigid-deformed": ("validation-oil", {"E_star": RIGID_E})}


def _post(res):
    f = res.pop("fields")
    N = f["invaded"].shape[0]
    a = res["a"]
    umag = np.hypot(f["u"][0], f["u"][1])
    near = node_distance(N, N, a) <= RADIUS_M
    front = pore_distance(N, N)[f["invaded"]].max() * 2 * a
    out = dict(mask=f["invaded"], umag=umag, u48=float(umag[near].max(initial=0.0)),
               front_m=float(front), a=a)
    if "V" in f:
        out["V_ratio"] = f["V"] / res["Vp"]
    return out


def plan(sz):
    """Two runs, one per fluid pair; both again with deformed pores; oil on a rigid solid
    with either."""
    N = sz["N"]
    tasks = [Task(tag, cfg=dict(case=case, Nx=N, Ny=N, snapshot_pv=0.0),
                  fields=("invaded", "u"), post=_post,
                  cost=estimate_s(N, 0.6, mechanics=True) * (2.0 if tag == "oil" else 1.0),
                  series=("t", "PV", "P_inj", "u_max", "volume_error"))
             for tag, case in CASES.items()]
    for tag, (case, keys) in DEFORMED.items():
        cfg = dict(case=case, Nx=N, Ny=N, snapshot_pv=0.0, pore_volume="deformed") | keys
        # measured: deformed oil 335 s against 93 s fixed (80 x 80, one rank each of the
        # check's farm, two runs at a time, load about 2)
        cost = estimate_s(N, 0.6, mechanics=True) * (4.0 if tag == "oil-deformed" else 1.0)
        tasks.append(Task(tag, cfg=cfg, fields=("invaded", "u", "V"), post=_post, cost=cost,
                          series=("t", "PV", "P_inj", "u_max", "volume_error"),
                          max_wall_s=max(1800.0, 6.0 * cost)))
    return tasks


def _normalized(r):
    s, sm = r["series"], r["summary"]
    return s["t"] / sm["T_p"], s["P_inj"] / sm["P_p"]


def evaluate(results, sz, figdir):
    """Flatness, rise and deformation; the curves and the patterns."""
    N = sz["N"]
    chk = CheckResult(NAME, TITLE, setup=(
        f"runs/cases/validation-water.toml and validation-oil.toml (a = 0.59 mm, D = 1.59 mm, "
        f"E* = 50 kPa, lam = 0.15, rbar = 0.39 mm, q = 1.67e-7 m3/s) on {N} x {N}, mechanics "
        f"on, fill_batch = 1. Pore spacing 2a = 1.18 mm: 48 mm is 40.7 pore spacings (not "
        f"24: D = 1.59 mm is the cell depth), and the network's half width is "
        f"{fmt(N * 0.59)} mm, so the pattern 'at 48 mm' is the pattern at percolation; "
        f"u_max is taken over the nodes within 48 mm of the inlet centre. Slopes: least "
        f"squares of P/P_p against t/T_p over t/T_p in [0.1, 1]."))
    w, o = results.get("water"), results.get("oil")
    bad = [k for k, r in (("water", w), ("oil", o)) if not r or r["status"] != "complete"]
    if bad:
        chk.add("runs", "both runs complete", ", ".join(
            f"{k}: {results.get(k, {}).get('status', 'missing')} "
            f"{results.get(k, {}).get('error', '')[:100]}" for k in bad), False)
        return chk
    nums = {}
    for tag, r in (("water", w), ("oil", o)):
        x, y = _normalized(r)
        nums[tag] = dict(slope=linear_slope(x, y, 0.1, 1.0), half=value_at(x, y, 0.5),
                         start=value_at(x, y, 0.1), u48=r["u48"], front_mm=1e3 * r["front_m"],
                         S_p=r["summary"]["S_p"], P_p=r["summary"]["P_p"],
                         T_p=r["summary"]["T_p"], n_open=int(r["summary"]["n_open_max"]))
    nw, no = nums["water"], nums["oil"]
    chk.add("water: flat", f"|slope| of P/P_p vs t/T_p < {FLAT_MAX}",
            f"slope {fmt(nw['slope'])}, P(0.5 T_p)/P_p = {fmt(nw['half'])}",
            abs(nw["slope"]) < FLAT_MAX)
    chk.add("oil: rising", f"slope of P/P_p vs t/T_p > {RISE_MIN}",
            f"slope {fmt(no['slope'])}, P(0.1 T_p)/P_p = {fmt(no['start'])}, "
            f"P(0.5 T_p)/P_p = {fmt(no['half'])}", no["slope"] > RISE_MIN)
    ratio = no["u48"] / nw["u48"] if nw["u48"] > 0 else float("inf")
    chk.add("deformation for oil only", f"u_max within 48 mm: oil >= {DEFORM_RATIO:g} x water",
            f"oil {fmt(1e6 * no['u48'])} µm, water {fmt(1e6 * nw['u48'])} µm (ratio "
            f"{fmt(ratio)})", ratio >= DEFORM_RATIO)
    chk.add("patterns", "front radius at percolation, saturation (for the record)",
            f"water: {fmt(nw['front_mm'])} mm, S_p {fmt(nw['S_p'])}; oil: "
            f"{fmt(no['front_mm'])} mm, S_p {fmt(no['S_p'])}", None)
    chk.numbers = nums
    curves = [dict(x=_normalized(r)[0], y=_normalized(r)[1], label=lab)
              for r, lab in ((w, "water into water"), (o, "mineral oil into water"))]
    p = F.xy_plot(curves, os.path.join(figdir, "lab_pressure.png"), "t / T_p", "P_inj / P_p",
                  "Laboratory cell: normalized injection pressure", hlines=[(1.0, "")])
    chk.figures.append((p, "Normalized pressure: water (flat) and oil (rising)"))
    chk.figures.append((_patterns(w, o, os.path.join(figdir, "lab_patterns.png")),
                        "Patterns at percolation and displacement magnitude (dashed: 48 mm)"))
    _deformed(chk, results, figdir)
    return chk


def _drop(r):
    """The largest early drop of a run: size, t/T_p and PV where it is largest."""
    x, y = _normalized(r)
    size, at = early_drop(x, y, EARLY)
    pv = float(np.interp(at, x, r["series"]["PV"])) if np.isfinite(at) else float("nan")
    return size, at, pv


def _deformed(chk, results, figdir):
    """The deformed pores' items (model note 18) and their figures."""
    runs = {k: results.get(k) for k in ("water", "oil", *DEFORMED)}
    bad = [k for k in DEFORMED if not runs[k] or runs[k]["status"] != "complete"]
    if bad:
        chk.add("deformed pores: runs", "every run complete", ", ".join(
            f"{k}: {(runs[k] or {}).get('status', 'missing')} "
            f"{(runs[k] or {}).get('error', '')[:160]}" for k in bad), False)
        return
    worst = max(float(runs[k]["series"]["volume_error"].max()) for k in DEFORMED)
    chk.add("deformed pores: volume balance", f"max volume_error of every deformed run < "
            f"{BALANCE_MAX:g}", f"{fmt(worst)}", worst < BALANCE_MAX)
    drops = {k: _drop(runs[k]) for k in runs}
    fr, dr = drops["oil-rigid"], drops["oil-rigid-deformed"]
    rig = [runs["oil-rigid"], runs["oil-rigid-deformed"]]
    l2 = relative_l2(rig[0]["series"]["PV"], rig[0]["series"]["P_inj"],
                     rig[1]["series"]["PV"], rig[1]["series"]["P_inj"])
    chk.add("rigid solid: no drop", f"E* = {RIGID_E / 1e6:g} MPa: early drop (t <= {EARLY:g} "
            f"T_p) with deformed <= with fixed + {RIGID_DROP:g}, P_inj(PV) within "
            f"{100 * RIGID_L2:g} % (relative L2)",
            f"drop {fmt(dr[0])} against {fmt(fr[0])}, P_inj(PV) {fmt(100 * l2)} %",
            dr[0] <= fr[0] + RIGID_DROP and l2 <= RIGID_L2)

    def said(k):
        size, at, pv = drops[k]
        return (f"{fmt(100 * size)} % at t/T_p {fmt(at)} (PV {fmt(pv)})" if size > 0
                else "none")

    for fluid in ("oil", "water"):
        f, d = runs[fluid], runs[f"{fluid}-deformed"]
        chk.add(f"{fluid}, E* = 50 kPa: early drop", "the largest fall of P_inj below its "
                f"running maximum for t <= {EARLY:g} T_p (for the record)",
                f"fixed {said(fluid)}; deformed {said(fluid + '-deformed')}; P_p "
                f"{fmt(f['summary']['P_p'])} -> {fmt(d['summary']['P_p'])} Pa, S_p "
                f"{fmt(f['summary']['S_p'])} -> {fmt(d['summary']['S_p'])}, u_max within 48 "
                f"mm {fmt(1e6 * f['u48'])} -> {fmt(1e6 * d['u48'])} µm", None)
    vr = runs["oil-deformed"].get("V_ratio")
    chk.numbers = {**(chk.numbers or {}), "drops": drops, "rigid_l2": l2}
    curves = []
    for k, label in (("oil", "oil, fixed"), ("oil-deformed", "oil, deformed"),
                     ("water", "water, fixed"), ("water-deformed", "water, deformed"),
                     ("oil-rigid", "oil, 50 MPa, fixed"),
                     ("oil-rigid-deformed", "oil, 50 MPa, deformed")):
        curves.append(dict(x=runs[k]["series"]["PV"], y=runs[k]["series"]["P_inj"],
                           label=label))
    p = F.xy_plot(curves, os.path.join(figdir, "lab_deformed.png"), "injected PV",
                  "P_inj (Pa)", "Laboratory cell: fixed against deformed pore volumes")
    chk.figures.append((p, "P_inj(PV) with fixed and deformed pore volumes (E* = 50 kPa; "
                        "and 50 MPa)"))
    if vr is not None:
        chk.figures.append((_volume_map(vr, os.path.join(figdir, "lab_volume.png")),
                            "Oil, deformed pores: V / Vp at percolation"))


def _volume_map(ratio, path):
    plt = F.plt()
    from matplotlib.colors import TwoSlopeNorm

    fig, ax = plt.subplots(figsize=(4.2, 3.6))
    norm = TwoSlopeNorm(1.0, min(ratio.min(), 1 - 1e-9), max(ratio.max(), 1 + 1e-9))
    im = ax.imshow(ratio.T, origin="lower", cmap="RdBu_r", norm=norm, interpolation="nearest")
    fig.colorbar(im, ax=ax).set_label("V / Vp")
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_title(f"V / Vp at percolation: {fmt(ratio.min())} to {fmt(ratio.max())}",
                 fontsize=8)
    return F.save(fig, path)


def _patterns(w, o, path):
    from matplotlib.patches import Circle

    plt = F.plt()
    fig, axes = plt.subplots(1, 4, figsize=(F.WIDTH_IN, 2.4))
    vmax = max(o["umag"].max(), w["umag"].max(), 1e-12) * 1e6
    for k, (r, lab) in enumerate(((w, "water"), (o, "oil"))):
        N = r["mask"].shape[0]
        rad = RADIUS_M / (2 * r["a"])
        ax = axes[k]
        ax.imshow(r["mask"].T, origin="lower", cmap="Blues", vmin=0, vmax=1.4,
                  interpolation="nearest")
        ax.add_patch(Circle((N / 2 - 0.5, N / 2 - 0.5), rad, fill=False, ec="#d7191c",
                            ls="--", lw=0.8))
        ax.set_title(f"{lab}: invaded", fontsize=7)
        ax = axes[k + 2]
        im = ax.imshow(1e6 * r["umag"].T, origin="lower", cmap="magma", vmin=0, vmax=vmax)
        ax.add_patch(Circle((N / 2, N / 2), rad, fill=False, ec="w", ls="--", lw=0.8))
        ax.set_title(f"{lab}: |u|, max {fmt(1e6 * r['umag'].max())} µm", fontsize=7)
    for ax in axes:
        ax.set_xticks([])
        ax.set_yticks([])
        ax.set_xlim(-0.5, r["mask"].shape[0] + 0.5)
        ax.set_ylim(-0.5, r["mask"].shape[1] + 0.5)
    fig.subplots_adjust(left=0.01, right=0.9, bottom=0.02, top=0.88, wspace=0.08)
    cax = fig.add_axes([0.92, 0.1, 0.015, 0.7])
    fig.colorbar(im, cax=cax).ax.tick_params(labelsize=6)
    return F.save(fig, path)
