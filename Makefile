# dynhair — two commands on a fresh machine: `make demo` and `make test`.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
DEMO   ?= demo

.PHONY: demo test bench install clean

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

test: $(STAMP)
	$(PY) -m pytest

# Regenerate BENCHMARKS.md (accuracy against ground truth and speed, side by side).
bench: $(STAMP)
	$(VENV)/bin/dynhair bench --out BENCHMARKS.md

clean:
	rm -rf $(DEMO) .pytest_cache
