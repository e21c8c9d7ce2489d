# Two entry points of the quick start: `make run` (a short real training) and `make test`.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-stamp
RUN_OUT ?= runs/quickstart-$(shell date +%Y%m%d-%H%M%S)

.PHONY: install run test test-fast docs bench clean

install: $(STAMP)

# torch is pinned (pyproject.toml) to the CPU build that lies on local disk; an unpinned torch
# would pull a multi-GB CUDA build.
$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --disable-pip-version-check -e '.[test]'
	touch $(STAMP)

run: install
	$(BIN)/evofeat train presets/quick/walker2d.toml --out $(RUN_OUT)

# two pytest-xdist workers (the machines we test on have 2 cores); the Ray tests share one of them
PYTEST := $(BIN)/python -m pytest -q -n 2 --dist loadgroup

test: install
	$(PYTEST)

# everything but the tests marked slow (CLI subprocesses, Ray clusters, long walker runs)
test-fast: install
	$(PYTEST) -m "not slow"

# the docs site into site/ (not committed); --strict fails on a broken link or anchor
docs: install
	NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs build --strict --site-dir site

bench: install
	$(BIN)/python benchmarks/throughput.py

clean:
	rm -rf $(VENV) build site src/*.egg-info
