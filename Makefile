# Every target creates the virtual environment itself from the pinned constraints.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
OUT    ?= out
PYTEST_WORKERS ?= 2

.PHONY: help venv demo test test-slow lint contracts typecheck bench docs clean statechart-docs

help:
	@echo "make demo      - install, run the main job and print its results"
	@echo "make test      - install, run the tests, lint and import contracts"
	@echo "make test-slow - the slow tests (acceptance runs, long property tests)"
	@echo "make bench     - benchmarks, each against its peer in the same run"
	@echo "make lint      - ruff, mypy and the import contracts"

$(STAMP): setup.cfg constraints.txt pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q -c constraints.txt -e ".[dev]"
	touch $@

venv: $(STAMP)

demo: $(STAMP)
	$(BIN)/annieway demo --out $(OUT)/demo

test: $(STAMP) lint
	$(BIN)/pytest -m "not slow" -n $(PYTEST_WORKERS) -q

test-slow: $(STAMP)
	$(BIN)/pytest -m slow -q

lint: $(STAMP) contracts
	$(BIN)/ruff check annieway_gym fsm_baseline envs policies experiments benchmarks tests
	$(BIN)/mypy

contracts: $(STAMP)
	$(BIN)/lint-imports

$(VENV)/.installed-bench: $(STAMP)
	$(BIN)/pip install -q -c constraints.txt -e ".[dev,bench]"
	touch $@

bench: $(VENV)/.installed-bench
	@for b in benchmarks/bench_*.py; do echo "== $$b"; $(BIN)/python $$b || exit 1; done

# docs/statechart.md from the state chart's code; `make test` fails while the committed page is stale.
statechart-docs: $(STAMP)
	$(BIN)/annieway statechart --docs-page --out docs/statechart.md

clean:
	rm -rf $(VENV) $(OUT) .pytest_cache .mypy_cache .ruff_cache .hypothesis
