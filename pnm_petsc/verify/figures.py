"""Small report figures (matplotlib Agg): about 700 px wide, well under 150 kB each."""

import os

import numpy as np

__all__ = ["plt", "save", "pattern_row", "pattern_grid", "xy_plot", "WIDTH_IN", "DPI"]

WIDTH_IN, DPI = 7.0, 100  # 700 px wide
_INVADED = "#2166ac"


def plt():
    """pyplot on the Agg backend."""
    from ..post.plotting_maps import use_agg

    return use_agg()


def save(fig, path):
    """Save as PNG at :data:`DPI`, close, return the path relative to the report."""
    fig.savefig(path, dpi=DPI)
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
