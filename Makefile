# The few commands people run. `make run` and `make test` work on a fresh machine:
# each creates .venv when missing, installing the pinned CPU torch first so that no
# resolver reaches for a CUDA build.
SHELL := /bin/bash
VENV ?= .venv
PY := $(VENV)/bin/python
PIP := $(PY) -m pip
STAMP := $(VENV)/.installed-stamp
PG_BIN := /usr/lib/postgresql/15/bin
CHROMIUM := /usr/bin/chromium

.PHONY: setup run run-mavlink demo test lint format typecheck pytest bench mutation system-deps clean

$(STAMP): pyproject.toml
	@test -x $(PY) || python3 -m venv $(VENV)
	$(PIP) install -q --upgrade pip
	$(PIP) install -q torch==2.13.0
	$(PIP) install -q -e '.[dev]'
	@touch $(STAMP)

setup: $(STAMP)

# System packages the tests drive for real: PostgreSQL server binaries, and Debian's
# Chromium for the browser tests (Playwright drives it; never `playwright install`).
system-deps:
	@if [ ! -x $(PG_BIN)/initdb ]; then \
	  echo "installing PostgreSQL 15 server binaries"; \
	  apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq postgresql-15 >/dev/null; \
	fi
	@if [ ! -x $(CHROMIUM) ]; then \
	  echo "installing Debian's chromium for the browser tests"; \
	  apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null; \
	fi

# The console on the embedded defaults: SQLite under data/, the simulated river, the
# shipped novice, http://127.0.0.1:8000 (map on :8080). Ctrl-C stops it cleanly.
run: setup
	$(VENV)/bin/spar serve

# The console flying the whole MAVLink path (MAVSDK <-> the MAVLink vehicle simulator).
run-mavlink: setup
	$(VENV)/bin/spar serve --vehicle mavlink-sim

# The simulator alone: one scripted flight to runs/demo (MP4 + top-down PNG).
demo: setup
	$(VENV)/bin/spar sim --preset medium --seed 0 --policy scripted --out runs/demo

lint: setup
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

format: setup
	$(VENV)/bin/ruff format .
	$(VENV)/bin/ruff check --fix .

typecheck: setup
	$(VENV)/bin/mypy core storage server bench tests

pytest: setup system-deps
	$(PY) -m pytest -q

test: lint typecheck pytest

bench: setup
	$(PY) bench/sim.py

# Mutation testing of the modules where a silent bug costs most (bench/mutation.py).
# Not part of `make test` or CI: it takes tens of minutes. Niced so it only takes idle CPU.
MUTATION_JOBS ?= 2
mutation: setup
	nice -n 19 $(PY) bench/mutation.py --jobs $(MUTATION_JOBS) $(MODULES)

clean:
	rm -rf $(VENV) build mutants *.egg-info .mypy_cache .ruff_cache .pytest_cache
