"""Small report figures (matplotlib Agg): about 700 px wide, well under 150 kB each."""

import os

import numpy as np

__all__ = ["plt", "save", "pattern_row", "pattern_grid", "xy_plot", "displacement_row",
           "contact_comparison", "WIDTH_IN", "DPI"]

WIDTH_IN, DPI = 7.0, 100  # 700 px wide
_INVADED = "#2166ac"


def plt():
    """pyplot on the Agg backend."""
    from ..post.plotting_maps import use_agg

    return use_agg()


def save(fig, path, dpi=DPI):
    """Save as PNG at ``dpi`` (:data:`DPI`), close, return the path relative to the report."""
    fig.savefig(path, dpi=dpi)
    plt().close(fig)
    return os.path.join(os.path.basename(os.path.dirname(path)), os.path.basename(path))


def _show_mask(ax, mask, title, trapped=None, circle=None):
    from matplotlib.colors import ListedColormap

    img = np.asarray(mask, dtype=float)
    if trapped is not None:
        img = np.where(np.asarray(trapped, dtype=bool), 0.5, img)
    cmap = ListedColormap(["white", "#bbbbbb", _INVADED])
    ax.imshow(img.T, origin="lower", cmap=cmap, vmin=0, vmax=1, interpolation="nearest")
    if circle is not None:
        from matplotlib.patches import Circle

        nx, ny = img.shape
        ax.add_patch(Circle((nx / 2 - 0.5, ny / 2 - 0.5), circle, fill=False, ec="#d7191c",
                            lw=0.8, ls="--"))
    ax.set_title(title, fontsize=7)
    ax.set_xticks([])
    ax.set_yticks([])


def pattern_row(masks, titles, path, suptitle=None, trapped=None, circle=None):
    """One row of invasion patterns (invaded blue, trapped grey, the rest white).

    Parameters
    ----------
    masks : list of ndarray
        ``(Nx, Ny)`` bool masks.
    titles : list of str
    path : str
        PNG file.
    suptitle : str, optional
    trapped : list of ndarray or None, optional
    circle : float, optional
        Radius (pore spacings) of a dashed circle around the inlet.

    Returns
    -------
    str
        Path relative to the report directory.
    """
    n = len(masks)
    fig, axes = plt().subplots(1, n, figsize=(WIDTH_IN, WIDTH_IN / max(n, 3) + 0.5),
                               squeeze=False)
    for k, ax in enumerate(axes[0]):
        _show_mask(ax, masks[k], titles[k], None if trapped is None else trapped[k], circle)
    if suptitle:
        fig.suptitle(suptitle, fontsize=8)
    fig.tight_layout()
    return save(fig, path)


def pattern_grid(masks, row_labels, col_labels, path, suptitle=None, colours=None):
    """A grid of small patterns: ``masks[r][c]`` (None: empty cell); optional frame colours."""
    nr, nc = len(row_labels), len(col_labels)
    fig, axes = plt().subplots(nr, nc, figsize=(WIDTH_IN, WIDTH_IN * nr / nc + 0.4),
                               squeeze=False)
    for r in range(nr):
        for c in range(nc):
            ax = axes[r][c]
            if masks[r][c] is None:
                ax.axis("off")
                continue
            _show_mask(ax, masks[r][c], "")
            if colours is not None and colours[r][c]:
                for sp in ax.spines.values():
                    sp.set_edgecolor(colours[r][c])
                    sp.set_linewidth(2.0)
            if r == nr - 1:
                ax.set_xlabel(col_labels[c], fontsize=7)
            if c == 0:
                ax.set_ylabel(row_labels[r], fontsize=7)
    if suptitle:
        fig.suptitle(suptitle, fontsize=8)
    fig.tight_layout()
    return save(fig, path)


def xy_plot(curves, path, xlabel, ylabel, title=None, logx=False, logy=False, hlines=(),
            vlines=(), height=3.6, legend_loc="best", xticks=None):
    """Lines and markers: ``curves`` is a list of dicts ``x, y`` plus optional ``label``,
    ``style`` (a format string), ``yerr`` and ``kw`` (extra matplotlib keywords);
    ``xticks`` labels these x values plainly."""
    fig, ax = plt().subplots(figsize=(WIDTH_IN, height))
    for c in curves:
        kw = dict(c.get("kw", {}))
        if c.get("label"):
            kw["label"] = c["label"]
        if c.get("yerr") is not None:
            ax.errorbar(c["x"], c["y"], yerr=c["yerr"], fmt=c.get("style", "o-"), capsize=3,
                        ms=4, lw=1, **kw)
        else:
            ax.plot(c["x"], c["y"], c.get("style", "-"), ms=4, lw=1, **kw)
    for y, text in hlines:
        ax.axhline(y, color="#555555", ls="--", lw=0.8)
        if text:
            ax.text(ax.get_xlim()[0], y, " " + text, fontsize=7, va="bottom", color="#333333")
    for x, text in vlines:
        ax.axvline(x, color="#555555", ls=":", lw=0.8)
        if text:
            ax.text(x, ax.get_ylim()[1], text, fontsize=7, va="top", ha="right", rotation=90)
    if logx:
        ax.set_xscale("log")
    if logy:
        ax.set_yscale("log")
    if xticks is not None:
        from matplotlib.ticker import NullLocator

        ax.xaxis.set_minor_locator(NullLocator())
        ax.set_xticks(list(xticks))
        ax.set_xticklabels([f"{v:g}" for v in xticks])
    ax.set_xlabel(xlabel, fontsize=8)
    ax.set_ylabel(ylabel, fontsize=8)
    ax.tick_params(labelsize=7)
    if title:
        ax.set_title(title, fontsize=8)
    if any(c.get("label") for c in curves):
        ax.legend(fontsize=7, loc=legend_loc)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return save(fig, path)


def displacement_row(us, titles, path, a=1e-3, suptitle=None, ring=None, shared=False,
                     dpi=DPI):
    """Maps of the displacement magnitude ``|u|`` side by side (one colour scale each).

    Parameters
    ----------
    us : list of ndarray
        Node displacements ``(2, Nx + 1, Ny + 1)`` (m).
    titles : list of str
    path : str
        PNG file.
    a : float, optional
        Particle radius (m): the axes are in mm, nodes at ``2 a (i, j)``.
    suptitle : str, optional
    ring : tuple of float, optional
        ``(r_min, r_max)`` in pores: dashed circles around the centre.
    shared : bool, optional
        One colour scale for all maps (default: each its own, so the shapes compare).
    dpi : int, optional

    Returns
    -------
    str
        Path relative to the report directory.
    """
    from matplotlib.patches import Circle

    mags = [np.hypot(u[0], u[1]) * 1e6 for u in us]
    top = max(float(m.max()) for m in mags)
    n = len(us)
    fig, axes = plt().subplots(1, n, figsize=(WIDTH_IN, WIDTH_IN / n * 0.92 + 0.5),
                               squeeze=False)
    for ax, m, title in zip(axes[0], mags, titles, strict=True):
        nx, ny = m.shape
        ext = [0, 2e3 * a * (nx - 1), 0, 2e3 * a * (ny - 1)]
        im = ax.imshow(m.T, origin="lower", extent=ext, cmap="magma",
                       vmin=0, vmax=top if shared else float(m.max()) or 1.0,
                       interpolation="nearest")
        cb = fig.colorbar(im, ax=ax, fraction=0.046, pad=0.03)
        cb.set_label("|u| (µm)", fontsize=7)
        cb.ax.tick_params(labelsize=6)
        if ring is not None:
            c = (ext[1] / 2, ext[3] / 2)
            for r in ring:
                ax.add_patch(Circle(c, 2e3 * a * r, fill=False, ec="#4dac26", lw=0.8,
                                    ls="--"))
        ax.set_title(title, fontsize=7)
        ax.set_xlabel("x (mm)", fontsize=7)
        ax.set_ylabel("y (mm)", fontsize=7)
        ax.tick_params(labelsize=6)
    if suptitle:
        fig.suptitle(suptitle, fontsize=8)
    fig.tight_layout()
    return save(fig, path, dpi)


def contact_comparison(runs, path, labels=None, ring=(10.0, 30.0), snapshot="percolation"):
    """The displacement maps of run files side by side, with the axis/diagonal ratio.

    For the README's figure (issue #16): the default case with ``contact = "normal"`` and
    ``"mindlin"``, ``python -c "from pnm_petsc.verify.figures import contact_comparison;
    contact_comparison(['A-normal.h5', 'A-mindlin.h5'], 'docs/figures/displacement-contact.png')"``.

    Parameters
    ----------
    runs : list of str
        Run files.
    path : str
        PNG file (written at 130 dpi).
    labels : list of str, optional
        Panel labels (default: ``contact = <law>`` from each file's configuration).
    ring : tuple of float
        Ring of the ratio, pores from the inlet.
    snapshot : str
        Snapshot label.

    Returns
    -------
    list of dict
        Per run: ``label, axis_ratio, u_max`` (of the snapshot) and the summary's ``S_p,
        P_avg``.
    """
    from ..post.anisotropy import axis_diagonal_ratio
    from ..post.reader import RunFile

    us, rows, a = [], [], 1e-3
    for k, run in enumerate(runs):
        with RunFile(run) as f:
            u = np.moveaxis(np.asarray(f.snapshot(snapshot)["u"], dtype=float), -1, 0)
            cfg, summ = f.config, f.summary
        a = float(cfg["a"])
        N = u.shape[1] - 1
        label = labels[k] if labels else f"contact = {cfg.get('contact', 'normal')}"
        rows.append(dict(label=label, u_max=float(np.hypot(u[0], u[1]).max()),
                         axis_ratio=axis_diagonal_ratio(u, (N / 2, N / 2), *ring),
                         S_p=float(summ["S_p"]), P_avg=float(summ["P_avg"])))
        us.append(u)
    titles = [f"{r['label']}: axis/diagonal {r['axis_ratio']:.2f}, u_max "
              f"{1e6 * r['u_max']:.0f} µm" for r in rows]
    displacement_row(us, titles, path, a=a, ring=ring, dpi=130, suptitle=(
        f"|u| at {snapshot}; axis/diagonal: mean |u| within 11.25° of the lattice axes over "
        f"that near the diagonals,\n{ring[0]:g}-{ring[1]:g} pores from the inlet (dashed)"))
    return rows


def pinj_figure(results, runs, path, title):
    """``P_inj`` against PV of the complete runs among ``runs`` (``(key, style, label)``),
    log-scaled, into ``path``; returns the path, or None when none is complete."""
    curves = [dict(x=r["series"]["PV"], y=r["series"]["P_inj"], style=style, label=label)
              for key, style, label in runs
              if (r := results.get(key)) and r["status"] == "complete"]
    if not curves:
        return None
    return xy_plot(curves, path, "PV", "P_inj (Pa)", title, logy=True)
