#!/bin/bash
# Issue #16 item 3: case A on 80 x 80 at E* = 50, 25, 15, 10 kPa under both contact laws,
# to percolation, couple_anderson = 10 (README model note 10), one rank a run, JOBS at a
# time. Output: runs/soft-solids/out/<law>-<E*>.h5 and .log, then the table (summary.py).
# Usage: bash runs/soft-solids/run.sh [JOBS]   (from the repository root, venv installed);
# LAWS="mindlin" or MODULI="50e3 25e3" for a part. A run is stopped after 25 minutes.
set -u
cd "$(dirname "$0")/../.."
JOBS=${1:-2}
PY=${PY:-.venv/bin/python}
OUT=runs/soft-solids/out
mkdir -p "$OUT"
for law in ${LAWS:-normal mindlin}; do for E in ${MODULI:-50e3 25e3 15e3 10e3}; do
  echo "$law $E"; done; done |
  xargs -P "$JOBS" -L 1 bash -c '
    law=$0; E=$1; f='"$OUT"'/$law-$E
    timeout 1500 '"$PY"' -m pnm_petsc run runs/cases/A.toml --set E_star=$E --set contact=$law --set couple_anderson=10 \
      --set snapshot_pv=0 --progress 0 --out $f.h5 > $f.log 2>&1
    echo "$law E*=$E exit $?"'
"$PY" runs/soft-solids/summary.py "$OUT"
