#!/bin/bash
# A whole study (grid x realizations) as one SLURM job over several nodes: one srun task
# farm that runs RANKS_PER_RUN-rank runs side by side until the run list is done.
# Submit from the repository root:
#     sbatch runs/cluster/slurm-study.sh
# Rerunning the same command resumes: the farm skips complete runs and restarts
# checkpointed ones, so a checkpointed job (status 4) just requeues itself (scontrol
# requeue: the same job id, the options given to sbatch, the same log). N = the argument
# (default 0) + SLURM_RESTART_COUNT counts resubmissions. Settings below can also be
# environment variables at submission (PNM_STUDY=... sbatch ...). When the study is done
# (status 0, or 3: some runs failed) the job aggregates it (python -m pnm_petsc aggregate).
# See runs/cluster/README.md.
#
# --- SLURM resources: edit these -------------------------------------------------------
#SBATCH --job-name=pnm-study
# Nodes and ranks (one core each, e.g. 2 nodes x 32 cores), split into runs of
# RANKS_PER_RUN ranks (below): make ntasks a multiple of RANKS_PER_RUN. sbatch --nodes=1
# --ntasks=8 overrides both lines. (An --ntasks-per-node line here would have to be
# overridden too: SLURM refuses a smaller job, "CPU count per node can not be satisfied".)
#SBATCH --nodes=2
#SBATCH --ntasks=64
# Wall time of one job (the study continues in the requeued job).
#SBATCH --time=12:00:00
# SIGUSR1 to every rank 300 s before the wall-time kill: every run in progress writes a
# checkpoint and the farm exits with status 4 (SLURM sends it 300 to 330 s before the end).
#SBATCH --signal=USR1@300
# The job may requeue itself (also where the site's default is not to), and a requeued
# job appends to the same log.
#SBATCH --requeue
#SBATCH --open-mode=append
# Log of the job and its requeued runs (%x: job name, %j: job id).
#SBATCH --output=%x-%j.out
# Site specifics (uncomment and edit): partition, account, memory.
##SBATCH --partition=compute
##SBATCH --account=myproject

set -uo pipefail

# --- The study: edit these -------------------------------------------------------------
# Study file (TOML): base case, grid, realizations, study_seed.
STUDY=${PNM_STUDY:-runs/studies/disorder.toml}
# Output directory: DIR/runs/<run_id>.h5, DIR/index.csv, DIR/study.h5.
OUT=${PNM_OUT:-runs/out/disorder}
# MPI ranks per run: 1 for networks up to about 160 x 160 (see the README).
RANKS_PER_RUN=${PNM_RANKS_PER_RUN:-1}
# PETSc options for every run, e.g. "-pressure_pc_type hypre".
PETSC_ARGS=${PNM_PETSC_ARGS:-}
# Aggregate when done (1) or not (0).
AGGREGATE=${PNM_AGGREGATE:-1}
# Stop resubmitting after this many resubmissions (a guard against an endless chain).
MAX_RESUBMITS=${PNM_MAX_RESUBMITS:-20}
# The Python that has pnm_petsc (e.g. /path/to/repo/.venv/bin/python).
PYTHON=${PNM_PETSC_PYTHON:-python}
# Extra srun options, e.g. "--mpi=pmix" if the site's MPI needs it.
SRUN_OPTS=${PNM_SRUN_OPTS:-}
# Fault isolation (1): every run its own srun step, started by one process in the batch
# step (study --launcher): a rank that dies or hangs fails its run alone. 0: one srun task
# farm (a crash in a run of 2+ ranks ends the whole job).
ISOLATE=${PNM_ISOLATE:-1}
# With ISOLATE=1: seconds a run may take before it is ended as hung (0: no limit).
RUN_TIME_LIMIT=${PNM_RUN_TIME_LIMIT:-0}

# --- Environment: edit for your site ---------------------------------------------------
# module load petsc py-petsc4py py-mpi4py py-h5py     # or: . /path/to/repo/.venv/bin/activate
cd "${PNM_WORKDIR:-${SLURM_SUBMIT_DIR:-.}}" || exit 2
export OMP_NUM_THREADS=1     # one thread per rank

# --- Nothing to edit below -------------------------------------------------------------
say() { echo "$(date '+%F %T') job ${SLURM_JOB_ID:-?}: $*"; }
N=${1:-0}
case $N in ''|*[!0-9]*) echo "error: resubmission count must be a number, got '$N'" >&2
                        exit 2 ;; esac
RESTARTS=${SLURM_RESTART_COUNT:-0}   # set by SLURM in a requeued job
case $RESTARTS in ''|*[!0-9]*) RESTARTS=0 ;; esac
N=$((N + RESTARTS))
read -r -a petsc_args <<< "$PETSC_ARGS"
read -r -a srun_opts <<< "$SRUN_OPTS"
RESUME="sbatch [the same options] runs/cluster/slurm-study.sh"

# A plain scancel and the wall-time kill signal this script too: wait for the farm (its
# runs are writing checkpoints) and stop. scancel --signal=USR1 or TERM signals the ranks
# only, as the --signal before the wall time does: they checkpoint and the job requeues.
got_term=0
trap 'got_term=1' TERM

say "study $STUDY into $OUT, ${SLURM_NTASKS:-?} ranks, $RANKS_PER_RUN per run" \
    "(resubmission $N)"
if [ "$ISOLATE" = 1 ]; then
    # The launcher passes SLURM's USR1 on to each step; its steps checkpoint and it exits 4.
    "$PYTHON" -m pnm_petsc study "$STUDY" --ranks-per-run "$RANKS_PER_RUN" --out "$OUT" \
        --launcher "srun --ntasks={ranks} --exact --kill-on-bad-exit=1${SRUN_OPTS:+ $SRUN_OPTS}" \
        --run-time-limit "$RUN_TIME_LIMIT" "${petsc_args[@]}" &
    wait $!; status=$?
    [ "$status" -gt 128 ] && { wait $!; status=$?; }  # a trapped signal ended the first wait
else
    srun "${srun_opts[@]}" "$PYTHON" -m pnm_petsc study "$STUDY" \
        --ranks-per-run "$RANKS_PER_RUN" --out "$OUT" "${petsc_args[@]}"
    status=$?
fi

if [ "$status" -eq 4 ]; then
    if [ "$got_term" = 1 ]; then
        say "checkpointed on SIGTERM (scancel or the wall time): not requeued; resume" \
            "with: $RESUME" >&2
    elif [ "$N" -ge "$MAX_RESUBMITS" ]; then
        say "checkpointed, but $N resubmissions reached MAX_RESUBMITS=$MAX_RESUBMITS: not" \
            "requeued; resume with: $RESUME" >&2
    else
        say "checkpointed: requeueing (resubmission $((N + 1)))"
        # SLURM ends this job now and starts it again, with the same options, once it is
        # eligible (AuthInfo cred_expire + 1 s later: 121 s by default) and resources are free.
        scontrol requeue "${SLURM_JOB_ID:-}" ||
            say "error: scontrol requeue failed; resume by hand with: $RESUME" >&2
    fi
elif { [ "$status" -eq 0 ] || [ "$status" -eq 3 ]; } && [ "$AGGREGATE" = 1 ]; then
    # Serial post-processing on the first node (no srun: no MPI, no PETSc).
    "$PYTHON" -m pnm_petsc aggregate "$OUT" ||
        say "warning: aggregate failed; run it by hand: python -m pnm_petsc aggregate $OUT" >&2
fi
exit "$status"
