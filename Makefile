# Two entry points for a fresh clone: `make demo` and `make test`.
# Each creates .venv on first use and reinstalls when pyproject.toml changes.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test check test-wheel lint compiled bench clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[all,test]'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/compass-eol demo

# pytest-xdist's workers: two per core of the CI machine (2): the suite waits on simulated clocks and browsers more than it computes (docs/testing.md)
WORKERS ?= 4

# the package byte-compiled once: the suite starts a few hundred Python processes (CLI runs, simulators, fit
# workers), and where PYTHONDONTWRITEBYTECODE is set (some CI hosts) each compiled the package again (~0.5 CPU-s)
compiled: $(STAMP)
	$(BIN)/python -m compileall -q compass_eol

# everything, what CI runs: the linter first (a finding fails the build before the suite's minutes)
test: lint compiled
	$(BIN)/python -m pytest -q -n $(WORKERS) --dist loadgroup --durations=20

# the quick lane before a commit: unit and the simulated tests that are not slow (no browser, database or wheel)
check: lint compiled
	$(BIN)/python -m pytest -q -n $(WORKERS) --dist loadgroup -m "not (slow or browser or pg or wheel)"

# the wheel lane alone: build the wheel, install it with [all] into a fresh venv, run it from an empty folder
test-wheel: compiled
	$(BIN)/python -m pytest -q -m wheel

lint: $(STAMP)
	$(BIN)/ruff check compass_eol tests examples

bench: $(STAMP)
	$(BIN)/compass-eol bench accuracy --update docs/benchmarks.md
	$(BIN)/compass-eol bench fit --update docs/benchmarks.md
	$(BIN)/compass-eol bench fixture --update docs/benchmarks.md
	$(BIN)/compass-eol bench station --update docs/benchmarks.md
	$(BIN)/compass-eol bench recipe --update docs/benchmarks.md
	$(BIN)/compass-eol bench results --update docs/benchmarks.md
	$(BIN)/compass-eol bench soak --update docs/benchmarks.md
	$(BIN)/compass-eol bench large --update docs/benchmarks.md
	$(BIN)/compass-eol bench charts --update docs/benchmarks.md

clean:
	rm -rf $(VENV) build *.egg-info
