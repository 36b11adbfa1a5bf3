"""Injection-pressure curves of one run, and the comparison of several runs."""

import csv
import math

import numpy as np

from .patterns import classify_pattern, pattern_indicators
from .plotting_io import (
    fmt_num,
    haines,
    percolated,
    pressure_unit,
    run_name,
    series,
    shown,
    stat,
)
from .plotting_maps import use_agg

HAINES_COLOUR = "#d7191c"
PERC_COLOUR = "#333333"

#: Configuration keys that follow from others (ignored when looking for the differing key,
#: unless nothing else differs).
DERIVED_KEYS = ("Vp", "dt_max", "k_stab", "fill_tol", "name")
#: Units of the configuration keys, for labels.
KEY_UNITS = {"E_star": "Pa", "E": "Pa", "mu_in": "Pa s", "mu_def": "Pa s", "q": "m³/s",
             "sigma": "N/m", "a": "m", "D": "m", "rbar": "m", "h0": "m", "theta": "rad",
             "dt_max": "s"}

#: Columns of the comparison table: (header, summary key or callable).
TABLE = (("S_p", "S_p"), ("PV_p", "PV_p"), ("P_p (Pa)", "P_p"), ("T_p (s)", "T_p"),
         ("P_avg (Pa)", "P_avg"), ("P_std (Pa)", "P_std"), ("Haines", "n_haines"),
         ("u_max (m)", "u_max"), ("open max", "n_open_max"), ("Ca", "Ca"), ("Mo", "Mo"),
         ("Fs/Fsk", "Fs_Fsk"), ("Fc/Fsk", "Fc_Fsk"), ("status", "status"))



def _pressure_axes(ax, pu, legend_loc):
    """Axes of a P_inj-against-PV plot (pressure unit ``pu``), from zero, with a legend."""
    ax.set_xlabel("injected pore volumes PV")
    ax.set_ylabel(f"injection pressure P_inj ({pu})")
    ax.set_xlim(left=0)
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc=legend_loc)

def pressure_curves(run, path=None, dpi=130):
    """``P_inj`` against injected PV (percolation and Haines jumps marked), and
    ``P/P_p`` against ``t/T_p`` if the run percolated.

    Returns
    -------
    matplotlib.figure.Figure
    """
    plt = use_agg()
    P, PV, t = series(run, "P_inj"), series(run, "PV"), series(run, "t")
    perc = percolated(run)
    ps, pu = pressure_unit(np.nanmax(np.abs(P)) if P.size else 1.0)
    fig, axes = plt.subplots(1, 2 if perc else 1, figsize=(11.0 if perc else 6.4, 4.4),
                             squeeze=False)
    ax = axes[0, 0]
    ax.plot(PV, P * ps, color="#2171b5", lw=1.0, label="injection pressure")
    steps, P_before, P_after, drop = haines(run)
    ok = (steps >= 0) & (steps < len(PV))
    if np.any(ok):
        ax.vlines(PV[steps[ok]], P_after[ok] * ps, P_before[ok] * ps, color=HAINES_COLOUR,
                  lw=1.0, zorder=3)
        ax.plot(PV[steps[ok]], P_after[ok] * ps, "v", color=HAINES_COLOUR, ms=5, zorder=4,
                label=f"Haines jump (drop > {fmt_num(shown(run.config.get('haines_drop', 0.05)))}"
                      f", {int(np.count_nonzero(ok))})")
    else:
        ax.plot([], [], "v", color=HAINES_COLOUR, ms=5, label="Haines jumps: none "
                f"(drop > {fmt_num(shown(run.config.get('haines_drop', 0.05)))})")
    if perc:
        pv_p, p_p = stat(run, "PV_p"), stat(run, "P_p")
        ax.axvline(pv_p, color=PERC_COLOUR, ls="--", lw=0.9)
        ax.plot([pv_p], [p_p * ps], "*", color="#ff7f00", mec="k", ms=12, zorder=5,
                label=f"percolation (PV = {pv_p:.3f}, P = {fmt_num(p_p * ps)} {pu})")
    _pressure_axes(ax, pu, legend_loc="lower right")
    ax.set_title(f"{run_name(run)}: injection pressure"
                 + ("" if perc else " (no percolation in this run)"), fontsize=10)
    if perc:
        ax2 = axes[0, 1]
        T_p, P_p = stat(run, "T_p"), stat(run, "P_p")
        ax2.plot(t / T_p, P / P_p, color="#2171b5", lw=1.0)
        ax2.axvline(1.0, color=PERC_COLOUR, ls="--", lw=0.9, label="percolation")
        ax2.axhline(1.0, color="#888888", ls=":", lw=0.9)
        if np.any(ok):
            ax2.plot(t[steps[ok]] / T_p, P_after[ok] / P_p, "v", color=HAINES_COLOUR, ms=5,
                     label="Haines jump")
        ax2.set_xlabel("normalized time t / T_p")
        ax2.set_ylabel("normalized pressure P_inj / P_p")
        ax2.set_xlim(left=0)
        ax2.set_ylim(bottom=0)
        ax2.grid(alpha=0.3)
        ax2.legend(fontsize=8, loc="lower right")
        ax2.set_title(f"normalized: T_p = {fmt_num(T_p)} s, P_p = {fmt_num(P_p * ps)} {pu}",
                      fontsize=10)
    fig.tight_layout()
    if path:
        fig.savefig(path, dpi=dpi)
    return fig


# ------------------------------------------------------------------ comparison
def _same(a, b):
    if isinstance(a, (int, float, np.number)) and isinstance(b, (int, float, np.number)):
        a, b = float(a), float(b)
        return a == b or (math.isnan(a) and math.isnan(b)) or math.isclose(a, b, rel_tol=1e-12)
    return str(a) == str(b)


def differing_keys(configs):
    """Configuration keys whose values differ between the runs, in the order of the first
    configuration. Keys some runs lack (files of other versions) count only if no common key
    differs; derived keys (:data:`DERIVED_KEYS`) only if no other key differs."""
    common = [k for k in configs[0] if all(k in c for c in configs)]
    partial = sorted({k for c in configs for k in c} - set(common))
    diff = [k for k in common if any(not _same(c[k], configs[0][k]) for c in configs[1:])]
    primary = [k for k in diff if k not in DERIVED_KEYS]
    if "E_star" in primary and ("E" in primary or "nu" in primary):
        primary.remove("E_star")  # E* = E / (2 (1 - nu^2)) follows from E and nu
    return primary or diff or partial


def run_label(run, keys, fallback):
    """``"E_star = 5e+04 Pa"`` from the label keys; ``fallback`` if there are none."""
    if not keys:
        return fallback
    parts = []
    for k in keys:
        v = shown(run.config.get(k, "?"))
        u = KEY_UNITS.get(k, "")
        parts.append(f"{k} = {fmt_num(v) if not isinstance(v, str) else v}"
                     + (f" {u}" if u else ""))
    return ", ".join(parts)


def summary_rows(runs, labels, keys=()):
    """Rows of the comparison table: label, file, pattern, :data:`TABLE` columns, keys."""
    rows = []
    for run, lab in zip(runs, labels, strict=True):
        row = {"label": lab, "file": run.path, "pattern": classify_pattern(
            pattern_indicators(run))}
        for head, key in TABLE:
            row[head] = shown(run.summary.get(key, ""))
        for k in keys:
            row[k] = shown(run.config.get(k, ""))
        rows.append(row)
    return rows


def markdown_table(rows):
    heads = ["label", "pattern"] + [h for h, _ in TABLE]
    out = ["| " + " | ".join(heads) + " |", "|" + "---|" * len(heads)]
    for r in rows:
        out.append("| " + " | ".join(
            fmt_num(r[h]) if not isinstance(r[h], str) else r[h] for h in heads) + " |")
    return "\n".join(out)


def write_csv(rows, path, keys=()):
    """CSV of the rows (full precision); the label keys' raw values in the last columns."""
    heads = ["label", "file", "pattern"] + [h for h, _ in TABLE] + list(keys)
    with open(path, "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(heads)
        for r in rows:
            w.writerow([r[h] if isinstance(r[h], str) else repr(_plain(r[h])) for h in heads])


def _plain(v):
    if isinstance(v, np.generic):
        return v.item()
    return v


def compare_figure(runs, labels, title="", path=None, dpi=130):
    """Overlay the pressure curves of several runs: ``P_inj`` against PV and, for the
    runs that percolated, ``P/P_p`` against ``t/T_p``.

    Returns
    -------
    matplotlib.figure.Figure
    """
    plt = use_agg()
    Pmax = max(float(np.nanmax(np.abs(series(r, "P_inj")))) for r in runs)
    ps, pu = pressure_unit(Pmax)
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(11.0, 4.6))
    colours = plt.get_cmap("tab10" if len(runs) <= 10 else "viridis")
    for n, (run, lab) in enumerate(zip(runs, labels, strict=True)):
        c = colours(n % 10) if len(runs) <= 10 else colours(n / max(len(runs) - 1, 1))
        P, PV, t = series(run, "P_inj"), series(run, "PV"), series(run, "t")
        ax.plot(PV, P * ps, color=c, lw=1.0, label=lab)
        if percolated(run):
            ax.plot([stat(run, "PV_p")], [stat(run, "P_p") * ps], "*", color=c, mec="k", ms=10)
            ax2.plot(t / stat(run, "T_p"), P / stat(run, "P_p"), color=c, lw=1.0, label=lab)
    ax.plot([], [], "*", color="w", mec="k", ms=10, label="percolation")
    _pressure_axes(ax, pu, legend_loc="best")
    ax.set_title(title or "injection pressure", fontsize=10)
    ax2.axvline(1.0, color=PERC_COLOUR, ls="--", lw=0.9)
    ax2.axhline(1.0, color="#888888", ls=":", lw=0.9)
    ax2.set_xlabel("normalized time t / T_p")
    ax2.set_ylabel("normalized pressure P_inj / P_p")
    ax2.set_xlim(left=0)
    ax2.set_ylim(bottom=0)
    ax2.grid(alpha=0.3)
    if ax2.get_lines()[2:]:
        ax2.legend(fontsize=8, loc="best")
    else:
        ax2.text(0.5, 0.5, "no run percolated", transform=ax2.transAxes, ha="center")
    ax2.set_title("normalized by the percolation values", fontsize=10)
    fig.tight_layout()
    if path:
        fig.savefig(path, dpi=dpi)
    return fig
