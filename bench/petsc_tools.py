"""PETSc helpers of the benchmark: log events per stage, peak memory, standalone solves.

Imported by ``bench/case.py`` after ``petsc4py.init``; nothing here touches ``pnm_petsc``.
"""

import resource
import time

from petsc4py import PETSc

#: Events read from PETSc's log in every stage of interest (times are per rank; the case
#: reports the maximum over ranks, as ``-log_view`` does).
EVENTS = (
    "KSPSolve", "KSPSetUp", "PCSetUp", "PCApply", "MatMult", "MatSolve", "MatCholFctrNum",
    "SNESSolve", "SNESFunctionEval", "SNESJacobianEval", "SNESLineSearch",
    "MatAssemblyBegin", "MatAssemblyEnd", "VecScatterBegin", "VecScatterEnd",
)

#: BoomerAMG settings PETSC-NOTES.md found fastest for this matrix family.
HYPRE_OPTIONS = {
    "pc_hypre_type": "boomeramg",
    "pc_hypre_boomeramg_coarsen_type": "HMIS",
    "pc_hypre_boomeramg_interp_type": "ext+i",
    "pc_hypre_boomeramg_P_max": "4",
    "pc_hypre_boomeramg_agg_nl": "1",
}


def event_times(stages, mpi):
    """``{stage name: {event: {"time": max over ranks (s), "count": rank-0 count}}}``.

    Parameters
    ----------
    stages : dict
        Stage name to ``PETSc.Log.Stage``.
    mpi : mpi4py communicator
    """
    from mpi4py import MPI

    out = {}
    for sname, stage in stages.items():
        rows = {}
        for name in EVENTS:
            info = PETSc.Log.Event(name).getPerfInfo(stage.id)
            t = mpi.allreduce(float(info["time"]), op=MPI.MAX)
            # messages, their total length (bytes) and reductions: what the projection to
            # larger machines (report.projection) is built on; rank 0's counts
            rows[name] = {"time": t, "count": int(info["count"]),
                          "messages": float(info.get("numMessages", 0.0)),
                          "msg_bytes": float(info.get("messageLength", 0.0)),
                          "reductions": float(info.get("numReductions", 0.0))}
        out[sname] = rows
    return out


def peak_rss_mb(mpi):
    """Peak resident set size so far (``ru_maxrss``), MB, maximum over ranks."""
    from mpi4py import MPI

    kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # kilobytes on Linux
    return mpi.allreduce(kb / 1024.0, op=MPI.MAX)


def _methods(nranks, direct):
    """``(name, ksp type, pc type, solver package, options)`` of the standalone solves."""
    m = [("cg+gamg", "cg", "gamg", None, {}),
         ("cg+boomeramg", "cg", "hypre", None, HYPRE_OPTIONS)]
    if nranks == 1 and direct:
        m.append(("cholesky (petsc, nd)", "preonly", "cholesky", "petsc", {}))
        m.append(("cholesky (cholmod)", "preonly", "cholesky", "cholmod", {}))
    return m


def _timed(mpi, fn):
    mpi.Barrier()
    t0 = time.perf_counter()
    fn()
    mpi.Barrier()
    return time.perf_counter() - t0


def standalone_solves(A, b, ref_ksp, mpi, direct=True, repeats=2):
    """Solve ``A x = b`` afresh with each method; setup and solve timed separately.

    Parameters
    ----------
    A : PETSc.Mat
        A copy of the pressure matrix (not the simulation's own).
    b : PETSc.Vec
        Right-hand side (a copy of ``b_phi``).
    ref_ksp : PETSc.KSP
        The simulation's pressure KSP: its tolerances and norm type are reused, so that
        the standalone solves stop where the loop's do.
    mpi : mpi4py communicator
    direct : bool
        Include the Cholesky factorizations (one rank only).
    repeats : int
        Solves after one setup (zero initial guess each); the fastest counts.

    Returns
    -------
    list of dict
        ``name, setup_s, solve_s, total_s, its, reason`` (or ``error``) per method.
    """
    rtol, atol, dtol, max_it = ref_ksp.getTolerances()
    norm = ref_ksp.getNormType()
    out = []
    for k, (name, ktype, ptype, package, opts) in enumerate(_methods(mpi.size, direct)):
        prefix = f"benchsolve{k}_"
        db = PETSc.Options(prefix)
        for key, val in opts.items():
            db.setValue(key, val)
        ksp = PETSc.KSP().create(comm=A.getComm())
        x = b.duplicate()
        row = {"name": name}
        try:
            ksp.setOptionsPrefix(prefix)
            ksp.setOperators(A)
            ksp.setType(ktype)
            ksp.setTolerances(rtol=rtol, atol=atol, divtol=dtol, max_it=max_it)
            if ktype != "preonly":
                ksp.setNormType(norm)
            pc = ksp.getPC()
            pc.setType(ptype)
            if package:
                pc.setFactorSolverType(package)
                if package == "petsc":
                    pc.setFactorOrdering(PETSc.Mat.OrderingType.ND)
            ksp.setFromOptions()
            row["setup_s"] = _timed(mpi, ksp.setUp)
            solves = []
            for _ in range(repeats):
                x.set(0.0)
                solves.append(_timed(mpi, lambda: ksp.solve(b, x)))  # noqa: B023
            row["solve_s"] = min(solves)
            row["total_s"] = row["setup_s"] + row["solve_s"]
            row["its"] = ksp.getIterationNumber()
            row["reason"] = int(ksp.getConvergedReason())
            r = b.duplicate()
            A.mult(x, r)
            r.aypx(-1.0, b)
            row["rel_residual"] = r.norm() / max(b.norm(), 1e-300)
            r.destroy()
        except PETSc.Error as exc:  # a package missing from this PETSc build
            row["error"] = str(exc).splitlines()[0]
        finally:
            for key in opts:
                db.delValue(key)
            ksp.destroy()
            x.destroy()
        out.append(row)
    return out


def best_method(rows):
    """The converged standalone row with the smallest ``total_s`` (or None)."""
    ok = [r for r in rows if "total_s" in r and r.get("reason", 1) > 0]
    return min(ok, key=lambda r: r["total_s"]) if ok else None
