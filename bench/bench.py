"""Benchmark driver (issue #6 item 4): ``python bench/bench.py [--quick] [--out DIR]``.

Runs each case as its own ``mpiexec -n R python bench/case.py ...`` (a fresh PETSc and a
clean peak-memory figure per case) and writes ``DIR/results.json`` and ``DIR/RESULTS.md``
(rewritten after every case, so a stopped run keeps what it measured). Cases: every size of
``--sizes`` on every rank count of ``--ranks`` (case A physics, coupled), a weak-scaling
case and a profiled case. Also runs as ``mpiexec -n NP python bench/bench.py``: rank 0
drives and the other ranks exit (the cases get their own ``mpiexec``).

Budget. ``fill_batch = max(1, pores // --fill-pores)`` keeps the steps to percolation near
``S_p * fill_pores`` at every size. The step cap is ``--max-steps-large`` at the largest
size and grows as ``1 / pores`` below it (the same work per case); a size whose cap would
reach ``--full-limit`` steps runs to percolation instead. A case may step for at most
``--case-budget`` seconds and 3/4 of its share of what is left of ``--total-budget`` (the
default run: 35 minutes on 2 cores); the big cases run last and take what the small ones
left. Capped cases report an extrapolated time to percolation.
"""

import argparse
import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import analysis  # noqa: E402
import report  # noqa: E402

#: Environment variables an mpiexec sets for its processes: a nested mpiexec must not see
#: them (it would take itself for one of the parent's ranks).
_LAUNCHER_MCA = ("ess", "orte_", "pmix", "initial_wdir", "mpi_oversubscribe", "shmem_")

QUICK = dict(sizes="32,64", max_steps_large=30, full_limit=100, case_budget=30.0,
             total_budget=100.0, weak_base=32, weak_steps=30, profile_size=64,
             profile_steps=10, fill_pores=256, default_case=False)


def build_parser():
    """The command line of the driver."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    a = p.add_argument
    a("--sizes", default="64,128,256,512,1024", help="square network sides, comma separated")
    a("--ranks", default="1,2", help="rank counts, comma separated")
    a("--quick", action="store_true",
      help="smoke test in < 2 min: " + ", ".join(f"{k}={v}" for k, v in QUICK.items())
      + ", --out bench/quick")
    a("--max-steps-large", type=int, default=12, help="step cap at the largest size")
    a("--full-limit", type=int, default=600,
      help="sizes whose cap would be at least this many steps run to percolation")
    a("--case-budget", type=float, default=300.0,
      help="wall seconds of stepping per case before it is cut (0: none)")
    a("--total-budget", type=float, default=2100.0,
      help="wall seconds for the whole benchmark: each case may step for at most 3/4 of "
      "what is left over the cases left (and --case-budget; at least 20 s)")
    a("--fill-pores", type=int, default=1024, help="fill_batch = max(1, pores // this)")
    a("--no-default-case", dest="default_case", action="store_false",
      help="skip the default case (case A, 80 x 80, fill_batch 1, to percolation)")
    a("--no-default-reference", dest="default_reference", action="store_false",
      help="skip the default case at one pore a step (fill_tol = 0, 1 rank)")
    a("--weak-base", type=int, default=128,
      help="weak scaling: SIDE x SIDE on 1 rank against SIDE x 2 SIDE on 2 ranks")
    a("--weak-steps", type=int, default=150, help="steps of the weak-scaling case")
    a("--profile-size", type=int, default=256, help="side of the cProfile case (1 rank)")
    a("--profile-steps", type=int, default=20, help="steps of the cProfile case")
    a("--no-direct-above", type=int, default=1024,
      help="no standalone Cholesky above this side")
    a("--petsc-opts", default="", help="PETSc options for every case, with '=': "
      "--petsc-opts='-pressure_pc_type hypre'")
    a("--dry-run", action="store_true", help="print the plan and exit")
    a("--out", default=None, help="output directory (default bench, or bench/quick)")
    a("--resume", action="store_true", help="reuse case results already in OUT/cases")
    a("--mpiexec", default="mpiexec", help="MPI launcher")
    a("--python", default=sys.executable, help="Python interpreter of the cases")
    return p


def child_env():
    """This environment without the variables of an enclosing mpiexec, ready for OpenMPI."""
    env = {}
    for k, v in os.environ.items():
        if k.startswith("PMIX_") or k in ("HFI_NO_BACKTRACE", "IPATH_NO_BACKTRACE"):
            continue
        if k.startswith("OMPI_") and not k.startswith(("OMPI_MCA_", "OMPI_ALLOW_RUN_AS_ROOT")):
            continue
        if k.startswith("OMPI_MCA_") and k[9:].startswith(_LAUNCHER_MCA):
            continue
        env[k] = v
    if os.geteuid() == 0:
        env.setdefault("OMPI_ALLOW_RUN_AS_ROOT", "1")
        env.setdefault("OMPI_ALLOW_RUN_AS_ROOT_CONFIRM", "1")
    env.setdefault("OMPI_MCA_rmaps_base_oversubscribe", "1")
    env.setdefault("OMPI_MCA_mpi_yield_when_idle", "1")  # as the Makefile
    env.setdefault("OMP_NUM_THREADS", "1")
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(HERE.parent),
                                                      env.get("PYTHONPATH")]))
    return env


def plan(args):
    """The cases to run: dicts with ``name, kind, nx, ny, ranks`` and case.py arguments."""
    sizes = sorted(int(s) for s in args.sizes.split(","))
    ranks = sorted(int(r) for r in args.ranks.split(","))
    largest = sizes[-1] ** 2
    cases = []

    def add(kind, nx, ny, r, max_steps, extra=(), fb=None, tol="0"):
        # fill_tol = 0 unless asked: fill_batch alone sets the step of the scaling cases.
        fb = fb or max(1, nx * ny // args.fill_pores)
        snap = max_steps // 2 if max_steps else max(1, int(0.3 * nx * ny / fb))
        cases.append(dict(
            name=f"{nx}x{ny}-np{r}" + ("" if kind == "main" else f"-{kind}"), kind=kind,
            nx=nx, ny=ny, ranks=r, fill_batch=fb, max_steps=max_steps,
            fill_tol=tol,
            argv=["--nx", str(nx), "--ny", str(ny), "--fill-batch", str(fb), "--fill-tol", tol,
                  "--max-steps", str(max_steps), "--snap-step", str(snap), *extra]))

    def extras(n):
        # the weak-scaling and profile cases run after the main cases of their size, so
        # that the big cases come last and take what is left of the total budget
        base, psize = args.weak_base, args.profile_size
        if n == base and 1 in ranks and 2 in ranks:
            add("weak", base, 2 * base, 2, args.weak_steps, ("--no-standalone",))
        if n == psize:
            prof = args.out_dir / f"profile_{psize}.txt"
            add("profile", psize, psize, 1, args.profile_steps,
                ("--no-standalone", "--write-output", "--profile", str(prof)))

    if args.default_case:
        # the headline target: case A as `make run` runs it (fill_batch 1, the
        # default window fill_tol), and one pore a step for the record (1 rank)
        for r in ranks:
            add("default", 80, 80, r, 0, ("--no-standalone",), fb=1, tol="none")
        if args.default_reference:
            add("default-ref", 80, 80, min(ranks), 0, ("--no-standalone",), fb=1, tol="0")
    extra_sizes = {args.weak_base, args.profile_size} - set(sizes)
    for n in sorted(set(sizes) | extra_sizes):
        if n in sizes:
            cap = math.ceil(args.max_steps_large * largest / n**2)
            direct = () if n <= args.no_direct_above else ("--no-direct",)
            for r in ranks:
                add("main", n, n, r, 0 if cap >= args.full_limit else cap, direct)
        elif n == args.weak_base and 1 in ranks and 2 in ranks:
            add("main", n, n, 1, args.weak_steps, ("--no-standalone",))
        extras(n)
    return cases


def run_case(case, args, env, budget):
    """Run one case under mpiexec (``budget`` s of stepping), echoing its output."""
    cdir = args.out_dir / "cases"
    out, log = cdir / f"{case['name']}.json", cdir / f"{case['name']}.log"
    cmd = [args.mpiexec, "-n", str(case["ranks"]), args.python, str(HERE / "case.py"),
           *case["argv"], "--budget-s", f"{budget:.0f}", "--json", str(out),
           *args.petsc_opts.split()]
    timeout = 4 * budget + 600
    if args.resume and out.exists():
        res = json.loads(out.read_text())
        res.update(name=case["name"], kind=case["kind"], reused=True)
        res.setdefault("wall_s", 0.0)
        return res
    out.unlink(missing_ok=True)
    t0, load = time.perf_counter(), os.getloadavg()[0]
    with open(log, "w") as fh:
        fh.write(" ".join(cmd) + "\n")
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                text=True, env=env, cwd=HERE.parent, start_new_session=True)
        timer = threading.Timer(timeout, lambda: os.killpg(proc.pid, signal.SIGTERM))
        timer.start()
        try:
            for line in proc.stdout:
                fh.write(line)
                print(line, end="", flush=True)
            rc = proc.wait()
        finally:
            timer.cancel()
    wall = time.perf_counter() - t0
    if rc == 0 and out.exists():
        res = json.loads(out.read_text())
    else:
        tail = log.read_text().splitlines()[-5:]
        res = {"error": f"exit status {rc} after {wall:.0f} s (timeout {timeout:.0f} s); "
                        f"log {log}", "log_tail": tail}
    res.update(name=case["name"], kind=case["kind"], wall_s=wall, command=" ".join(cmd),
               load_before=load)
    for k in ("nx", "ny", "ranks", "fill_batch", "max_steps"):
        res.setdefault(k, case[k])
    if "error" not in res:
        out.write_text(json.dumps(res, indent=1))  # with the driver's figures, for --resume
    return res


def meta(args, argv):
    """Where and how the benchmark ran."""
    import platform

    commit = ""
    try:  # read-only
        commit = subprocess.run(["git", "-C", str(HERE.parent), "rev-parse", "--short", "HEAD"],
                                capture_output=True, text=True, timeout=10).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(HERE.parent), "status", "--porcelain",
                                "--untracked-files=no"], capture_output=True, text=True,
                               timeout=10).stdout.strip()
        commit += " (with uncommitted changes)" if dirty else ""
    except (OSError, subprocess.SubprocessError):
        pass
    return dict(command="python bench/bench.py " + " ".join(argv), host=platform.node(),
                cpus=os.cpu_count(), python=platform.python_version(), commit=commit,
                start=time.strftime("%Y-%m-%d %H:%M:%S %Z"), load_start=os.getloadavg(),
                settings={k: v for k, v in vars(args).items() if k != "out_dir"})


def write(args, info, cases):
    """results.json and RESULTS.md from what has run so far."""
    res = analysis.analyse(cases, args.weak_base, args.profile_size)
    doc = {"meta": info, "cases": cases, "analysis": res}
    (args.out_dir / "results.json").write_text(json.dumps(doc, indent=1, default=str))
    (args.out_dir / "RESULTS.md").write_text(report.markdown(info, cases, res, args.out_dir))


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    rank = os.environ.get("OMPI_COMM_WORLD_RANK", os.environ.get("PMI_RANK", "0"))
    if rank != "0":
        return 0  # under mpiexec: rank 0 drives
    args = build_parser().parse_args(argv)
    if args.quick:
        for k, v in QUICK.items():
            setattr(args, k, v)
    args.out_dir = Path(args.out or (HERE / "quick" if args.quick else HERE)).resolve()
    (args.out_dir / "cases").mkdir(parents=True, exist_ok=True)
    try:  # an enclosing mpiexec may have bound this process to one core
        os.sched_setaffinity(0, range(os.cpu_count()))
    except (AttributeError, OSError):
        pass
    env = child_env()
    cases_plan = plan(args)
    info = meta(args, argv)
    print(f"bench: {len(cases_plan)} cases into {args.out_dir}; total budget "
          f"{args.total_budget:g} s, at most {args.case_budget:g} s of stepping a case",
          flush=True)
    for c in cases_plan:
        steps = f"cap {c['max_steps']} steps" if c["max_steps"] else "to percolation"
        print(f"  {c['name']:<22} fill_batch {c['fill_batch']:<5} fill_tol {c['fill_tol']:<5} "
              f"{steps}")
    if args.dry_run:
        return 0
    t0, cases = time.perf_counter(), []
    for i, c in enumerate(cases_plan, 1):
        elapsed = time.perf_counter() - t0
        share = (args.total_budget - elapsed) / (len(cases_plan) - i + 1)
        budget = max(20.0, min(args.case_budget or math.inf, 0.75 * share))
        if c["kind"] == "default":  # the headline figure runs to percolation, not cut
            budget = args.case_budget or math.inf
        print(f"[{i}/{len(cases_plan)}] {c['name']} on {c['ranks']} rank(s), elapsed "
              f"{elapsed:.0f} s, stepping budget {budget:.0f} s", flush=True)
        res = run_case(c, args, env, budget)
        res["budget_given_s"] = budget
        cases.append(res)
        if "error" in res:
            print(f"  FAILED: {res['error']}", flush=True)
        else:
            print(f"  done in {res['wall_s']:.0f} s: {res['steps']} steps, median "
                  f"{res['step_stats']['median']:.4g} s/step, {res['stopped_by']}", flush=True)
        info.update(wall_s=time.perf_counter() - t0, load_end=os.getloadavg())
        write(args, info, cases)
    print(f"bench: done in {time.perf_counter() - t0:.0f} s; "
          f"{args.out_dir / 'RESULTS.md'}", flush=True)
    return 1 if any("error" in c for c in cases) else 0


if __name__ == "__main__":
    sys.exit(main())
