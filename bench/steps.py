"""What a step costs: pressure solves, CG iterations, solid iterations and seconds a step.

    mpiexec -n 2 python bench/steps.py --n 256 --steps 40 [--set key=value ...] [PETSc options]

Runs case A on an ``n x n`` network for ``--steps`` steps (or to percolation, if sooner)
and prints, per step, the means of: pressure KSP solves, CG iterations, coupling
iterations, SNES iterations, and wall seconds (the slowest rank), with the load average
before and after (a figure taken under load is not a result: run it alone). ``--json``
appends the row to a file. Not part of ``make test``.
"""

import argparse
import json
import os
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def main(argv):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--n", type=int, required=True)
    p.add_argument("--steps", type=int, default=40)
    p.add_argument("--set", dest="overrides", action="append", default=[])
    p.add_argument("--json", default=None)
    sys.path.insert(0, ROOT)
    from pnm_petsc.model.cmdline import split_petsc_args

    ours, petsc_args = split_petsc_args(argv)
    args = p.parse_args(ours)
    import petsc4py

    petsc4py.init([sys.argv[0], *petsc_args])
    import numpy as np
    from mpi4py import MPI
    from petsc4py import PETSc

    from pnm_petsc.model.config import resolve
    from pnm_petsc.solver.simulation import Simulation

    load0 = os.getloadavg()
    cfg = resolve("A", [f"Nx={args.n}", f"Ny={args.n}", "snapshot_pv=0",
                        f"max_steps={args.steps}", *args.overrides])
    sim = Simulation(cfg, PETSc.COMM_WORLD)
    mpi = sim.lat.mpi
    solves = [0]
    inner = sim.pressure._ksp_solve

    def counted(*a, **kw):
        solves[0] += 1
        return inner(*a, **kw)

    sim.pressure._ksp_solve = counted
    solid = {"s": 0.0, "lin": 0}
    if sim.solid is not None:
        inner_solid = sim.solid.solve

        def timed_solid(*args, **kwargs):
            t = time.perf_counter()
            try:
                return inner_solid(*args, **kwargs)
            finally:
                solid["s"] += time.perf_counter() - t
                solid["lin"] += sim.solid.snes.getLinearSolveIterations()

        sim.solid.solve = timed_solid
    mpi.Barrier()
    t0 = time.perf_counter()
    sim.run()
    wall = mpi.allreduce(time.perf_counter() - t0, op=MPI.MAX)
    ser = {k: np.asarray(v) for k, v in sim.record.series.items()}
    n = max(sim.step, 1)
    row = dict(n=args.n, ranks=mpi.size, steps=sim.step, overrides=args.overrides,
               petsc=petsc_args, pc=sim.pressure.ksp.getPC().getType(),
               solves_per_step=mpi.allreduce(solves[0], op=MPI.MAX) / n,
               cg_per_step=float(ser["ksp_its"].sum()) / n,
               coupling_per_step=float(ser["coupling_its"].sum()) / n,
               snes_per_step=float(ser["snes_its"].sum()) / n,
               solid_linear_its_per_step=solid["lin"] / n,
               solid_s_per_step=mpi.allreduce(solid["s"], op=MPI.MAX) / n,
               invaded_per_step=float((ser["n_invaded"][-1] - 4) / n),
               s_per_step=wall / n, wall_s=wall,
               bordered_two_solve=list(sim.pressure.path_solves), load_before=load0,
               load_after=os.getloadavg())
    sim.destroy()
    if mpi.rank == 0:
        print(json.dumps(row))
        if args.json:
            with open(args.json, "a") as f:
                f.write(json.dumps(row) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
