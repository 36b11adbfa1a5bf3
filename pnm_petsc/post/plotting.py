"""Figures of run files: ``plot``, ``compare`` and ``regimes`` (docs/figures.md).

``python -m pnm_petsc plot RUN.h5 [-o DIR] [--snapshot percolation|end|K] [--magnify F]
[--movie]``, ``python -m pnm_petsc compare RUN1.h5 RUN2.h5 ... [-o DIR] [--label KEY]`` and
``python -m pnm_petsc regimes RUN*.h5 [-o DIR]``: each ``*_main(argv)`` returns the exit
status (0 done, 2 bad input: one ``error:`` line naming the file and the problem).

From Python, :func:`plot` and :func:`compare` (``pnm_petsc.plot``, ``pnm_petsc.compare``)
return the same figures as matplotlib ``Figure`` objects, for a run file path, an open
:class:`~pnm_petsc.post.reader.RunFile` or the in-memory result of ``pnm_petsc.run``; the
commands are built on them.

Importing this module imports neither PETSc, mpi4py nor matplotlib. The figure functions
select matplotlib's headless Agg backend unless the caller chose a backend (see
:func:`~pnm_petsc.post.plotting_maps.use_agg`); the commands always use Agg. Run files are
read with :class:`pnm_petsc.post.reader.RunFile` (h5py, read-only, on one process); a
:class:`~pnm_petsc.post.reader.RunFileError` is reported like any other bad input.
"""

import argparse
import contextlib
import os
import sys

from ..model.errors import EXIT_BAD_INPUT, EXIT_OK
from .patterns import (  # noqa: F401 - the public API of the figures
    PATTERNS,
    classify_pattern,
    pattern_indicators,
)
from .plotting_io import (  # noqa: F401 - the public API of the figures
    PlotError,
    label_of,
    open_run,
    select_snapshot,
)
from .reader import RunFile, RunFileError  # noqa: F401 - the public API of the figures
from .toolargs import HelpShown, ToolParser, UsageError

#: Resolution of the PNGs (dots per inch); the movie uses 0.6 of it.
DPI = 130


def _fail(exc):
    """One ``error:`` line on stderr; the exit status for bad input. A
    :class:`~pnm_petsc.post.reader.RunFileError` names its file already (as ``'FILE' ...``)."""
    print(f"error: {exc}", file=sys.stderr)
    return EXIT_BAD_INPUT


def _outdir(path):
    try:
        os.makedirs(path, exist_ok=True)
    except OSError as exc:
        raise PlotError(f"{path}: cannot create the output directory ({exc.strerror})") from None
    if not os.access(path, os.W_OK):
        raise PlotError(f"{path}: the output directory is not writable")
    return path


def _dpi_option(p):
    def dpi(text):
        try:
            v = int(text)
        except ValueError:
            v = 0
        if not 20 <= v <= 600:
            raise argparse.ArgumentTypeError(f"must be an integer in [20, 600], got {text!r}")
        return v

    p.add_argument("--dpi", type=dpi, default=DPI, metavar="N",
                   help=f"resolution of the PNGs (default {DPI})")


def _close(figs):
    import matplotlib.pyplot as plt

    for f in figs:
        plt.close(f)


def _headless():
    """The commands only write files: Agg, whatever backend the environment names."""
    from .plotting_maps import use_agg

    use_agg(force=True)


def _safe(label):
    return "".join(c if c.isalnum() or c in "._-" else "_" for c in label)


@contextlib.contextmanager
def _opened(run):
    """A run for the figure functions: a path is opened (and closed after), a run object
    (:class:`~pnm_petsc.post.reader.RunFile`, an in-memory result) is used as it is."""
    if isinstance(run, str | os.PathLike):
        with open_run(os.fspath(run)) as r:
            yield r
    else:
        yield run


def _file_label(run):
    """What names a run in a legend when its keys do not: the file name, or the run name
    of an in-memory result (which has no file)."""
    from .plotting_io import run_name

    return os.path.basename(run.path) if run.path else run_name(run)


# ------------------------------------------------------------------ plot
def plot(run, snapshot=None, magnify=None):
    """The figures of one run: pattern map, displacement map and pressure curves.

    Parameters
    ----------
    run : str, os.PathLike, RunFile or in-memory result
        A run file, or a run already open (:class:`~pnm_petsc.post.reader.RunFile`, the
        result of ``pnm_petsc.run``).
    snapshot : str, int or Snapshot, optional
        The snapshot the maps show: a label (``"percolation"``, ``"end"``, ``"pv0.5"``), an
        index (negative from the end) or a group name; default: ``percolation`` if the run
        percolated, else the last.
    magnify : float, optional
        Displacement magnification of the pattern map; default: the largest displacement
        shows as about 0.3 lattice spacing.

    Returns
    -------
    dict
        ``"pattern"``, ``"displacement"``, ``"pressure"`` and, for a run with deformed
        pores (its snapshots hold ``V``), ``"volume"`` (``V / Vp``): matplotlib ``Figure``
        objects, still open (save them with ``fig.savefig``, close them with
        ``matplotlib.pyplot.close``).

    Raises
    ------
    PlotError
        A path that is not a complete run file, an unknown snapshot, ``magnify <= 0``.
    """
    from .plotting_curves import pressure_curves
    from .plotting_maps import displacement_map, pattern_map, volume_map

    if magnify is not None and not magnify > 0:
        raise PlotError(f"magnify must be > 0, got {magnify}")
    figs = {}
    try:
        with _opened(run) as r:
            snap = select_snapshot(r, snapshot)
            figs["pattern"] = pattern_map(r, snap, magnify=magnify)
            figs["displacement"] = displacement_map(r, snap)
            figs["pressure"] = pressure_curves(r)
            if "V" in snap:
                figs["volume"] = volume_map(r, snap)
    except BaseException:
        _close(figs.values())
        raise
    return figs


def plot_run(path, outdir=None, snapshot=None, magnify=None, movie=False, close=True,
             dpi=DPI):
    """Write the pattern map, displacement map and pressure curves of one run.

    Returns
    -------
    (list of str, list of Figure)
        Files written and the figures (closed if ``close``).
    """
    from .plotting_maps import pattern_movie

    if magnify is not None and not magnify > 0:
        raise PlotError(f"--magnify must be > 0, got {magnify}")
    with open_run(path) as run:
        snap = select_snapshot(run, snapshot)
        label = _safe(label_of(snap))
        if outdir is None:
            outdir = os.path.splitext(os.path.abspath(path))[0] + "-figures"
        _outdir(outdir)
        files = [os.path.join(outdir, f"pattern-{label}.png"),
                 os.path.join(outdir, f"displacement-{label}.png"),
                 os.path.join(outdir, "pressure.png"),
                 os.path.join(outdir, f"volume-{label}.png")]
        figs = list(plot(run, snap, magnify).values())
        files = files[:len(figs)]
        try:
            for file, fig in zip(files, figs, strict=True):
                fig.savefig(file, dpi=dpi)
        except OSError as exc:
            _close(figs)
            raise PlotError(f"{file}: cannot write ({exc.strerror or exc})") from None
        if movie:
            files += pattern_movie(run, os.path.join(outdir, "pattern"), magnify=magnify,
                                   dpi=max(40, int(dpi * 0.6)))
    if close:
        _close(figs)
    return files, figs


def plot_main(argv):
    """``python -m pnm_petsc plot RUN.h5 [-o DIR] [--snapshot S] [--magnify F] [--movie]``."""
    p = ToolParser(prog="python -m pnm_petsc plot",
                description="Pattern map, displacement map and pressure curves of a run file.")
    p.add_argument("run", help="run file (.h5)")
    p.add_argument("-o", "--out", default=None, metavar="DIR",
                   help="output directory (default: <run>-figures/ next to the run file)")
    p.add_argument("--snapshot", default=None, metavar="percolation|end|K",
                   help="snapshot label (percolation, end, pv0.5, ...) or index K "
                        "(default: percolation if present, else the last)")
    p.add_argument("--magnify", type=float, default=None, metavar="F",
                   help="displacement magnification of the pattern map (default: max |u| "
                        "shows as ~0.3 lattice spacing)")
    p.add_argument("--movie", action="store_true",
                   help="also animate the pattern map over all snapshots (GIF; MP4 with ffmpeg)")
    _dpi_option(p)
    try:
        args = p.parse_args(argv)
        _headless()
        files, _ = plot_run(args.run, args.out, args.snapshot, args.magnify, args.movie,
                            dpi=args.dpi)
    except HelpShown as exc:
        return exc.code
    except (PlotError, RunFileError, UsageError) as exc:
        return _fail(exc)
    for f in files:
        print(f"wrote {f}")
    return EXIT_OK


# ------------------------------------------------------------------ compare
def _open_all(paths):
    runs = []
    try:
        for p in paths:
            runs.append(open_run(p))
    except PlotError:
        for r in runs:
            r.close()
        raise
    return runs


def _compare_labels(runs, label=None):
    """``(keys, labels)``: the configuration keys that label the runs (``label``, or the
    keys whose values differ) and each run's legend label."""
    from .plotting_curves import differing_keys, run_label

    if label is not None:
        missing = [r for r in runs if label not in r.config]
        if missing:
            raise PlotError(f"{missing[0].path or _file_label(missing[0])}: --label {label!r} "
                            "is not a configuration key of this run file")
        keys = [label]
    else:
        keys = differing_keys([r.config for r in runs])
    labels = [run_label(r, keys, _file_label(r)) for r in runs]
    if len(set(labels)) < len(labels):
        labels = [f"{lab} ({_file_label(r)})" for lab, r in zip(labels, runs, strict=True)]
    return keys, labels


def _compare_title(keys):
    return ("runs differing in " + ", ".join(keys)) if keys else "runs"


def compare(runs, label=None):
    """The pressure curves of several runs on one figure, labelled by what differs.

    Parameters
    ----------
    runs : sequence of str, os.PathLike, RunFile or in-memory result
        Run files or runs already open (as :func:`plot` takes them), mixed as you like.
    label : str, optional
        The configuration key that labels the runs; default: the keys whose values differ.

    Returns
    -------
    matplotlib.figure.Figure
        Still open (``fig.savefig``, ``matplotlib.pyplot.close``).

    Raises
    ------
    PlotError
        A path that is not a complete run file, or a ``label`` that is no key of a run.
    """
    from .plotting_curves import compare_figure

    with contextlib.ExitStack() as stack:
        opened = [stack.enter_context(_opened(r)) for r in runs]
        if not opened:
            raise PlotError("compare needs at least one run")
        keys, labels = _compare_labels(opened, label)
        return compare_figure(opened, labels, title=_compare_title(keys))


def compare_runs(paths, outdir=None, label=None, close=True, dpi=DPI):
    """Overlay the pressure curves of several runs and tabulate their summaries.

    Returns
    -------
    dict
        ``keys`` (label keys), ``labels``, ``rows``, ``markdown``, ``files``, ``figure``.
    """
    from .plotting_curves import compare_figure, markdown_table, summary_rows, write_csv

    with contextlib.ExitStack() as stack:
        runs = [stack.enter_context(_opened(p)) for p in paths]
        keys, labels = _compare_labels(runs, label)
        if outdir is None:
            outdir = os.path.join(os.path.dirname(os.path.abspath(paths[0])), "compare-figures")
        _outdir(outdir)
        rows = summary_rows(runs, labels, keys)
        csv_path = os.path.join(outdir, "compare.csv")
        write_csv(rows, csv_path, keys)
        png = os.path.join(outdir, "compare-pressure.png")
        fig = compare_figure(runs, labels, title=_compare_title(keys), path=png, dpi=dpi)
    if close:
        _close([fig])
    return dict(keys=keys, labels=labels, rows=rows, markdown=markdown_table(rows),
                files=[png, csv_path], figure=fig)


def compare_main(argv):
    """``python -m pnm_petsc compare RUN1.h5 RUN2.h5 ... [-o DIR] [--label KEY]``."""
    p = ToolParser(prog="python -m pnm_petsc compare",
                description="Overlay the pressure curves of several runs and tabulate their "
                            "summaries (Markdown on stdout, CSV in DIR).")
    p.add_argument("runs", nargs="+", help="run files (.h5)")
    p.add_argument("-o", "--out", default=None, metavar="DIR",
                   help="output directory (default: compare-figures/ next to the first run)")
    p.add_argument("--label", default=None, metavar="KEY",
                   help="configuration key that labels the runs (default: the key(s) whose "
                        "values differ between the runs)")
    _dpi_option(p)
    try:
        args = p.parse_args(argv)
        _headless()
        res = compare_runs(args.runs, args.out, args.label, dpi=args.dpi)
    except HelpShown as exc:
        return exc.code
    except (PlotError, RunFileError, UsageError) as exc:
        return _fail(exc)
    print(f"label: {', '.join(res['keys']) or '(file names: no configuration key differs)'}")
    print(res["markdown"])
    for f in res["files"]:
        print(f"wrote {f}")
    return EXIT_OK


# ------------------------------------------------------------------ regimes
def regime_diagrams(paths, outdir=None, close=True, dpi=DPI):
    """The log Ca - log M and force-ratio diagrams of a set of runs.

    Returns
    -------
    dict
        ``points`` (per-run values and pattern class), ``files``, ``figures``.
    """
    import csv

    from .plotting_regimes import ca_mo_figure, force_figure, run_points

    runs = _open_all(paths)
    try:
        if outdir is None:
            outdir = os.path.join(os.path.dirname(os.path.abspath(paths[0])), "regimes-figures")
        _outdir(outdir)
        files = [os.path.join(outdir, "regimes-ca-mo.png"),
                 os.path.join(outdir, "regimes-forces.png"),
                 os.path.join(outdir, "regimes.csv")]
        figs = [ca_mo_figure(runs, path=files[0], dpi=dpi),
                force_figure(runs, path=files[1], dpi=dpi)]
        points = run_points(runs)
    finally:
        for r in runs:
            r.close()
    cols = ("path", "name", "pattern", "S_p", "active_fraction", "Ca", "Mo", "Fs_Fsk",
            "Fc_Fsk", "u_max")
    with open(files[2], "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(cols)
        for pt in points:
            w.writerow([pt[c] for c in cols])
    if close:
        _close(figs)
    return dict(points=points, files=files, figures=figs)


def regimes_main(argv):
    """``python -m pnm_petsc regimes RUN*.h5 [-o DIR]``."""
    p = ToolParser(prog="python -m pnm_petsc regimes",
                description="log Ca - log M regime diagram and force-ratio diagram of runs.")
    p.add_argument("runs", nargs="+", help="run files (.h5)")
    p.add_argument("-o", "--out", default=None, metavar="DIR",
                   help="output directory (default: regimes-figures/ next to the first run)")
    _dpi_option(p)
    try:
        args = p.parse_args(argv)
        _headless()
        res = regime_diagrams(args.runs, args.out, dpi=args.dpi)
    except HelpShown as exc:
        return exc.code
    except (PlotError, RunFileError, UsageError) as exc:
        return _fail(exc)
    from .plotting_io import fmt_num

    print("| run | pattern | S_p | active fraction | Ca | Mo | Fs/Fsk | Fc/Fsk | u_max (m) |")
    print("|---|---|---|---|---|---|---|---|---|")
    for pt in res["points"]:
        print(f"| {pt['path']} | {pt['pattern']} | " + " | ".join(
            fmt_num(pt[k]) for k in ("S_p", "active_fraction", "Ca", "Mo", "Fs_Fsk", "Fc_Fsk",
                                     "u_max")) + " |")
    for f in res["files"]:
        print(f"wrote {f}")
    return EXIT_OK


def main(argv=None):
    """``python -m pnm_petsc.post.plotting {plot|compare|regimes} ...`` (for use before the CLI
    dispatches to the three commands)."""
    argv = sys.argv[1:] if argv is None else list(argv)
    cmds = {"plot": plot_main, "compare": compare_main, "regimes": regimes_main}
    if not argv or argv[0] not in cmds:
        return _fail(PlotError("usage: python -m pnm_petsc.post.plotting {plot|compare|regimes} "
                               "ARGS (see --help of each)"))
    return cmds[argv[0]](argv[1:])


if __name__ == "__main__":
    sys.exit(main())
