#!/bin/bash
# Issue #15 item 1: case A on SIDE x SIDE (1024) to percolation on NP ranks (2), at
# fill_batch FB (pores / 1024) with dt_max large, so that the batch and not the time cap
# ends a step. Restartable: a run file holding a checkpoint (a wall-time kill, Ctrl-C,
# SIGTERM) is continued with --restart, on any rank count, so the run can be done in
# parts; a complete one is only summarised. Then the table (summary.py).
# Usage: bash runs/scale/run.sh [NP]    (from anywhere; the venv installed)
#        SIDE=512 FB=256 bash runs/scale/run.sh 2
# Output: OUT/A<SIDE>-fb<FB>.h5 and .log (appended per part), OUT=runs/scale/out.
# Exit 4: checkpointed, not done (run it again); the table only once the run is complete.
set -eu
cd "$(dirname "$0")/../.."
NP=${1:-2}
SIDE=${SIDE:-1024}
FB=${FB:-$(( SIDE * SIDE / 1024 > 1 ? SIDE * SIDE / 1024 : 1 ))}
PY=${PY:-.venv/bin/python}
MPIEXEC=${MPIEXEC:-mpiexec}
# as the Makefile: OpenMPI as root, one thread per rank
export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1 OMP_NUM_THREADS=1
OUT=${OUT:-runs/scale/out}
mkdir -p "$OUT"
f=$OUT/A$SIDE-fb$FB
status=$("$PY" - "$f.h5" <<'PYEOF'
import sys
from pnm_petsc.post.reader import RunFile, RunFileError
try:
    with RunFile(sys.argv[1]) as run:
        print(run.status)
except (OSError, RunFileError):
    print("none")
PYEOF
)
echo "$(date -u +%FT%TZ) load $(cut -d' ' -f1-3 /proc/loadavg): $f.h5 is '$status'" | tee -a "$f.log"
rc=0
case $status in
  complete) ;;
  failed)
    echo "$f.h5 records a failed run (see $f.log); remove it to start again"
    rc=3 ;;
  checkpoint)
    $MPIEXEC -n "$NP" "$PY" -m pnm_petsc --restart "$f.h5" --progress 60 >> "$f.log" 2>&1 \
      || rc=$? ;;
  *)
    $MPIEXEC -n "$NP" "$PY" -m pnm_petsc run runs/cases/A.toml --set "Nx=$SIDE" \
      --set "Ny=$SIDE" --set "fill_batch=$FB" --set dt_max=1e6 --set "name=A$SIDE-fb$FB" \
      --out "$f.h5" --progress 60 >> "$f.log" 2>&1 || rc=$? ;;
esac
echo "$(date -u +%FT%TZ) load $(cut -d' ' -f1-3 /proc/loadavg): exit $rc" | tee -a "$f.log"
if [ "$rc" = 4 ]; then
  echo "checkpointed (a signal or a wall-time kill): the same command continues the run"
  exit 4
elif [ "$rc" != 0 ]; then
  echo "the run stopped (exit $rc): see $f.log"
  exit "$rc"
fi
"$PY" runs/scale/summary.py "$f.h5" ${REF:+"$REF"}
