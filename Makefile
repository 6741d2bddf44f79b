# The two set-up commands of the README: `make demo` and `make test`. Each creates (or reuses)
# the virtual environment .venv in the checkout and installs the project into it.
PYTHON ?= python3
VENV ?= .venv
# Torch goes in first as a CPU build (the file this machine keeps on disk); elsewhere use e.g.
# make TORCH="torch --index-url https://download.pytorch.org/whl/cpu"
TORCH ?= torch==2.13.0
BIN := $(VENV)/bin
STAMP := $(VENV)/.npfield-wb-installed

.PHONY: demo test lint bench clean browser

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -c "import torch" 2>/dev/null || $(BIN)/python -m pip install -q $(TORCH)
	$(BIN)/python -m pip install -q -e ".[dev]"
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/npfield-wb demo --out out/demo

test: $(STAMP) browser
	$(BIN)/python -m pytest -q --durations=12

# The Meshcat test renders the exported page in Debian's Chromium; install it where apt can
# (as root, with a package index), otherwise that one test skips and says why.
browser:
	@command -v chromium >/dev/null 2>&1 || { [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null \
	  && (DEBIAN_FRONTEND=noninteractive apt-get install -y -q chromium >/dev/null 2>&1 \
	      || (apt-get update -q >/dev/null 2>&1 \
	          && DEBIAN_FRONTEND=noninteractive apt-get install -y -q chromium >/dev/null 2>&1)) \
	  || echo "chromium could not be installed: the browser test will skip"; }

lint: $(STAMP)
	$(BIN)/ruff check . && $(BIN)/ruff format --check .

bench: $(STAMP)
	$(BIN)/npfield-wb bench footprint --json --out out/bench/footprint.json
	$(BIN)/npfield-wb bench mpc --json --out out/bench/mpc
	$(BIN)/npfield-wb bench scene --json --out out/bench/scene.json

clean:
	rm -rf out .pytest_cache
