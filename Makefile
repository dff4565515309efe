# The few commands people run. `make run` and `make test` work on a fresh machine:
# each creates .venv when missing and installs exactly requirements.lock into it (every
# package, direct and transitive, pinned with its hashes; the CPU torch wheel among them).
SHELL := /bin/bash
VENV ?= .venv
PY := $(VENV)/bin/python
PIP := $(PY) -m pip
LOCK := requirements.lock
STAMP := $(VENV)/.installed-stamp
PG_BIN := /usr/lib/postgresql/15/bin
CHROMIUM := /usr/bin/chromium
# pip-compile's flags: the dev extra and the build backend too (`-e .` builds without
# isolation, from the locked setuptools), pip itself pinned, hashes for every file.
PIP_COMPILE_FLAGS := --generate-hashes --extra dev --all-build-deps --allow-unsafe \
	--strip-extras --no-emit-index-url --no-emit-find-links

.PHONY: setup lock lock-check run run-mavlink demo test lint format typecheck pytest bench mutation system-deps clean

# A stale lock stops here, before anything is installed, with the command that refreshes it.
lock-check:
	@python3 .ci/lockfile.py check

$(STAMP): $(LOCK) pyproject.toml
	@python3 .ci/lockfile.py check
	@test -x $(PY) || python3 -m venv $(VENV)
	$(PIP) install -q --require-hashes --no-deps -r $(LOCK)
	$(PIP) install -q --no-deps --no-build-isolation -e .
	$(PY) .ci/lockfile.py sync $(PY)
	@touch $(STAMP)

# Re-resolve requirements.lock from pyproject.toml (kept pins stay where they still fit;
# `make lock UPGRADE=1` moves every package to the newest release the registry has).
lock:
	@test -x $(VENV)/bin/pip-compile || { test -x $(PY) || python3 -m venv $(VENV); \
	  $(PIP) install -q --require-hashes --no-deps -r $(LOCK); }
	$(VENV)/bin/pip-compile --quiet $(PIP_COMPILE_FLAGS) $(if $(UPGRADE),--upgrade) \
	  --output-file $(LOCK) pyproject.toml
	python3 .ci/lockfile.py stamp
	@echo "$(LOCK) refreshed: commit it with pyproject.toml"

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
# shipped novice, http://127.0.0.1:8000 (the map at /map/). Ctrl-C stops it cleanly.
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
	$(VENV)/bin/mypy core storage server bench tests .ci/lockfile.py .ci/import_cycles.py

pytest: setup system-deps
	$(PY) -m pytest -q

test: lock-check lint typecheck pytest

bench: setup
	$(PY) bench/sim.py

# Mutation testing of the modules where a silent bug costs most (bench/mutation.py).
# Not part of `make test` or CI: it takes tens of minutes. Niced so it only takes idle CPU.
MUTATION_JOBS ?= 2
mutation: setup
	nice -n 19 $(PY) bench/mutation.py --jobs $(MUTATION_JOBS) $(MODULES)

clean:
	rm -rf $(VENV) build mutants *.egg-info .mypy_cache .ruff_cache .pytest_cache
