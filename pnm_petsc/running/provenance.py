"""Where a run file came from: versions, command line, PETSc options, ranks, hosts, times."""

import datetime
import os
import socket
import subprocess
import sys

from ..model.version import __version__


def _git_commit():
    here = os.path.dirname(os.path.abspath(__file__))
    try:
        out = subprocess.run(["git", "-C", here, "rev-parse", "HEAD"], capture_output=True,
                             text=True, timeout=5, check=False)
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return out.stdout.strip() if out.returncode == 0 else "unknown"


def now():
    """UTC time as ISO 8601."""
    return datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")


def provenance(mpi, argv, restart=None):
    """Attributes for ``/provenance`` (collective: identical on every rank)."""
    hosts = sorted(set(mpi.allgather(socket.gethostname())))
    info = None
    if mpi.rank == 0:
        import h5py
        import mpi4py
        import numpy
        import petsc4py
        import scipy
        from petsc4py import PETSc

        opts = PETSc.Options().getAll()
        info = dict(
            version=__version__, git_commit=_git_commit(),
            petsc=".".join(map(str, PETSc.Sys.getVersion())), petsc4py=petsc4py.__version__,
            mpi4py=mpi4py.__version__, h5py=h5py.__version__, numpy=numpy.__version__,
            scipy=scipy.__version__, python=sys.version.split()[0],
            command=" ".join([sys.executable, "-m", "pnm_petsc", *argv]),
            petsc_options=" ".join(f"-{k} {v}".rstrip() for k, v in sorted(opts.items())),
            ranks=mpi.size, hosts=",".join(hosts), start=now(),
            restarted_from=restart or "",
        )
    return mpi.bcast(info)
