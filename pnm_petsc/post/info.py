"""``python -m pnm_petsc info RUN.h5``: what a run file holds, without PETSc (via RunFile)."""

import math
import sys

from ..model.errors import EXIT_BAD_INPUT
from .reader import RunFile, RunFileError


def _fmt(value):
    if isinstance(value, float):
        return f"{value:.6g}" if math.isfinite(value) else str(value)
    return str(value)


def _mb(n):
    return f"{n / 1e6:.3g} MB"


def _storage(st):
    """``float32, gzip 1 + shuffle, chunks 256 x 256, 1.2 MB each`` (RunFile.storage)."""
    if st["precision"] is None:
        return "none"
    chunks = " x ".join(str(n) for n in st["chunks"][:2]) if st["chunks"] else None
    layout = f"chunks {chunks}" if chunks else "contiguous"
    return (f"{st['precision']}, {st['compression']}, {layout}, "
            f"{_mb(st['snapshot_bytes'])} each")


def print_info(path, file=None):
    """Print the configuration, summary, storage and snapshot list of a run file; returns
    the exit status (2, with one line on stderr, for a file that is not a readable run
    file)."""
    out = sys.stdout if file is None else file
    if path is None:
        print("error: info needs a run file: python -m pnm_petsc info RUN.h5", file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        with RunFile(path) as run:
            config, summary, prov = run.config, run.summary, run.provenance
            snaps = run.snapshots
            ts = run.timeseries
            steps = ts.shape("t")[0] if "t" in ts else summary.get("steps")
            status = run.status
            storage = run.storage()
    except RunFileError as exc:
        print(f"error: not a readable pnm_petsc run file: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except (OSError, KeyError, ValueError) as exc:  # damaged inside (a dataset unreadable)
        print(f"error: not a readable pnm_petsc run file: {path!r}: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    print(f"{path}: {config.get('name')} ({config.get('Nx')} x {config.get('Ny')}), "
          f"{steps if steps is not None else '?'} steps, {len(snaps)} snapshots, "
          f"status {status}", file=out)
    sections = [("config", config), ("summary", summary)]
    if prov:
        sections.append(("provenance", prov))
    for title, d in sections:
        print(f"[{title}]", file=out)
        for k, v in d.items():
            print(f"  {k} = {v}", file=out)
    print("[storage]", file=out)
    print(f"  snapshots = {_storage(storage)}", file=out)
    print(f"  file = {_mb(storage['file_bytes'])}", file=out)
    print("[snapshots]", file=out)
    if snaps:
        print(f"  {'index':>5}  {'label':<12} {'step':>6}  {'t (s)':>12}  {'PV':>10}", file=out)
    for s in snaps:
        print(f"  {s.index:>5}  {str(s.label):<12} {_fmt(s.step):>6}  {_fmt(s.t):>12}  "
              f"{_fmt(s.PV):>10}", file=out)
    if not snaps:
        print("  (none)", file=out)
    return 0
