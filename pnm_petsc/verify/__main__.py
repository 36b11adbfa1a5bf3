"""``mpiexec -n 2 python -m pnm_petsc.verify [--out DIR] [--quick] [--only CHECK,...]``.

Runs the checks in groups (``GROUPS``: the runs of a group's checks share one farm over
the ranks, so a short check's idle tail is filled; then rank 0 evaluates each check),
rewriting ``DIR/REPORT.md``, ``DIR/results.json`` and ``DIR/figures/`` after every check,
so an interrupted run keeps what it finished. With ``--only`` the checks not named stay in
the report as the last run of the same mode left them, marked with its commit and date.
PETSc options (single dash) are passed on to PETSc. Exit status: 0 when the report is
written (failing checks are findings, written into it), 1 with ``--strict`` if some check
fails, 2 bad input.
"""

import argparse
import dataclasses
import importlib
import os
import sys
import time
import traceback

from ..running.entry import collective_main, split_petsc_args
from .report import CheckResult, kept_checks, write_report
from .sizes import ESTIMATE_MIN, sizes

CHECKS = ("ip", "fingering", "regimes", "publication", "lab", "conservation", "steprule",
          "faster")
#: Checks whose runs share a farm; conservation comes last (it judges every run's volume).
GROUPS = (("ip", "regimes", "lab"), ("fingering",), ("steprule",), ("faster",),
          ("publication", "conservation"))


def parse(argv):
    """The command line: ``(args, petsc_args)``."""
    ours, petsc = split_petsc_args(list(argv))
    p = argparse.ArgumentParser(prog="python -m pnm_petsc.verify",
                                description="Verification and validation report (issue #8).")
    p.add_argument("--out", default=os.path.join("runs", "verification"),
                   help="output directory (default runs/verification)")
    p.add_argument("--quick", action="store_true",
                   help="reduced sizes: the machinery in a few minutes, not a verification")
    p.add_argument("--strict", action="store_true",
                   help="exit with status 1 if any check fails")
    p.add_argument("--only", default="", metavar="CHECK,...",
                   help=f"run only these checks, of: {', '.join(CHECKS)}")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="a configuration key for every run of the checks, over the checks' "
                        "own (e.g. pore_volume=deformed; write the report elsewhere, --out)")
    args = p.parse_args(ours)
    from ..model.config import Config, ConfigError, parse_override

    try:
        args.overrides = dict(parse_override(item) for item in args.set)
        Config.from_dict(args.overrides)  # checked before MPI work starts
    except (ConfigError, ValueError) as exc:
        p.error(f"--set: {exc}")
    only = [c.strip() for c in args.only.split(",") if c.strip()]
    bad = [c for c in only if c not in CHECKS]
    if bad:
        p.error(f"unknown check(s) {', '.join(bad)}; known: {', '.join(CHECKS)}")
    args.checks = [c for c in CHECKS if c in only] if only else list(CHECKS)
    return args, petsc


def _mode(args):
    return "quick (reduced sizes: a test of the machinery, not the verification)" \
        if args.quick else "full"


def _meta(args, world, wall):
    from petsc4py import PETSc

    from ..running.provenance import _git_commit, now

    mode = _mode(args)
    if args.overrides:
        mode += "; every run with " + ", ".join(f"{k} = {v}" for k, v in args.overrides.items())
    return dict(title="pnm_petsc verification and validation report (issue #8)", mode=mode,
                ranks=world.size, commit=_git_commit()[:12], date=now(), wall_s=wall,
                petsc_options=" ".join(f"-{k} {v}".rstrip() for k, v in
                                       sorted(PETSc.Options().getAll().items())),
                checks=args.checks, sizes={c: sizes(args.quick)[c] for c in args.checks},
                estimate_min={c: ESTIMATE_MIN[c] for c in args.checks},
                notes=["Each check lists its criteria with the measured values; PASS/FAIL "
                       "lines are judged against criteria fixed before the runs, INFO lines "
                       "report findings. A failing physics check is a finding about the "
                       "model or the code, not something tuned away.",
                       "Estimated wall minutes of the full run on 2 cores: " + ", ".join(
                           f"{c} {ESTIMATE_MIN[c]:g}" for c in args.checks)
                       + f" (total {sum(ESTIMATE_MIN[c] for c in args.checks):g})."])


def run(args):
    """Run the checks (collective); returns the exit status."""
    from mpi4py import MPI

    from .farm import run_tasks

    world = MPI.COMM_WORLD
    root = world.rank == 0
    figdir = os.path.join(args.out, "figures")
    if root:
        os.makedirs(figdir, exist_ok=True)
    world.Barrier()
    t_start, done, volume, extra = time.perf_counter(), [], [], {}
    table = sizes(args.quick)
    # with --only, the other checks of the report already in --out stay in it (marked)
    kept, kept_extra = kept_checks(args.out, args.checks, _mode(args)) if root and set(
        args.checks) != set(CHECKS) else ([], {})
    for group in GROUPS:
        names = [c for c in group if c in args.checks]
        if not names:
            continue
        mods = {c: importlib.import_module(f".check_{c}", __package__) for c in names}
        t0 = time.perf_counter()
        tasks = []
        for name in names:
            if root:
                print(f"[verify] check {name}: {mods[name].TITLE} ...", flush=True)
            tasks += [dataclasses.replace(t, key=f"{name}:{t.key}", cfg=None if t.cfg is None
                                          else {**t.cfg, **args.overrides})
                      for t in mods[name].plan(dict(table[name]))]
        per_check = {name: {} for name in names}
        for key, res in run_tasks(tasks, label="+".join(names)).items():
            name, _, res["key"] = key.partition(":")
            per_check[name][res["key"]] = res
        for name in names:
            if not root:
                continue
            chk = _evaluate(name, mods[name], dict(table[name]), per_check[name], figdir,
                            volume, extra)
            chk.wall_s = time.perf_counter() - t0
            done.append(chk)
            md, _ = write_report(args.out, sorted(done + kept,
                                                  key=lambda c: CHECKS.index(c.name)),
                                 _meta(args, world, time.perf_counter() - t_start),
                                 {**kept_extra, **extra})
            print(f"[verify] check {name}: {'PASS' if chk.passed else 'FAIL'} "
                  f"({chk.wall_s:.1f} s into its group); report {md}", flush=True)
        world.Barrier()
    failed = world.bcast(sum(not c.passed for c in done) if root else None)
    if root:
        print(f"[verify] {len(done) - failed} of {len(done)} checks pass "
              f"({time.perf_counter() - t_start:.0f} s); {os.path.join(args.out, 'REPORT.md')}",
              flush=True)
    return 1 if failed and args.strict else 0


def _evaluate(name, mod, sz, results, figdir, volume, extra):
    """Judge one check (rank 0); ``volume`` and ``extra`` gather what later checks use."""
    sizes_used = dict(sz)
    volume += [(name, k, r["summary"]["volume_error_max"]) for k, r in results.items()
               if r.get("summary", {}).get("volume_error_max") is not None]
    if name == "conservation":
        sz["volume_errors"] = list(volume)
    try:
        chk = mod.evaluate(results, sz, figdir)
    except Exception as exc:  # noqa: BLE001 - a broken evaluation fails its check only
        chk = CheckResult(name, mod.TITLE, error=f"{type(exc).__name__}: {exc}")
        traceback.print_exc()
    chk.numbers["sizes"] = sizes_used
    chk.numbers["task_wall_s"] = {k: r.get("wall_s") for k, r in results.items()}
    if name == "conservation":
        extra["fill_batch"] = dict(
            network=f"{sz['N_fb']} x {sz['N_fb']}", seed=0, stop="percolation",
            case="uncoupled (case A with mechanics = false)", ranks=1,
            rows=chk.numbers.get("fill_batch", []))
    return chk


def main(argv=None):
    """Entry point: parse, initialise PETSc, run; any uncaught error aborts every rank."""
    args, petsc = parse(sys.argv[1:] if argv is None else argv)
    return collective_main(lambda: run(args), petsc)


if __name__ == "__main__":
    sys.exit(main())
