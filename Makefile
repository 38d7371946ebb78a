# Two commands are all the set-up: `make demo` and `make test`. Each creates .venv if it is
# missing and installs the pinned dependencies into it (re-installed when pyproject.toml changes).
PYTHON ?= python3.11
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: demo test lint docs bench clean

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[leo,shields,ray,dev,docs]'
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
	$(VENV)/bin/ruff check src tests bench docs
	$(VENV)/bin/ruff format --check src tests bench docs
	$(VENV)/bin/mypy
	$(VENV)/bin/lint-imports

# The documentation site into site/ (strict: a broken link or reference fails), then the docs'
# tests: every example of the pages executed, the built site opened in headless Chromium.
docs: $(STAMP)
	NO_MKDOCS_2_WARNING=1 $(VENV)/bin/mkdocs build --strict --quiet
	$(PY) -m pytest -q -m docs tests/docs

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
	rm -rf $(VENV) runs build site *.egg-info
