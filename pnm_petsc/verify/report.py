"""Check results and the report: ``REPORT.md`` (Markdown) and ``results.json``.

Pure Python: a :class:`CheckResult` per check holds its criteria (each PASS, FAIL or
INFO), text, tables, figures and the measured numbers; :func:`write_report` writes both
files. A check passes when it has criteria and every PASS/FAIL criterion passes.
"""

import json
import math
import os
from dataclasses import dataclass, field

import numpy as np

__all__ = ["Criterion", "CheckResult", "write_report", "md_table", "cell", "fmt", "to_jsonable"]


@dataclass
class Criterion:
    """One criterion: what is required, what was measured, whether it holds.

    ``passed`` None marks an informational line (a finding reported, not judged).
    """

    label: str
    criterion: str
    measured: str
    passed: bool | None


@dataclass
class CheckResult:
    """The outcome of one check."""

    name: str
    title: str
    criteria: list = field(default_factory=list)
    text: list = field(default_factory=list)
    figures: list = field(default_factory=list)  # (relative path, caption)
    numbers: dict = field(default_factory=dict)
    setup: str = ""
    wall_s: float = float("nan")
    error: str = ""

    def add(self, label, criterion, measured, passed):
        """Append a :class:`Criterion` (``passed`` None: INFO) and return it."""
        c = Criterion(label, criterion, measured, None if passed is None else bool(passed))
        self.criteria.append(c)
        return c

    @property
    def passed(self):
        judged = [c.passed for c in self.criteria if c.passed is not None]
        return bool(judged) and all(judged) and not self.error


def fmt(v, digits=3):
    """A number for the report: ``nan`` as n/a, 3 significant digits, ints as ints."""
    if v is None:
        return "n/a"
    if isinstance(v, (bool, np.bool_)):
        return "yes" if v else "no"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    try:
        x = float(v)
    except (TypeError, ValueError):
        return str(v)
    if not math.isfinite(x):
        return "n/a" if math.isnan(x) else ("inf" if x > 0 else "-inf")
    if x != 0 and (abs(x) < 1e-3 or abs(x) >= 1e5):
        return f"{x:.{digits - 1}e}"
    return f"{x:.{digits}g}"


def cell(text):
    """Text for a Markdown table cell (pipes escaped, no line breaks)."""
    return str(text).replace("|", "\\|").replace("\n", " ")


def md_table(header, rows):
    """A Markdown table (cells formatted with :func:`fmt` unless already strings)."""
    cells = [[cell(c if isinstance(c, str) else fmt(c)) for c in row] for row in rows]
    lines = ["| " + " | ".join(cell(h) for h in header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(row) + " |" for row in cells]
    return "\n".join(lines)


def _word(passed):
    return {True: "**PASS**", False: "**FAIL**", None: "INFO"}[passed]


def to_jsonable(x):
    """Numbers, arrays and nested containers as JSON values (non-finite floats as null)."""
    if isinstance(x, dict):
        return {str(k): to_jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [to_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return to_jsonable(x.tolist())
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (int, np.integer)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        return float(x) if math.isfinite(x) else None
    return x if x is None or isinstance(x, str) else str(x)


def _summary_line(k, chk):
    judged = [c for c in chk.criteria if c.passed is not None]
    if len(judged) <= 4:
        crit = "; ".join(f"{c.label}: {c.criterion} → {c.measured}"
                         + ("" if c.passed else " ✗") for c in judged)
    else:
        bad = [c for c in judged if not c.passed]
        crit = f"{len(judged) - len(bad)} of {len(judged)} criteria met"
        crit += "".join(f"; ✗ {c.label}: {c.criterion} → {c.measured}" for c in bad)
        crit += "; met: " + ", ".join(c.label for c in judged if c.passed)
    crit = crit or chk.error or "no criterion evaluated"
    return (f"| {k} | {chk.title} | {_word(chk.passed)} | {cell(crit)} | "
            f"{fmt(chk.wall_s / 60.0, 2)} |")


def _section(k, chk):
    out = [f"## {k}. {chk.title}: {_word(chk.passed)}", ""]
    if chk.setup:
        out += [f"*Set-up:* {chk.setup}", ""]
    if chk.error:
        out += [f"**Error:** `{chk.error}`", ""]
    if chk.criteria:
        out += ["| | item | criterion | measured |", "|---|---|---|---|"]
        out += [f"| {_word(c.passed)} | {cell(c.label)} | {cell(c.criterion)} | "
                f"{cell(c.measured)} |" for c in chk.criteria]
        out.append("")
    for block in chk.text:
        out += [block, ""]
    for path, caption in chk.figures:
        out += [f"![{caption}]({path})", "", f"*{caption}*", ""]
    out += [f"Wall time of this check: {fmt(chk.wall_s, 3)} s.", ""]
    return out


def write_report(out_dir, checks, meta, extra=None):
    """Write ``REPORT.md`` and ``results.json`` into ``out_dir``.

    Parameters
    ----------
    out_dir : str
    checks : list of CheckResult
        In report order (numbered from 1).
    meta : dict
        ``title``, ``mode``, ``ranks``, ``commit``, ``date``, ``wall_s``, ``notes`` (list).
    extra : dict, optional
        Top-level entries of ``results.json`` (e.g. ``fill_batch``).

    Returns
    -------
    (str, str)
        The two paths.
    """
    os.makedirs(out_dir, exist_ok=True)
    n_pass = sum(c.passed for c in checks)
    lines = [f"# {meta.get('title', 'Verification and validation report')}", "",
             f"Mode **{meta.get('mode', '?')}**, {meta.get('ranks', '?')} rank(s), "
             f"commit `{meta.get('commit', '?')}`, {meta.get('date', '')}; total wall time "
             f"{fmt(meta.get('wall_s', float('nan')) / 60.0, 3)} min"
             + (f", PETSc options `{meta['petsc_options']}`" if meta.get("petsc_options")
                else "") + f". **{n_pass} of {len(checks)} checks pass.**", ""]
    for note in meta.get("notes", []):
        lines += [note, ""]
    lines += ["| # | check | result | criteria → measured (✗: not met) | wall (min) |",
              "|---|---|---|---|---|"]
    lines += [_summary_line(k, c) for k, c in enumerate(checks, 1)]
    lines.append("")
    for k, chk in enumerate(checks, 1):
        lines += _section(k, chk)
    md = os.path.join(out_dir, "REPORT.md")
    with open(md, "w") as fh:
        fh.write("\n".join(lines))
    data = dict(meta=meta, checks={
        c.name: dict(title=c.title, passed=c.passed, wall_s=c.wall_s, error=c.error,
                     setup=c.setup, numbers=c.numbers,
                     criteria=[dict(label=x.label, criterion=x.criterion, measured=x.measured,
                                    passed=x.passed) for x in c.criteria])
        for c in checks}, **(extra or {}))
    js = os.path.join(out_dir, "results.json")
    with open(js, "w") as fh:
        json.dump(to_jsonable(data), fh, indent=1, allow_nan=False)
    return md, js
