#!/usr/bin/env bash
# Every run behind docs/RESULTS.md, in the order they ran (from the run files' command
# lines). Needs the memory they name: train it with the command in docs/results/notes.md.
# The runs wrote to out/results (session 5), out/results-v2/runs (session 6) or out/results-v3/runs
# (session 7); their run
# files were copied here.
set -euo pipefail
cd "$(dirname "$0")/../.."
actor-reasoner bench retrieval --sizes 1000,10000,100000 --queries 20000 --store-up-to 0 --hnsw-up-to 0 --json docs/results/bench-retrieval.json
actor-reasoner eval --scenario intersection --hvs 3 --policy idm,game --episodes 100 --seed 101 --quiet --results out/results --name baselines-3hv
actor-reasoner eval --scenario all --policy idm,game --episodes 100 --seed 101 --quiet --results out/results --name baselines-1hv
actor-reasoner eval --scenario intersection --hvs 3 --policy reasoner-only --episodes 100 --seed 101 --quiet --results out/results --name reasoner-only-3hv-100
actor-reasoner eval --scenario intersection --policy reasoner-only --episodes 100 --seed 101 --quiet --results out/results-v2/runs --name reasoner-only-intersection
actor-reasoner eval --scenario roundabout --policy reasoner-only --episodes 100 --seed 101 --quiet --results out/results-v2/runs --name reasoner-only-roundabout
actor-reasoner eval --scenario intersection --policy actor-reasoner --episodes 100 --guard --memory out/results-v2/memory.sqlite --reasoner-latency-ms 1000 --empty-layer nearest --seed 101 --quiet --results out/results-v2/runs --name ar-guard-intersection
actor-reasoner eval --scenario merge --policy reasoner-only --episodes 100 --seed 101 --quiet --results out/results-v2/runs --name reasoner-only-merge
actor-reasoner eval --scenario roundabout --policy actor-reasoner --episodes 100 --guard --memory out/results-v2/memory.sqlite --reasoner-latency-ms 1000 --empty-layer nearest --seed 101 --quiet --results out/results-v2/runs --name ar-guard-roundabout
actor-reasoner eval --scenario merge --policy actor-reasoner --episodes 100 --guard --memory out/results-v2/memory.sqlite --reasoner-latency-ms 1000 --empty-layer nearest --seed 101 --quiet --results out/results-v2/runs --name ar-guard-merge
actor-reasoner eval --scenario intersection --hvs 3 --policy actor-reasoner --episodes 100 --guard --memory out/results-v2/memory.sqlite --reasoner-latency-ms 1000 --empty-layer nearest --seed 101 --quiet --results out/results-v2/runs --name ar-guard-3hv
actor-reasoner eval --scenario merge --policy ar-no-instructions,ar-no-partition,ar-no-two-layer --episodes 100 --guard --memory out/results-v2/memory.sqlite --reasoner-latency-ms 1000 --empty-layer nearest --seed 101 --quiet --results out/results-v2/runs --name ablations-guard-merge
actor-reasoner eval --scenario intersection --policy ar-no-instructions,ar-no-partition,ar-no-two-layer --episodes 100 --guard --memory out/results-v2/memory.sqlite --reasoner-latency-ms 1000 --empty-layer nearest --seed 101 --quiet --results out/results-v2/runs --name ablations-guard-intersection
actor-reasoner eval --scenario intersection --policy actor-reasoner --episodes 100 --memory out/results-v2/memory.sqlite --reasoner-latency-ms 1000 --empty-layer nearest --seed 101 --quiet --results out/results-v2/runs --name ar-noguard-intersection
actor-reasoner eval --scenario roundabout --policy actor-reasoner --episodes 100 --memory out/results-v2/memory.sqlite --reasoner-latency-ms 1000 --empty-layer nearest --seed 101 --quiet --results out/results-v2/runs --name ar-noguard-roundabout
actor-reasoner eval --scenario roundabout --policy ar-no-instructions,ar-no-partition,ar-no-two-layer --episodes 100 --guard --memory out/results-v2/memory.sqlite --reasoner-latency-ms 1000 --empty-layer nearest --seed 101 --quiet --results out/results-v2/runs --name ablations-guard-roundabout
actor-reasoner eval --scenario merge --policy actor-reasoner --episodes 100 --memory out/results-v2/memory.sqlite --reasoner-latency-ms 1000 --empty-layer nearest --seed 101 --quiet --results out/results-v2/runs --name ar-noguard-merge
actor-reasoner eval --scenario intersection --hvs 3 --policy actor-reasoner --episodes 100 --memory out/results-v2/memory.sqlite --reasoner-latency-ms 1000 --empty-layer nearest --seed 101 --quiet --results out/results-v2/runs --name ar-noguard-3hv
actor-reasoner eval --scenario intersection --policy actor-reasoner --episodes 100 --guard --phrases default --memory out/results-v2/memory.sqlite --reasoner-latency-ms 1000 --empty-layer nearest --seed 101 --quiet --results out/results-v2/runs --name ar-guard-intersection-heldout-phrases
actor-reasoner eval --scenario intersection --policy actor-reasoner --episodes 100 --guard --hv-caution-scale 1.25 --empty-layer nearest --memory out/results-v2/memory.sqlite --reasoner-latency-ms 1000 --seed 101 --quiet --results out/results-v2/runs --name ar-guard-intersection-caution1.25
actor-reasoner eval --scenario intersection --policy actor-reasoner --episodes 100 --guard --hv-caution-scale 0.8 --memory out/results-v2/memory.sqlite --reasoner-latency-ms 1000 --empty-layer nearest --seed 101 --quiet --results out/results-v2/runs --name ar-guard-intersection-caution0.8
actor-reasoner eval --scenario intersection --policy actor-reasoner --episodes 100 --empty-layer slower --memory out/results-v2/memory.sqlite --reasoner-latency-ms 1000 --seed 101 --quiet --results out/results-v2/runs --name ar-reference-rule-intersection
# Session 7 (issue 8): the observer's ceiling and the Reasoner beside the observer, 300 baseline
# encounters per scenario (about 15 min each on 2 cores: three Reasoner calls per encounter).
for sc in intersection roundabout merge; do
  actor-reasoner eval --scenario $sc --policy idm --episodes 300 --seed 101 --reasoner-styles --quiet --results out/results-v3/runs --name styles-$sc
done
actor-reasoner report --results docs/results --out docs/RESULTS.md --notes docs/results/notes.md
