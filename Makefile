# fpctl: set up, demo, test. Everything runs in .venv, created on first use.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: setup demo test bench docs clean

# torch first, pinned: the CPU build on this machine's disk. A plain `torch`
# requirement on a machine without torch would download a multi-GB CUDA build.
$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet torch==2.13.0
	$(PY) -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

setup: $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/fpctl model
	$(VENV)/bin/fpctl compare --controllers pid,impedance,hybrid,mpc,sac --sac-seeds 42,43,44 --out results/demo
	$(VENV)/bin/fpctl rollout --controller hybrid --seed 1000 --out results/demo/rollout_hybrid

test: $(STAMP)
	$(PY) -m pytest

DOCS_STAMP := $(VENV)/.docs-installed
$(DOCS_STAMP): $(STAMP)
	$(PY) -m pip install --quiet -e '.[docs]'
	touch $(DOCS_STAMP)

# The site, warnings as errors, then a check of every link inside it.
docs: $(DOCS_STAMP)
	$(VENV)/bin/sphinx-build -W --keep-going -b html docs docs/_build/html
	$(PY) docs/check_links.py docs/_build/html

bench: $(STAMP)
	$(PY) benchmarks/env_step.py

clean:
	rm -rf $(VENV) .pytest_cache build dist *.egg-info docs/_build docs/auto_examples docs/_generated
