# Haulwise: the two set-up commands are `make run` and `make test` (see README.md).
SHELL := /bin/bash
PY ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
HAULWISE := $(BIN)/haulwise
HOST ?= 127.0.0.1
PORT ?= 8000
export HAULWISE_DATABASE_URL ?= sqlite:///$(CURDIR)/var/haulwise.db
export HAULWISE_ARCHIVE_DIR ?= $(CURDIR)/var/archive

.PHONY: venv run stop test lint postgres chromium bench clean

$(BIN)/.installed: pyproject.toml requirements.lock
	test -d $(VENV) || $(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -r requirements.lock
	$(BIN)/pip install -q --no-deps -e .
	touch $@

venv: $(BIN)/.installed

# The main job on the embedded default (SQLite): migrate, start service + worker, feed an emulated fleet.
run: venv
	mkdir -p var
	$(HAULWISE) db upgrade
	bash scripts/run_demo.sh "$(HOST)" "$(PORT)"

stop:
	-bash scripts/run_demo.sh --stop

# PostgreSQL must be up for the test suite (it is never skipped in CI).
postgres:
	@pg_isready -q -h 127.0.0.1 -p 5432 || pg_ctlcluster --skip-systemctl-redirect $$(ls /etc/postgresql) main start
	@for i in $$(seq 1 30); do pg_isready -q -h 127.0.0.1 -p 5432 && exit 0; sleep 1; done; echo "PostgreSQL did not start"; exit 1

# Debian's Chromium + ChromeDriver for the dashboard's browser tests.
chromium:
	@command -v chromium >/dev/null && command -v chromedriver >/dev/null || \
	  (apt-get update -q && DEBIAN_FRONTEND=noninteractive apt-get install -y -q chromium chromium-driver)

lint: venv
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/mypy service pipelines
	$(BIN)/python -m pytest -q -p no:cacheprovider tests/test_import_contracts.py

test: venv postgres chromium lint
	bash scripts/run_tests.sh

bench: venv postgres
	bash bench/run_all.sh

clean:
	rm -rf var .pytest_cache test-artifacts
