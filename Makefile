# runcurve: every target builds (once) and reuses the virtual environment .venv
# from pyproject.toml, so a fresh clone needs nothing but python3.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-from-pyproject
STUDIES := $(sort $(basename $(notdir $(wildcard studies/*.yaml))))

.DEFAULT_GOAL := help
.PHONY: help test lint fuzz regression study bench docs clean-cache regression-data

help:  ## list the targets
	@echo "runcurve targets:"
	@grep -E '^[a-z-]+:.*## ' $(MAKEFILE_LIST) | sed -E 's/:.*## /\t/' | sed 's/^/  make /'
	@echo "studies: $(STUDIES)"

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

# The docs extras in a stamp of their own, so that make test does not wait for them.
DOCS_STAMP := $(VENV)/.installed-docs-from-pyproject
$(DOCS_STAMP): $(STAMP) pyproject.toml
	$(PY) -m pip install --quiet -e '.[docs]'
	touch $(DOCS_STAMP)

lint: $(STAMP)  ## ruff: pyflakes, pycodestyle, imports, bugbear, numpy docstrings, hints (pyproject.toml)
	$(VENV)/bin/ruff check .

# Two pytest workers, one per core; each test file stays on one worker, so a
# module's fixture (the regression's paper_cases run) is computed once. The
# slowest tests are listed, so a budget that creeps shows where. The kernels
# are compiled first, in two processes at once (pipeline/tools/precompile.py), not
# by each worker in full.
test: lint  ## lint, then the tests (kernels also with NUMBA_DISABLE_JIT=1)
	$(PY) -m pipeline.tools.precompile
	$(PY) -m pytest -q -n 2 --dist loadfile --durations=15
	NUMBA_DISABLE_JIT=1 $(PY) -m pytest -q -n 2 --dist loadfile tests/kernels

fuzz: $(STAMP)  ## 500 random mutations of every shipped study: valid or refused clearly, never a traceback
	RUNCURVE_FUZZ=500 $(PY) -m pytest -q tests/pipeline/test_fuzz.py

regression: $(STAMP)  ## the paper-case regression with every method on every case (make test: 5 of the 9)
	RUNCURVE_REGRESSION=full $(PY) -m pytest -q tests/regression

study: $(STAMP)  ## run a study, then its report: make study STUDY=paper_cases [RUN_ARGS=--smoke]
	@if [ -z "$(STUDY)" ] || [ ! -f "studies/$(STUDY).yaml" ]; then \
	  echo "make study: STUDY='$(STUDY)' is not a study; choose one of: $(STUDIES)" >&2; exit 2; fi
	$(PY) -m pipeline run studies/$(STUDY).yaml $(RUN_ARGS)
	$(PY) -m pipeline report studies/$(STUDY).yaml $(filter --smoke,$(RUN_ARGS))

bench: $(STAMP)  ## benchmarks -> results/bench/bench.json [BENCH_ARGS="--robustness --phase-sweep --lines --timetable --algorithm3 --scale --scale-optimisation --runner-overhead"; the last: 10 000 scenarios, some 40 min]
	$(PY) -m pipeline.tools.bench $(BENCH_ARGS)

# --strict: a broken link, a page missing from the nav, an unknown anchor or an
# API reference that does not resolve fails the build (mkdocs.yml, validation).
docs: $(DOCS_STAMP)  ## the docs site into site/ (mkdocs build --strict; reference pages generated from the code)
	NO_MKDOCS_2_WARNING=1 $(VENV)/bin/mkdocs build --strict

clean-cache:  ## drop numba's compiled-kernel cache (it is keyed on the kernels' sources)
	rm -rf .numba_cache

regression-data: $(STAMP)  ## rerun the paper cases and rewrite tests/regression/paper_cases_stored.json
	$(PY) -m tests.regression.regenerate
