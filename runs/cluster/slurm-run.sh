#!/bin/bash
# One parallel pnm_petsc run under SLURM, checkpointed before the wall-time kill and
# requeued until it is done. Submit from the repository root:
#     sbatch runs/cluster/slurm-run.sh          # a fresh run
#     sbatch runs/cluster/slurm-run.sh 1        # resume RUN.h5 by hand (N > 0: --restart)
# Options given to sbatch override the #SBATCH lines below (sbatch --ntasks=2 --time=30
# --signal=USR1@120 ...) and the whole chain keeps them: a checkpointed job requeues itself
# (scontrol requeue: the same job id, options, environment and log file), and SLURM starts
# this script again with SLURM_RESTART_COUNT one higher, which makes it --restart the run.
# N = the argument + SLURM_RESTART_COUNT counts resubmissions.
# Every setting below can also be given as an environment variable at submission,
#     PNM_CASE=runs/cases/B.toml PNM_OUT=runs/out/B.h5 sbatch runs/cluster/slurm-run.sh
# (sbatch exports the submitting environment; a requeued job gets the same one).
# See runs/cluster/README.md.
#
# --- SLURM resources: edit these -------------------------------------------------------
#SBATCH --job-name=pnm-run
# MPI ranks of the run (one core each). 80 x 80 is fastest on 1 rank; see the README.
#SBATCH --ntasks=4
# Wall time of one job (the run continues in the requeued job).
#SBATCH --time=04:00:00
# SIGUSR1 to every rank 300 s before the wall-time kill: the run writes a checkpoint and
# exits with status 4 (SLURM sends it 300 to 330 s before the end: it checks every 30 s).
# Keep it larger than 10 steps plus one checkpoint write, and well below --time.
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
##SBATCH --mem-per-cpu=2G

set -uo pipefail

# --- The run: edit these ---------------------------------------------------------------
# Case file (TOML) of the run.
CASE=${PNM_CASE:-runs/cases/A.toml}
# The run file; restarts continue in the same file.
OUT=${PNM_OUT:-runs/out/A.h5}
# Extra arguments of the first job only (configuration): --set KEY=VALUE ... (a restart
# may not change the physics, so these are not repeated on restart).
RUN_ARGS=${PNM_RUN_ARGS:-}
# PETSc options, on every job: e.g. "-pressure_pc_type hypre -log_view".
PETSC_ARGS=${PNM_PETSC_ARGS:-}
# Stop resubmitting after this many resubmissions (a guard against an endless chain).
MAX_RESUBMITS=${PNM_MAX_RESUBMITS:-20}
# The Python that has pnm_petsc (e.g. /path/to/repo/.venv/bin/python).
PYTHON=${PNM_PETSC_PYTHON:-python}
# Extra srun options, e.g. "--mpi=pmix" if the site's MPI needs it.
SRUN_OPTS=${PNM_SRUN_OPTS:-}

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
read -r -a run_args <<< "$RUN_ARGS"
read -r -a petsc_args <<< "$PETSC_ARGS"
read -r -a srun_opts <<< "$SRUN_OPTS"
RESUME="sbatch [the same options] runs/cluster/slurm-run.sh $((N + 1))"

# A plain scancel and the wall-time kill send SIGTERM to this script as well as to the
# ranks: the trap keeps the script waiting for srun (the ranks are writing a checkpoint),
# and the chain stops. scancel --signal=TERM (or USR1) signals only the ranks, as the
# --signal before the wall time does: they checkpoint and the job requeues itself.
got_term=0
trap 'got_term=1' TERM

if [ "$N" -gt 0 ] && [ -e "$OUT" ]; then
    say "resubmission $N, resuming $OUT"
    srun "${srun_opts[@]}" "$PYTHON" -m pnm_petsc --restart "$OUT" "${petsc_args[@]}"
else
    if [ "$N" -gt 0 ]; then
        # E.g. SLURM requeued the job after a node failure, before the first checkpoint.
        say "resubmission $N, but there is no $OUT to resume: a new run of $CASE"
    else
        say "new run of $CASE into $OUT"
    fi
    srun "${srun_opts[@]}" "$PYTHON" -m pnm_petsc run "$CASE" "${run_args[@]}" --out "$OUT" \
        "${petsc_args[@]}"
fi
status=$?

# Exit statuses (README): 0 done, 2 bad input, 3 run failed, 4 checkpointed on a signal.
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
elif [ "$status" -ne 0 ]; then
    say "exit status $status: not requeued (2: bad input, 3: the run failed; see above)" >&2
fi
exit "$status"
