#!/bin/sh
# The secondary arm pre-registered in campaign.toml here: seeds SEEDS (default 1-15, the seed
# study's) into RUNS (default target/square-broad-hardness), two at a time, the report over them
# in RUNS/report, then `mulligan study plan` on what ran. About 21 minutes on a 2-core machine
# with nothing else running; rerun it to resume. Needs a built `mulligan` (cargo xtask campaign builds it) and the set-up of
# `cargo xtask setup`.
set -eu
here=$(cd "$(dirname "$0")" && pwd)
root=$(cd "$here/../../../.." && pwd)
runs=${RUNS:-$root/target/square-broad-hardness}
mulligan=${MULLIGAN:-$root/target/debug/mulligan}
"$mulligan" campaign sweep --config "$here/campaign.toml" --seeds "${SEEDS:-1-15}" --jobs 2 --out "$runs"
"$mulligan" study plan --pilot "$runs"/seed-* --effect 0.05
