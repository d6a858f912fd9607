# The two Quick start commands: `make demo` and `make test`.
# Each creates the virtual environment (.venv) if needed and installs the project into it.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: demo test test-fast bench clean

$(STAMP): pyproject.toml
	@$(PYTHON) -c 'import sys; sys.exit(0 if sys.version_info >= (3, 11) else "Python 3.11 or newer is needed: run make PYTHON=python3.11 ...")'
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/rins-host demo --out demo-out

# The linter, then everything, slow end-to-end and real-SocketCAN tests included (what CI runs),
# on two pytest-xdist workers, a test file to a worker (tests/conftest.py).
test: $(STAMP)
	$(BIN)/python -m ruff check .
	$(BIN)/python -m pytest -m '' -q -n 2 --dist loadgroup

# The fast tests only (a bare `pytest` does the same).
test-fast: $(STAMP)
	$(BIN)/python -m pytest -q

bench: $(STAMP)
	@for b in bench/bench_*.py; do echo "== $$b"; $(BIN)/python $$b || exit 1; done

clean:
	rm -rf $(VENV) demo-out .pytest_cache .hypothesis
