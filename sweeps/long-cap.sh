#!/usr/bin/env bash
# Issue 30, censoring: every paper-profile run of the ratio and disturbance
# stores that ran to the 1500 s cap, rerun with a 3000 s cap, paired by seed
# (the same cell and seed as the stored run), into docs/sweep/long-cap.jsonl.
# The leader-based ratio cell at black 0.48 is rerun whole (20 seeds): its 15
# runs that decided before 1500 s are the control that the cap changes
# nothing in a run that ends before it (same trace hash). Resumable: rerun
# this script. Niced, one run at a time (the machine is shared).
set -euo pipefail
cd "$(dirname "$0")/.."
SUBCDM="${SUBCDM:-.venv/bin/subcdm}"
OUT=docs/sweep/long-cap.jsonl
CAP=3000
if [[ ! -f "$OUT" && -f "$OUT.gz" ]]; then gunzip -k "$OUT.gz"; fi
run() { echo "== $(date -u +%H:%M:%S) $*" >&2; nice -n 19 "$SUBCDM" sweep "$@" --max-time $CAP --jobs 1 --out "$OUT"; }
# the ratio sweep's leader-based cell at 0.48, whole (coverage on, as the ratio sweep)
run sweeps/paper-ratio.toml --strategy leader --black 0.48 --reps 20
# the disturbance sweep's runs that reached the cap (seeds from docs/sweep/robustness.jsonl.gz)
d() { run sweeps/disturbances.toml --strategy "$1" --scenario "$2" --black "$3" --seeds "$4"; }
d leader noise-20 0.44 381472332,1347748915,849463510
d leader comm-period-10 0.40 1665169945,717825040
d leader comm-period-10 0.44 1928401555,1793533263,1844686232,1826858840,1581048873,434398278
d leader comm-reduced 0.40 1928401555,849463510,1844686232
d leader comm-reduced 0.44 1839656119,38817230,1918933416
d leader noise-30 0.44 381472332,1793533263,1826858840
d leader noise-40 0.40 1347748915,1793533263
d leader noise-40 0.44 381472332,1262315925,38817230,1665169945,2056214050,488569669,1581048873,434398278
d distributed noise-30 0.44 381472332
d distributed noise-40 0.40 488569669
d distributed noise-40 0.44 717825040,488569669,434398278
echo "== $(date -u +%H:%M:%S) done" >&2
