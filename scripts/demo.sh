#!/usr/bin/env bash
# `make demo`: the main job on its built-in defaults, growing as the project does.
set -euo pipefail
RB=.venv/bin/rulebook
echo "== lint every rule file (syntax, names, types, units, priorities, z3 proof that rules are >= 0)"
$RB lint rules/paper.rb rules/examples/*.rb
echo "== the paper's rulebook"
$RB show rules/paper.rb
echo "== score a random realization of 1000 states x 8 objects"
mkdir -p runs
.venv/bin/python - <<'PY'
import numpy as np
from benchmarks.bench_scorer import random_world
np.savez("runs/demo_world.npz", **random_world(1000, 8, seed=0))
PY
$RB score rules/paper.rb runs/demo_world.npz
