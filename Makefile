# Two entry points of the quick start: `make run` (a short real training) and `make test`.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-stamp
# simply expanded, once: a recursive variable would call `date` again for each command
ifndef RUN_OUT
RUN_OUT := runs/quickstart-$(shell date +%Y%m%d-%H%M%S)
endif

.PHONY: install run test test-fast docs docs-serve bench clean

install: $(STAMP)

# torch is pinned (pyproject.toml) to the CPU build that lies on local disk; an unpinned torch
# would pull a multi-GB CUDA build.
$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --disable-pip-version-check -e '.[test]'
	touch $(STAMP)

# The quick start's run: EtE on HalfCheetah, seed 1, 10^6 steps (presets/quick/start.toml), then its
# best agent's animation and what its number means
QUICK_RUN := $(RUN_OUT)/halfcheetah-EtE-s1

run: install
	$(BIN)/evofeat train presets/quick/start.toml --out $(RUN_OUT)
	$(BIN)/evofeat replay $(QUICK_RUN) --out $(QUICK_RUN)/replay.gif
	@echo "what it means: HalfCheetah's return is its forward progress, about 60 per metre run (0 for a"
	@echo "  cheetah that stands); this seed's cheetah learns to run, to about 1,100 (the grid's 5 seeds of"
	@echo "  these settings reach 193-1,229 in this budget: docs/reproduction.md#halfcheetah)."
	@echo "  Watch it: $(QUICK_RUN)/replay.gif"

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

# the docs site at http://127.0.0.1:8000, rebuilt on every edit (search works there, not over file://);
# on localhost only
docs-serve: install
	NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs serve --dev-addr 127.0.0.1:8000

bench: install
	$(BIN)/python benchmarks/throughput.py

clean:
	rm -rf $(VENV) build site src/*.egg-info
