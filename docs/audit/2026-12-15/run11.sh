#!/bin/bash
# usage: run11.sh FILE [args]  -- runs rulebook check on audit11
cd /work/wt/audit11 && PYTHONPATH=/work/wt/audit11 nice timeout ${T:-60} /work/main/.venv/bin/python -m rulebook.cli check "$@"; echo "rc=$?"
