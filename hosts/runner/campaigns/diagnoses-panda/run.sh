#!/bin/sh
# Do failures cluster on the Panda (#18)? The uniform arm's (HG-DAgger's) SQUARE-NARROW model at
# 70-90% success, diagnosed by `mulligan campaign diagnose` (512 Sobol states x 4 draws), and
# SQUARE-BROAD's campaign on the same settings. Campaigns go to RUNS (default
# target/diagnoses-panda), the diagnoses into each campaign's diagnoses/ folder (compare them
# with square-narrow/ here). About 45 minutes on a 2-core machine. Needs a built `mulligan`
# (cargo xtask campaign builds it) and the set-up of `cargo xtask setup` (robosuite's files).
set -eu
here=$(cd "$(dirname "$0")" && pwd)
root=$(cd "$here/../../../.." && pwd)
runs=${RUNS:-$root/target/diagnoses-panda}
mulligan=${MULLIGAN:-$root/target/debug/mulligan}
"$mulligan" campaign run --dir "$runs/square-narrow" --config "$here/square-narrow.toml" --progress quiet
"$mulligan" campaign diagnose --dir "$runs/square-narrow" --arm hg-dagger --round 4
"$mulligan" campaign run --dir "$runs/square-broad" --config "$here/square-broad.toml" --progress quiet
