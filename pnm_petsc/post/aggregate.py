"""``python -m pnm_petsc aggregate DIR [-o OUTDIR] [--by KEY]``: statistics of a study.

Reads a study output directory (``DIR/index.csv``, written by ``python -m pnm_petsc study``),
groups the complete runs by grid point (the swept keys: the ``index.csv`` columns that are
not one of :data:`FIXED_COLUMNS`; ``--by KEY`` groups by that one key alone, pooling the
others) and computes, for each group and each quantity of :data:`QUANTITIES`, the number of
values ``n``, their mean, standard deviation (``ddof = 1``; nan for ``n < 2``) and standard
error ``std / sqrt(n)``. Failed, checkpointed and pending runs do not count; they are
reported per group (``n_failed``, ``n_missing``; ``n_missing`` also counts realizations that
``DIR/study.h5`` announces but ``index.csv`` lacks). Writes ``OUTDIR/aggregate.csv``, one
figure per quantity (``aggregate-<Q>.png``, error bars = standard error) and the 2 x 2 summary
``aggregate.png``, and prints a Markdown table. Then, from the complete runs' files, the
disorder statistics of :mod:`~pnm_petsc.post.disorder` (ensemble curves, bursts and their
power-law fits, finite-size scaling with ``--by Nx``; ``--no-curves``: the index alone).
No PETSc and no MPI: h5py for ``study.h5`` and the run files, matplotlib (Agg) for the
figures.

>>> from pnm_petsc.post.aggregate import aggregate_rows
>>> rows = [{"lam": "0.1", "status": "complete", "S_p": "0.5"},
...         {"lam": "0.1", "status": "complete", "S_p": "0.7"},
...         {"lam": "0.1", "status": "failed", "S_p": ""}]
>>> g, = aggregate_rows(rows, "lam")
>>> g["lam"], g["n_complete"], g["n_failed"], g["S_p_n"], round(g["S_p_mean"], 12)
(0.1, 2, 1, 2, 0.6)
"""

import csv
import math
import os
import sys

import numpy as np

from ..model.errors import EXIT_BAD_INPUT, EXIT_OK
from .toolargs import HelpShown, ToolParser, UsageError

__all__ = ["aggregate_main", "aggregate_rows", "aggregate_study", "read_index",
           "quantity_figure", "summary_figure", "markdown_table", "AggregateError",
           "QUANTITIES", "FIXED_COLUMNS"]


#: Quantities aggregated, with their units (axis labels).
QUANTITIES = {
    "S_p": "-",
    "P_avg": "Pa",
    "P_std": "Pa",
    "u_max": "m",
    "n_open_max": "-",
    "Ca": "-",
    "Fs_Fsk": "-",
    # per-run measures of docs/studies.md "Per-run measures" (index.csv columns since
    # 2026-12-21: optional, an older index has none of them)
    "M_p": "pores",
    "D_mass": "-",
    "trapped_fraction": "-",
    "n_haines": "-",
    "haines_pores_mean": "pores",
    "open_cluster_max": "contacts",
}
#: The quantities an older ``index.csv`` may lack.
OPTIONAL = ("M_p", "D_mass", "trapped_fraction", "n_haines", "haines_pores_mean",
            "open_cluster_max")
#: Descriptions for the axis labels.
_DESCRIPTION = {
    "S_p": "saturation at percolation",
    "P_avg": "time-averaged injection pressure",
    "P_std": "std of injection pressure",
    "u_max": "max node displacement",
    "n_open_max": "max open contacts",
    "Ca": "capillary number",
    "Fs_Fsk": "seepage / skeletal force",
    "M_p": "pores invaded at percolation",
    "D_mass": "mass-radius dimension at percolation",
    "trapped_fraction": "trapped / invaded pores at percolation",
    "n_haines": "Haines jumps",
    "haines_pores_mean": "mean pores invaded per Haines jump",
    "open_cluster_max": "largest cluster of open contacts",
}
#: The four quantities of the summary figure ``aggregate.png``.
SUMMARY_QUANTITIES = ("S_p", "P_avg", "P_std", "u_max")

#: ``index.csv`` columns that are not swept keys (README "Studies").
FIXED_COLUMNS = ("run_id", "point", "realization", "seed", "status", "error", "steps", "S_p",
                 "P_p", "P_avg", "P_std", "u_max", "n_open_max", "Ca", "Fs_Fsk", "Fc_Fsk",
                 "wall_s", "file", *OPTIONAL)
_REQUIRED = ("run_id", "point", "status", *(q for q in QUANTITIES if q not in OPTIONAL))
STATUSES = ("complete", "failed", "checkpoint", "pending")

#: Units of the configuration keys a study is likely to sweep (x-axis labels).
KEY_UNITS = {
    "lam": "-", "mu_in": "Pa s", "mu_def": "Pa s", "q": "m$^3$/s", "E_star": "Pa", "E": "Pa",
    "nu": "-", "sigma": "N/m", "theta": "rad", "a": "m", "D": "m", "rbar": "m", "h0": "m",
    "Nx": "pores", "Ny": "pores", "fill_batch": "pores", "k_stab": "N/m", "seed": "-",
    "point": "grid point",
}

#: Swept values spanning more than this factor get a log axis.
LOG_SPAN = 100.0


class AggregateError(ValueError):
    """Bad input to ``aggregate``: the message names the file or directory and the problem."""


# ------------------------------------------------------------------ values
def _number(text):
    """A CSV cell as float: empty or None -> nan; raises ValueError if not a number."""
    if text is None:
        return math.nan
    if isinstance(text, (int, float, np.integer, np.floating)) and not isinstance(text, bool):
        return float(text)
    text = str(text).strip()
    if text == "" or text.lower() in ("nan", "none"):
        return math.nan
    return float(text)


def _key_value(text):
    """A swept key's cell as a group label: a float when it is a number, else the string."""
    if isinstance(text, (int, float, np.integer, np.floating)) and not isinstance(text, bool):
        return float(text)
    text = "" if text is None else str(text).strip()
    try:
        return float(text)
    except ValueError:
        return text


def _sort_key(label):
    """Numbers before strings, each in their natural order."""
    return tuple((0, v, "") if isinstance(v, float) else (1, 0.0, str(v)) for v in label)


def _stats(values):
    """``(n, mean, std (ddof=1), sem)`` of the finite values."""
    x = np.asarray([v for v in values if math.isfinite(v)], dtype=float)
    n = int(x.size)
    if n == 0:
        return 0, math.nan, math.nan, math.nan
    mean = float(x.mean())
    if n < 2:
        return n, mean, math.nan, math.nan
    std = float(x.std(ddof=1))
    return n, mean, std, std / math.sqrt(n)


# ------------------------------------------------------------------ the pure part
def aggregate_rows(rows, by, expected=None, quantities=tuple(QUANTITIES)):
    """Statistics per group of ``rows`` (mappings like ``index.csv`` rows, str or numbers).

    Parameters
    ----------
    rows : iterable of mappings
        Each with ``status`` and the columns named in ``by`` and ``quantities``. Only rows
        with status ``complete`` enter the statistics; empty values are left out of that
        quantity's ``n``.
    by : str or sequence of str
        The column(s) to group by (values equal as numbers are one group: ``1e-3``, ``0.001``).
    expected : int, optional
        Realizations per grid point (``study.h5`` attribute ``realizations``): a group of
        ``k`` grid points (distinct ``point`` values, 1 if rows have no ``point``) with fewer
        than ``k * expected`` rows counts the difference as missing.

    Returns
    -------
    list of dict, sorted by the group values
        ``{<by keys>: value, n_runs, n_complete, n_failed, n_missing, n_points,
        <Q>_n, <Q>_mean, <Q>_std, <Q>_sem for Q in quantities}``. ``n_missing`` counts
        checkpointed and pending runs and absent realizations.
    """
    keys = (by,) if isinstance(by, str) else tuple(by)
    groups = {}
    for row in rows:
        label = tuple(_key_value(row.get(k)) for k in keys)
        groups.setdefault(label, []).append(row)
    out = []
    for label in sorted(groups, key=_sort_key):
        members = groups[label]
        status = [str(r.get("status", "")).strip() for r in members]
        complete = [r for r, s in zip(members, status, strict=True) if s == "complete"]
        n_failed = sum(s == "failed" for s in status)
        n_missing = len(members) - len(complete) - n_failed
        points = {str(r.get("point")).strip() for r in members if r.get("point") is not None}
        n_points = max(1, len(points))
        if expected:
            n_missing += max(0, n_points * int(expected) - len(members))
        g = dict(zip(keys, label, strict=True))
        g.update(n_runs=len(members), n_complete=len(complete), n_failed=n_failed,
                 n_missing=n_missing, n_points=n_points)
        for q in quantities:
            n, mean, std, sem = _stats([_number(r.get(q)) for r in complete])
            g.update({f"{q}_n": n, f"{q}_mean": mean, f"{q}_std": std, f"{q}_sem": sem})
        out.append(g)
    return out


# ------------------------------------------------------------------ reading the directory
def read_index(directory):
    """``(rows, swept_keys)`` of ``DIR/index.csv``; :class:`AggregateError` on bad input.

    ``rows`` are dicts of strings with an extra ``_line`` (the row's line number).
    """
    if not os.path.exists(directory):
        raise AggregateError(f"{directory}: no such directory")
    if not os.path.isdir(directory):
        raise AggregateError(f"{directory}: not a directory (give the study output directory)")
    path = os.path.join(directory, "index.csv")
    if not os.path.isfile(path):
        raise AggregateError(f"{path}: no such file (is {directory} a study output "
                             "directory? 'python -m pnm_petsc study' writes it)")
    rows, seen = [], {}
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            reader = csv.reader(fh, strict=True)
            header = next(reader, None)
            if not header or not any(h.strip() for h in header):
                raise AggregateError(f"{path}: malformed CSV: empty file, no header")
            header = [h.strip() for h in header]
            missing = [c for c in _REQUIRED if c not in header]
            if missing:
                raise AggregateError(f"{path}: malformed CSV: header lacks column(s) "
                                     f"{', '.join(missing)}")
            dup = sorted({h for h in header if header.count(h) > 1})
            if dup:
                raise AggregateError(f"{path}: malformed CSV: repeated column(s) "
                                     f"{', '.join(dup)}")
            for cells in reader:
                line = reader.line_num
                if not cells or all(not c.strip() for c in cells):
                    continue
                if len(cells) != len(header):
                    raise AggregateError(f"{path}: malformed CSV: line {line} has {len(cells)} "
                                         f"fields, the header has {len(header)}")
                row = dict(zip(header, cells, strict=True))
                row["_line"] = line
                status = row["status"].strip()
                if status not in STATUSES:
                    raise AggregateError(f"{path}: malformed CSV: line {line}: status "
                                         f"{status!r} is not one of {', '.join(STATUSES)}")
                if status == "complete":
                    for q in (q for q in QUANTITIES if q in row):
                        try:
                            _number(row[q])
                        except ValueError:
                            raise AggregateError(f"{path}: malformed CSV: line {line}: {q} = "
                                                 f"{row[q]!r} is not a number") from None
                run_id = row["run_id"].strip()
                if run_id in seen:
                    raise AggregateError(f"{path}: malformed CSV: line {line}: run_id "
                                         f"{run_id!r} repeated (first on line {seen[run_id]})")
                seen[run_id] = line
                rows.append(row)
    except csv.Error as exc:
        raise AggregateError(f"{path}: malformed CSV: {exc}") from None
    except UnicodeDecodeError as exc:
        raise AggregateError(f"{path}: malformed CSV: not UTF-8 text ({exc.reason} at byte "
                             f"{exc.start})") from None
    except OSError as exc:
        raise AggregateError(f"{path}: cannot read ({exc.strerror or exc})") from None
    swept = [h for h in header if h not in FIXED_COLUMNS and h]
    return rows, swept


def read_study_attrs(directory):
    """The attributes of ``DIR/study.h5`` as a dict (``{}`` if absent or unreadable)."""
    path = os.path.join(directory, "study.h5")
    if not os.path.isfile(path):
        return {}
    try:
        import h5py

        from .reader import _attrs

        with h5py.File(path, "r") as f:
            return _attrs(f)
    except Exception as exc:  # noqa: BLE001 - study.h5 is optional for aggregating
        print(f"warning: {path}: cannot read ({exc}); going on without it", file=sys.stderr)
        return {}


# ------------------------------------------------------------------ tables
def _fmt(v, digits=4):
    if v is None:
        return ""
    if isinstance(v, str):
        return v
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if not math.isfinite(v):
        return ""
    return f"{v:.{digits}g}"


def _csv_value(v):
    if isinstance(v, float):
        return "" if not math.isfinite(v) else repr(v)
    return str(v)


def csv_columns(keys, quantities=tuple(QUANTITIES)):
    """Column order of ``aggregate.csv``."""
    cols = [*keys, "n_runs", "n_complete", "n_failed", "n_missing"]
    for q in quantities:
        cols += [f"{q}_n", f"{q}_mean", f"{q}_std", f"{q}_sem"]
    return cols


def write_csv(groups, keys, path):
    cols = csv_columns(keys)
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(cols)
        for g in groups:
            w.writerow([_csv_value(g[c]) for c in cols])


def markdown_table(groups, keys, quantities=tuple(QUANTITIES)):
    """The groups as a Markdown table: counts, then ``mean ± sem`` of each quantity."""
    head = [*keys, "runs", "complete", "failed", "missing"]
    head += [f"{q} ({QUANTITIES[q]})" if QUANTITIES[q] != "-" else q for q in quantities]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for g in groups:
        cells = [_fmt(g[k]) for k in keys]
        cells += [str(g["n_runs"]), str(g["n_complete"]), str(g["n_failed"]),
                  str(g["n_missing"])]
        for q in quantities:
            mean, sem = g[f"{q}_mean"], g[f"{q}_sem"]
            if not math.isfinite(mean):
                cells.append("-")
            elif math.isfinite(sem):
                cells.append(f"{_fmt(mean)} ± {_fmt(sem, 2)}")
            else:
                cells.append(f"{_fmt(mean)} (n={g[f'{q}_n']})")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


# ------------------------------------------------------------------ figures
def _key_label(key):
    unit = KEY_UNITS.get(key)
    if unit is None:
        try:  # the configuration's own description, e.g. "injection rate (m^3/s)"
            from ..model.config import _SPEC

            desc = _SPEC[key][5]
            unit = desc[desc.index("(") + 1:desc.index(")")] if "(" in desc else "-"
        except (ImportError, KeyError, ValueError, IndexError, AttributeError):
            unit = "-"
    return f"{key} ({unit})"


def _spans(values):
    """True if the values are all positive and span more than :data:`LOG_SPAN`."""
    v = np.asarray([x for x in values if isinstance(x, float) and math.isfinite(x)])
    return v.size >= 2 and bool(np.all(v > 0)) and v.max() / v.min() > LOG_SPAN


_STAT_FIELDS = ("n_runs", "n_complete", "n_failed", "n_missing", "n_points")


def _group_keys(g):
    """The grouping keys of a group dict (what is not a count or a statistic)."""
    stats = {f"{q}_{s}" for q in QUANTITIES for s in ("n", "mean", "std", "sem")}
    return [k for k in g if k not in _STAT_FIELDS and k not in stats]


def _series(groups, x_key):
    """``[(label, [groups])]``: one series per combination of the keys other than x_key."""
    other = [k for k in _group_keys(groups[0]) if k != x_key] if groups else []
    series = {}
    for g in groups:
        label = ", ".join(f"{k} = {_fmt(g[k])}" for k in other)
        series.setdefault(label, []).append(g)
    return list(series.items())


def _draw(ax, groups, quantity, x_key, small=False):
    numeric = all(isinstance(g[x_key], float) for g in groups)
    cats = [] if numeric else sorted({str(g[x_key]) for g in groups})
    series = _series(groups, x_key)
    all_y = []
    for label, members in series:
        pts = [g for g in members if g[f"{quantity}_n"] > 0]
        if not pts:
            continue
        x = [g[x_key] if numeric else cats.index(str(g[x_key])) for g in pts]
        y = [g[f"{quantity}_mean"] for g in pts]
        err = [g[f"{quantity}_sem"] if math.isfinite(g[f"{quantity}_sem"]) else 0.0
               for g in pts]
        all_y += y
        ax.errorbar(x, y, yerr=err, marker="o", ms=4 if small else 5, capsize=3, lw=1.2,
                    label=label or None)
    if numeric and _spans([g[x_key] for g in groups]):
        ax.set_xscale("log")
    if _spans([float(v) for v in all_y]):
        ax.set_yscale("log")
    if not numeric:
        ax.set_xticks(range(len(cats)), cats)
    ax.set_xlabel(_key_label(x_key))
    ax.set_ylabel(f"{quantity} ({QUANTITIES[quantity]})")
    ax.set_title(_DESCRIPTION[quantity], fontsize=10 if small else 11)
    ax.grid(True, alpha=0.3, which="both")
    if len(series) > 1:
        ax.legend(fontsize=7 if small else 8)


def _n_caption(groups, quantities):
    ns = [g[f"{q}_n"] for g in groups for q in quantities if g[f"{q}_n"] > 0]
    if not ns:
        return "no complete runs"
    rng = f"{min(ns)}" if min(ns) == max(ns) else f"{min(ns)}-{max(ns)}"
    return f"mean ± standard error over n = {rng} complete runs per point"


def quantity_figure(groups, quantity, x_key, title=None, path=None, dpi=150):
    """One quantity's mean against ``x_key`` with standard-error bars (a matplotlib Figure);
    log x when the values span more than a factor 100. Saved to ``path`` if given."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6.0, 4.2), layout="constrained")
    ax = fig.add_subplot()
    _draw(ax, groups, quantity, x_key)
    head = f"{title}: {_DESCRIPTION[quantity]}" if title else _DESCRIPTION[quantity]
    ax.set_title(f"{head}\n{_n_caption(groups, (quantity,))}", fontsize=10)
    if path:
        fig.savefig(path, dpi=dpi)
    return fig


def summary_figure(groups, x_key, title=None, path=None, dpi=150):
    """The 2 x 2 figure of :data:`SUMMARY_QUANTITIES` against ``x_key``."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10.0, 7.5), layout="constrained")
    axes = fig.subplots(2, 2)
    for ax, q in zip(axes.flat, SUMMARY_QUANTITIES, strict=True):
        _draw(ax, groups, q, x_key, small=True)
    fig.suptitle(f"{title or ''}\n{_n_caption(groups, SUMMARY_QUANTITIES)}", fontsize=11)
    if path:
        fig.savefig(path, dpi=dpi)
    return fig


# ------------------------------------------------------------------ the command
def aggregate_study(directory, outdir=None, by=None, plots=True, dpi=150, curves=True):
    """Aggregate the study in ``directory``; returns a dict ``groups keys markdown files
    counts``. Raises :class:`AggregateError` on bad input.

    ``curves``: also the disorder statistics of the run files
    (:func:`pnm_petsc.post.disorder.disorder_outputs`: ensemble curves, bursts, and with
    ``by = "Nx"`` finite-size scaling)."""
    rows, swept = read_index(directory)
    if by is not None:
        if by not in swept and by != "point":
            raise AggregateError(f"--by {by}: not a swept key of "
                                 f"{os.path.join(directory, 'index.csv')} (swept: "
                                 f"{', '.join(swept) or 'none'})")
        keys = [by]
    else:
        keys = swept or ["point"]
    counts = {s: sum(r["status"].strip() == s for r in rows) for s in STATUSES}
    if counts["complete"] == 0:
        what = ", ".join(f"{n} {s}" for s, n in counts.items() if n) or "no rows"
        raise AggregateError(f"{os.path.join(directory, 'index.csv')}: no complete runs "
                             f"({what})")
    attrs = read_study_attrs(directory)
    expected = attrs.get("realizations")
    try:
        expected = int(expected) if expected is not None else None
    except (TypeError, ValueError):
        expected = None
    groups = aggregate_rows(rows, keys, expected=expected)
    outdir = directory if outdir is None else outdir
    try:
        os.makedirs(outdir, exist_ok=True)
        files = [os.path.join(outdir, "aggregate.csv")]
        write_csv(groups, keys, files[0])
    except OSError as exc:
        raise AggregateError(f"{outdir}: cannot write ({exc.strerror or exc})") from None
    if plots:
        title = str(attrs.get("name") or os.path.basename(os.path.abspath(directory)))
        x_key = keys[0]
        try:
            for q in QUANTITIES:
                if q in OPTIONAL and not any(g[f"{q}_n"] for g in groups):
                    continue  # an index from before the per-run measures
                p = os.path.join(outdir, f"aggregate-{q}.png")
                quantity_figure(groups, q, x_key, title=title, path=p, dpi=dpi)
                files.append(p)
            p = os.path.join(outdir, "aggregate.png")
            summary_figure(groups, x_key, title=title, path=p, dpi=dpi)
            files.append(p)
        except ImportError as exc:
            raise AggregateError(f"cannot draw the figures: {exc} (install matplotlib, e.g. "
                                 f"Debian's python3-matplotlib); {files[0]} is written") from None
        except OSError as exc:
            raise AggregateError(f"{outdir}: cannot write ({exc.strerror or exc})") from None
    present = [q for q in QUANTITIES if q not in OPTIONAL or any(g[f"{q}_n"] for g in groups)]
    markdown = markdown_table(groups, keys, present)
    if curves:
        from .disorder import disorder_outputs

        title = str(attrs.get("name") or os.path.basename(os.path.abspath(directory)))
        try:
            more, text = disorder_outputs(directory, rows, keys, outdir, title, plots, dpi)
        except ImportError as exc:
            raise AggregateError(f"cannot draw the figures: {exc} (install matplotlib, e.g. "
                                 f"Debian's python3-matplotlib); {files[0]} is written") from None
        except OSError as exc:
            raise AggregateError(f"{outdir}: cannot write ({exc.strerror or exc})") from None
        files += more
        markdown += text
    return {"groups": groups, "keys": keys, "markdown": markdown,
            "files": files, "counts": counts, "expected": expected}


def aggregate_main(argv):
    """``python -m pnm_petsc aggregate DIR [-o OUTDIR] [--by KEY] [--no-plots]``."""
    p = ToolParser(prog="python -m pnm_petsc aggregate",
                description="Mean, standard deviation and standard error of the summary "
                            "values of a study's complete runs, per grid point: a Markdown "
                            "table on stdout, aggregate.csv and figures in OUTDIR.")
    p.add_argument("directory", metavar="DIR", help="study output directory (has index.csv)")
    p.add_argument("-o", "--out", default=None, metavar="OUTDIR",
                   help="where to write aggregate.csv and the figures (default: DIR)")
    p.add_argument("--by", default=None, metavar="KEY",
                   help="group by this swept key only, pooling the others (default: by grid "
                        "point, i.e. every swept key; figures against the first one)")
    p.add_argument("--no-plots", action="store_true", help="write the CSV files only")
    p.add_argument("--no-curves", action="store_true",
                   help="the index's summary values only: no run file is read (no ensemble "
                        "curves, bursts or finite-size scaling)")
    p.add_argument("--dpi", type=int, default=150, help="figure resolution (default 150)")
    try:
        args = p.parse_args(list(argv))
        res = aggregate_study(args.directory, args.out, args.by, plots=not args.no_plots,
                              dpi=args.dpi, curves=not args.no_curves)
    except HelpShown as exc:
        return exc.code
    except (AggregateError, UsageError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    c = res["counts"]
    print(f"{sum(c.values())} runs in {os.path.join(args.directory, 'index.csv')}: "
          + ", ".join(f"{n} {s}" for s, n in c.items())
          + (f"; {res['expected']} realizations per point" if res["expected"] else ""))
    print(f"grouped by {', '.join(res['keys'])}; mean ± standard error of the complete runs")
    print()
    print(res["markdown"])
    print()
    for g in res["groups"]:
        if g["n_failed"] or g["n_missing"]:
            where = ", ".join(f"{k} = {_fmt(g[k])}" for k in res["keys"])
            total = g["n_complete"] + g["n_failed"] + g["n_missing"]
            print(f"{where}: {g['n_failed']} failed, {g['n_missing']} missing (of {total})")
    for f in res["files"]:
        print(f"wrote {f}")
    return EXIT_OK


if __name__ == "__main__":
    sys.exit(aggregate_main(sys.argv[1:]))
