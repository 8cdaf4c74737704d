#!/bin/sh
# Do failures cluster on the Panda (#18)? The uniform arm's (HG-DAgger's) round-4 models of
# SQUARE-NARROW (86% success) and SQUARE-BROAD (64%), each diagnosed by `mulligan campaign
# diagnose` (512 Sobol states x 4 draws). Campaigns go to RUNS (default target/diagnoses-panda),
# the diagnoses into each campaign's diagnoses/ folder (compare them with square-narrow/ and
# square-broad/ here). About an hour on a 2-core machine (12 and 17 minutes of campaigns, about
# 10 minutes a diagnosis). Needs a built `mulligan` (cargo xtask campaign builds it) and the
# set-up of `cargo xtask setup` (robosuite's files).
set -eu
here=$(cd "$(dirname "$0")" && pwd)
root=$(cd "$here/../../../.." && pwd)
runs=${RUNS:-$root/target/diagnoses-panda}
mulligan=${MULLIGAN:-$root/target/debug/mulligan}
"$mulligan" campaign run --dir "$runs/square-narrow" --config "$here/square-narrow.toml" --progress quiet
"$mulligan" campaign diagnose --dir "$runs/square-narrow" --arm hg-dagger --round 4
"$mulligan" campaign run --dir "$runs/square-broad" --config "$here/square-broad.toml" --progress quiet
"$mulligan" campaign diagnose --dir "$runs/square-broad" --arm hg-dagger --round 4
