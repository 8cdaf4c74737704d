#!/bin/sh
# Do failures cluster on the current simulator (the floating gripper)? The uniform arm's models
# at 70-90% success, diagnosed by `mulligan campaign diagnose` (512 Sobol states x 4 draws):
# SQUARE-BROAD's round-2 HG-DAgger model of the embedded default campaign (seed 7) and
# SQUARE-NARROW's round-1 model of square-narrow.toml here. Campaigns go to RUNS (default
# target/diagnoses), the diagnoses into each campaign's diagnoses/ folder (compare them with
# square-broad/ and square-narrow/ here: the same outcomes, bit for bit). About 10 minutes on a
# 2-core machine. Needs a built `mulligan` (cargo xtask campaign builds it) and the set-up of
# `cargo xtask setup`.
set -eu
here=$(cd "$(dirname "$0")" && pwd)
root=$(cd "$here/../../../.." && pwd)
runs=${RUNS:-$root/target/diagnoses}
mulligan=${MULLIGAN:-$root/target/debug/mulligan}
"$mulligan" campaign run --dir "$runs/square-broad" --progress quiet
"$mulligan" campaign diagnose --dir "$runs/square-broad" --arm hg-dagger --round 2
"$mulligan" campaign run --dir "$runs/square-narrow" --config "$here/square-narrow.toml" --progress quiet
"$mulligan" campaign diagnose --dir "$runs/square-narrow" --arm hg-dagger --round 1
