# Two entry points on a fresh machine: `make demo` and `make test`. Both create .venv and install.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: install demo test lint bench clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	# The CPU build of torch lies on disk; pinning it first keeps pip from pulling a CUDA build.
	$(PY) -m pip install -q torch==2.13.0
	$(PY) -m pip install -q -e '.[dev,sim,check,fast,logs,ray]'
	touch $(STAMP)

install: $(STAMP)

lint: install
	$(VENV)/bin/ruff check .
	$(VENV)/bin/mypy rulebook

# Two pytest workers, one per core (pytest-xdist); a test file stays on one worker (module fixtures
# such as the local Ray instance are built once). 6.4 min on 2 quiet cores, 12.8 min in one process.
test: install lint
	$(VENV)/bin/python -m pytest -n 2 --dist loadfile

demo: install
	bash scripts/demo.sh

bench: install
	$(PY) benchmarks/bench_scorer.py

clean:
	rm -rf $(VENV) runs .hypothesis
