"""One benchmark case: ``mpiexec -n R python bench/case.py --nx N --ny N --json OUT.json``.

Runs case A (coupled) on an ``nx x ny`` network with ``pnm_petsc.Simulation``, timing every
``sim.advance()``, until percolation, ``--max-steps`` or ``--budget-s`` seconds of stepping.
PETSc logging is on: the loop runs in stage ``bench-loop`` and every mechanics solve in
``bench-mech``, so the pressure ``KSPSolve`` (loop stage) and the mechanics ``SNESSolve``
(whose own ``KSPSolve`` lands in the mech stage) are separated exactly. A few Python methods
are wrapped with timers where they exist (missing ones are reported as absent). At step
``--snap-step`` the pressure matrix and ``b_phi`` are copied; after the loop they are solved
by fresh KSPs (``petsc_tools.standalone_solves``). Rank 0 writes one JSON file. Driven by
``bench/bench.py``; unknown arguments are passed to PETSc.
"""

import argparse
import json
import sys
import time
from collections import defaultdict
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

#: (attribute path from the Simulation, method, timer key): wrapped when present.
WRAPPED = (
    ("pressure", "solve", "pressure_solve"),
    ("pressure.problem", "assemble", "pressure_assemble"),
    ("pressure.problem", "assemble_rate", "pressure_assemble"),
    ("pressure", "set_state", "pressure_set_state"),
    ("pressure", "set_radii", "pressure_set_radii"),
    ("solid.problem", "set_pressure", "mech_set_pressure"),
    ("solid", "radii", "mech_radii"),
    ("state", "update_trapping", "trapping"),
    ("record", "add", "record"),
)


def parse(argv):
    """Split the command line into our arguments and PETSc's."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--nx", type=int, required=True, help="pores along x (even)")
    p.add_argument("--ny", type=int, required=True, help="pores along y (even)")
    p.add_argument("--case", default=str(ROOT / "runs" / "cases" / "A.toml"),
                   help="case file (physics)")
    p.add_argument("--fill-batch", type=int, default=1, help="fill_batch of the run")
    p.add_argument("--fill-tol", default="none",
                   help="fill_tol of the run (none: the configuration's default, model note 11)")
    p.add_argument("--max-steps", type=int, default=0, help="step cap (0: to percolation)")
    p.add_argument("--budget-s", type=float, default=0.0,
                   help="stop stepping after this many wall seconds (0: no limit)")
    p.add_argument("--min-steps", type=int, default=5, help="steps before --budget-s applies")
    p.add_argument("--snap-step", type=int, default=0,
                   help="step after which the pressure matrix is copied (0: half the cap)")
    p.add_argument("--no-standalone", action="store_true", help="skip the standalone solves")
    p.add_argument("--no-direct", action="store_true", help="no Cholesky standalone solves")
    p.add_argument("--profile", default=None, metavar="TXT",
                   help="cProfile the loop (1 rank) and write the top 15 by cumulative time")
    p.add_argument("--write-output", action="store_true",
                   help="time writing one snapshot and the final results to a run file")
    p.add_argument("--json", required=True, help="result file (written by rank 0)")
    p.add_argument("--progress", type=float, default=15.0, help="seconds between progress lines")
    return p.parse_known_args(argv)


def wrap_methods(sim, timers, mech_stage):
    """Wrap the methods of WRAPPED (and the mechanics solve, in its own log stage)."""
    present = []

    def timed(obj, name, key, stage=None):
        orig = getattr(obj, name)

        def wrapper(*a, **kw):
            if stage is not None:
                stage.push()
            t0 = time.perf_counter()
            try:
                return orig(*a, **kw)
            finally:
                timers[key] += time.perf_counter() - t0
                if stage is not None:
                    stage.pop()

        setattr(obj, name, wrapper)
        present.append(key)

    for path, name, key in WRAPPED:
        obj = sim
        for part in filter(None, path.split(".")):
            obj = getattr(obj, part, None)
        if obj is not None and callable(getattr(obj, name, None)):
            timed(obj, name, key)
    if sim.solid is not None:
        timed(sim.solid, "solve", "mech_solve", stage=mech_stage)
    return present


def split(total, ev, timers):
    """Seconds of the loop by component (exclusive); ``None`` where not measurable."""
    loop, mech = ev["bench-loop"], ev["bench-mech"]
    t = timers.get
    p_ksp = loop["KSPSolve"]["time"]
    snes = mech["SNESSolve"]["time"]
    m_ksp, fe, je = (mech[k]["time"] for k in ("KSPSolve", "SNESFunctionEval",
                                              "SNESJacobianEval"))
    out = {"pressure KSPSolve": p_ksp, "mech SNESSolve": snes,
           "  mech KSPSolve": m_ksp, "  mech SNESFunctionEval": fe,
           "  mech SNESJacobianEval": je, "  mech SNES other": snes - m_ksp - fe - je}
    aas = t("pressure_assemble_and_solve")
    asm = t("pressure_assemble")
    if asm is None and aas is not None:
        asm = aas - p_ksp
    out["pressure assembly"] = asm
    out["  pressure MatAssembly"] = (loop["MatAssemblyBegin"]["time"]
                                     + loop["MatAssemblyEnd"]["time"])
    solve = t("pressure_solve")
    # every pressure KSPSolve of the loop happens inside PressureProblem.solve
    out["pressure active set + P_inj"] = (solve - asm - p_ksp if None not in (solve, asm)
                                          else None)
    out["mech forces + radii"] = (t("mech_set_pressure") or 0.0) + (t("mech_radii") or 0.0)
    out["state/ghost updates"] = ((t("pressure_set_state") or 0.0)
                                  + (t("pressure_set_radii") or 0.0))
    out["trapping"] = t("trapping")
    out["record"] = t("record")
    top = [v for k, v in out.items() if not k.startswith(" ") and v is not None]
    out["other Python glue"] = total - sum(top)
    return out


def _matrix_copy(sim):
    """The pressure matrix and a right-hand side of it (``b_inj`` of the bordered system,
    ``P_inj`` an unknown; else ``b_phi``, or with the rate-controlled matrix, whose
    ``b_phi`` is 0, ``b_psi``), copied, and the step."""
    pr = sim.pressure.problem
    if pr.bordered:
        b = pr.b_inj
    else:
        b = pr.b_phi if pr.b_phi.norm() > 0 else pr.b_psi
    return pr.A.duplicate(copy=True), b.copy(), sim.step


def stats(x):
    """Median, p10, p90, mean, min, max of a sample."""
    x = np.asarray(x, dtype=float)
    if x.size == 0:
        return {}
    p10, p50, p90 = np.percentile(x, [10, 50, 90])
    return dict(median=p50, p10=p10, p90=p90, mean=x.mean(), min=x.min(), max=x.max(), n=x.size)


def output_timing(sim, mpi, writer_cls):
    """Seconds to write one snapshot and the final results (temporary run file)."""
    import shutil
    import tempfile

    tmp = mpi.bcast(tempfile.mkdtemp(prefix="pnm-bench-") if mpi.rank == 0 else None)
    try:
        t0 = time.perf_counter()
        w = writer_cls(str(Path(tmp) / "bench.h5"), sim)
        t1 = time.perf_counter()
        w.snapshot(sim, "bench")
        t2 = time.perf_counter()
        from pnm_petsc.solver.driver import RunDriver

        w.finish(RunDriver(sim), sim.summary())
        t3 = time.perf_counter()
        return {"open_s": t1 - t0, "snapshot_s": t2 - t1, "finish_s": t3 - t2}
    finally:
        mpi.Barrier()
        if mpi.rank == 0:
            shutil.rmtree(tmp, ignore_errors=True)


def main(argv=None):
    args, petsc_args = parse(sys.argv[1:] if argv is None else argv)
    import petsc4py

    petsc4py.init([sys.argv[0]] + petsc_args)
    from petsc4py import PETSc

    PETSc.Log.begin()
    import petsc_tools as pt
    from mpi4py import MPI

    from pnm_petsc.model.config import DT_MAX_UNCAPPED, resolve
    from pnm_petsc.solver.simulation import Simulation

    stages = {n: PETSc.Log.Stage(n) for n in ("bench-loop", "bench-mech")}
    extra = [f"dt_max={DT_MAX_UNCAPPED:g}"] if args.fill_batch > 1 else []
    cfg = resolve(args.case, [f"Nx={args.nx}", f"Ny={args.ny}",
                              f"fill_batch={args.fill_batch}", f"fill_tol={args.fill_tol}",
                              f"max_steps={args.max_steps}", *extra])
    t0 = time.perf_counter()
    sim = Simulation(cfg, PETSc.COMM_WORLD)
    init_s = time.perf_counter() - t0
    mpi = sim.lat.mpi
    root = mpi.rank == 0
    mem_init = pt.peak_rss_mb(mpi)
    timers = defaultdict(float)
    present = wrap_methods(sim, timers, stages["bench-mech"])
    snap_step = args.snap_step or max(1, (args.max_steps or 200) // 2)
    snap, times = None, []
    prof = None
    if args.profile and root:
        import cProfile

        prof = cProfile.Profile()
    cap = "percolation"
    last_print = loop_start = time.perf_counter()
    stages["bench-loop"].push()
    if prof:
        prof.enable()
    while not sim.done():
        a = time.perf_counter()
        sim.advance()
        times.append(time.perf_counter() - a)
        if sim.step == snap_step:
            snap = _matrix_copy(sim)
        elapsed = mpi.allreduce(time.perf_counter() - loop_start, op=MPI.MAX)
        if root and time.perf_counter() - last_print > args.progress:
            last_print = time.perf_counter()
            print(f"    step {sim.step}  S {sim.record.series['S'][-1]:.4f}  "
                  f"last step {times[-1]:.3f} s  elapsed {elapsed:.0f} s", flush=True)
        if args.budget_s and sim.step >= args.min_steps and elapsed > args.budget_s \
                and not sim.done():
            cap = "budget"
            break
    if prof:
        prof.disable()
    stages["bench-loop"].pop()
    if cap != "budget" and not sim.percolated:
        cap = "max_steps"
    times = np.asarray(times, dtype=float)
    mpi.Allreduce(MPI.IN_PLACE, times, op=MPI.MAX)  # per step, the slowest rank
    ev = pt.event_times(stages, mpi)
    mem_loop = pt.peak_rss_mb(mpi)
    tmax = {k: mpi.allreduce(timers[k], op=MPI.MAX) for k in present}
    summ = sim.summary()
    ser = sim.record.series
    res = dict(
        nx=args.nx, ny=args.ny, n_pores=args.nx * args.ny, ranks=mpi.size,
        petsc=".".join(map(str, PETSc.Sys.getVersion())),
        fill_batch=args.fill_batch, fill_tol=cfg.fill_tol, max_steps=args.max_steps,
        budget_s=args.budget_s,
        petsc_options=petsc_args, pc_type=sim.pressure.ksp.getPC().getType(),
        local_shapes=mpi.allgather([int(sim.lat.nx), int(sim.lat.ny)]),
        steps=sim.step, percolated=bool(sim.percolated), stopped_by=cap,
        steps_to_percolation=summ.get("steps") if sim.percolated else None,
        S_p=summ.get("S_p"), S_end=summ.get("S_end"), init_s=init_s,
        loop_s=float(times.sum()), step_times=times.tolist(), step_stats=stats(times),
        series={k: ser[k] for k in ("ksp_its", "snes_its", "coupling_its", "S")},
        events=ev, timers=tmax, split=split(float(times.sum()), ev, tmax),
        mem_mb=dict(init=mem_init, loop=mem_loop),
    )
    if snap is None:
        snap = _matrix_copy(sim)
    if not args.no_standalone:
        A, b, k = snap
        rows = pt.standalone_solves(A, b, sim.pressure.ksp, mpi, direct=not args.no_direct)
        n = ev["bench-loop"]["KSPSolve"]["count"]
        res["standalone"] = dict(step=k, methods=rows, best=pt.best_method(rows),
                                 loop_solves=n,
                                 loop_per_solve_s=ev["bench-loop"]["KSPSolve"]["time"] / n
                                 if n else None)
        A.destroy()
        b.destroy()
    res["mem_mb"]["total"] = pt.peak_rss_mb(mpi)
    if args.write_output:
        try:
            from pnm_petsc.running.output import RunWriter

            res["output"] = output_timing(sim, mpi, RunWriter)
        except Exception as exc:  # noqa: BLE001 - the writer's API may change; report it
            res["output"] = {"error": f"{type(exc).__name__}: {exc}"}
    if prof:
        import io
        import pstats

        buf = io.StringIO()
        pstats.Stats(prof, stream=buf).sort_stats("cumulative").print_stats(15)
        Path(args.profile).write_text(f"cProfile of {sim.step} steps, {args.nx} x {args.ny}, "
                                      f"1 rank, sorted by cumulative time\n{buf.getvalue()}")
        res["profile_file"] = args.profile
    if root:
        Path(args.json).write_text(json.dumps(res, indent=1, default=float))
        print(f"    {sim.step} steps, median {res['step_stats']['median']:.4g} s/step, "
              f"{'percolated' if sim.percolated else 'stopped by ' + cap}", flush=True)
    if callable(getattr(sim, "destroy", None)):
        sim.destroy()
    return 0


if __name__ == "__main__":
    sys.exit(main())
