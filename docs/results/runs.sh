#!/usr/bin/env bash
# Every run behind docs/RESULTS.md, in the order they ran (from the run files' command
# lines). Needs the memory they name: train it with the command in docs/results/notes.md.
set -euo pipefail
cd "$(dirname "$0")/../.."
actor-reasoner bench retrieval --sizes 1000,10000,100000 --queries 20000 --store-up-to 0 --hnsw-up-to 0 --json docs/results/bench-retrieval.json
actor-reasoner eval --scenario intersection --hvs 3 --policy idm,game --episodes 100 --seed 101 --quiet --results docs/results --name baselines-3hv
actor-reasoner eval --scenario all --policy idm,game --episodes 100 --seed 101 --quiet --results docs/results --name baselines-1hv
actor-reasoner eval --scenario intersection --policy actor-reasoner --episodes 100 --seed 101 --quiet --results docs/results --memory out/results/memory.sqlite --reasoner-latency-ms 1000 --empty-layer nearest --guard --name ar-guard-intersection
actor-reasoner eval --scenario roundabout --policy actor-reasoner --episodes 100 --seed 101 --quiet --results docs/results --memory out/results/memory.sqlite --reasoner-latency-ms 1000 --empty-layer nearest --guard --name ar-guard-roundabout
actor-reasoner eval --scenario merge --policy actor-reasoner --episodes 100 --seed 101 --quiet --results docs/results --memory out/results/memory.sqlite --reasoner-latency-ms 1000 --empty-layer nearest --guard --name ar-guard-merge
actor-reasoner eval --scenario intersection --hvs 3 --policy actor-reasoner --episodes 100 --seed 101 --quiet --results docs/results --memory out/results/memory.sqlite --reasoner-latency-ms 1000 --empty-layer nearest --guard --name ar-guard-3hv
actor-reasoner eval --scenario intersection --policy actor-reasoner --episodes 100 --seed 101 --quiet --results docs/results --memory out/results/memory.sqlite --reasoner-latency-ms 1000 --empty-layer nearest --name ar-noguard-intersection
actor-reasoner eval --scenario roundabout --policy actor-reasoner --episodes 100 --seed 101 --quiet --results docs/results --memory out/results/memory.sqlite --reasoner-latency-ms 1000 --empty-layer nearest --name ar-noguard-roundabout
actor-reasoner eval --scenario merge --policy actor-reasoner --episodes 100 --seed 101 --quiet --results docs/results --memory out/results/memory.sqlite --reasoner-latency-ms 1000 --empty-layer nearest --name ar-noguard-merge
actor-reasoner eval --scenario intersection --hvs 3 --policy actor-reasoner --episodes 100 --seed 101 --quiet --results docs/results --memory out/results/memory.sqlite --reasoner-latency-ms 1000 --empty-layer nearest --name ar-noguard-3hv
actor-reasoner eval --scenario intersection --policy ar-no-instructions,ar-no-partition,ar-no-two-layer --episodes 50 --seed 101 --quiet --results docs/results --memory out/results/memory.sqlite --reasoner-latency-ms 1000 --empty-layer nearest --guard --name ablations-guard-intersection
actor-reasoner eval --scenario intersection --policy ar-no-instructions,ar-no-partition,ar-no-two-layer --episodes 30 --seed 101 --quiet --results docs/results --memory out/results/memory.sqlite --reasoner-latency-ms 1000 --empty-layer nearest --name ablations-noguard-intersection
actor-reasoner eval --scenario intersection --policy actor-reasoner --episodes 30 --seed 101 --quiet --results docs/results --memory out/results/memory.sqlite --reasoner-latency-ms 1000 --empty-layer slower --name ar-reference-rule-intersection
actor-reasoner eval --scenario intersection --hvs 3 --policy reasoner-only --episodes 100 --seed 101 --quiet --results docs/results --name reasoner-only-3hv-100
actor-reasoner report --results docs/results --out docs/RESULTS.md --notes docs/results/notes.md
