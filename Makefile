# One command each: `make demo` and `make test` set up .venv themselves on a fresh machine.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test browser lint typecheck bench clean distclean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/mapfly demo --out out

# The headless browser that tests/analysis/test_viewer.py drives (`mapfly view`'s page): Debian's chromium and
# chromium-driver, installed with apt-get when missing (as root, or through passwordless sudo); where that cannot
# be done, it says so and those tests skip with the reason.
browser:
	@if command -v chromium >/dev/null && command -v chromedriver >/dev/null; then :; \
	elif ! command -v apt-get >/dev/null; then \
	  echo "make browser: no apt-get here; install chromium and chromedriver to run the browser tests"; \
	else \
	  if [ "$$(id -u)" = 0 ]; then sudo=; else sudo="sudo -n"; fi; \
	  { $$sudo apt-get update -qq && $$sudo apt-get install -y -qq chromium chromium-driver >/dev/null; } || \
	    echo "make browser: could not install chromium with apt-get; the browser tests will skip"; \
	fi

# CI runs this (.ci/run): lint, type check, then the tests on three pytest workers: the real-time cflib flights
# (most of the wall time, little CPU) in two groups on two, the CPU-bound tests beside them (tests/conftest.py).
test: $(STAMP) browser
	$(BIN)/ruff check .
	$(BIN)/mypy
	$(BIN)/python -m pytest -n 3 --dist loadgroup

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
