"""One run on a communicator, from configuration to published run file.

Shared by ``python -m pnm_petsc run`` (on ``COMM_WORLD``) and the study farm (on a
sub-communicator per group). Needs PETSc initialised by the caller.
"""

import os
import sys
from dataclasses import dataclass, field

from ..model.errors import EXIT_CHECKPOINTED, EXIT_OK, EXIT_RUN_FAILED, PnmError
from ..solver.driver import EveryStep, RunDriver
from ..solver.simulation import Simulation
from .control import Interrupted, RunControl
from .output import RunWriter
from .progress import Progress, summary_table
from .provenance import provenance


@dataclass
class Outcome:
    """How a run ended: exit status, summary (if any) and error text."""

    status: int
    summary: dict = field(default_factory=dict)
    error: str = ""
    #: The exception that ended a failed or checkpointed run (the Python API re-raises it).
    exception: BaseException | None = None


def execute(cfg, out, comm, restart=None, progress_every=5.0, argv=(), verbose=True,
            signals=None, progress=None):
    """Run ``cfg`` on ``comm`` writing ``out`` (collective); returns an :class:`Outcome`.

    Parameters
    ----------
    cfg : Config
    out : str
        Run file to write.
    comm : PETSc.Comm
        The run's communicator (any sub-communicator).
    restart : str, optional
        Checkpointed run file to continue from.
    progress_every : float
        Seconds between progress lines (0: none).
    argv : sequence of str
        The command line, for the provenance.
    verbose : bool
        Print the banner and the summary table (on the communicator's rank 0).
    signals : RunControl, optional
        A control whose signal flag is shared (the farm installs one handler for all runs).
    progress : callable or observer, optional
        ``progress(sim)`` after every step, or an observer of the run driver (with
        ``after_step``), instead of the progress lines.
    """
    mpi = comm.tompi4py()
    root = mpi.rank == 0
    if progress is None:
        progress = Progress(progress_every if verbose else 0, root)
    elif not hasattr(progress, "after_step"):
        progress = EveryStep(progress)
    sim = Simulation(cfg, comm)
    driver = RunDriver(sim)
    writer, clean = None, True
    try:
        if restart:
            driver.restore(restart)
            mpi.Barrier()  # everyone has read the checkpoint before it is copied over
        if restart and sim.done():
            if root and verbose:
                print(f"{restart}: nothing to do, the run already meets stop = {cfg.stop}")
            return Outcome(EXIT_OK, sim.summary())
        prov = provenance(mpi, list(argv), restart)
        writer = RunWriter(out, sim, provenance=prov, resume_from=restart)
        control = RunControl(writer, cfg.checkpoint_every_s, mpi, shared=signals)
        # snapshots to the writer; after a step, progress, then checkpoints and signals
        driver.observers += [writer, progress, control]
        if signals is None:
            control.install()
        if root and verbose:
            what = f"continuing {restart} from step {sim.step}" if restart else "starting"
            print(f"pnm_petsc: {cfg.name}, {cfg.Nx} x {cfg.Ny} pores on {mpi.size} rank(s), "
                  f"{what}, stop at {cfg.stop}; writing {out}", flush=True)
        try:
            summary = driver.run()
        except Interrupted as exc:
            writer.abandon(remove=True)
            if root and verbose:
                print(f"{exc}\nresume with: {resume_command(out, mpi.size)}",
                      file=sys.stderr, flush=True)
            return Outcome(EXIT_CHECKPOINTED, sim.summary(final=False), str(exc), exc)
        except PnmError as exc:
            # Raised on every rank together (the solvers' decisions are collective).
            summary = sim.summary()
            error = stop_text(sim, exc)
            writer.finish(driver, summary, status="failed", error=error)
            if root and verbose:
                print(f"{error}\n(the run file {out} records the steps done)",
                      file=sys.stderr)
            return Outcome(EXIT_RUN_FAILED, summary, error, exc)
        finally:
            control.uninstall()
        writer.finish(driver, summary)
        if root and verbose:
            print(summary_table(cfg, summary, sim.record), flush=True)
        if root:
            write_xdmf_quietly(out, verbose)
        return Outcome(EXIT_OK, summary)
    except Exception:
        # An unexpected error, maybe on this rank alone: with other ranks, which may be
        # waiting in a collective, nothing collective (freeing the solvers is); the caller
        # aborts every rank.
        clean = mpi.size == 1
        if clean and writer is not None:
            writer.abandon()  # closed, so that the caller can record the crash in it
        raise
    finally:
        if clean:
            sim.destroy()


def stop_text(sim, exc):
    """What a run that stopped on ``exc`` says, first the line to act on, then the evidence.

    Parameters
    ----------
    sim : Simulation
        The run, at the step that stopped.
    exc : PnmError
        Why; its ``headline``, when it has one, is the first line.

    Returns
    -------
    str
        ``"error at step N, t = T s: <headline>"`` and the evidence on the next line, or
        the message alone on one line.
    """
    where = f"error at step {sim.step}, t = {sim.t:.6g} s"
    if exc.headline:
        return f"{where}: {exc.headline}\ndetails: {exc}"
    return f"{where}: {exc}"


def write_xdmf_quietly(out, verbose=True):
    """ParaView file next to the run file; a failure here costs the run nothing."""
    from ..post.xdmf import write_xdmf

    try:
        path = write_xdmf(out)
        if verbose:
            print(f"ParaView: {path}", flush=True)
    except (OSError, ValueError, KeyError) as exc:
        print(f"warning: no XDMF file written for {out}: {exc} (retry with "
              f"'python -m pnm_petsc xdmf {out}')", file=sys.stderr)


def resume_command(out, ranks, environ=None):
    """How to continue a checkpointed run, for the launcher it ran under.

    Parameters
    ----------
    out : str
        The run file.
    ranks : int
        Ranks of the run.
    environ : mapping, optional
        The environment (default ``os.environ``); ``SLURM_JOB_ID`` means a SLURM job.
    """
    environ = os.environ if environ is None else environ
    if environ.get("SLURM_JOB_ID"):
        return (f"srun -n {ranks} python -m pnm_petsc --restart {out} (in a SLURM "
                "allocation; runs/cluster/slurm-run.sh requeues itself, or by hand: "
                "sbatch [the same options] runs/cluster/slurm-run.sh 1)")
    return f"mpiexec -n {ranks} python -m pnm_petsc --restart {out}"

