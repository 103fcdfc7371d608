#!/usr/bin/env bash
# Every sweep behind the README's fidelity table (issues 9 and 17), in the order
# the verdicts need them. Each step resumes: rerun this script after an
# interrupt (or in a later session) and it skips every finished run. The
# stores are plain JSONL while they grow; commit them gzipped
# (gzip -9 -k docs/sweep/NAME.jsonl), and gunzip a committed .gz before
# resuming it. JOBS (default: the cores) is read again before every step.
#
#   sweeps/campaign.sh            # all of it: 7204 runs, 58 700 CPU s (~8.2 h of 2 cores) as
#                                 # measured on the pure-Python path; about x5 less with the
#                                 # compiled tick (docs/sweeps.md, "Sweep benchmark")
#
# The reference-code profile's robustness step is trimmed to the cells its
# verdicts need (baseline, noise 20/40 %, both reduced-communication
# scenarios that are not drops, faulty robots) at black 0.44, 20 repetitions.
# Add the others with --scenario and --black.
#   then: see docs/fidelity.md for the report command
set -euo pipefail
cd "$(dirname "$0")/.."
SUBCDM="${SUBCDM:-.venv/bin/subcdm}"
jobs() {  # JOBS_FILE (if set and not empty) lets a long campaign change its pace
  local j=""; [[ -n "${JOBS_FILE:-}" ]] && j="$(cat "$JOBS_FILE" 2>/dev/null || true)"
  echo "${j:-${JOBS:-$(nproc)}}"
}
step() {
  # a committed store is gzipped: resume from it
  local out="" prev="" a
  for a in "$@"; do [[ "$prev" == "--out" ]] && out="$a"; prev="$a"; done
  if [[ ! -f "$out" && -f "$out.gz" ]]; then gunzip -k "$out.gz"; fi
  echo "== $(date -u +%H:%M:%S) $*" >&2
  "$SUBCDM" sweep "$@" --jobs "$(jobs)"
}

# the paper profile: the ratio sweep, robustness (R1-R3), R4, fixed s
step sweeps/paper-ratio.toml --reps 100 --out docs/sweep/ratio.jsonl
step sweeps/disturbances.toml --out docs/sweep/robustness.jsonl
step sweeps/moran.toml --out docs/sweep/moran.jsonl
step sweeps/fixed-s.toml --reps 20 --out docs/sweep/fixed-s.jsonl
step sweeps/fixed-s-tail.toml --out docs/sweep/fixed-s.jsonl
# DMMD (the majority rule) against DMVD: the ratio sweep's seeds (its first 20
# repetitions) at black 0.44 (issue 19's fidelity note; more with --black)
step sweeps/paper-ratio.toml --reps 20 --black 0.44 --set dmvd.method=dmmd \
    --out docs/sweep/dmmd.jsonl
# the reference-code profile (the authors' ARGoS values): the same verdicts.
# Trimmed to fit a session: the disturbances at black 0.44 only (20 pairs per
# cell, as every verdict needs), the ratio sweep at five other fractions
# (its 0.44 point is the disturbance sweep's baseline: the same seeds).
step sweeps/disturbances.toml --profile reference-code --black 0.44 \
    --scenario baseline,noise-20,noise-40,comm-period-10,comm-reduced,faulty-robots \
    --out docs/sweep/robustness-reference.jsonl
step sweeps/paper-ratio.toml --reps 20 --profile reference-code \
    --black 0.34,0.38,0.42,0.46,0.48 --out docs/sweep/ratio-reference.jsonl
# its fixed-s claims (issue 17): the same two sweeps as the paper profile's
step sweeps/fixed-s.toml --reps 20 --profile reference-code --out docs/sweep/fixed-s-reference.jsonl
step sweeps/fixed-s-tail.toml --profile reference-code --out docs/sweep/fixed-s-reference.jsonl
# issue 30, the paper's scale: the disturbance cells whose verdicts sit near
# their thresholds (R1's leader-based accuracy, R3) to 40 pairs per black
# (repetitions 21-40: the same seeds as every other cell's first 20 and then
# new ones), and every disturbance at two more floors, 0.36 and 0.46
step sweeps/disturbances.toml --reps 40 --strategy leader \
    --scenario baseline,noise-10,noise-20,faulty-robots --out docs/sweep/robustness.jsonl
step sweeps/disturbances.toml --reps 40 --strategy distributed \
    --scenario baseline,faulty-robots --out docs/sweep/robustness.jsonl
step sweeps/disturbances.toml --black 0.36,0.46 --out docs/sweep/robustness.jsonl
# R2's leader-based decision-quality part held by one run at 20 pairs per black
# (35/40 against 40/40, -12.5 points [-26.1, -1.3]): to 40 pairs as well
step sweeps/disturbances.toml --reps 40 --strategy leader --scenario comm-reduced \
    --black 0.40,0.44 --out docs/sweep/robustness.jsonl
# and the same near-threshold cells to 40 pairs there too (every floor alike);
# their baseline runs are the ratio sweep's (the same seeds), so none is rerun
step sweeps/disturbances.toml --reps 40 --strategy leader --black 0.36,0.46 \
    --scenario noise-10,noise-20,faulty-robots --out docs/sweep/robustness.jsonl
step sweeps/disturbances.toml --reps 40 --strategy distributed --black 0.36,0.46 \
    --scenario faulty-robots --out docs/sweep/robustness.jsonl
# issue 30: every paper run that reached the 1500 s cap, rerun at 3000 s paired by
# seed (docs/sweep/long-cap.jsonl; niced, one run at a time)
sweeps/long-cap.sh
