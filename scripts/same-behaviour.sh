#!/usr/bin/env bash
# Same behaviour before and after a change: runs two builds of `actor-reasoner` on the same
# seeded episodes and compares every episode they write and the tables they print.
#
#   scripts/same-behaviour.sh BEFORE_BIN AFTER_BIN [WORKDIR]
#
# BEFORE_BIN is typically an older checkout's build:
#   git worktree add /tmp/before REV && (cd /tmp/before && cargo build --release)
#   scripts/same-behaviour.sh /tmp/before/target/release/actor-reasoner target/release/actor-reasoner
#
# Compared: the baselines (idm, game) over 300 episodes per scenario on two seeds, and the
# Actor-Reasoner with two of its variants on a small memory (trained once by BEFORE_BIN and
# read by both) with a fixed Reasoner latency, so that every run is deterministic. Timing
# columns (latencies, wall time) are left out; everything else must be equal.
set -euo pipefail
before=${1:?usage: same-behaviour.sh BEFORE_BIN AFTER_BIN [WORKDIR]}
after=${2:?usage: same-behaviour.sh BEFORE_BIN AFTER_BIN [WORKDIR]}
work=${3:-out/same-behaviour}
mkdir -p "$work"
for bin in "$before" "$after"; do
    [ -x "$bin" ] || { echo "not an executable: $bin" >&2; exit 2; }
done

memory="$work/memory.sqlite"
if [ ! -f "$memory" ]; then
    echo "training a small memory with $before (2 intersection episodes, seed 5)"
    "$before" train --scenario intersection --episodes 2 --seed 5 --memory "$memory" >"$work/train.log" 2>&1
fi

# Tables without timing: the summary table, and the observer table; an Actor-Reasoner row's
# latency columns are dropped.
tables() {
    awk '/^\|/ {print; next} {print ""}' "$1" | cat -s |
        sed -E '/reasoner p50|retrieval p50/,/^$/d'
}

run_case() { # NAME ARGS...
    local name=$1
    shift
    for side in before after; do
        local bin=$before
        [ "$side" = after ] && bin=$after
        "$bin" eval --quiet "$@" --out "$work/$name.$side.jsonl" >"$work/$name.$side.txt" 2>"$work/$name.$side.log"
        tables "$work/$name.$side.txt" >"$work/$name.$side.tables"
    done
    if cmp -s "$work/$name.before.jsonl" "$work/$name.after.jsonl" &&
        cmp -s "$work/$name.before.tables" "$work/$name.after.tables"; then
        echo "same: $name ($(wc -l <"$work/$name.after.jsonl") episodes, $(grep -c '^|' "$work/$name.after.tables") table lines)"
    else
        echo "DIFFERENT: $name"
        diff "$work/$name.before.tables" "$work/$name.after.tables" | head -20 || true
        failed=1
    fi
}

failed=0
for seed in 11 23; do
    run_case "baselines-seed$seed" --scenario all --hvs 1 --policy idm,game --episodes 300 --seed "$seed"
done
run_case "baselines-3hv" --scenario intersection --hvs 3 --policy idm,game --episodes 300 --seed 11
for seed in 11 23; do
    run_case "actor-reasoner-seed$seed" --scenario intersection --hvs 1 \
        --policy actor-reasoner,ar-no-partition --episodes 5 --seed "$seed" \
        --memory "$memory" --reasoner-latency-ms 300 --empty-layer slower --weights f32
done
[ "$failed" = 0 ] && echo "all runs behave the same" || { echo "some runs differ"; exit 1; }
