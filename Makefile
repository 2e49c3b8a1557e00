# dynhair — two commands on a fresh machine: `make demo` and `make test`.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
DEMO   ?= demo

.PHONY: demo test test-slow bench install clean

# (virtualenv as a fallback where the interpreter ships without the venv module)
$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV) || { $(PYTHON) -m pip install --quiet virtualenv && $(PYTHON) -m virtualenv $(VENV); }
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e ".[test]"
	touch $(STAMP)

install: $(STAMP)

# Synthesise a small capture with ground truth, run every stage, write a report.
demo: $(STAMP)
	$(VENV)/bin/dynhair demo $(DEMO)

# Lint, then the fast tests (under 5 minutes on 2 cores); a lint failure fails it.
test: $(STAMP)
	$(VENV)/bin/ruff check src tests
	$(PY) -m pytest -m "not slow"

# The heavy integration tests that `make test` leaves out (CI runs both).
test-slow: $(STAMP)
	$(PY) -m pytest -m slow

# Regenerate BENCHMARKS.md (accuracy against ground truth and speed, side by side).
bench: $(STAMP)
	$(VENV)/bin/dynhair bench --out BENCHMARKS.md

clean:
	rm -rf $(DEMO) .pytest_cache
