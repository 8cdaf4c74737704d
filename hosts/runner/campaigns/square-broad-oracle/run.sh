#!/bin/sh
# The oracle's headroom (campaign.toml here): seeds SEEDS (default 1-10) into RUNS (default
# target/square-broad-oracle), two at a time, the report over them in RUNS/report. About 45
# minutes for the ten on a 2-core machine (each seed's 4 rounds of a 512-episode diagnosis
# included); rerun it to resume. Needs a built `mulligan` (cargo xtask campaign builds it) and the set-up of
# `cargo xtask setup`.
set -eu
here=$(cd "$(dirname "$0")" && pwd)
root=$(cd "$here/../../../.." && pwd)
runs=${RUNS:-$root/target/square-broad-oracle}
mulligan=${MULLIGAN:-$root/target/debug/mulligan}
"$mulligan" campaign sweep --config "$here/campaign.toml" --seeds "${SEEDS:-1-10}" --jobs 2 --out "$runs"
