#!/bin/bash
# Issue #29 item 6 (first issue #16 item 3): case A on 80 x 80 at E* = 50, 25, 15, 10 kPa
# under both contact laws, to percolation, with the plain command a user types:
#   mpiexec -n RANKS python -m pnm_petsc run A --set E_star=E --set contact=LAW
# (below 100 kPa the defaults mix the coupling loop, couple_anderson = 10: README model
# note 10). Runs one after the other (JOBS=1) so each wall time is measured alone.
# Output: runs/soft-solids/out/<law>-<E*>.h5 and .log, then the table (summary.py).
# Usage: bash runs/soft-solids/run.sh [JOBS]   (from the repository root, venv installed);
# LAWS="mindlin" or MODULI="50e3 25e3" for a part, RANKS=1 for one rank a run, EXTRA="--set
# couple_anderson=0" to add keys. A run is stopped after LIMIT seconds (default 1500).
set -u
cd "$(dirname "$0")/../.."
JOBS=${1:-1}
PY=${PY:-.venv/bin/python}
export RANKS=${RANKS:-2} LIMIT=${LIMIT:-1500} EXTRA=${EXTRA:-}
export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1
export OMPI_MCA_rmaps_base_oversubscribe=1 OMPI_MCA_hwloc_base_binding_policy=none
OUT=runs/soft-solids/out
mkdir -p "$OUT"
for law in ${LAWS:-normal mindlin}; do for E in ${MODULI:-50e3 25e3 15e3 10e3}; do
  echo "$law $E"; done; done |
  xargs -P "$JOBS" -L 1 bash -c '
    law=$0; E=$1; f='"$OUT"'/$law-$E
    echo "$law E*=$E start $(date +%T) load $(cut -d" " -f1-3 /proc/loadavg)"
    timeout "$LIMIT" mpiexec -n "$RANKS" '"$PY"' -m pnm_petsc run A --set E_star=$E \
      --set contact=$law $EXTRA --out $f.h5 > $f.log 2>&1
    echo "$law E*=$E exit $? end $(date +%T) load $(cut -d" " -f1-3 /proc/loadavg)"'
"$PY" runs/soft-solids/summary.py "$OUT"
