"""Maps of a snapshot: the invasion pattern over the deformed lattice, the displacement
field, and the pattern movie (matplotlib, Agg backend).
"""

import math
import os
import shutil
import sys

import numpy as np

from ..model.physics import pore_volume
from .plotting_io import (
    PlotError,
    fields,
    fmt_num,
    label_of,
    length_unit,
    run_name,
    select_snapshot,
    snapshots,
    spacing,
)

#: Colours of the pattern map.
TRAPPED_COLOUR = "#9a9a9a"
OPEN_COLOUR = "#d7191c"
#: Pore saturation shades: white (defending fluid) to blue (invaded).
S_COLOURS = ("#ffffff", "#c6dbef", "#6baed6", "#2171b5", "#08306b")
#: Default magnification: the largest displacement shows as this fraction of a spacing.
MAGNIFY_TARGET = 0.3


def use_agg(force=False):
    """pyplot, on the headless Agg backend unless the caller has chosen a backend.

    The caller has chosen one when pyplot is imported already, ``MPLBACKEND`` is set, or
    this runs in a Jupyter kernel: a notebook's inline backend must stay (switching the
    backend would also close every open figure). Called inside functions only, so that
    importing the figure modules imports no matplotlib.

    Parameters
    ----------
    force : bool
        Select Agg whatever was chosen (the command-line tools, which only write files).
    """
    import matplotlib

    chosen = ("matplotlib.pyplot" in sys.modules or "MPLBACKEND" in os.environ
              or "ipykernel" in sys.modules)
    if force or not chosen:
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def saturation_cmap():
    from matplotlib.colors import LinearSegmentedColormap

    return LinearSegmentedColormap.from_list("pnm_saturation", S_COLOURS)


def default_magnify(u_max, spacing):
    """Nice factor (1, 2, 5 x 10^k, at least 1) so ``u_max`` shows as ~0.3 spacing: the
    nice value nearest (in log) to ``0.3 spacing / u_max``."""
    if not (u_max > 0 and math.isfinite(u_max)):
        return 1.0
    raw = MAGNIFY_TARGET * spacing / u_max
    e = math.floor(math.log10(raw))
    nice = [m * 10.0**k for k in (e, e + 1) for m in (1, 2, 5)]
    return max(1.0, min(nice, key=lambda c: abs(math.log(c / raw))))


def fmt_factor(f):
    return f"{f:.0f}" if f >= 1 and abs(f - round(f)) < 1e-9 else f"{f:.3g}"


def node_positions(u, spacing, magnify):
    """Deformed node positions ``(X, Y)``, each ``(Nx+1, Ny+1)``, in m."""
    nx, ny = u.shape[0], u.shape[1]
    i, j = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
    return spacing * i + magnify * u[..., 0], spacing * j + magnify * u[..., 1]


def pore_quads(X, Y):
    """``(Nx*Ny, 4, 2)`` corners of every pore, counter-clockwise, pore ``(i, j)`` at row
    ``i*Ny + j`` (corners: nodes (i,j), (i+1,j), (i+1,j+1), (i,j+1))."""
    corners = [(X[:-1, :-1], Y[:-1, :-1]), (X[1:, :-1], Y[1:, :-1]),
               (X[1:, 1:], Y[1:, 1:]), (X[:-1, 1:], Y[:-1, 1:])]
    return np.stack([np.stack([cx.ravel(), cy.ravel()], axis=-1) for cx, cy in corners], axis=1)


def open_segments(X, Y, open_x, open_y):
    """``(n, 2, 2)`` node-to-node segments of the open contacts (x-edges, then y-edges)."""
    ix, jx = np.nonzero(np.asarray(open_x) != 0)
    iy, jy = np.nonzero(np.asarray(open_y) != 0)
    sx = np.stack([np.stack([X[ix, jx], Y[ix, jx]], -1),
                   np.stack([X[ix + 1, jx], Y[ix + 1, jx]], -1)], axis=1)
    sy = np.stack([np.stack([X[iy, jy], Y[iy, jy]], -1),
                   np.stack([X[iy, jy + 1], Y[iy, jy + 1]], -1)], axis=1)
    return np.concatenate([sx.reshape(-1, 2, 2), sy.reshape(-1, 2, 2)])


def pore_colours(s, trapped):
    """RGBA face colour of every pore (rows as :func:`pore_quads`)."""
    rgba = saturation_cmap()(np.clip(np.asarray(s, dtype=float).ravel(), 0.0, 1.0))
    from matplotlib.colors import to_rgba

    rgba[np.asarray(trapped).ravel() != 0] = to_rgba(TRAPPED_COLOUR)
    return rgba


def _line_widths(n):
    """(lattice edge, open contact) line widths for an ``n``-pore-wide map."""
    return min(0.5, 10.0 / n), max(1.0, min(2.5, 60.0 / n))


def _title(run, snap, extra):
    """Title of a map of ``snap`` (a :class:`~pnm_petsc.post.reader.Snapshot`)."""
    Nx, Ny = run.Nx, run.Ny
    S = float(np.sum(snap["s"]) / (Nx * Ny))
    pv = float(snap.PV) if snap.PV is not None else float("nan")
    label = label_of(snap) if snap.label is not None else ""
    lam = fmt_num(run.config.get("lam", float("nan")))
    status = run.summary.get("status", "")
    note = f", {status}" if status not in ("complete", "") else ""
    return (f"{run_name(run)} ({Nx} × {Ny}{note}), λ = {lam}: "
            f"PV = {pv:.3f}, S = {S:.3f} [{label}]"
            + (f"\n{extra}" if extra else ""))


def _lattice_axes(ax, run, scale, unit):
    L = spacing(run)
    pad = 0.6 * L
    ax.set_xlim(-pad, run.Nx * L + pad)
    ax.set_ylim(-pad, run.Ny * L + pad)
    ax.set_aspect("equal")
    from matplotlib.ticker import FuncFormatter

    f = FuncFormatter(lambda v, _p: f"{v * scale:g}")
    ax.xaxis.set_major_formatter(f)
    ax.yaxis.set_major_formatter(f)
    ax.set_xlabel(f"x ({unit})")
    ax.set_ylabel(f"y ({unit})")


def _inlet_marker(ax, run, X, Y):
    cx, cy = run.Nx // 2, run.Ny // 2
    ax.plot([X[cx, cy]], [Y[cx, cy]], marker="+", color="k", ms=8, mew=1.2, ls="none",
            zorder=5)


class PatternArtists:
    """The artists of one pattern map, updatable for a movie."""

    def __init__(self, fig, ax, polys, lines, title):
        self.fig, self.ax, self.polys, self.lines, self.title = fig, ax, polys, lines, title


def pattern_map(run, snap, magnify=None, path=None, dpi=130, edges=True, _u_max=None):
    """Pore saturation over the deformed lattice, open contacts in red.

    Parameters
    ----------
    run : pnm_petsc.post.reader.RunFile
    snap : pnm_petsc.post.reader.Snapshot or str or int
        The snapshot, or a spec for :func:`~pnm_petsc.post.plotting_io.select_snapshot`
        (``"percolation"``, ``"end"``, an index, a group name).
    magnify : float, optional
        Displacement magnification; default: :func:`default_magnify` of this snapshot.
    path : str, optional
        PNG to write.
    edges : bool
        Draw the lattice (pore outlines).

    Returns
    -------
    matplotlib.figure.Figure
        ``fig.pnm`` holds the :class:`PatternArtists` and ``fig.pnm_magnify`` the factor.
    """
    plt = use_agg()
    from matplotlib.collections import LineCollection, PolyCollection
    from matplotlib.colorbar import ColorbarBase
    from matplotlib.colors import Normalize
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    snap = select_snapshot(run, snap)
    f = fields(snap)
    u = np.asarray(f["u"], dtype=float)
    umag = np.hypot(u[..., 0], u[..., 1])
    u_max = float(umag.max()) if _u_max is None else _u_max
    L = spacing(run)
    if magnify is None:
        magnify = default_magnify(u_max, L)
    X, Y = node_positions(u, L, magnify)
    scale, unit = length_unit(run.Nx * L)
    lw_edge, lw_open = _line_widths(max(run.Nx, run.Ny))

    fig = plt.figure(figsize=(7.4, 6.2))
    ax = fig.add_axes([0.09, 0.08, 0.68, 0.80])
    cax = fig.add_axes([0.80, 0.43, 0.03, 0.45])
    polys = PolyCollection(pore_quads(X, Y), facecolors=pore_colours(f["s"], f["trapped"]),
                           edgecolors="#b0b0b0" if edges else "face",
                           linewidths=lw_edge if edges else 0.3, zorder=1)
    polys.set_gid("pores")
    ax.add_collection(polys)
    lines = LineCollection(open_segments(X, Y, f["open_x"], f["open_y"]),
                           colors=OPEN_COLOUR, linewidths=lw_open, zorder=3)
    lines.set_gid("open_contacts")
    ax.add_collection(lines)
    _inlet_marker(ax, run, X, Y)
    _lattice_axes(ax, run, scale, unit)
    us, uu = length_unit(u_max if u_max > 0 else 1e-6)
    mag_text = (f"displacement magnified × {fmt_factor(magnify)} "
                f"(max |u| = {u_max * us:.3g} {uu})" if u_max > 0 else "no displacement (u = 0)")
    title = ax.set_title(_title(run, snap, mag_text), fontsize=10)
    ColorbarBase(cax, cmap=saturation_cmap(), norm=Normalize(0, 1))
    cax.set_ylabel("pore saturation s of the invading fluid")
    n_open = len(lines.get_segments())
    handles = [Patch(fc=S_COLOURS[-1], ec="#b0b0b0", label="invaded (s = 1)"),
               Patch(fc=S_COLOURS[1], ec="#b0b0b0", label="filling (0 < s < 1)"),
               Patch(fc="white", ec="#b0b0b0", label="defending fluid"),
               Patch(fc=TRAPPED_COLOUR, ec="#b0b0b0", label="trapped"),
               Line2D([], [], color=OPEN_COLOUR, lw=2, label=f"open contact ({n_open})"),
               Line2D([], [], color="k", marker="+", ls="none", label="inlet")]
    leg = fig.legend(handles=handles, loc="lower left", bbox_to_anchor=(0.77, 0.06),
                     fontsize=8, frameon=False)
    fig.pnm = PatternArtists(fig, ax, polys, lines, title)
    fig.pnm.open_text = leg.get_texts()[4]
    fig.pnm_magnify = magnify
    if path:
        fig.savefig(path, dpi=dpi)
    return fig


def displacement_map(run, snap, path=None, dpi=130):
    """Node displacement magnitude ``|u|`` (reference positions), open contacts in red and
    the invasion front (``s = 1/2`` contour of the pore saturation). ``snap`` as in
    :func:`pattern_map`.

    Returns
    -------
    matplotlib.figure.Figure
    """
    plt = use_agg()
    from matplotlib.collections import LineCollection
    from matplotlib.lines import Line2D

    snap = select_snapshot(run, snap)
    f = fields(snap)
    u = np.asarray(f["u"], dtype=float)
    umag = np.hypot(u[..., 0], u[..., 1])
    u_max = float(umag.max())
    us, uu = length_unit(u_max if u_max > 0 else 1e-6)
    L = spacing(run)
    X, Y = node_positions(np.zeros_like(u), L, 0.0)
    scale, unit = length_unit(run.Nx * L)
    _lw_edge, lw_open = _line_widths(max(run.Nx, run.Ny))

    fig = plt.figure(figsize=(7.4, 6.2))
    ax = fig.add_axes([0.09, 0.08, 0.68, 0.80])
    cax = fig.add_axes([0.80, 0.43, 0.03, 0.45])
    mesh = ax.pcolormesh(X, Y, umag * us, shading="nearest", cmap="viridis",
                         vmin=0, vmax=u_max * us if u_max > 0 else 1.0, zorder=1)
    cb = fig.colorbar(mesh, cax=cax)
    cb.set_label(f"node displacement |u| ({uu})")
    lines = LineCollection(open_segments(X, Y, f["open_x"], f["open_y"]),
                           colors=OPEN_COLOUR, linewidths=lw_open, zorder=3)
    lines.set_gid("open_contacts")
    ax.add_collection(lines)
    pi, pj = np.meshgrid((np.arange(run.Nx) + 0.5) * L, (np.arange(run.Ny) + 0.5) * L,
                         indexing="ij")
    # the front encloses the trapped pores: contour of "invaded or trapped"
    s = np.maximum(np.asarray(f["s"], dtype=float), np.asarray(f["trapped"]) != 0)
    handles = [Line2D([], [], color=OPEN_COLOUR, lw=2,
                      label=f"open contact ({len(lines.get_segments())})")]
    if s.min() < 0.5 < s.max():
        ax.contour(pi, pj, s, levels=[0.5], colors="white", linewidths=1.0, zorder=2)
        handles.append(Line2D([], [], color="white", lw=1.2, label="invasion front"))
    _inlet_marker(ax, run, X, Y)
    handles.append(Line2D([], [], color="k", marker="+", ls="none", label="inlet"))
    _lattice_axes(ax, run, scale, unit)
    mech = str(run.config.get("mechanics", True)).lower() not in ("false", "0")
    extra = (f"max |u| = {u_max * us:.3g} {uu}" if u_max > 0
             else "u = 0" + ("" if mech else " (mechanics = false)"))
    ax.set_title(_title(run, snap, "node displacement magnitude, " + extra), fontsize=10)
    leg = fig.legend(handles=handles, loc="lower left", bbox_to_anchor=(0.77, 0.06),
                     fontsize=8, frameon=True, facecolor="#d0d0d0", edgecolor="none")
    leg.get_frame().set_alpha(1.0)
    if path:
        fig.savefig(path, dpi=dpi)
    return fig


def volume_map(run, snap, path=None, dpi=130):
    """Pore volumes over their undeformed value, ``V / Vp``, of a run with deformed pores
    (``pore_volume = "deformed"``, model note 18), with the invasion front. ``snap`` as in
    :func:`pattern_map`; the snapshot must hold ``V``.

    Returns
    -------
    matplotlib.figure.Figure
    """
    plt = use_agg()
    from matplotlib.colors import TwoSlopeNorm
    from matplotlib.lines import Line2D

    snap = select_snapshot(run, snap)
    f = fields(snap, ("s", "trapped", "V"))
    a = float(run.config["a"])
    D = run.config.get("D")
    D = 2.0 * a if D is None or str(D).lower() == "none" else float(D)  # derived: 2a
    ratio = np.asarray(f["V"], dtype=float) / pore_volume(a, D)
    L = spacing(run)
    scale, unit = length_unit(run.Nx * L)
    pi, pj = np.meshgrid((np.arange(run.Nx) + 0.5) * L, (np.arange(run.Ny) + 0.5) * L,
                         indexing="ij")
    fig = plt.figure(figsize=(7.4, 6.2))
    ax = fig.add_axes([0.09, 0.08, 0.68, 0.80])
    cax = fig.add_axes([0.80, 0.43, 0.03, 0.45])
    lo, hi = float(ratio.min()), float(ratio.max())
    norm = TwoSlopeNorm(1.0, min(lo, 1.0 - 1e-9), max(hi, 1.0 + 1e-9))
    mesh = ax.pcolormesh(pi, pj, ratio, shading="nearest", cmap="RdBu_r", norm=norm,
                         zorder=1)
    fig.colorbar(mesh, cax=cax).set_label("pore volume V / Vp")
    s = np.maximum(np.asarray(f["s"], dtype=float), np.asarray(f["trapped"]) != 0)
    handles = []
    if s.min() < 0.5 < s.max():
        ax.contour(pi, pj, s, levels=[0.5], colors="k", linewidths=1.0, zorder=2)
        handles.append(Line2D([], [], color="k", lw=1.2, label="invasion front"))
    _lattice_axes(ax, run, scale, unit)
    ax.set_title(_title(run, snap, f"V / Vp from {lo:.3g} to {hi:.3g}"), fontsize=10)
    if handles:
        fig.legend(handles=handles, loc="lower left", bbox_to_anchor=(0.77, 0.06),
                   fontsize=8)
    if path:
        fig.savefig(path, dpi=dpi)
    return fig


def pattern_movie(run, path_stem, magnify=None, fps=4, dpi=90):
    """Animate the pattern map over all snapshots (one magnification for all frames).

    Writes ``<path_stem>.gif`` (Pillow) and ``<path_stem>.mp4`` if ffmpeg is on the path.

    Returns
    -------
    list of str
        The files written.
    """
    use_agg()
    from matplotlib import animation

    snaps = snapshots(run)
    L = spacing(run)
    u_max = 0.0
    for snap in snaps:
        u = fields(snap, ("u",))["u"]
        u_max = max(u_max, float(np.hypot(u[..., 0], u[..., 1]).max()))
    if magnify is None:
        magnify = default_magnify(u_max, L)
    # lattice lines alias into a moire at movie resolution on large networks
    fig = pattern_map(run, snaps[0], magnify=magnify, edges=max(run.Nx, run.Ny) <= 40,
                      _u_max=u_max)
    art = fig.pnm

    def frame(n):
        snap = snaps[n]
        f = fields(snap)
        X, Y = node_positions(np.asarray(f["u"], dtype=float), L, magnify)
        art.polys.set_verts(pore_quads(X, Y))
        art.polys.set_facecolors(pore_colours(f["s"], f["trapped"]))
        segs = open_segments(X, Y, f["open_x"], f["open_y"])
        art.lines.set_segments(segs)
        art.open_text.set_text(f"open contact ({len(segs)})")
        us, uu = length_unit(u_max if u_max > 0 else 1e-6)
        art.title.set_text(_title(run, snap, f"displacement magnified × {fmt_factor(magnify)} "
                                             f"(max |u| over the run = {u_max * us:.3g} {uu})"))
        return art.polys, art.lines, art.title

    anim = animation.FuncAnimation(fig, frame, frames=len(snaps), blit=False)
    written = []
    try:
        anim.save(path_stem + ".gif", writer=animation.PillowWriter(fps=fps), dpi=dpi)
        written.append(path_stem + ".gif")
        if shutil.which("ffmpeg") and animation.writers.is_available("ffmpeg"):
            anim.save(path_stem + ".mp4", writer=animation.FFMpegWriter(fps=fps), dpi=dpi)
            written.append(path_stem + ".mp4")
    except (OSError, RuntimeError) as exc:
        raise PlotError(f"{path_stem}: cannot write the movie ({exc})") from None
    finally:
        import matplotlib.pyplot as plt

        plt.close(fig)
    return written
