# Every target works from a clean clone: `make install` builds .venv, the others build it when missing.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: install test check lint bench run clean

install: $(STAMP)

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

lint: $(STAMP)
	$(VENV)/bin/ruff check planner floorplans service tests benchmarks
	$(VENV)/bin/lint-imports --no-cache
	$(VENV)/bin/mypy

# The planner's and the floor plans' tests are pure computation with no timing in them: they run on both
# cores. The service's run two at a time, a test file per worker (a module's live server starts once); most
# of their time is spent waiting on time-scaled trips, leases and servers. Those marked `timing` (they measure
# what a live loop does each control period, on a quiet machine) run alone after them. Then the tests marked
# `postgres` (none of them `timing`) again on PostgreSQL, when a server answers (tests/postgres_pass.py).
SERVICE_PARALLEL := -n 2 --dist loadfile

test: lint
	$(PY) -m pytest -q -n 2 --durations=15 tests/planner tests/floorplans
	$(PY) -m pytest -q $(SERVICE_PARALLEL) --durations=40 -m "not timing" tests/service tests/test_deploy_files.py
	$(PY) -m pytest -q --durations=10 -m timing tests/service
	$(PY) tests/postgres_pass.py $(SERVICE_PARALLEL) -m postgres tests/service

# The edit-test loop: lint, the planner's and floor plans' tests, and the service's tests that need no live
# server, browser, second process or PostgreSQL (marked `live` or `slow`: those run in `make test`).
check: lint
	$(PY) -m pytest -q -x -n 2 tests/planner tests/floorplans
	$(PY) -m pytest -q -x $(SERVICE_PARALLEL) --durations=10 -m "not live and not slow and not timing" tests/service
	$(PY) -m pytest -q -x -m "timing and not live and not slow" tests/service

bench: $(STAMP)
	$(PY) benchmarks/run_all.py

run: $(STAMP)
	$(PY) -m service.tools.demo

clean:
	rm -rf $(VENV) var .pytest_cache .hypothesis .mypy_cache
