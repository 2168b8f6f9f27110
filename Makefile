# The two commands (README): `make demo` sets everything up and runs the service on a simulated
# aisle; `make test` sets everything up and runs the whole suite on SQLite and on PostgreSQL.

PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV := .venv
BIN := $(VENV)/bin
PLUGINS := plugins/mrl plugins/hologram plugins/threedloc plugins/shelfml plugins/llrp
PROJECT_FILES := pyproject.toml $(wildcard plugins/*/pyproject.toml)
PG_ADMIN_URL ?= postgresql+psycopg://postgres@127.0.0.1:5432/postgres
PG_TEST_DB ?= shelfscan_ci
# the suite names the databases it makes after this one (tests/conftest.py, pg_scratch_name)
PG_TEST_URL = postgresql+psycopg://postgres@127.0.0.1:5432/$(PG_TEST_DB)

.PHONY: setup demo test lint test-passes test-sqlite test-postgres migrations-check deploy-check postgres benchmarks chromium

setup: $(VENV)/.installed chromium

# The console's browser tests drive the operating system's Chromium (Playwright's own browser
# download is not used); CI runs as root on Debian, so apt installs it when it is missing. Without
# root it only says so (the demo does not need it; the browser tests then fail and say why).
chromium:
	@if [ -x /usr/bin/chromium ]; then :; \
	elif [ "$$(id -u)" = 0 ]; then apt-get update -q && DEBIAN_FRONTEND=noninteractive apt-get install -y -q chromium; \
	else echo "make: /usr/bin/chromium is missing; the browser tests need it: sudo apt-get install chromium" >&2; fi

$(VENV)/.installed: $(PROJECT_FILES)
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test,bench]' $(foreach p,$(PLUGINS),-e $(p))
	touch $@

demo: setup
	$(BIN)/shelfscan demo

# PostgreSQL runs on these machines; start it if it is down, then make a fresh test database.
postgres:
	@pg_isready -q -h 127.0.0.1 -p 5432 || pg_ctlcluster --skip-systemctl-redirect $$(ls /etc/postgresql) main start
	@for i in $$(seq 30); do pg_isready -q -h 127.0.0.1 -p 5432 && break; sleep 1; done
	psql -q -h 127.0.0.1 -U postgres -d postgres -c 'DROP DATABASE IF EXISTS $(PG_TEST_DB) WITH (FORCE)' -c 'CREATE DATABASE $(PG_TEST_DB)'

test: setup lint postgres test-passes migrations-check deploy-check

# The two passes run at the same time (`make test PASSES_JOBS=1`: one after the other). Neither keeps
# two cores busy on its own (its tests wait for servers to start, for PostgreSQL's disk, for the
# timeouts they check): the SQLite pass used about one core's worth of CPU over its run. Together
# they fill both (a whole `make test` took 732 s this way on a 2-core machine that was also running
# other jobs). Each pass's output is printed whole when it ends (--output-sync).
PASSES_JOBS ?= 2
test-passes:
	@$(MAKE) --no-print-directory -j$(PASSES_JOBS) --output-sync=target test-sqlite test-postgres

# ruff (lint and the formatter's check) and the import-linter contract that imports point down
lint:
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/lint-imports

# Both passes spread their test files over the machine's cores (pytest-xdist): a file's tests stay on
# one worker, so its module fixtures (a demo server, a simulated pass) are built once. Files are
# handed out in collection order (--no-loadscope-reorder; xdist's default puts the files with the
# most tests first), and tests/conftest.py puts the longest files first (LONGEST_FILES), so that
# no long file starts last and keeps one core busy alone at the end. The slowest tests are listed
# at the end of each pass, to see where the time goes.
XDIST ?= -n auto --dist loadfile --no-loadscope-reorder

test-sqlite:
	$(BIN)/python -m pytest --backend sqlite $(XDIST) --durations=15

# What runs once, in the SQLite pass only:
# - every test that takes no fixture built on `backend` (db_url, engine, shelfscan, the API's
#   server...): it cannot see which database the pass is for, so on PostgreSQL it would only run
#   again exactly as on SQLite (parsing, formats, planning maths, the localizers, CLI argument
#   errors, tests with a SQLite file of their own). tests/conftest.py deselects them in the
#   PostgreSQL pass (pytest counts them as deselected; `--every-test` keeps them);
# - the pure numeric suites (plugins, simulator), which are not even collected there, and the
#   console's browser tests (they drive one demo server, which runs on SQLite).
# Every test that talks to the pass's database runs on both.
PURE_SUITES := plugins/mrl plugins/hologram plugins/threedloc plugins/shelfml tests/sim tests/example_plugin tests/console

test-postgres:
	SHELFSCAN_TEST_PG_URL=$(PG_TEST_URL) $(BIN)/python -m pytest --backend postgresql $(XDIST) --durations=15 $(foreach d,$(PURE_SUITES),--ignore=$(d))

# An empty database of each kind upgraded to head, then `alembic check`: the models and the
# migrations must agree exactly.
migrations-check:
	@set -e; dir=$$(mktemp -d); trap 'rm -rf "$$dir"' EXIT; \
	url=sqlite:///$$dir/check.db; \
	SHELFSCAN_DATABASE_URL=$$url $(BIN)/alembic -c alembic.ini upgrade head; \
	SHELFSCAN_DATABASE_URL=$$url $(BIN)/alembic -c alembic.ini check
	psql -q -h 127.0.0.1 -U postgres -d postgres -c 'DROP DATABASE IF EXISTS $(PG_TEST_DB)_migrations WITH (FORCE)' -c 'CREATE DATABASE $(PG_TEST_DB)_migrations'
	SHELFSCAN_DATABASE_URL=postgresql+psycopg://postgres@127.0.0.1:5432/$(PG_TEST_DB)_migrations $(BIN)/alembic -c alembic.ini upgrade head
	SHELFSCAN_DATABASE_URL=postgresql+psycopg://postgres@127.0.0.1:5432/$(PG_TEST_DB)_migrations $(BIN)/alembic -c alembic.ini check

# Under `make test`, deploy/check leaves out tests/deploy/test_deploy_files.py (--files-tested):
# test-sqlite has just run it (PyYAML is in the test extra). `make deploy-check` alone runs it.
test: DEPLOY_CHECK_FLAGS := --files-tested
deploy-check:
	@if [ -x deploy/check ]; then SHELFSCAN_TEST_PG_URL=$(PG_TEST_URL) deploy/check $(DEPLOY_CHECK_FLAGS); else echo "deploy/check missing" >&2; exit 1; fi

# Benchmarks stay out of `make test`; each writes its table into docs/ (see docs/benchmarks.md).
benchmarks: setup
	$(BIN)/python tests/benchmarks/bench_accuracy.py
