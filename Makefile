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

# The database-heavy tests again on PostgreSQL, when a server answers (tests/postgres_pass.py).
PG_TESTS := tests/service/test_storage.py tests/service/test_chairs.py tests/service/test_trips.py \
            tests/service/test_routines_api.py tests/service/test_realtime.py tests/service/test_bridge_api.py \
            tests/service/test_floor_leases.py tests/service/test_cluster_live.py tests/service/test_database_outage.py tests/service/test_alerts.py \
            tests/service/test_events.py tests/service/test_webhooks.py

# The planner's and the floor plans' tests are pure computation with no timing in them: they run on both
# cores. The service's run one at a time (live servers, control ticks, time-scaled trips).
test: lint
	$(PY) -m pytest -q -n 2 --durations=15 tests/planner tests/floorplans
	$(PY) -m pytest -q --durations=40 tests/service tests/test_deploy_files.py
	$(PY) tests/postgres_pass.py $(PG_TESTS)

# The edit-test loop: lint, the planner's and floor plans' tests, and the service's tests that need no live
# server, browser, second process or PostgreSQL (those run in `make test`). A few minutes.
CHECK_SKIP := $(addprefix --ignore-glob=,tests/service/*_live.py tests/service/test_dashboard*.py \
              tests/service/test_api_docs.py tests/service/test_demo*.py tests/service/test_database_outage.py \
              tests/service/test_http_guard.py tests/service/test_control_process.py \
              tests/service/test_bridge_comfort.py tests/service/test_preflight_abort.py \
              tests/service/test_fuzz_api.py tests/service/test_worst_request.py tests/service/test_stop_survives.py \
              tests/service/test_live_server.py)
check: lint
	$(PY) -m pytest -q -x -n 2 tests/planner tests/floorplans
	$(PY) -m pytest -q -x --durations=10 tests/service $(CHECK_SKIP)

bench: $(STAMP)
	$(PY) benchmarks/run_all.py

run: $(STAMP)
	$(PY) -m service.demo

clean:
	rm -rf $(VENV) var .pytest_cache .hypothesis
