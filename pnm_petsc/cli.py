"""Command line: ``python -m pnm_petsc [run] [CASE.toml] [--set k=v] [--out F] [-petsc_opts]``.

Arguments are split and the configuration validated before MPI or PETSc is touched, so a
bad input costs nothing and exits with status 2 on every rank (printed once).
"""

import argparse
import os
import sys

from .model.config import ConfigError, describe_fields, resolve
from .model.errors import EXIT_BAD_INPUT, EXIT_OK
from .running.entry import collective_main, quiet_broken_pipe, rank_from_env, split_petsc_args
from .running.outpath import check_out
from .solver.checkpoint import restart_config

USAGE = """\
python -m pnm_petsc [run] [CASE.toml] [--set KEY=VALUE ...] [--out RUN.h5] [PETSc options]
       python -m pnm_petsc --restart RUN.h5 [--set stop=pv:2]
       python -m pnm_petsc info|plot|compare|regimes|xdmf RUN.h5 ...
       mpiexec -n 2 python -m pnm_petsc study runs/studies/disorder-small.toml
       python -m pnm_petsc aggregate runs/out/disorder-small
       mpiexec -n 2 python -m pnm_petsc run runs/cases/A.toml --set lam=0.5 \\
           -pressure_ksp_type cg -pressure_pc_type hypre -log_view"""

EPILOG = """\
PETSc options go on the same command line (after the case file): the pressure solver reads
the prefix -pressure_ (a KSP: -pressure_ksp_type, -pressure_pc_type, -pressure_ksp_monitor),
the mechanics solver -mech_ (a SNES: -mech_snes_monitor, -mech_snes_linesearch_type,
-mech_snes_test_jacobian, -mech_ksp_type); -log_view profiles the run.

Configuration keys (TOML case files and --set; MODEL.md names):
"""


def build_parser():
    """The argument parser of ``python -m pnm_petsc``."""
    p = argparse.ArgumentParser(
        prog="python -m pnm_petsc", usage=USAGE,
        description="Viscous injection into a soft, disordered porous medium: a pore network "
                    "coupled to a block-spring solid, on PETSc.",
        epilog=EPILOG + describe_fields(), formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("command", nargs="?", default="run", choices=("run", "info"),
                   help="run a case (default) or print a run file's summary")
    p.add_argument("target", nargs="?", default=None,
                   help="case file for 'run' (default: case A on 80 x 80), run file for 'info'")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a configuration key (repeatable)")
    p.add_argument("--out", default=None,
                   help="run file to write (default: runs/out/<name>.h5)")
    p.add_argument("--restart", default=None, metavar="RUN.h5",
                   help="continue the run checkpointed in RUN.h5 (same or other rank count); "
                        "only run-control keys may be --set")
    p.add_argument("--progress", type=float, default=5.0, metavar="SECONDS",
                   help="seconds between progress lines on rank 0 (0: none)")
    p.add_argument("--version", action="store_true", help="print the version and exit")
    return p


#: Post-processing commands: ``module:function`` taking the remaining arguments.
TOOLS = {
    "plot": "post.plotting:plot_main",
    "compare": "post.plotting:compare_main",
    "regimes": "post.plotting:regimes_main",
    "xdmf": "post.xdmf:xdmf_main",
    "study": "running.study:study_main",
    "aggregate": "post.aggregate:aggregate_main",
}


def main(argv=None):
    """Entry point; returns the exit status. A closed stdout (``| head``) ends it quietly."""
    try:
        try:
            status = _main(sys.argv[1:] if argv is None else list(argv))
        except SystemExit as exc:  # argparse: --help, usage errors
            status = exc.code
        # A pipe's stdout is block-buffered: flush here, where a closed reader is caught,
        # not at interpreter exit, where Python can only print "Exception ignored".
        sys.stdout.flush()
        return status
    except BrokenPipeError:
        quiet_broken_pipe()
        return 1


def _main(argv):
    if argv and argv[0] in TOOLS:
        import importlib

        module, func = TOOLS[argv[0]].split(":")
        return getattr(importlib.import_module(f".{module}", __package__), func)(argv[1:])
    ours, petsc_args = split_petsc_args(argv)
    args = build_parser().parse_args(ours)
    root = rank_from_env() == 0
    if args.version:
        from .model.version import __version__

        if root:
            print(__version__)
        return EXIT_OK
    if args.command == "info":
        from .post.info import print_info

        return print_info(args.target)
    try:
        if args.restart:
            if args.target:
                raise ConfigError(None, "give either a case file or --restart, not both")
            cfg = restart_config(args.restart, args.overrides)
            out = args.out or args.restart
        else:
            cfg = resolve(args.target, args.overrides)
            out = args.out or os.path.join("runs", "out", f"{cfg.name}.h5")
        check_out(out, cfg)
    except ConfigError as exc:
        if root:
            print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    return _run(cfg, out, petsc_args, args.progress, args.restart, argv)


def _run(cfg, out, petsc_args, progress_every, restart, argv):
    def go():
        from petsc4py import PETSc

        from .running.runner import execute

        return execute(cfg, out, PETSc.COMM_WORLD, restart, progress_every, argv).status

    return collective_main(go, petsc_args)
