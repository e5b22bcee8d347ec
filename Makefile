# One command each: `make demo` and `make test` set up .venv themselves on a fresh machine.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test lint typecheck bench clean distclean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/mapfly demo --out out

# CI runs this (.ci/run): lint, type check, then the tests on two pytest workers: the real-time cflib flights
# (most of the wall time, little CPU) on one, the CPU-bound tests beside them (tests/conftest.py).
test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/mypy
	$(BIN)/python -m pytest -n 2 --dist loadgroup

lint: $(STAMP)
	$(BIN)/ruff check .

typecheck: $(STAMP)
	$(BIN)/mypy

bench: $(STAMP)
	$(BIN)/python benchmarks/mapf_scaling.py --quick

# Outputs only; `make distclean` also removes the virtual environment.
clean:
	rm -rf out .pytest_cache

distclean: clean
	rm -rf $(VENV)
