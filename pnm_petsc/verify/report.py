"""Check results and the report: ``REPORT.md`` (Markdown) and ``results.json``.

Pure Python: a :class:`CheckResult` per check holds its criteria (each PASS, FAIL or
INFO), text, tables, figures and the measured numbers; :func:`write_report` writes both
files. A check passes when it has criteria and every PASS/FAIL criterion passes.
"""

import json
import math
import os
import re
from dataclasses import dataclass, field

import numpy as np

__all__ = ["Criterion", "CheckResult", "write_report", "kept_checks", "md_table", "cell", "fmt",
           "to_jsonable"]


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
    #: set on a check kept from an earlier report (``--only``): its section as it was, and
    #: the commit and date of the run that made it
    kept: str = ""
    commit: str = ""
    date: str = ""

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
    if chk.kept:
        return out + [f"*Not re-run: kept from the report of commit `{chk.commit}`, "
                      f"{chk.date}.*", "", chk.kept.strip(), ""]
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
    kept = [c for c in checks if c.kept]
    if kept:
        lines += ["Not re-run in this invocation (`--only`), kept from earlier reports: " +
                  ", ".join(f"{c.name} (commit `{c.commit}`, {c.date})" for c in kept) + ".",
                  ""]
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
                     setup=c.setup, numbers=c.numbers, kept=bool(c.kept),
                     commit=c.commit or meta.get("commit", ""),
                     date=c.date or meta.get("date", ""),
                     criteria=[dict(label=x.label, criterion=x.criterion, measured=x.measured,
                                    passed=x.passed) for x in c.criteria])
        for c in checks}, **(extra or {}))
    js = os.path.join(out_dir, "results.json")
    with open(js, "w") as fh:
        json.dump(to_jsonable(data), fh, indent=1, allow_nan=False)
    return md, js


def kept_checks(out_dir, rerun, mode=None):
    """The checks of the report in ``out_dir`` that are not in ``rerun``, to keep.

    Each comes back as a :class:`CheckResult` with its criteria, numbers and wall time from
    ``results.json`` and its section of ``REPORT.md`` verbatim (:attr:`CheckResult.kept`),
    so ``--only`` re-runs some checks and the report keeps the others, marked with the
    commit and date they were run at. Returns ``([], {})`` when there is no report or
    its mode is not ``mode`` (a quick report is no part of a full one); also the
    top-level extras of ``results.json`` (``fill_batch``).
    """
    js, md = os.path.join(out_dir, "results.json"), os.path.join(out_dir, "REPORT.md")
    if not (os.path.exists(js) and os.path.exists(md)):
        return [], {}
    with open(js) as fh:
        data = json.load(fh)
    with open(md) as fh:
        sections = _sections(fh.read())
    meta, out = data.get("meta", {}), []
    if mode is not None and meta.get("mode") != mode:
        return [], {}
    for name, c in data.get("checks", {}).items():
        if name in rerun or c.get("title") not in sections:
            continue
        chk = CheckResult(name, c["title"], setup=c.get("setup", ""),
                          numbers=c.get("numbers", {}), error=c.get("error", ""),
                          kept=sections[c["title"]],
                          commit=c.get("commit") or meta.get("commit", "?"),
                          date=c.get("date") or meta.get("date", "?"))
        chk.wall_s = float("nan") if c.get("wall_s") is None else c["wall_s"]
        chk.criteria = [Criterion(x["label"], x["criterion"], x["measured"], x["passed"])
                        for x in c.get("criteria", [])]
        out.append(chk)
    extra = {k: v for k, v in data.items() if k not in ("meta", "checks")}
    return out, extra


def _sections(text):
    """``{title: body}`` of the numbered ``## k. title: RESULT`` sections of a report
    (a kept section's own "not re-run" line dropped: it is written again)."""
    out, title, body = {}, None, []
    for line in text.splitlines():
        m = re.match(r"## \d+\. (.*): (\*\*PASS\*\*|\*\*FAIL\*\*|INFO)$", line)
        if m:
            if title is not None:
                out[title] = "\n".join(body)
            title, body = m.group(1), []
        elif title is not None and not line.startswith("*Not re-run: kept from"):
            body.append(line)
    if title is not None:
        out[title] = "\n".join(body)
    return out
