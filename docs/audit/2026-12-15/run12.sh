#!/bin/bash
# usage: run12.sh CMD FILE [args]
cd /work/wt/audit12 && PYTHONPATH=/work/wt/audit12 nice timeout ${T:-60} /work/main/.venv/bin/python -m rulebook.cli "$@"; echo "rc=$?"
