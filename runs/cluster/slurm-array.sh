#!/bin/bash
# A study as a SLURM job array: array task K runs run K of the study's run list (one run
# per task; the scheduler fills gaps between other jobs). Submit from the repository root,
# with the array range taken from the run list (--dry-run prints one line per run:
# index, run_id, seed, parameters; N = the last index):
#     N=$(python -m pnm_petsc study runs/studies/disorder.toml --dry-run |
#         awk '$1 ~ /^[0-9]+$/ {n = $1} END {print n}')
#     sbatch --array=0-$N runs/cluster/slurm-array.sh
# (--array on the command line overrides the #SBATCH --array line below; "%8" after the
# range, --array=0-$N%8, caps the tasks running at once.) A checkpointed task (status 4)
# requeues itself (scontrol requeue ARRAYID_K: the same options, the same log),
# and runs --only K again, which restarts the run from its checkpoint. N = the argument
# (default 0) + SLURM_RESTART_COUNT counts resubmissions. Settings below can also be
# environment variables at submission. See runs/cluster/README.md.
#
# --- SLURM resources: edit these (they are per array task, i.e. per run) ---------------
#SBATCH --job-name=pnm-array
# Run indices 0..N: replace 0-99 by 0-N (or give --array to sbatch, see above).
#SBATCH --array=0-99
# MPI ranks of one run (RANKS_PER_RUN below follows this).
#SBATCH --ntasks=1
# Wall time of one task (a run continues in its requeued task).
#SBATCH --time=02:00:00
# SIGUSR1 to the run's ranks 300 s before the wall-time kill (SLURM sends it 300 to 330 s
# before the end): checkpoint, status 4.
#SBATCH --signal=USR1@300
# A task may requeue itself (also where the site's default is not to), and a requeued
# task appends to the same log.
#SBATCH --requeue
#SBATCH --open-mode=append
# Log of each task (%x: job name, %A: array job id, %a: task index).
#SBATCH --output=%x-%A_%a.out
# Site specifics (uncomment and edit): partition, account, memory.
##SBATCH --partition=compute
##SBATCH --account=myproject

set -uo pipefail

# --- The study: edit these -------------------------------------------------------------
# Study file (TOML): base case, grid, realizations, study_seed.
STUDY=${PNM_STUDY:-runs/studies/disorder.toml}
# Output directory (every task writes its run into the same one).
OUT=${PNM_OUT:-runs/out/disorder}
# MPI ranks per run: the task's --ntasks.
RANKS_PER_RUN=${PNM_RANKS_PER_RUN:-${SLURM_NTASKS:-1}}
# PETSc options, e.g. "-pressure_pc_type hypre".
PETSC_ARGS=${PNM_PETSC_ARGS:-}
# Stop resubmitting a task after this many resubmissions.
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
say() { echo "$(date '+%F %T') job ${SLURM_JOB_ID:-?} (task ${K:-?}): $*"; }
N=${1:-0}
case $N in ''|*[!0-9]*) echo "error: resubmission count must be a number, got '$N'" >&2
                        exit 2 ;; esac
RESTARTS=${SLURM_RESTART_COUNT:-0}   # set by SLURM in a requeued task
case $RESTARTS in ''|*[!0-9]*) RESTARTS=0 ;; esac
N=$((N + RESTARTS))
K=${SLURM_ARRAY_TASK_ID:-}
case $K in ''|*[!0-9]*) echo "error: SLURM_ARRAY_TASK_ID is '$K': submit with" \
                             "sbatch --array=0-N" >&2
                        exit 2 ;; esac
read -r -a petsc_args <<< "$PETSC_ARGS"
read -r -a srun_opts <<< "$SRUN_OPTS"
RESUME="sbatch --array=$K [the same options] runs/cluster/slurm-array.sh $((N + 1))"

# A plain scancel and the wall-time kill signal this script too: wait for the run (it is
# writing a checkpoint) and stop. scancel --signal=USR1 or TERM signals the ranks only, as
# the --signal before the wall time does: they checkpoint and the task requeues itself.
got_term=0
trap 'got_term=1' TERM

say "run $K of $STUDY into $OUT (resubmission $N)"
srun "${srun_opts[@]}" "$PYTHON" -m pnm_petsc study "$STUDY" --only "$K" \
    --ranks-per-run "$RANKS_PER_RUN" --out "$OUT" "${petsc_args[@]}"
status=$?

if [ "$status" -eq 4 ]; then
    if [ "$got_term" = 1 ]; then
        say "checkpointed on SIGTERM (scancel or the wall time): not requeued; resume" \
            "with: $RESUME" >&2
    elif [ "$N" -ge "$MAX_RESUBMITS" ]; then
        say "checkpointed, but $N resubmissions reached MAX_RESUBMITS=$MAX_RESUBMITS: not" \
            "requeued; resume with: $RESUME" >&2
    else
        say "checkpointed: requeueing run $K (resubmission $((N + 1)))"
        # ARRAYID_K names this task alone (one task's SLURM_JOB_ID is the array's id,
        # which would requeue every task), requeued with the array's options.
        scontrol requeue "${SLURM_ARRAY_JOB_ID:-}_$K" ||
            say "error: scontrol requeue failed; resume by hand with: $RESUME" >&2
    fi
fi
exit "$status"
