"""Disorder statistics of a study beyond scalar means (``aggregate``'s second half): ensemble
curves per grid point, pooled burst-size distributions with power-law fits, and finite-size
scaling of the cluster at percolation.

The per-run numbers come from each run file (``DIR/<file>`` of ``index.csv``): its
``/timeseries`` (the curves; the bursts through :func:`~pnm_petsc.post.cluster.bursts`
with the run's own ``haines_drop``) and its ``/summary`` (``M_p``, ``S_p``, ``D_mass``).

Published values compared against (docs/studies.md "Disorder statistics"):

- 2D invasion percolation with trapping, mass-radius dimension of the cluster: about 1.82
  (Wilkinson and Willemsen 1983, J. Phys. A 16, 3365); without trapping, the percolation
  cluster's 91/48 = 1.896;
- burst sizes of 2D invasion percolation, ``N(s) ~ s^-tau`` with ``tau = 1 + D_e/D -
  1/(nu D) = 1.527`` (``D = 91/48``, hull ``D_e = 7/4``, ``nu = 4/3``: Roux and Guyon
  1989, J. Phys. A 22, 3693; Martys, Robbins and Cieplak 1991, Phys. Rev. B 44, 12294;
  measured 1.5 +- 0.1 in slow drainage by Maloy et al. 1992, Phys. Rev. Lett. 68, 2161).

Pure numpy (h5py through :class:`~pnm_petsc.post.reader.RunFile`, matplotlib for the
figures), no PETSc.
"""

import math
import os

import numpy as np
from scipy import special

from .cluster import bursts
from .ensemble import CURVES
from .powerlaw import fit_power_law, log_binned

__all__ = ["D_IP_TRAPPING", "D_PERCOLATION", "TAU_IP", "disorder_outputs", "group_runs", "read_run",
           "burst_table", "bursts_figure", "size_scaling", "scaling_figure"]

#: Mass dimension of 2D invasion percolation with trapping (Wilkinson and Willemsen 1983).
D_IP_TRAPPING = 1.82
#: Mass dimension of the 2D percolation cluster (no trapping): 91/48.
D_PERCOLATION = 91.0 / 48.0
#: Burst-size exponent of 2D invasion percolation (Roux and Guyon 1989; Maloy et al. 1992).
TAU_IP = 1.0 + (7.0 / 4.0) / D_PERCOLATION - 1.0 / ((4.0 / 3.0) * D_PERCOLATION)


def read_run(path):
    """What the disorder statistics need of one run file: the curves' series, the bursts'
    pore counts and ``Nx``; ``None`` if the file is missing or unreadable."""
    from .reader import RunFile, RunFileError

    try:
        with RunFile(path) as run:
            ts = run.timeseries
            series = {k: np.asarray(ts[k], dtype=float) for k in ("PV", *CURVES, "n_invaded")
                      if k in ts}
            drop = float(run.config.get("haines_drop", 0.05))
            summary = dict(run.summary)
    except (RunFileError, OSError, KeyError, ValueError):
        return None
    if "P_inj" in series and "n_invaded" in series:
        b = bursts(series["P_inj"], series["n_invaded"], drop)
        series["bursts"] = b["pores"][b["closed"]]  # an open burst's size is cut by the end
    else:
        series["bursts"] = np.zeros(0, dtype=np.int64)
    series["summary"] = summary
    return series


def group_runs(directory, rows, keys):
    """``[(label, group values, [run data])]``: the complete runs of ``rows`` grouped by
    ``keys`` (as ``aggregate`` groups them), each read with :func:`read_run`; unreadable
    files are left out."""
    from .aggregate import _key_value, _sort_key

    groups = {}
    for row in rows:
        if str(row.get("status", "")).strip() != "complete" or not row.get("file"):
            continue
        label = tuple(_key_value(row.get(k)) for k in keys)
        data = read_run(os.path.join(directory, row["file"]))
        if data is not None:
            groups.setdefault(label, []).append(data)
    out = []
    for label in sorted(groups, key=_sort_key):
        text = ", ".join(f"{k} = {v:g}" if isinstance(v, float) else f"{k} = {v}"
                         for k, v in zip(keys, label, strict=True))
        out.append((text, dict(zip(keys, label, strict=True)), groups[label]))
    return out


def burst_table(grouped):
    """Per group: the bursts of all its realizations pooled, and their power-law fit
    (:func:`~pnm_petsc.post.powerlaw.fit_power_law`). Rows ``dict(group, runs, bursts,
    alpha, sigma, xmin, n_tail, x_c, alpha_c, xmin_c, x_max, sizes)``."""
    rows = []
    for label, _, runs in grouped:
        sizes = np.concatenate([r["bursts"] for r in runs]) if runs else np.zeros(0)
        fit = fit_power_law(sizes)
        rows.append(dict(group=label, runs=len(runs), bursts=int(np.count_nonzero(sizes >= 1)),
                         **{k: fit[k] for k in ("alpha", "sigma", "xmin", "n_tail", "x_c",
                                                "alpha_c", "xmin_c", "x_max")}, sizes=sizes))
    return rows


def bursts_figure(table, title="", path=None, dpi=150):
    """Log-binned burst-size densities per group with their fitted power laws."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6.4, 4.8), layout="constrained")
    ax = fig.add_subplot()
    for c, row in enumerate(table):
        x, dens, _ = log_binned(row["sizes"])
        if not x.size:
            continue
        ax.loglog(x, dens, "o", ms=4, color=f"C{c}",
                  label=f"{row['group']}: {row['bursts']} bursts")
        if math.isfinite(row["alpha"]):
            xm = row["xmin"]
            k = np.geomspace(xm, max(row["x_max"], xm + 1), 50)
            tail = np.count_nonzero(row["sizes"] >= xm) / max(row["bursts"], 1)
            ax.loglog(k, tail * k ** -row["alpha"] / special.zeta(row["alpha"], xm), "-",
                      color=f"C{c}", lw=1,
                      label=f"alpha = {row['alpha']:.3f} ± {row['sigma']:.3f}, "
                            f"x_min = {xm:g}")
    ax.set_xlabel("burst size s (pores invaded per Haines jump)")
    ax.set_ylabel("probability density")
    ax.grid(True, alpha=0.3, which="both")
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=7)
    ax.set_title(f"{title}\nbursts pooled over each grid point's realizations; "
                 f"2D IP: tau = {TAU_IP:.3f}", fontsize=10)
    if path:
        fig.savefig(path, dpi=dpi)
    return fig


def size_scaling(grouped, key="Nx"):
    """Finite-size scaling over the groups of ``key`` (the network size ``L``).

    Returns
    -------
    dict
        ``L``, ``n`` (realizations), ``M_mean``, ``M_sem`` (cluster mass at percolation,
        ``M_p``), ``S_mean``, ``S_sem`` (``S_p``), ``D_mass_mean`` (the runs' own mass-radius
        dimension), and the dimension from the slope of ``ln M_p`` against ``ln L`` over all
        realizations (least squares) ``D_L`` with its standard error ``D_L_err``.
    """
    L, n, M_mean, M_sem, S_mean, S_sem, D_mean = [], [], [], [], [], [], []
    xs, ys = [], []
    for _, values, runs in grouped:
        size = values[key]
        M = np.array([float(r["summary"].get("M_p", np.nan)) for r in runs])
        S = np.array([float(r["summary"].get("S_p", np.nan)) for r in runs])
        D = np.array([float(r["summary"].get("D_mass", np.nan)) for r in runs])
        ok = np.isfinite(M) & (M > 0)
        if not ok.any():
            continue
        L.append(float(size))
        n.append(int(ok.sum()))
        M_mean.append(float(M[ok].mean()))
        M_sem.append(float(M[ok].std(ddof=1) / math.sqrt(ok.sum())) if ok.sum() > 1
                     else math.nan)
        s = S[np.isfinite(S)]
        S_mean.append(float(s.mean()) if s.size else math.nan)
        S_sem.append(float(s.std(ddof=1) / math.sqrt(s.size)) if s.size > 1 else math.nan)
        d = D[np.isfinite(D)]
        D_mean.append(float(d.mean()) if d.size else math.nan)
        xs += [math.log(size)] * int(ok.sum())
        ys += list(np.log(M[ok]))
    D_L = D_err = math.nan
    if len(set(xs)) >= 2:
        x, y = np.asarray(xs), np.asarray(ys)
        A = np.stack([x, np.ones_like(x)], axis=1)
        coef, res, *_ = np.linalg.lstsq(A, y, rcond=None)
        D_L = float(coef[0])
        dof = x.size - 2
        if dof > 0:
            sigma2 = float(np.sum((y - A @ coef) ** 2) / dof)
            D_err = math.sqrt(sigma2 / float(np.sum((x - x.mean()) ** 2)))
    return dict(L=L, n=n, M_mean=M_mean, M_sem=M_sem, S_mean=S_mean, S_sem=S_sem,
                D_mass_mean=D_mean, D_L=D_L, D_L_err=D_err)


def scaling_figure(sc, title="", path=None, dpi=150):
    """``M_p(L)`` (log-log, with the fitted slope and the IP reference) and ``S_p(L)``."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10.0, 4.2), layout="constrained")
    a, b = fig.subplots(1, 2)
    L = np.asarray(sc["L"])
    a.errorbar(L, sc["M_mean"], yerr=np.nan_to_num(sc["M_sem"]), fmt="o", capsize=3,
               label="mean ± standard error")
    if L.size >= 2 and math.isfinite(sc["D_L"]):
        g = np.exp(np.mean(np.log(sc["M_mean"])) - sc["D_L"] * np.mean(np.log(L)))
        a.plot(L, g * L ** sc["D_L"], "-", label=f"slope D = {sc['D_L']:.3f} ± "
                                                  f"{sc['D_L_err']:.3f}")
        g0 = np.exp(np.mean(np.log(sc["M_mean"])) - D_IP_TRAPPING * np.mean(np.log(L)))
        a.plot(L, g0 * L ** D_IP_TRAPPING, ":", color="k",
               label=f"2D IP with trapping, D = {D_IP_TRAPPING}")
    a.set_xscale("log")
    a.set_yscale("log")
    a.set_xlabel("L (pores a side)")
    a.set_ylabel("M_p (pores invaded at percolation)")
    a.grid(True, alpha=0.3, which="both")
    a.legend(fontsize=8)
    b.errorbar(L, sc["S_mean"], yerr=np.nan_to_num(sc["S_sem"]), fmt="o-", capsize=3)
    b.set_xscale("log")
    b.set_xlabel("L (pores a side)")
    b.set_ylabel("S_p (saturation at percolation)")
    b.grid(True, alpha=0.3, which="both")
    fig.suptitle(f"{title}: finite-size scaling", fontsize=11)
    if path:
        fig.savefig(path, dpi=dpi)
    return fig


def _cell(v, digits=4):
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    return f"{v:.{digits}g}" if isinstance(v, float) and math.isfinite(v) else "-"


def _safe(label):
    return "".join(c if c.isalnum() or c in "-_.=" else "_" for c in label.replace(" ", ""))


def disorder_outputs(directory, rows, keys, outdir, title, plots=True, dpi=150):
    """Write the disorder statistics of a study's complete runs to ``outdir``.

    - ``ensemble.csv``, and with ``plots`` ``ensemble-<group>.png`` (each group's mean
      curves and bands) and ``ensemble.png`` (the groups compared);
    - ``bursts.csv`` (the power-law fit of each group's pooled bursts) and ``bursts.png``;
    - when the study is grouped by ``Nx`` alone: ``scaling.csv`` and ``scaling.png``
      (:func:`size_scaling`).

    Returns
    -------
    (list of str, str)
        The files written and the Markdown tables (bursts, scaling) to print.
    """
    import csv

    from .ensemble import compare_figure, curves_csv, curves_figure, ensemble

    grouped = group_runs(directory, rows, keys)
    if not grouped:
        return [], "\n\n(no readable run files: no ensemble curves, bursts or scaling)"
    files = []
    ens = [(label, ensemble(runs)) for label, _, runs in grouped]
    p = os.path.join(outdir, "ensemble.csv")
    curves_csv(ens, p)
    files.append(p)
    if plots:
        for label, e in ens:
            p = os.path.join(outdir, f"ensemble-{_safe(label)}.png")
            curves_figure(e, f"{title}: {label}", p, dpi)
            files.append(p)
        p = os.path.join(outdir, "ensemble.png")
        compare_figure(ens, title, p, dpi)
        files.append(p)
    table = burst_table(grouped)
    cols = ("group", "runs", "bursts", "alpha", "sigma", "xmin", "n_tail", "x_c", "alpha_c",
            "xmin_c", "x_max")
    p = os.path.join(outdir, "bursts.csv")
    with open(p, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(cols)
        for r in table:
            w.writerow([r[c] if isinstance(r[c], (str, int)) else repr(float(r[c]))
                        for c in cols])
    files.append(p)
    if plots:
        p = os.path.join(outdir, "bursts.png")
        bursts_figure(table, title, p, dpi)
        files.append(p)
    text = ["", "", f"Burst sizes (pores per Haines jump), pooled per group; discrete "
            f"power-law fit (Clauset et al. 2009); 2D invasion percolation: tau = "
            f"{TAU_IP:.3f}", "",
            "| group | runs | bursts | alpha ± sigma | x_min | tail | with a cut-off: x_c, alpha, "
            "x_min |", "|---|---|---|---|---|---|---|"]
    for r in table:
        text.append(f"| {r['group']} | {r['runs']} | {r['bursts']} | {_cell(r['alpha'])} ± "
                    f"{_cell(r['sigma'], 2)} | {_cell(r['xmin'])} | {r['n_tail']} | "
                    f"{_cell(r['x_c'])}, {_cell(r['alpha_c'])}, {_cell(r['xmin_c'])} |")
    if list(keys) == ["Nx"]:
        sc = size_scaling(grouped)
        p = os.path.join(outdir, "scaling.csv")
        with open(p, "w", newline="", encoding="utf-8") as fh:
            w = csv.writer(fh)
            w.writerow(["L", "n", "M_mean", "M_sem", "S_mean", "S_sem", "D_mass_mean"])
            for i in range(len(sc["L"])):
                w.writerow([repr(sc[c][i]) for c in ("L", "n", "M_mean", "M_sem", "S_mean",
                                                      "S_sem", "D_mass_mean")])
        files.append(p)
        if plots:
            p = os.path.join(outdir, "scaling.png")
            scaling_figure(sc, title, p, dpi)
            files.append(p)
        text += ["", f"Finite-size scaling: M_p ~ L^D with D = {_cell(sc['D_L'])} ± "
                 f"{_cell(sc['D_L_err'], 2)} (2D IP with trapping: {D_IP_TRAPPING}; "
                 f"percolation: {D_PERCOLATION:.3f})", "",
                 "| L | runs | M_p | S_p | D_mass (per run) |", "|---|---|---|---|---|"]
        for i, L in enumerate(sc["L"]):
            text.append(f"| {L:g} | {sc['n'][i]} | {_cell(sc['M_mean'][i])} ± "
                        f"{_cell(sc['M_sem'][i], 2)} | {_cell(sc['S_mean'][i])} ± "
                        f"{_cell(sc['S_sem'][i], 2)} | {_cell(sc['D_mass_mean'][i])} |")
    return files, "\n".join(text)
