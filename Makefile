# Two entry points for a fresh machine with only Python: `make demo` and `make test`.
# constraints.txt pins every dependency, so a part set is byte-identical on any machine.
# Each creates/updates the virtual environment in .venv and installs what it needs.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin

.PHONY: demo test lint venv browser clean ship-models

$(BIN)/.stamp: pyproject.toml constraints.txt
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet torch==2.13.0
	$(BIN)/python -m pip install --quiet -c constraints.txt -e '.[dev]'
	touch $@

venv: $(BIN)/.stamp

demo: $(BIN)/.stamp
	$(BIN)/asmgrasp demo --out runs/demo

lint: $(BIN)/.stamp
	$(BIN)/ruff check src tests benchmarks examples
	$(BIN)/ruff format --check src tests benchmarks examples
	$(BIN)/mypy

# The page's browser test (tests/test_page.py) drives Debian's chromium through chromium-driver:
# installed here when missing (as root, with apt-get). Never fails the make: without them the
# test skips and names what is missing.
BROWSER_PACKAGES := chromium chromium-driver
browser:
	@if [ -x /usr/bin/chromium ] && [ -x /usr/bin/chromedriver ]; then :; \
	elif ! command -v apt-get >/dev/null 2>&1; then \
		echo "make browser: no apt-get to install $(BROWSER_PACKAGES); tests/test_page.py will skip"; \
	else \
		echo "make browser: installing $(BROWSER_PACKAGES) (apt-get)"; \
		export DEBIAN_FRONTEND=noninteractive; \
		apt-get install -y -q $(BROWSER_PACKAGES) >/dev/null 2>&1 \
		|| { apt-get update -q >/dev/null 2>&1 && apt-get install -y -q $(BROWSER_PACKAGES) >/dev/null 2>&1; } \
		|| echo "make browser: apt-get could not install $(BROWSER_PACKAGES); tests/test_page.py will skip"; \
	fi

test: lint browser
	$(BIN)/python -m pytest -q -m "not benchmark"

clean:
	rm -rf $(VENV) runs .pytest_cache .mypy_cache .ruff_cache

# Replace the shipped networks by those of a `medium` reproduction (README: shipped models);
# `make ship-models RUN=runs/small` takes another run's; `CELL=robotiq_2f85` ships a run of that
# cell's beside the default cell's (shipped_models/robotiq_2f85/, found by the gripper's digest).
RUN ?= runs/medium
CELL ?=
SHIP := src/asmgrasp/shipped_models$(if $(CELL),/$(CELL))
ship-models:
	for m in gqn gdn iqn_bracket iqn_gear iqn_shape; do \
		mkdir -p $(SHIP)/$$m && \
		cp $(RUN)/models/$$m/model.safetensors $(RUN)/models/$$m/config.json $(SHIP)/$$m/; \
	done
