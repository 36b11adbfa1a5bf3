"""Where a run file goes: the checks of an output path before any MPI work starts.

Shared by the command line (``--out``) and the Python API (``out=``); no MPI, no PETSc.
"""

import os

from ..model.config import ConfigError


def estimated_bytes(cfg):
    """A generous estimate of a run file's size (snapshots, checkpoint, series)."""
    n = cfg.Nx * cfg.Ny
    span = cfg.stop_value if cfg.stop_kind == "pv" else 1.0
    snapshots = (span / cfg.snapshot_pv if cfg.snapshot_pv > 0 else 0) + 3
    # per snapshot about 51 bytes a pore (s, p, trapped, u, r and open flags of the edges),
    # the checkpoint about 100, and the series of up to n steps about 150 a step
    return int(n * (51 * snapshots + 100 + 150))


def check_space(out, cfg):
    """ConfigError unless the directory of ``out`` has room for the run file (twice: a
    checkpoint copies it once)."""
    import shutil

    probe = os.path.dirname(os.path.abspath(out))
    while not os.path.exists(probe):
        probe = os.path.dirname(probe)
    free = shutil.disk_usage(probe).free
    need = 2 * estimated_bytes(cfg)  # a checkpoint copies the file once
    if need > free:
        raise ConfigError("--out", f"--out: the run file may need about {need / 1e9:.3g} GB "
                                   f"(with its checkpoint copy) but {probe!r} has "
                                   f"{free / 1e9:.3g} GB free; free space, choose another "
                                   "--out, or raise snapshot_pv")


def check_writable(out):
    """ConfigError unless ``out`` can be written (its directory, or the nearest existing
    parent, is writable) and is not a directory."""
    d = os.path.dirname(os.path.abspath(out)) or "."
    probe = d
    while not os.path.exists(probe):
        probe = os.path.dirname(probe)
    if not os.access(probe, os.W_OK):
        raise ConfigError("--out", f"--out: cannot write {out!r} (directory {probe!r} is not "
                                   "writable)")
    if os.path.isdir(out):
        raise ConfigError("--out", f"--out: {out!r} is a directory, expected a file name")


def check_out(out, cfg):
    """Both checks of :func:`check_writable` and :func:`check_space`, as ``--out``.

    Raises
    ------
    ConfigError
        Naming ``--out``, the path and what to do.
    """
    check_writable(out)
    check_space(out, cfg)


__all__ = ["check_out", "check_space", "check_writable", "estimated_bytes"]
