# grindforce: `make run` starts the console on the simulator, `make test` runs every test.
SHELL := /bin/bash
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: install run test bench clean

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[dev]'
	touch $(STAMP)

install: $(STAMP)

HOST ?= 127.0.0.1
PORT ?= 8000

# The console on the simulated cell. The database is data/grindforce.db (GRINDFORCE_DATABASE_URL
# overrides it); on its first start the server prints an admin token and the address to open.
run: install
	$(VENV)/bin/grindforce migrate
	@echo "grindforce: open http://$(HOST):$(PORT)/ (API docs at http://$(HOST):$(PORT)/docs)"
	GRINDFORCE_CELL__BACKEND=simulated $(VENV)/bin/grindforce serve --host $(HOST) --port $(PORT)

test: install
	$(PY) -m pytest -q

bench: install
	$(PY) bench/core_speed.py
	$(PY) bench/trace_store.py

clean:
	rm -rf $(VENV) out .pytest_cache
