"""Regime diagrams of a set of runs: log Ca - log M with published flow-regime domains, and
the force-ratio diagram of MODEL.md section 11 item 6.

The regime domains below are APPROXIMATE: simplified polygons in (log10 M, log10 Ca) after
the published diagrams (docs/figures.md, "Regime boundaries"). Correct them here if you
digitize the original figures.
"""

import math

import numpy as np

from .patterns import PATTERNS, classify_pattern, pattern_indicators
from .plotting_io import (
    fmt_num,
    length_unit,
    run_name,
    stat,
)
from .plotting_maps import use_agg

#: Lenormand, Touboul & Zarcone (1988), J. Fluid Mech. 189:165, Fig. 15 (drainage in
#: micromodels): domains of the three basic displacement regimes, (log10 M, log10 Ca).
LENORMAND_1988 = {
    "capillary fingering": [(-5.0, -10.0), (5.0, -10.0), (5.0, -6.0), (0.0, -6.0),
                            (-5.0, -7.5)],
    "viscous fingering": [(-5.0, -5.5), (-1.5, -3.5), (-1.5, 0.0), (-5.0, 0.0)],
    "stable displacement": [(0.3, -4.5), (5.0, -4.5), (5.0, 0.0), (0.3, 0.0)],
}
#: Zhang, Oostrom, Wietsma, Grate & Warner (2011), Energy & Fuels 25:3493 (micromodel phase
#: diagram, log10 M from about -2 to 2, log10 Ca from about -7 to -1).
ZHANG_2011 = {
    "capillary fingering": [(-2.0, -7.0), (2.0, -7.0), (2.0, -5.2), (-2.0, -5.2)],
    "viscous fingering": [(-2.0, -3.5), (-0.5, -3.0), (-0.5, -1.0), (-2.0, -1.0)],
    "stable displacement": [(0.5, -4.3), (2.0, -4.6), (2.0, -1.0), (0.5, -1.0)],
}
#: Where the domain names are written, (log10 M, log10 Ca, vertical alignment).
LABELS = {
    "Lenormand": {"capillary fingering": (0.0, -8.0, "center"),
                  "viscous fingering": (-3.4, -1.2, "center"),
                  "stable displacement": (3.2, -3.6, "center")},
    "Zhang": {"capillary fingering": (0.0, -7.2, "top"),
              "viscous fingering": (-1.25, -0.9, "bottom"),
              "stable displacement": (1.25, -0.9, "bottom")},
}
REGIME_COLOURS = {"capillary fingering": "#fdae61", "viscous fingering": "#abd9e9",
                  "stable displacement": "#a6d96a"}
#: Marker and colour of each pattern class (classify_pattern).
MARKERS = {"compact": "o", "viscous fingering": "^", "capillary fingering": "s"}
CLASS_COLOURS = {"compact": "#1a9641", "viscous fingering": "#2c7bb6",
                 "capillary fingering": "#d7191c"}
#: MODEL.md section 11 item 6.
FS_THRESHOLDS = (1e-5, 1e-4)
FC_THRESHOLD = 0.1
LOG_M_RANGE = (-5.0, 5.0)
LOG_CA_RANGE = (-10.0, 0.0)


def run_points(runs):
    """Per run: dict of ``Ca, Mo, Fs_Fsk, Fc_Fsk, u_max, pattern`` (summary values)."""
    out = []
    for run in runs:
        ind = pattern_indicators(run)
        out.append(dict(path=run.path, name=run_name(run), Ca=stat(run, "Ca"),
                        Mo=stat(run, "Mo"), Fs_Fsk=stat(run, "Fs_Fsk"),
                        Fc_Fsk=stat(run, "Fc_Fsk"), u_max=stat(run, "u_max", 0.0),
                        pattern=classify_pattern(ind),
                        active_fraction=ind["active_fraction"], S_p=ind["S_p"]))
    return out


def _log_clipped(v, lo, hi):
    """``(log10 v clipped to [lo, hi], clipped?)`` (0 and inf go to the edges)."""
    if not v > 0:
        return lo, True
    if not math.isfinite(v):
        return hi, True
    lv = math.log10(v)
    return min(max(lv, lo), hi), not lo <= lv <= hi


def _sizes(u, u_ref):
    u = np.asarray(u, dtype=float)
    return 25.0 + 275.0 * np.sqrt(np.clip(u / u_ref, 0.0, 1.0)) if u_ref > 0 \
        else np.full(u.shape, 60.0)


def _size_legend(ax, u_ref, loc):
    if not u_ref > 0:
        return None
    us, uu = length_unit(u_ref)
    h = [ax.scatter([], [], s=float(_sizes([f * u_ref], u_ref)[0]), marker="o", fc="none",
                    ec="k", label=f"{fmt_num(f * u_ref * us)} {uu}") for f in (0.1, 0.5, 1.0)]
    return ax.legend(handles=h, title="u_max", loc=loc, fontsize=7, title_fontsize=8,
                     framealpha=0.9, labelspacing=1.2, borderpad=0.8)


def _class_scatter(ax, pts, xs, ys, sizes, colours=None):
    """One scatter per pattern class (marker shape); returns the collections."""
    cols = []
    for cls in PATTERNS:
        idx = [n for n, p in enumerate(pts) if p["pattern"] == cls]
        if not idx:
            continue
        kw = dict(marker=MARKERS[cls], s=sizes[idx], ec="k", lw=0.7, zorder=5,
                  label=cls, clip_on=False)
        kw["c"] = CLASS_COLOURS[cls] if colours is None else np.asarray(colours)[idx]
        sc = ax.scatter(np.asarray(xs)[idx], np.asarray(ys)[idx], **kw)
        sc.set_gid("runs")
        cols.append(sc)
    return cols


def ca_mo_figure(runs, path=None, dpi=130):
    """log Ca - log M diagram, one panel with the Lenormand et al. (1988) domains and one
    with those of Zhang et al. (2011); one marker per run (shape: pattern class, size:
    u_max).

    Returns
    -------
    matplotlib.figure.Figure
    """
    plt = use_agg()
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch, Polygon

    pts = run_points(runs)
    xs, ys, clipped = [], [], False
    for p in pts:
        x, cx = _log_clipped(p["Mo"], *LOG_M_RANGE)
        y, cy = _log_clipped(p["Ca"], *LOG_CA_RANGE)
        xs.append(x)
        ys.append(y)
        clipped |= cx or cy
    u_ref = max((p["u_max"] for p in pts), default=0.0)
    sizes = _sizes([p["u_max"] for p in pts], u_ref)
    fig, axes = plt.subplots(1, 2, figsize=(11.5, 5.4), sharey=True)
    sources = (("Lenormand, Touboul & Zarcone (1988)", LENORMAND_1988, LABELS["Lenormand"]),
               ("Zhang et al. (2011), micromodel", ZHANG_2011, LABELS["Zhang"]))
    for ax, (title, domains, labels) in zip(axes, sources, strict=True):
        for regime, poly in domains.items():
            ax.add_patch(Polygon(poly, closed=True, fc=REGIME_COLOURS[regime], ec="#555555",
                                 lw=0.8, ls="--", alpha=0.55, zorder=1))
            x, y, va = labels[regime]
            ax.text(x, y, regime.replace(" ", "\n"), ha="center", va=va, fontsize=7,
                    color="#333333", zorder=2, style="italic")
        _class_scatter(ax, pts, xs, ys, sizes)
        ax.set_xlim(*LOG_M_RANGE)
        ax.set_ylim(*LOG_CA_RANGE)
        ax.set_xlabel("log₁₀ M   (M = μ_in / μ_def)")
        ax.set_title(f"domains after {title}\n(approximate boundaries)", fontsize=9)
        ax.grid(alpha=0.25, zorder=0)
    axes[0].set_ylabel("log₁₀ Ca   (Ca = μ_in V / σ)")
    handles = [Line2D([], [], marker=MARKERS[c], color="none", mfc=CLASS_COLOURS[c], mec="k",
                      ms=8, label=c) for c in PATTERNS]
    handles += [Patch(fc=REGIME_COLOURS[r], alpha=0.55, ec="#555555", ls="--",
                      label=f"domain: {r}") for r in REGIME_COLOURS]
    axes[1].legend(handles=handles, loc="lower right", fontsize=7, title="run pattern (marker)",
                   title_fontsize=8, framealpha=0.9)
    _size_legend(axes[0], u_ref, "lower left")
    note = f"{len(runs)} run(s); marker size: u_max"
    if clipped:
        note += "; runs with M or Ca = 0 (or Ca = inf) are drawn on the axis edge"
    fig.suptitle(f"Flow regimes: log Ca - log M ({note})", fontsize=10)
    fig.tight_layout()
    if path:
        fig.savefig(path, dpi=dpi)
    return fig


def force_figure(runs, path=None, dpi=130):
    """Force-ratio diagram ``Fs/Fsk`` against ``Fc/Fsk`` (log-log), colour ``u_max``,
    marker shape the pattern class, with the MODEL.md section 11 item 6 thresholds.

    Returns
    -------
    matplotlib.figure.Figure
    """
    plt = use_agg()
    from matplotlib.colors import LogNorm, Normalize
    from matplotlib.lines import Line2D

    pts = run_points(runs)
    fc = np.array([p["Fc_Fsk"] for p in pts])
    fs = np.array([p["Fs_Fsk"] for p in pts])

    def decade_range(v, must):
        good = v[(v > 0) & np.isfinite(v)]
        lo = min([*good, *must]) if good.size else min(must)
        hi = max([*good, *must]) if good.size else max(must)
        return 10.0 ** math.floor(math.log10(lo) - 0.5), 10.0 ** math.ceil(math.log10(hi) + 0.5)

    xlo, xhi = decade_range(fc, [FC_THRESHOLD / 10, FC_THRESHOLD * 10])
    ylo, yhi = decade_range(fs, [FS_THRESHOLDS[0] / 10, FS_THRESHOLDS[1] * 10])
    clipped = bool(np.any(~((fc > 0) & np.isfinite(fc))) or np.any(~((fs > 0) & np.isfinite(fs))))
    xs = np.where(fc > 0, np.where(np.isfinite(fc), fc, xhi), xlo)
    ys = np.where(fs > 0, np.where(np.isfinite(fs), fs, yhi), ylo)
    u = np.array([p["u_max"] for p in pts])
    us, uu = length_unit(u.max() if u.size and u.max() > 0 else 1e-6)
    upos = u[u > 0] * us
    if upos.size and upos.max() / upos.min() > 20:
        norm = LogNorm(vmin=upos.min(), vmax=upos.max())
    else:
        norm = Normalize(vmin=0, vmax=upos.max() if upos.size else 1.0)
    cmap = plt.get_cmap("plasma")
    rgba = cmap(norm(np.where(u > 0, u * us, upos.min() if upos.size else 0.0)))
    rgba[u <= 0] = (1.0, 1.0, 1.0, 1.0)  # no displacement (mechanics off): white
    fig, ax = plt.subplots(figsize=(7.6, 5.8))
    _class_scatter(ax, pts, xs, ys, np.full(len(pts), 90.0), rgba)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlim(xlo, xhi)
    ax.set_ylim(ylo, yhi)
    for y, text in zip(FS_THRESHOLDS, ("Fs/Fsk = 1e-5: no deformation below",
                                       "Fs/Fsk = 1e-4: drag-driven deformation above"),
                       strict=True):
        ax.axhline(y, color="#444444", ls="--", lw=1.0, zorder=2)
        ax.text(xhi / 1.4, y * 1.2, text, fontsize=7.5, color="#333333", ha="right",
                va="bottom")
    ax.axvline(FC_THRESHOLD, color="#444444", ls="--", lw=1.0, zorder=2)
    ax.text(FC_THRESHOLD / 1.15, math.sqrt(ylo * FS_THRESHOLDS[0]),
            "Fc/Fsk = 0.1: capillary forces\nmatter little to the left", fontsize=7.5,
            color="#333333", ha="right", va="center", rotation=90)
    from matplotlib.cm import ScalarMappable
    from matplotlib.ticker import LogLocator, ScalarFormatter

    sm = ScalarMappable(norm=norm, cmap=cmap)
    cb = fig.colorbar(sm, ax=ax)
    if isinstance(norm, LogNorm):
        cb.locator = LogLocator(subs=(1.0, 2.0, 5.0))
        cb.formatter = ScalarFormatter()
        cb.update_ticks()
    cb.set_label(f"max node displacement u_max ({uu}); white: none")
    ax.set_xlabel("capillary / skeletal force  Fc / Fsk")
    ax.set_ylabel("seepage / skeletal force  Fs / Fsk")
    handles = [Line2D([], [], marker=MARKERS[c], color="none", mfc="#bbbbbb", mec="k", ms=8,
                      label=c) for c in PATTERNS]
    ax.legend(handles=handles, loc="lower right", fontsize=7.5, title="pattern",
              title_fontsize=8, framealpha=0.9)
    note = "; zero ratios drawn on the axis edge" if clipped else ""
    ax.set_title(f"Force ratios (MODEL.md §11.6 thresholds dashed), {len(runs)} run(s){note}",
                 fontsize=9)
    ax.grid(alpha=0.25, which="major")
    fig.tight_layout()
    if path:
        fig.savefig(path, dpi=dpi)
    return fig
