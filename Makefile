# Every target bootstraps .venv from nothing (python3 -m venv + pip install with the CPU
# constraints), so a clean clone needs only `make demo` and `make test`.
PYTHON ?= python3
VENV ?= .venv
CONSTRAINTS ?= constraints-cpu.txt
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
DEV_STAMP := $(VENV)/.installed-dev
PIP := $(BIN)/python -m pip install --quiet --disable-pip-version-check -c $(CONSTRAINTS)
DEMO_DIR ?= demo-out

.PHONY: venv demo test lint bench clean

# The package and what it runs on; the demo needs no more. The test tools come on top
# (pytest, ruff, import-linter: about half a minute of a first run saved for the demo).
$(STAMP): pyproject.toml $(CONSTRAINTS)
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(PIP) -e .
	touch $(STAMP)

$(DEV_STAMP): $(STAMP)
	$(PIP) -e ".[dev]"
	touch $(DEV_STAMP)

venv: $(DEV_STAMP)

demo: $(STAMP)
	$(BIN)/enslsr demo --out $(DEMO_DIR)

test: $(DEV_STAMP)
	$(BIN)/python -m pytest -n 2 --dist loadfile --durations=15

# The layer check runs on the package as pip installs it (the folders become enslsr.*),
# so it also proves that the installed layout imports.
LAYERS := build/layers
lint: $(DEV_STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	rm -rf $(LAYERS) && $(BIN)/python -m pip install --quiet --disable-pip-version-check \
		--no-deps --no-build-isolation --target $(LAYERS) . >/dev/null
	cd build && PYTHONPATH=layers ../$(BIN)/lint-imports ../.importlinter --no-cache

bench: $(STAMP)
	$(BIN)/enslsr bench roadmap --json
	$(BIN)/enslsr bench select --json
	$(BIN)/enslsr bench wake --json
	$(BIN)/enslsr bench serve --members 2 --json
	$(BIN)/enslsr bench serve --members 10 --json
	$(BIN)/enslsr bench serve --members 10 --members-per-worker 5 --json
	$(BIN)/enslsr bench serve --members 30 --cmax 1 5 10 --members-per-worker 6 --json

clean:
	rm -rf $(VENV) $(DEMO_DIR) build *.egg-info
