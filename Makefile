# Two entry points for a fresh machine with only Python: `make demo` and `make test`.
# Each creates/updates the virtual environment in .venv and installs what it needs.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin

.PHONY: demo test lint venv clean

$(BIN)/.stamp: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	touch $@

venv: $(BIN)/.stamp

demo: $(BIN)/.stamp
	$(BIN)/asmgrasp demo --out runs/demo

lint: $(BIN)/.stamp
	$(BIN)/ruff check src tests benchmarks
	$(BIN)/ruff format --check src tests benchmarks
	$(BIN)/mypy

test: lint
	$(BIN)/python -m pytest -q -m "not benchmark"

clean:
	rm -rf $(VENV) runs .pytest_cache .mypy_cache .ruff_cache
