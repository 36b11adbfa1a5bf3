"""What every MPI entry point shares: argument splitting, the launcher's rank before MPI
starts, and the wrapper that initialises PETSc and never leaves ranks waiting.

``python -m pnm_petsc`` (run and study) and ``python -m pnm_petsc.verify`` all go through
:func:`collective_main`; it is the only place outside a caller's own script where
``petsc4py.init`` is called.
"""

import os
import sys
import time
import traceback

from ..model.cmdline import is_number, split_petsc_args

_RANK_VARS = ("OMPI_COMM_WORLD_RANK", "PMI_RANK", "PMIX_RANK", "MV2_COMM_WORLD_RANK",
              "SLURM_PROCID")


def rank_from_env():
    """This process's MPI rank, read from the launcher's environment (MPI is not started).

    Used to print a bad-input message once before any MPI call; 0 when not launched by
    an MPI launcher.
    """
    for var in _RANK_VARS:
        if var in os.environ:
            try:
                return int(os.environ[var])
            except ValueError:
                pass
    return 0


def init_petsc(petsc_args=()):
    """``petsc4py.init`` with these options, unless PETSc is already initialised.

    Returns
    -------
    bool
        True if this call initialised PETSc (the options were taken).
    """
    import petsc4py

    if _petsc_initialised():
        return False
    petsc4py.init([sys.argv[0]] + list(petsc_args))
    return True


def _petsc_initialised():
    mod = sys.modules.get("petsc4py.PETSc")
    return mod is not None and bool(mod.Sys.isInitialized())


def quiet_broken_pipe():
    """After stdout's reader went away (``... | head``): send the rest to /dev/null, so the
    interpreter's final flush does not print a second traceback."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except OSError:
        pass


def collective_main(func, petsc_args=()):
    """Initialise PETSc with ``petsc_args``, run ``func()`` on every rank, return its status.

    Any exception on any rank prints its traceback once (with the rank) and aborts every
    rank of ``COMM_WORLD``: a failure on one rank must never leave the others waiting in
    a collective. A closed stdout (``| head``) ends the command quietly.
    """
    init_petsc(petsc_args)
    from mpi4py import MPI

    world = MPI.COMM_WORLD
    try:
        status = func()
        sys.stdout.flush()  # a closed reader is caught here, not at interpreter exit
        return status
    except BrokenPipeError:
        quiet_broken_pipe()
        if world.size > 1:
            world.Abort(1)
        return 1
    except Exception:  # noqa: BLE001 - any other failure must not leave ranks waiting
        sys.stderr.write(f"[rank {world.rank}] " + traceback.format_exc())
        sys.stderr.flush()
        time.sleep(0.2)  # lets the launcher forward the traceback before the abort
        world.Abort(1)
    return 1


__all__ = ["rank_from_env", "split_petsc_args", "is_number", "init_petsc",
           "collective_main", "quiet_broken_pipe"]
