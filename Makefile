# `make run` and `make test` work on a fresh machine: they create .venv and install first.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: run test test-fast bench clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[test]'
	touch $(STAMP)

# the default scenario: Section 4.1 of the paper on factory map 1, a full 8 h shift
run: $(STAMP)
	$(VENV)/bin/agv-des run scenarios/paper_map1.toml

test: $(STAMP)
	$(PY) -m pytest -q

test-fast: $(STAMP)
	$(PY) -m pytest -q -m "not slow"

# time benchmarks while nothing else runs on the machine
bench: $(STAMP)
	$(PY) -m pip install -q -e '.[bench]'
	$(PY) benchmarks/table1.py --json benchmarks/results/table1.json
	$(PY) benchmarks/mapf.py --json benchmarks/results/mapf.json
	$(PY) benchmarks/shift.py --json benchmarks/results/shift.json
	$(PY) benchmarks/sweep.py --json benchmarks/results/sweep.json
	$(PY) benchmarks/execution.py --hours 4 --seeds 5 --json benchmarks/results/execution.json

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache
