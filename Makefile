# bevfg: one-command setup. Every target creates .venv and installs the project
# into it when missing or out of date; a second run installs nothing.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.bevfg-installed

.PHONY: setup sysdeps test test-fast lint format demo bench clean

setup: sysdeps $(STAMP)

sysdeps:
	@scripts/install_system_deps.sh

$(STAMP): pyproject.toml constraints.txt
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --disable-pip-version-check -c constraints.txt -e '.[dev]'
	@touch $(STAMP)

test: setup
	$(PY) -m pytest
	$(VENV)/bin/ruff check .

test-fast: setup
	$(PY) -m pytest -m "not slow"

lint: setup
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

format: setup
	$(VENV)/bin/ruff check --fix .
	$(VENV)/bin/ruff format .

demo: setup
	@if [ -f scripts/demo.sh ]; then bash scripts/demo.sh; \
	 else echo "make demo: not built yet (the end-to-end pipeline does not exist yet; see README status)"; fi

bench: setup
	$(PY) -m bevfg bench

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache .ruff_cache
