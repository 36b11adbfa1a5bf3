"""Parameter sweeps and disorder ensembles: ``python -m pnm_petsc study STUDY.toml``.

A study file names a base case, overrides for every run (``[set]``), a grid of swept keys
(``[grid]``, the Cartesian product of their lists; ``[same]`` keys follow a swept one, e.g.
``Ny = "Nx"``) and a number of realizations; each run's
seed derives from ``study_seed``, the grid point and the realization. The farm splits
``COMM_WORLD`` into groups of ``--ranks-per-run`` ranks; group leaders take the next run
from a shared counter (one-sided fetch-and-add on world rank 0, longest runs first:
:class:`~pnm_petsc.running.farm.TaskFarm`), so groups never wait for each other.
Rerunning the same command skips complete runs and continues checkpointed ones.
"""

import argparse
import csv
import itertools
import json
import os
import sys
import time
from dataclasses import dataclass, field

from ..model.config import FIELDS, ConfigError, find_case, load_case, parse_override, resolve
from ..model.errors import EXIT_BAD_INPUT, EXIT_CHECKPOINTED, EXIT_OK, EXIT_RUN_FAILED

try:
    import tomllib
except ModuleNotFoundError:  # Python < 3.11
    import tomli as tomllib

STUDY_KEYS = ("name", "base", "realizations", "study_seed", "set", "grid", "same")
INDEX_NUMBERS = ("steps", "S_p", "P_p", "P_avg", "P_std", "u_max", "n_open_max", "Ca",
                 "Fs_Fsk", "Fc_Fsk", "wall_s", "M_p", "D_mass", "trapped_fraction",
                 "n_haines", "haines_pores_mean", "open_cluster_max")


@dataclass
class Run:
    """One run of a study."""

    index: int
    run_id: str
    point: int
    realization: int
    seed: int
    params: dict
    cfg: object = field(repr=False, default=None)

    @property
    def cost(self):
        # Longest first: steps grow with the pores, each step with their number too.
        return (self.cfg.Nx * self.cfg.Ny) ** 1.5


@dataclass
class Study:
    """A parsed, validated study file."""

    name: str
    path: str
    base: str | None
    realizations: int
    study_seed: int
    overrides: dict
    grid: dict
    runs: list

    @property
    def keys(self):
        return list(self.grid)


def derive_seed(study_seed, point, realization):
    """Seed of a run: a hash of the study seed, the grid point and the realization."""
    from ..model.physics import uniform_from_index

    u = uniform_from_index(study_seed, [point * 1_000_003 + realization])[0]
    return int(u * 2**53)


def _fail(path, msg):
    raise ConfigError(None, f"study file '{path}': {msg}")


def load_study(path):
    """Parse and validate a study file (every run's configuration included).

    Raises
    ------
    ConfigError
        Naming the file, the key or the grid point that is wrong.
    """
    try:
        with open(path, "rb") as fh:
            data = tomllib.load(fh)
    except FileNotFoundError:
        _fail(path, "not found")
    except tomllib.TOMLDecodeError as exc:
        _fail(path, f"malformed TOML: {exc}")
    unknown = sorted(set(data) - set(STUDY_KEYS))
    if unknown:
        _fail(path, f"unknown key(s) {unknown}; allowed: {', '.join(STUDY_KEYS)}")
    name = str(data.get("name", os.path.splitext(os.path.basename(path))[0]))
    realizations = data.get("realizations", 1)
    if not isinstance(realizations, int) or isinstance(realizations, bool) or realizations < 1:
        _fail(path, f"realizations must be an int >= 1, got {realizations!r}")
    study_seed = data.get("study_seed", 0)
    if not isinstance(study_seed, int) or isinstance(study_seed, bool) or study_seed < 0:
        _fail(path, f"study_seed must be an int >= 0, got {study_seed!r}")
    overrides = data.get("set", {})
    grid = data.get("grid", {})
    if not isinstance(overrides, dict) or not isinstance(grid, dict):
        _fail(path, "[set] and [grid] must be tables")
    for key, values in grid.items():
        if key == "base":
            continue  # a list of case files: one grid point per case
        if key not in FIELDS or key in ("seed", "name"):
            _fail(path, f"grid key {key!r} is not a sweepable configuration key")
        if not isinstance(values, list) or not values:
            _fail(path, f"grid key {key!r} needs a non-empty list, got {values!r}")
    for key in overrides:
        if key in ("seed", "name"):
            _fail(path, f"[set] may not set {key!r} (the study derives it)")
    same = data.get("same", {})
    if not isinstance(same, dict):
        _fail(path, "[same] must be a table: key = \"swept key\"")
    for key, src in same.items():
        if key not in FIELDS or key in ("seed", "name"):
            _fail(path, f"[same] key {key!r} is not a configuration key")
        if src not in grid or src == "base":
            _fail(path, f"[same] {key} = {src!r}: not a swept key of [grid] (swept: "
                        f"{', '.join(k for k in grid if k != 'base') or 'none'})")
        if key in grid or key in overrides:
            _fail(path, f"[same] key {key!r} is also in [grid] or [set]")
    if "base" in grid and not isinstance(grid["base"], list):
        _fail(path, "grid key 'base' needs a list of case names")
    base = data.get("base")
    base_path = None
    if base is not None:
        base_path = _case_path(str(base), path)
        load_case(base_path)
    points = list(itertools.product(*grid.values())) if grid else [()]
    runs = []
    for p, values in enumerate(points):
        params = dict(zip(grid, values, strict=True))
        case = _case_path(str(params["base"]), path) if "base" in params else base_path
        for r in range(realizations):
            seed = derive_seed(study_seed, p, r)
            run_id = f"p{p:03d}_r{r:02d}"
            linked = {k: params[src] for k, src in same.items()}
            texts = [f"{k}={_toml(v)}" for k, v in {**overrides, **params, **linked}.items()
                     if k != "base"]
            try:
                cfg = resolve(case, [*texts, f"seed={seed}", f"name={run_id}"])
            except ConfigError as exc:
                raise ConfigError(exc.field, f"study file '{path}', grid point {p} "
                                             f"{params}: {exc}") from None
            runs.append(Run(len(runs), run_id, p, r, seed, params, cfg))
    return Study(name, path, base_path, realizations, study_seed, overrides, grid, runs)


def _toml(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return json.dumps(v)
    return repr(v)


def _case_path(base, study_path):
    # Relative to the study file first, then as every command finds a case (find_case).
    return str(find_case(base, near=[os.path.dirname(study_path)]))


def _file_status(path):
    """``complete``/``failed``/``checkpoint`` of an existing run file, else ``pending``."""
    if not os.path.exists(path):
        return "pending"
    try:
        import h5py

        with h5py.File(path, "r") as f:
            return str(f["summary"].attrs["status"]) if "summary" in f else "pending"
    except (OSError, KeyError):
        return "pending"


# ---------------------------------------------------------------------------- the farm
_DONE, _FAILED = 1, 2  # slots of the farm's counter (slot 0 hands out the runs)


def farm(study, out_dir, ranks_per_run, write_index_files=True):
    """Run every pending run of ``study`` over ``COMM_WORLD``; returns the exit status."""
    from mpi4py import MPI
    from petsc4py import PETSc

    from .control import RunControl
    from .farm import TaskFarm
    from .runner import execute

    world = MPI.COMM_WORLD
    if world.size % ranks_per_run:
        if world.rank == 0:
            print(f"error: --ranks-per-run {ranks_per_run} does not divide the {world.size} "
                  "ranks", file=sys.stderr)
        return 2
    run_dir = os.path.join(out_dir, "runs")
    if world.rank == 0:
        os.makedirs(run_dir, exist_ok=True)
    world.Barrier()

    results, t0, interrupted = {}, time.perf_counter(), False
    total = len(study.runs)
    # Counters on world rank 0 besides the next run (slot 0): runs done, runs failed.
    with TaskFarm(world, study.runs, ranks_per_run, slots=3) as tasks:
        group, leader, counter = tasks.group, tasks.leader, tasks.counter
        signals = RunControl(None, 0, group).install()
        comm = PETSc.Comm(group)
        for _, run in tasks:
            path = os.path.join(run_dir, f"{run.run_id}.h5")
            status = _file_status(path) if leader else None
            status = group.bcast(status)
            if status in ("complete", "failed"):
                results[run.index] = _summary_row(path)
                if leader:
                    counter.add(_DONE)
                    if status == "failed":
                        counter.add(_FAILED)
                continue
            restart = path if status == "checkpoint" else None
            try:
                outcome = execute(run.cfg, path, comm, restart=restart, verbose=False,
                                  progress_every=0, argv=sys.argv[1:], signals=signals)
            except Exception as exc:  # noqa: BLE001 - isolate what can be isolated
                if group.size > 1:
                    raise  # the group's other ranks may wait in a collective: abort all
                # A one-rank group has no partner left waiting: record the failure, go on.
                outcome = _record_crash(path, run, exc)
            interrupted = outcome.status == EXIT_CHECKPOINTED
            if leader:
                results[run.index] = _summary_row(path)
                failed = outcome.status == EXIT_RUN_FAILED
                done = counter.add(_DONE) if not interrupted else len(results)
                n_failed = counter.add(_FAILED, 1 if failed else 0)
                elapsed = time.perf_counter() - t0
                eta = elapsed / max(done, 1) * (total - done)
                what = f"failed: {outcome.error}" if failed else _word(outcome.status)
                print(f"[group {tasks.index}] {run.run_id} {what}; {done}/{total} done, "
                      f"{n_failed} failed, about {eta:.0f} s left", flush=True)
            if interrupted:
                break  # signalled: this group's run is checkpointed, take no other
        signals.uninstall()
        n_groups = tasks.n_groups
    gathered = world.gather(results if leader else {}, root=0)
    interrupted = world.allreduce(interrupted, op=MPI.LOR)
    code = 0
    if world.rank == 0:
        merged = {}
        for part in gathered:
            merged.update(part)
        if write_index_files:
            rows = write_index(study, out_dir, merged)
        else:
            rows = [merged.get(r.index, {"status": "pending"}) for r in study.runs]
        failed = sum(r["status"] == "failed" for r in rows)
        done = sum(r["status"] == "complete" for r in rows)
        print(f"study {study.name}: {done}/{len(rows)} complete, {failed} failed, "
              f"{time.perf_counter() - t0:.1f} s on {n_groups} group(s) of {ranks_per_run}; "
              f"index: {os.path.join(out_dir, 'index.csv')}", flush=True)
        code = EXIT_CHECKPOINTED if interrupted else (EXIT_RUN_FAILED if failed else EXIT_OK)
        if write_index_files and done:
            _aggregate(out_dir)
    return world.bcast(code)


def _record_crash(path, run, exc):
    """A run that died on an unexpected error in a one-rank group: note it in its file."""
    from .runner import Outcome

    error = f"{type(exc).__name__}: {exc}"
    _record_failure(path, run, error)
    return Outcome(EXIT_RUN_FAILED, {}, error)


def _record_failure(path, run, error):
    """Mark run file ``path`` ``failed`` with ``error`` (a file with only that if the run
    left none), so that the index records it and a rerun of the study skips it."""
    import h5py

    partial = path + ".partial"
    try:
        with h5py.File(path if os.path.exists(path) else partial, "a") as f:
            f.require_group("summary").attrs.update(status="failed", error=error)
        if not os.path.exists(path) and os.path.exists(partial):
            os.replace(partial, path)
    except OSError:
        pass  # the index still records it
    print(f"{run.run_id} crashed: {error}", file=sys.stderr, flush=True)


def _aggregate(out_dir):
    """Statistics and plots of the study so far; a failure here fails no run."""
    from ..post.aggregate import aggregate_main

    try:
        aggregate_main([out_dir])
    except Exception as exc:  # noqa: BLE001 - the runs and the index are already safe
        print(f"warning: aggregation failed ({exc}); retry with "
              f"'python -m pnm_petsc aggregate {out_dir}'", file=sys.stderr)


def _word(status):
    return {0: "complete", 4: "checkpointed"}.get(status, f"status {status}")


def _summary_row(path):
    import h5py

    try:
        with h5py.File(path, "r") as f:
            a = dict(f["summary"].attrs)
    except (OSError, KeyError):
        return {"status": "pending", "error": ""}
    row = {k: (a[k].item() if hasattr(a[k], "item") else a[k]) for k in INDEX_NUMBERS if k in a}
    row["status"], row["error"] = str(a.get("status", "pending")), str(a.get("error", ""))
    return row


def write_index(study, out_dir, results):
    """``index.csv`` and ``study.h5`` with every run's parameters, summary and status."""
    import h5py
    import numpy as np

    columns = ["run_id", "point", "realization", "seed", *study.keys, "status", "error",
               *INDEX_NUMBERS, "file"]
    rows = []
    for run in study.runs:
        res = results.get(run.index) or _summary_row(
            os.path.join(out_dir, "runs", f"{run.run_id}.h5"))
        row = dict(run_id=run.run_id, point=run.point, realization=run.realization,
                   seed=run.seed, **run.params, file=os.path.join("runs", f"{run.run_id}.h5"))
        row.update({k: res.get(k, "") for k in ("status", "error", *INDEX_NUMBERS)})
        rows.append(row)
    tmp = os.path.join(out_dir, "index.csv.tmp")
    with open(tmp, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=columns)
        w.writeheader()
        w.writerows(rows)
    os.replace(tmp, os.path.join(out_dir, "index.csv"))
    tmp = os.path.join(out_dir, "study.h5.tmp")
    with h5py.File(tmp, "w") as f:
        f.attrs.update(name=study.name, base=study.base or "", grid=json.dumps(study.grid),
                       set=json.dumps(study.overrides), realizations=study.realizations,
                       study_seed=study.study_seed, study_file=study.path)
        g = f.create_group("runs")
        for c in columns:
            vals = [r.get(c, "") for r in rows]
            if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in vals):
                g[c] = np.asarray(vals, dtype=float)
            else:
                g.create_dataset(c, data=[str(v) for v in vals],
                                 dtype=h5py.string_dtype("utf-8"))
    os.replace(tmp, os.path.join(out_dir, "study.h5"))
    return rows


# ---------------------------------------------------------------------------- command line
def _check_launcher(args):
    """``--launcher`` and its options, before anything starts (ConfigError naming them)."""
    from .launcher import LAUNCHERS, launcher_command

    if args.only is not None:
        raise ConfigError("--launcher", "--launcher runs every run; --only runs one")
    if any(int(os.environ.get(v, "1") or 1) > 1 for v in ("OMPI_COMM_WORLD_SIZE", "PMI_SIZE")):
        raise ConfigError("--launcher", "--launcher starts the MPI jobs itself: run it as one "
                                        "process, not under mpiexec")
    if args.launcher not in LAUNCHERS and "{ranks}" not in args.launcher:
        raise ConfigError("--launcher", f"--launcher must be one of {', '.join(LAUNCHERS)} or "
                                        f"a command template with {{ranks}}, got "
                                        f"{args.launcher!r}")
    try:
        launcher_command(args.launcher, args.ranks_per_run)
    except (ValueError, KeyError, IndexError) as exc:
        raise ConfigError("--launcher", f"--launcher {args.launcher!r}: {exc}") from None
    if args.jobs is not None and args.jobs < 1:
        raise ConfigError("--jobs", f"--jobs must be >= 1, got {args.jobs}")
    if not args.run_time_limit >= 0:
        raise ConfigError("--run-time-limit", f"--run-time-limit must be >= 0 seconds, got "
                                              f"{args.run_time_limit}")


def study_main(argv):
    """``python -m pnm_petsc study STUDY.toml [--ranks-per-run R] [--out DIR] ...``."""
    from .entry import collective_main, rank_from_env, split_petsc_args

    ours, petsc_args = split_petsc_args(list(argv))
    p = argparse.ArgumentParser(prog="python -m pnm_petsc study",
                                description="Run a parameter sweep / disorder ensemble.")
    p.add_argument("study")
    p.add_argument("--ranks-per-run", type=int, default=1, metavar="R")
    p.add_argument("--out", default=None, help="output directory (default runs/out/<name>)")
    p.add_argument("--dry-run", action="store_true", help="print the run list and exit")
    p.add_argument("--only", type=int, default=None, metavar="K",
                   help="run only run K of the list (job arrays)")
    p.add_argument("--launcher", default=None, metavar="L",
                   help="fault isolation: start every run as its own MPI job by 'mpiexec', "
                        "'srun' or a template such as 'mpirun -np {ranks}' (from one plain "
                        "process, not under mpiexec); a run whose rank dies or hangs fails "
                        "alone")
    p.add_argument("--jobs", type=int, default=None, metavar="J",
                   help="with --launcher: runs at a time (default: SLURM_NTASKS or the "
                        "cores, over --ranks-per-run)")
    p.add_argument("--run-time-limit", type=float, default=0.0, metavar="S",
                   help="with --launcher: end a run after S seconds as hung (default 0: "
                        "no limit)")
    args = p.parse_args(ours)
    root = rank_from_env() == 0
    try:
        study = load_study(args.study)
        if args.ranks_per_run < 1:
            raise ConfigError("--ranks-per-run", f"--ranks-per-run must be >= 1, got "
                                                  f"{args.ranks_per_run}")
        if args.only is not None and not 0 <= args.only < len(study.runs):
            raise ConfigError("--only", f"--only must be in [0, {len(study.runs)}), got "
                                        f"{args.only}")
        if args.launcher is not None:
            _check_launcher(args)
    except ConfigError as exc:
        if root:
            print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    if args.dry_run:
        if root:
            for run in study.runs:
                params = " ".join(f"{k}={v}" for k, v in run.params.items())
                print(f"{run.index} {run.run_id} seed={run.seed} {params}".rstrip())
        return 0
    if args.only is not None:
        study.runs = [study.runs[args.only]]
    out_dir = args.out or os.path.join("runs", "out", study.name)
    if args.launcher is not None:
        from .launcher import launch_study

        return launch_study(study, out_dir, args.ranks_per_run, args.launcher, args.jobs,
                            args.run_time_limit, petsc_args)
    # A job-array task writes its run file only: the plain command builds the index.
    return collective_main(lambda: farm(study, out_dir, args.ranks_per_run,
                                        write_index_files=args.only is None), petsc_args)


__all__ = ["load_study", "derive_seed", "farm", "write_index", "study_main", "parse_override"]
