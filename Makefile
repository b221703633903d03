# Two entry points (see README): `make demo` and `make test`. Each builds the local venv first.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
SOURCES := slung_load_model offboard plant_sim mavlink_bridge tools tests

.PHONY: demo test lint typecheck venv clean mutation

venv: $(STAMP)

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/python tools/demo.py

lint: $(STAMP)
	$(BIN)/ruff check $(SOURCES)
	$(BIN)/ruff format --check $(SOURCES)

typecheck: $(STAMP)
	$(BIN)/mypy

test: lint typecheck
	$(BIN)/python -m pytest -n 2 --timeout 600

# Mutation testing of the safety-critical modules ([tool.mutmut] in pyproject.toml; slow, so
# not part of `test`; docs/testing.md). Starts afresh each time and prints, per module, the
# mutants killed by a test, caught by mypy, timed out and survived, and the kill rate
# (killed + mypy + timeout over all). `mutmut show NAME` (venv) shows a mutant.
MUTATION_JOBS ?= 2
mutation: $(STAMP)
	$(BIN)/python -m pip install --quiet -e '.[test,mutation]'
	rm -rf mutants
	PATH="$(CURDIR)/$(BIN):$$PATH" $(BIN)/mutmut run --max-children $(MUTATION_JOBS)
	@$(BIN)/mutmut results --all true | awk -F': ' ' \
	  { k = $$1; sub(/^ +/, "", k); sub(/\.[^.]*$$/, "", k); n[k]++; c[k, $$2]++ } \
	  END { printf "%-26s %6s %5s %7s %8s %6s %9s\n", "module", "killed", "mypy", "timeout", \
	          "survived", "total", "kill rate"; \
	        for (m in n) printf "%-26s %6d %5d %7d %8d %6d %8.1f%%\n", m, c[m, "killed"], \
	          c[m, "caught by type check"], c[m, "timeout"], c[m, "survived"], n[m], \
	          100 * (c[m, "killed"] + c[m, "caught by type check"] + c[m, "timeout"]) / n[m] }'

clean:
	rm -rf $(VENV) .mypy_cache .ruff_cache .pytest_cache
