"""The items of check 4 (MODEL.md section 11), each adding criteria, a table and figures.

Every function takes ``(chk, runs, sz, figdir)``: ``runs`` maps task keys to results with
``p`` (:func:`until_percolation`), ``mask``, ``summary``, ``series`` and ``cfg``.
"""

import os

import numpy as np

from . import figures as F
from .measures import is_monotone, jaccard, mean_std, spearman
from .report import fmt, md_table

OVERLAP_SAME, FS_NONE, FS_DRAG, U_NONE = 0.7, 1e-5, 1e-4, 1e-6
HAINES_DROP = 0.05


def until_percolation(res):
    """Add ``res['p']``: summary values over the steps up to percolation (all steps if the
    run stopped there): ``S_p P_p T_p P_avg P_std fluct jitter u_max n_open_max n_haines
    early_peak Fs_Fsk Fc_Fsk``. ``fluct`` is ``P_std / P_avg`` (MODEL.md section 9: it
    also grows with a steady rise of the pressure); ``jitter`` the rms of the relative
    step-to-step change of ``P_inj`` (the fluctuation without the trend)."""
    ser, s = res["series"], res["summary"]
    n = res.get("perc_step") or len(ser["t"])
    t, P = ser["t"][:n], ser["P_inj"][:n]
    dt = np.diff(np.concatenate([[0.0], t]))
    T = dt.sum()
    P_avg = float(np.sum(P * dt) / T) if T > 0 else float("nan")
    P_std = float(np.sqrt(np.sum((P - P_avg) ** 2 * dt) / T)) if T > 0 else float("nan")
    V = float(np.sum(ser["V"][:n] * dt) / T) if "V" in ser and T > 0 else float("nan")
    scale = V / s["V"] if s.get("V") else float("nan")
    res["p"] = dict(S_p=s["S_p"], P_p=s["P_p"], T_p=s["T_p"], P_avg=P_avg, P_std=P_std,
                    fluct=P_std / P_avg if P_avg else float("nan"),
                    jitter=float(np.sqrt(np.mean((np.diff(P) / P[:-1]) ** 2)))
                    if P.size > 1 else float("nan"),
                    u_max=float(ser["u_max"][:n].max(initial=0.0)),
                    n_open_max=int(ser["n_open"][:n].max(initial=0)),
                    n_haines=int(np.count_nonzero(P[1:] < (1 - HAINES_DROP) * P[:-1])),
                    early_peak=float(P[t <= 0.1 * s["T_p"]].max(initial=0.0)),
                    Fs_Fsk=s["Fs_Fsk"] * scale if s.get("V") else 0.0, Fc_Fsk=s["Fc_Fsk"])
    return res


def _um(x):
    return f"{fmt(1e6 * x)} µm"


def _list(keys, values, show=fmt, unit=""):
    """``"k1: v1, k2: v2"`` with ``show(v)`` and a unit."""
    return ", ".join(f"{k:g}: {show(v)}{unit}" for k, v in zip(keys, values, strict=True))


def _row(label, r, extra=()):
    p = r["p"]
    return [label, p["S_p"], p["P_avg"], p["fluct"], p["jitter"], p["n_haines"],
            1e6 * p["u_max"], p["n_open_max"], p["Fs_Fsk"], *extra]


HEAD = ["run", "S_p", "P_avg (Pa)", "P_std/P_avg", "rms dP/P", "Haines jumps", "u_max (µm)",
        "open max", "Fs/Fsk"]


def _patterns(chk, runs, keys, labels, figdir, name, title):
    masks = [runs[k]["mask"] for k in keys if runs[k].get("mask") is not None]
    if len(masks) == len(keys):
        p = F.pattern_row(masks, labels, os.path.join(figdir, name), title)
        chk.figures.append((p, title))


def coupling(chk, runs, sz, figdir):
    """Item 1: coupled vs uncoupled, and after percolation."""
    c, u = runs["A-past"], runs["uncoupled-past"]
    pc, pu = c["p"]["P_avg"], u["p"]["P_avg"]
    chk.add("1 coupling: pressure", "mean P_inj to percolation lower with coupling",
            f"{fmt(pc)} Pa coupled vs {fmt(pu)} Pa uncoupled ({fmt(100 * (pc / pu - 1), 2)} %)",
            pc < pu)
    ov = jaccard(c["mask"], u["mask"])
    chk.add("1 coupling: pattern", f"patterns at percolation barely change: overlap >= "
            f"{OVERLAP_SAME}", f"overlap {fmt(ov)}", ov >= OVERLAP_SAME)
    ser, k = c["series"], c["perc_step"] or len(c["series"]["t"])
    P, t, um = ser["P_inj"][k:], ser["t"][k:], ser["u_max"]
    if P.size > 2:
        fall = 1 - P[-1] / P.max()
        tail = P[t >= t[0] + 0.8 * (t[-1] - t[0])]
        settle = float(np.ptp(tail) / P[-1])
        chk.add("1 after percolation: pressure", "P_inj falls >= 5 % from its post-percolation "
                "peak and varies < 5 % over the last 20 % of the time", f"fall "
                f"{fmt(100 * fall, 2)} %, last-20 % variation {fmt(100 * settle, 2)} %",
                fall >= 0.05 and settle < 0.05)
        rec = 1 - um[-1] / um.max()
        chk.add("1 after percolation: deformation", "u_max at the end below its peak (partial "
                "recovery)", f"peak {_um(um.max())}, end {_um(um[-1])} ({fmt(100 * rec, 2)} % "
                "recovered)", rec > 0.01)
    else:
        chk.add("1 after percolation", "the run continues past percolation", "it did not", False)
    curves = []
    for key, lab in (("A-past", "coupled"), ("uncoupled-past", "uncoupled")):
        s = runs[key]["series"]
        curves.append(dict(x=s["PV"], y=s["P_inj"], label=lab))
    p = F.xy_plot(curves, os.path.join(figdir, "pub_coupling.png"), "injected pore volumes",
                  "P_inj (Pa)", "Case A coupled and uncoupled (dotted: percolation)",
                  vlines=[(runs["A-past"]["summary"]["PV_p"], "")])
    chk.figures.append((p, "Item 1: injection pressure with and without coupling"))
    p = F.xy_plot([dict(x=c["series"]["PV"], y=1e6 * um, label="u_max, coupled")],
                  os.path.join(figdir, "pub_deformation.png"), "injected pore volumes",
                  "u_max (µm)", "Deformation before and after percolation (dotted)",
                  vlines=[(c["summary"]["PV_p"], "")], height=2.8)
    chk.figures.append((p, "Item 1: maximum displacement, recovering after percolation"))
    chk.numbers["coupling"] = dict(P_avg_coupled=pc, P_avg_uncoupled=pu, overlap=ov)


def _sweep(runs, values, key_of, a_value):
    keys = [("A-past" if v == a_value else key_of(v)) for v in values]
    return keys, [runs[k] for k in keys]


def stiffness(chk, runs, sz, figdir):
    """Item 2: softer solid -> more deformation, lower pressure, same pattern."""
    E = sorted(set(sz["stiffness"]) | {500e3})
    keys, rs = _sweep(runs, E, lambda v: f"E{v:g}", 500e3)
    u = [r["p"]["u_max"] for r in rs]
    P = [r["p"]["P_avg"] for r in rs]
    chk.add("2 stiffness: deformation", "u_max decreases as E* grows",
            _list(E, u, _um), is_monotone(u, False))
    chk.add("2 stiffness: pressure", "mean P_inj grows with E*",
            _list(E, P, unit=" Pa"), is_monotone(P, True))
    ovs = [jaccard(r["mask"], rs[-1]["mask"]) for r in rs]
    chk.add("2 stiffness: pattern", f"overlap with the stiffest run >= {OVERLAP_SAME}",
            _list(E, ovs), min(ovs) >= OVERLAP_SAME)
    if 50e3 in E:
        n = rs[E.index(50e3)]["p"]["n_open_max"]
        chk.add("2 stiffness: opening", "contacts open at E* = 50 kPa", f"{n} open at most",
                n > 0)
    chk.text.append("Item 2, stiffness:\n\n" + md_table(
        ["E* (Pa)", *HEAD[1:], "overlap"], [_row(f"{v:g}", r, (o,))
                                            for v, r, o in zip(E, rs, ovs, strict=True)]))
    _patterns(chk, runs, keys, [f"E* = {v:g} Pa" for v in E], figdir, "pub_stiffness.png",
              "Item 2: patterns at percolation against the stiffness")


def viscosity(chk, runs, sz, figdir):
    """Item 3: saturation and pressure grow with mu_in; fingering -> compact."""
    mu = sorted(set(sz["viscosity"]) | {28e-3})
    keys, rs = _sweep(runs, mu, lambda v: f"mu{v:g}", 28e-3)
    S = [r["p"]["S_p"] for r in rs]
    P = [r["p"]["P_avg"] for r in rs]
    for what, vals, unit in (("saturation", S, ""), ("pressure", P, " Pa")):
        rho = spearman(mu, vals)
        chk.add(f"3 viscosity: {what}", f"{'S_p' if unit == '' else 'mean P_inj'} grows with "
                "mu_in: Spearman rank correlation >= 0.9", f"rho = {fmt(rho)}; "
                + _list(mu, vals, unit=unit), rho >= 0.9)
    u = [r["p"]["u_max"] for r in rs]
    low = [x for v, x in zip(mu, u, strict=True) if v <= 1e-5]
    chk.add("3 viscosity: deformation", "inviscid and 1e-5 Pa s deform little: u_max < 25 % "
            "of the 28 mPa s run's", f"{', '.join(_um(x) for x in low)} vs {_um(u[-1])}",
            bool(low) and max(low) < 0.25 * u[-1])
    chk.add("3 viscosity: compact", "at 28 mPa s the invasion is compact (S_p > 0.5)",
            f"S_p = {fmt(S[-1])}, {rs[-1]['p']['n_open_max']} open contacts", S[-1] > 0.5)
    chk.text.append("Item 3, viscosity:\n\n" + md_table(
        ["mu_in (Pa s)", *HEAD[1:]], [_row(f"{v:g}", r) for v, r in zip(mu, rs, strict=True)]))
    _patterns(chk, runs, keys, [f"mu_in = {v:g}" for v in mu], figdir, "pub_viscosity.png",
              "Item 3: patterns at percolation against the invading viscosity")


def rate(chk, runs, sz, figdir):
    """Item 4: rate; the model's capillary fingering at small Ca is reported, not judged."""
    q = sorted(set(sz["rates"]) | {1e-6})
    keys, rs = _sweep(runs, q, lambda v: f"q{v:g}", 1e-6)
    p = [r["p"] for r in rs]
    P, u = [x["P_avg"] for x in p], [x["u_max"] for x in p]
    chk.add("4 rate: pressure", "mean P_inj grows with q",
            _list(q, P, unit=" Pa"), is_monotone(P, True))
    chk.add("4 rate: deformation", "u_max grows with q",
            _list(q, u, _um), is_monotone(u, True))
    lo = [x for v, x in zip(q, p, strict=True) if v <= 1e-8]
    chk.add("4 rate: fluctuation", "at q <= 1e-8 more Haines jumps and a larger rms "
            "step-to-step change of P_inj than at 1e-6", ", ".join(
                f"{v:g}: {x['n_haines']} jumps, rms dP/P {fmt(x['jitter'])}"
                for v, x in zip(q, p, strict=True)),
            bool(lo) and all(x["n_haines"] > p[-1]["n_haines"] and x["jitter"] > p[-1]["jitter"]
                             for x in lo))
    peaks = [x["early_peak"] for x in p]
    chk.add("4 rate: early peak", "peak P_inj over the first 10 % of T_p similar at all rates "
            "(max / min <= 1.5)", _list(q, peaks, unit=" Pa"),
            min(peaks) > 0 and max(peaks) / min(peaks) <= 1.5)
    chk.add("4 rate: pattern (departure)", "MODEL.md 11.4: the publication saw little pattern "
            "change; this model turns to capillary fingering as Ca falls (Lenormand)",
            ", ".join(f"{v:g}: S_p {fmt(x['S_p'])}, IP overlap {fmt(r.get('ip_overlap'))}"
                      for v, x, r in zip(q, p, rs, strict=True)), None)
    chk.text.append("Item 4, rate:\n\n" + md_table(
        ["q (m3/s)", *HEAD[1:], "IP overlap", "early peak (Pa)"],
        [_row(f"{v:g}", r, (r.get("ip_overlap"), x["early_peak"]))
         for v, r, x in zip(q, rs, p, strict=True)]))
    curves = []
    for v, r in zip(q, rs, strict=True):
        n = r.get("perc_step") or len(r["series"]["t"])
        curves.append(dict(x=r["series"]["t"][:n] / r["p"]["T_p"],
                           y=r["series"]["P_inj"][:n] / r["p"]["P_p"], label=f"q = {v:g}"))
    fig = F.xy_plot(curves, os.path.join(figdir, "pub_rate.png"), "t / T_p", "P_inj / P_p",
                    "Item 4: normalized pressure against the rate (to percolation)")
    chk.figures.append((fig, "Item 4: P/P_p against t/T_p for each rate"))
    _patterns(chk, runs, keys, [f"q = {v:g}" for v in q], figdir, "pub_rate_patterns.png",
              "Item 4: patterns at percolation against the rate")


def disorder(chk, runs, sz, figdir):
    """Item 5: disorder ensemble (fill_batch > 1): means and spreads against lam."""
    lams, rows, st = sz["lams"], [], {}
    for lam in lams:
        rs = [r for k, r in runs.items() if k.startswith(f"lam{lam:g}-")]
        st[lam] = {q: mean_std([r["p"][q] if q in r["p"] else r.get(q) for r in rs])
                   for q in ("S_p", "P_avg", "fluct", "jitter", "u_max", "boundary")}
        rows.append([f"{lam:g}", st[lam]["S_p"][2]] + [
            f"{fmt(st[lam][q][0] * (1e6 if q == 'u_max' else 1))} ± "
            f"{fmt(st[lam][q][1] * (1e6 if q == 'u_max' else 1))}"
            for q in ("S_p", "P_avg", "fluct", "jitter", "u_max", "boundary")])
    for q, what, inc, judged in (
            ("S_p", "mean S_p decreases", False, True),
            ("fluct", "mean P_std/P_avg grows", True, True),
            ("jitter", "mean rms step-to-step change of P_inj grows (information)", True, False),
            ("u_max", "mean u_max grows", True, True),
            ("boundary", "patterns more irregular: mean boundary fraction grows", True, True)):
        means = [st[lam][q][0] for lam in lams]
        show = _um if q == "u_max" else fmt
        ok = is_monotone(means, inc)
        chk.add(f"5 disorder: {q}", f"{what} with lam", _list(lams, means, show)
                + ("" if judged else f" ({'monotone' if ok else 'not monotone'})"),
                ok if judged else None)
    chk.add("5 disorder: pressure", "publication: higher mean P_inj with lam (model: depends "
            "on the regime; reported)", ", ".join(f"{lam:g}: {fmt(st[lam]['P_avg'][0])} Pa"
                                                  for lam in lams), None)
    chk.text.append(f"Item 5, disorder (fill_batch = {sz['lam_fb']}; mean ± std over "
                    "realizations):\n\n" + md_table(
                        ["lam", "n", "S_p", "P_avg (Pa)", "P_std/P_avg", "rms dP/P",
                         "u_max (µm)", "boundary fraction"], rows))
    curves = [dict(x=lams, y=[st[lam][q][0] for lam in lams],
                   yerr=[st[lam][q][1] for lam in lams], style="o-", label=lab)
              for q, lab in (("S_p", "S_p"), ("fluct", "P_std / P_avg"),
                             ("boundary", "boundary fraction"))]
    p = F.xy_plot(curves, os.path.join(figdir, "pub_disorder.png"), "disorder lam",
                  "mean ± std", f"Item 5: disorder ensemble ({sz['lam_realizations']} "
                  f"realizations, fill_batch = {sz['lam_fb']})")
    chk.figures.append((p, "Item 5: saturation, fluctuation and front roughness against lam"))
    chk.numbers["disorder"] = {f"{lam:g}": {q: dict(mean=v[0], std=v[1], n=v[2])
                                            for q, v in st[lam].items()} for lam in lams}


def forces(chk, runs, sz, figdir):
    """Item 6: deformation against Fs/Fsk (every coupled run except the ensemble)."""
    pts = [(k, r["p"]["Fs_Fsk"], r["p"]["u_max"], r["p"]["Fc_Fsk"], r["cfg"].get("E_star"))
           for k, r in sorted(runs.items())
           if r["cfg"].get("mechanics", True) and not k.startswith("lam")]
    below = [x for x in pts if x[1] < FS_NONE]
    chk.add("6 forces: no deformation", f"u_max < 1 µm in runs with Fs/Fsk < {FS_NONE:g}",
            "; ".join(f"{k}: Fs/Fsk {fmt(f)}, u_max {_um(u)}" for k, f, u, _, _ in below)
            or "no such run", bool(below) and max(x[2] for x in below) < U_NONE)
    drag = [x for x in pts if x[1] > FS_DRAG]
    rho = spearman([x[1] for x in drag], [x[2] for x in drag]) if len(drag) > 2 else np.nan
    chk.add("6 forces: drag-driven", f"where Fs/Fsk > {FS_DRAG:g}, u_max grows with Fs/Fsk "
            "(Spearman >= 0.8; judged with 3 runs or more)", f"rho = {fmt(rho)} over "
            f"{len(drag)} runs: " + ", ".join(f"{k} {_um(u)}" for k, _, u, _, _ in drag),
            (rho >= 0.8) if len(drag) > 2 else None)
    chk.add("6 forces: capillary", "Fc/Fsk of the runs (< 0.1: capillary forces matter little)",
            ", ".join(sorted({fmt(x[3]) for x in pts})), None)
    fig, ax = F.plt().subplots(figsize=(F.WIDTH_IN, 3.6))
    for k, f, u, _, _ in pts:
        ax.scatter([max(f, 1e-9)], [max(u * 1e6, 1e-3)], s=18, c="#2166ac")
        ax.annotate(k.replace("-past", ""), (max(f, 1e-9), max(u * 1e6, 1e-3)), fontsize=6)
    for x in (FS_NONE, FS_DRAG):
        ax.axvline(x, color="#555555", ls="--", lw=0.8)
    ax.set(xscale="log", yscale="log", xlabel="Fs / Fsk (to percolation; 0 drawn at 1e-9)",
           ylabel="u_max (µm)")
    ax.set_title("Item 6: deformation against the seepage force ratio", fontsize=8)
    fig.tight_layout()
    chk.figures.append((F.save(fig, os.path.join(figdir, "pub_forces.png")),
                        "Item 6: u_max against Fs/Fsk (dashed: 1e-5 and 1e-4)"))
