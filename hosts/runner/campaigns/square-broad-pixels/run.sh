#!/bin/sh
# Runs this folder's campaign (the actor sees the two cameras and the proprioception) and the
# same campaign on the whole low-dimensional observation (no [[train.cameras]], no train.obs)
# into RUNS (default target/pixels), one after the other, and prints each one's status with its
# round-1 success rate. Resumable: rerun it after an interruption. Needs a built `mulligan`
# (cargo xtask campaign builds it) and the set-up of `cargo xtask setup`.
set -eu
here=$(cd "$(dirname "$0")" && pwd)
root=$(cd "$here/../../../.." && pwd)
runs=${RUNS:-$root/target/pixels}
mulligan=${MULLIGAN:-$root/target/debug/mulligan}
mkdir -p "$runs"
# The low-dimensional twin: the same file without the lines that make the actor see.
sed -e '/^obs = /d' -e '/^\[\[train.cameras\]\]/,/^height/d' -e 's/^name = "square-broad-pixels"/name = "square-broad-lowdim"/' \
  "$here/campaign.toml" > "$runs/lowdim.toml"
"$mulligan" campaign run --dir "$runs/pixels" --config "$here/campaign.toml" --progress json 2> "$runs/pixels.log"
"$mulligan" campaign run --dir "$runs/lowdim" --config "$runs/lowdim.toml" --progress json 2> "$runs/lowdim.log"
for c in pixels lowdim; do
  echo "== $c"
  "$mulligan" campaign status --dir "$runs/$c"
done
