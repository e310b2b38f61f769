#!/usr/bin/env bash
# Every run behind docs/RESULTS.md (2026-12-21, a 2-core VM), from the run files' command lines.
# The Actor-Reasoner rows use the memory the repository ships (memory_index/shipped, SHA-256
# 314b06f9...a6f2), built by: actor-reasoner train --memory M --episodes 300 --weights f32
# --workers 2, with layer 2's vote weighing each phrasing by how well it matches (docs/MEMORY.md).
# The runs wrote to out/ablation; their run files were copied here (compact JSON).
set -euo pipefail
cd "$(dirname "$0")/../.."
common="--episodes 1000 --seed 9001 --ehmi rule --reasoner-latency-ms 300 --weights f32 --observed-episodes 0 --quiet --results out/ablation"
for humans in reference mixed; do
  actor-reasoner eval --scenario all --policy actor-reasoner,ar-no-instructions,ar-no-partition,ar-no-two-layer,reasoner-only,guard,idm,game,ppo --humans $humans $common --name ablation-$humans
done
for humans in mixed reference; do
  actor-reasoner eval --scenario intersection --hvs 3 --policy actor-reasoner,guard,idm,game,ppo --humans $humans $common --name ablation-3hv-$humans
done
for humans in mixed reference; do
  actor-reasoner eval --scenario all --policy actor-reasoner --guard --humans $humans $common --name guarded-$humans
done
# bench-retrieval.json is from 2026-12-13 (synthetic memories; layer 1 and 2 timings):
# actor-reasoner bench retrieval --sizes 1000,10000,100000 --queries 20000 --store-up-to 0 --hnsw-up-to 0 --json docs/results/bench-retrieval.json
for f in out/ablation/*.run.json; do cp "$f" docs/results/; done
actor-reasoner report --results docs/results --out docs/RESULTS.md --notes docs/results/notes.md
