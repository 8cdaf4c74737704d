#!/bin/sh
# Runs this folder's campaign at seeds 1-5 (two at a time) into RUNS (default target/seeds) and
# writes the report over the seeds to RUNS/report. Resumable: rerun it after an interruption.
# Needs a built `mulligan` (cargo xtask campaign builds it) and the set-up of `cargo xtask setup`.
set -eu
here=$(cd "$(dirname "$0")" && pwd)
root=$(cd "$here/../../../.." && pwd)
runs=${RUNS:-$root/target/seeds}
mulligan=${MULLIGAN:-$root/target/debug/mulligan}
mkdir -p "$runs"
lane() {
  for s in "$@"; do
    "$mulligan" campaign run --dir "$runs/seed-$s" --config "$here/campaign.toml" --seed "$s" --progress json \
      2> "$runs/seed-$s.log"
  done
}
lane 1 3 5 &
lane 2 4 &
wait
# From inside RUNS, so that the report names the campaigns by their folders only.
cd "$runs"
"$mulligan" campaign compare --out report seed-1 seed-2 seed-3 seed-4 seed-5
echo "the report over the seeds is $runs/report/index.html"
