#!/usr/bin/env bash
# `make demo`: the main job on its built-in defaults, growing as the project does.
set -euo pipefail
RB=.venv/bin/rulebook
mkdir -p runs
echo "== lint every rule file (syntax, names, types, units, priorities, z3 proof that rules are >= 0)"
$RB lint rules/paper.rb rules/repaired.rb rules/examples/*.rb
echo "== the paper's rulebook"
$RB show rules/paper.rb
echo "== score a random realization of 1000 states x 8 objects"
.venv/bin/python - <<'PY'
import numpy as np
from benchmarks.bench_scorer import random_world
np.savez("runs/demo_world.npz", **random_world(1000, 8, seed=0))
PY
$RB score rules/paper.rb runs/demo_world.npz
echo "== prove the paper's lemmas under every one-step model (docs/paper.md reads the verdicts)"
# --timeout 30: a margin for a loaded machine (every query runs a portfolio of strategies and seeds; quiet: ~1 s for the slowest)
$RB check proofs/paper.rb --timeout 30 --save runs/counterexamples || echo "(a lemma lacks its expected verdict: see the table)"
echo "== the repaired rulebook (rules/repaired.rb): Lemmas 1-3 and the corollary under the exact model"
$RB check proofs/repaired.rb --model exact --timeout 30 || echo "(a lemma lacks its expected verdict: see the table)"
echo "== a synthetic fleet of Parquet logs, scored per log by the fused backend"
rm -rf runs/demo_fleet runs/demo_fleet_scores.parquet
$RB fleet --logs 20 --steps 200 --seed 0 --out runs/demo_fleet
$RB score rules/repaired.rb runs/demo_fleet --out runs/demo_fleet_scores.parquet --backend fused
echo "== one closed-loop episode with ground-truth perception, as a GIF"
$RB sim --map train --scenario lead_brake --seed 3 --fog 40 --out runs/demo_lead_brake.gif
echo "== the shipped detector, per fog level"
$RB detect --fog 0,20,40,60 --images 50
echo "== fine-tune it briefly with the perception reward (pc) and the rulebook reward (rb), then evaluate"
rm -rf runs/demo_pc runs/demo_rb report/demo
$RB train --reward pc --epochs 3 --seed 0 --out runs/demo_pc
$RB train --reward rb --epochs 3 --seed 0 --out runs/demo_rb
$RB eval runs/demo_pc runs/demo_rb --fog 0,40 --episodes 10 --out report/demo
echo "tables: report/demo/tables.md; figures: report/demo/*.png"
