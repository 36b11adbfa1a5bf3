"""Fault injection for the tests, from outside the package: a launcher of ``pnm_petsc``, and
the same faults in-process.

    python tests/inject.py [--signal-at-step N] [--fault RANK:STEP[:NAME]] -- -m pnm_petsc ...

Both wrap the run control's per-step call (:meth:`RunControl.after_step`) before the run
starts: ``--signal-at-step N`` acts as if SIGUSR1 arrived after step N (a checkpoint and a
stop at the next checkpointable step, whatever the machine's speed); ``--fault`` raises a
RuntimeError on one rank after step STEP (of the run named NAME only, if given), the
unexpected crash the farm and the entry point must contain. The production code has no
hook for either.
"""

import argparse
import contextlib
import os
import runpy
import signal
import sys


def _parse(argv):
    p = argparse.ArgumentParser(prog="tests/inject.py")
    p.add_argument("--signal-at-step", type=int, default=None)
    p.add_argument("--fault", default=None, metavar="RANK:STEP[:NAME]")
    if "--" not in argv:
        p.error("give the command after --")
    cut = argv.index("--")
    return p.parse_args(argv[:cut]), argv[cut + 1:]


def install(signal_at=None, fault=None):
    """Wrap the run control's per-step call with the requested faults; returns the original
    (to put back with :func:`uninstall`)."""
    from pnm_petsc.running import control

    rank_step_name = None
    if fault:
        parts = fault.split(":")
        rank_step_name = (int(parts[0]), int(parts[1]), parts[2] if len(parts) > 2 else None)
    original = control.RunControl.after_step

    def after_step(self, driver):
        sim = driver.sim
        if rank_step_name is not None:
            rank, step, name = rank_step_name
            if self.mpi.rank == rank and sim.step == step and name in (None, sim.cfg.name):
                raise RuntimeError(f"injected fault on rank {rank} at step {step}")
        if signal_at is not None and sim.step == signal_at:
            self.signum = signal.SIGUSR1
        return original(self, driver)

    control.RunControl.after_step = after_step
    return original


def uninstall(original):
    """Put back the run control's own per-step call."""
    from pnm_petsc.running import control

    control.RunControl.after_step = original


@contextlib.contextmanager
def faults(signal_at=None, fault=None):
    """The faults of :func:`install` for the runs inside a ``with`` block (in-process)."""
    original = install(signal_at, fault)
    try:
        yield
    finally:
        uninstall(original)


def command(*args, signal_at=None, fault=None):
    """``[python, tests/inject.py, options..., --, *args]`` for a subprocess."""
    opts = [] if signal_at is None else ["--signal-at-step", str(signal_at)]
    opts += [] if fault is None else ["--fault", fault]
    return [sys.executable, os.path.abspath(__file__), *opts, "--", *args]


def main(argv):
    opts, cmd = _parse(argv)
    if cmd[:1] != ["-m"]:
        # not a module run (a script on stdin, say): Python as it is, no faults
        os.execv(sys.executable, [sys.executable, *cmd])
    install(opts.signal_at_step, opts.fault)
    sys.argv = [cmd[1], *cmd[2:]]
    runpy.run_module(cmd[1], run_name="__main__", alter_sys=True)


if __name__ == "__main__":
    sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    main(sys.argv[1:])
