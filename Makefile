# Two commands are all the set-up: `make demo` and `make test`. Each creates .venv if it is
# missing and installs the pinned dependencies into it (re-installed when pyproject.toml changes).
PYTHON ?= python3.11
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: demo test lint bench clean

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[leo,shields,ray,dev]'
	touch $(STAMP)

# The main job: the LEO comparison of paper Table 4 at the quick budget (an existing runs/demo
# from an earlier `make demo` is reused part by part; delete it to start afresh).
demo: $(STAMP)
	$(VENV)/bin/opsrl compare --task leo --preset quick --out runs/demo

# One test process per core (pytest-xdist), each test file in one process (module fixtures are
# built once); TEST_WORKERS=0 runs the suite in this process alone.
TEST_WORKERS ?= auto
test: $(STAMP)
	$(PY) -m pytest -q -n $(TEST_WORKERS) --dist loadfile

lint: $(STAMP)
	$(VENV)/bin/ruff check src tests bench
	$(VENV)/bin/ruff format --check src tests bench
	$(VENV)/bin/mypy
	$(VENV)/bin/lint-imports

bench: $(STAMP)
	$(PY) bench/env_throughput.py
	$(PY) bench/ppo_throughput.py
	$(PY) bench/basilisk_speed.py
	$(PY) bench/surrogate_speed.py
	$(PY) bench/shield_synthesis.py
	$(PY) bench/shield_overhead.py
	$(PY) bench/onboard_latency.py
	$(PY) bench/jax_ppo_throughput.py

clean:
	rm -rf $(VENV) runs build *.egg-info
