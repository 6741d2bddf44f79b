# The two set-up commands of the README: `make demo` and `make test`. Each creates (or reuses)
# the virtual environment .venv in the checkout and installs the project into it.
PYTHON ?= python3
VENV ?= .venv
# Torch goes in first as a CPU build (the file this machine keeps on disk); elsewhere use e.g.
# make TORCH="torch --index-url https://download.pytorch.org/whl/cpu"
TORCH ?= torch==2.13.0
BIN := $(VENV)/bin
STAMP := $(VENV)/.npfield-wb-installed

.PHONY: demo test lint bench clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -c "import torch" 2>/dev/null || $(BIN)/python -m pip install -q $(TORCH)
	$(BIN)/python -m pip install -q -e ".[dev]"
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/npfield-wb demo --out out/demo

test: $(STAMP)
	$(BIN)/python -m pytest -q

lint: $(STAMP)
	$(BIN)/ruff check . && $(BIN)/ruff format --check .

bench: $(STAMP)
	$(BIN)/npfield-wb bench footprint --json --out out/bench/footprint.json

clean:
	rm -rf out .pytest_cache
