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

run: install
	mkdir -p out
	$(VENV)/bin/grindforce simulate examples/nonlinear_ramp.json --plot out/nonlinear_ramp.png
	@echo "wrote out/nonlinear_ramp.png"

test: install
	$(PY) -m pytest -q

bench: install
	$(PY) bench/core_speed.py

clean:
	rm -rf $(VENV) out .pytest_cache
