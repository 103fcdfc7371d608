#!/usr/bin/env bash
# Issue 30, censoring: every run of the ratio and disturbance stores (both
# profiles) that ran to the 1500 s cap, rerun with a 3000 s cap, paired by seed
# (the same cell and seed as the stored run), into docs/sweep/long-cap.jsonl.
# The leader-based ratio cell at black 0.48 is rerun whole (its first 20 seeds): its 15
# runs that decided before 1500 s are the control that the cap changes
# nothing in a run that ends before it (same trace hash). Resumable: rerun
# this script. Niced, one run at a time (JOBS=N for more; the machine is shared).
set -euo pipefail
cd "$(dirname "$0")/.."
SUBCDM="${SUBCDM:-.venv/bin/subcdm}"
OUT=docs/sweep/long-cap.jsonl
CAP=3000
if [[ ! -f "$OUT" && -f "$OUT.gz" ]]; then gunzip -k "$OUT.gz"; fi
run() { echo "== $(date -u +%H:%M:%S) $*" >&2; nice -n 19 "$SUBCDM" sweep "$@" --max-time $CAP --jobs "${JOBS:-1}" --out "$OUT"; }
# the ratio sweep's leader-based cell at 0.48, whole (coverage on, as the ratio sweep)
run sweeps/paper-ratio.toml --strategy leader --black 0.48 --reps 20
# every other paper run that reached the cap and has no rerun yet, found from
# the stores' rows (sweeps/capped.py: one cell and its seeds per line)
PY="${PY:-.venv/bin/python}"
rerun_capped() {  # STORE SWEEP_FILE [PROFILE]
  local store="$1" spec="$2" profile="${3:-paper}" line named=()
  [[ -f "$store" ]] || store="$store.gz"
  # the paper profile is the default and goes unnamed: named, it would be part
  # of the run's point, and the rerun would no longer pair with the stored run
  [[ "$profile" == paper ]] || named=(--profile "$profile")
  "$PY" sweeps/capped.py "$store" --profile "$profile" --reruns "$OUT" > "$OUT.todo"
  while read -r line; do
    # shellcheck disable=SC2086  # the line is sweep arguments
    run "$spec" "${named[@]}" $line
  done < "$OUT.todo"
  rm -f "$OUT.todo"
}
rerun_capped docs/sweep/robustness.jsonl sweeps/disturbances.toml
rerun_capped docs/sweep/ratio.jsonl sweeps/paper-ratio.toml
rerun_capped docs/sweep/robustness-reference.jsonl sweeps/disturbances.toml reference-code
rerun_capped docs/sweep/ratio-reference.jsonl sweeps/paper-ratio.toml reference-code
echo "== $(date -u +%H:%M:%S) done" >&2
