# `make demo` and `make test` each set up .venv on first use.
# TORCH_SPEC picks the PyTorch build; the default is the CPU build. A GPU user runs e.g.
#   make setup TORCH_SPEC="torch==2.13.0 --index-url https://download.pytorch.org/whl/cu128"
PYTHON ?= python3
TORCH_SPEC ?= torch==2.13.0
VENV := .venv
BIN := $(VENV)/bin

.PHONY: setup demo test test-all lint bench clean

setup: $(VENV)/.installed

$(VENV)/.installed: pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet $(TORCH_SPEC)
	$(BIN)/pip install --quiet -e ".[dev,export,video]"
	touch $@

demo: setup
	$(BIN)/egodepth demo --out runs/demo

test: setup
	$(BIN)/python -m pytest -m "not slow"

test-all: setup
	$(BIN)/python -m pytest

lint: setup
	$(BIN)/ruff check .

# The speed benchmarks (each prints JSON figures). The learning study's probes live in
# studies/learning/ and are run by hand.
BENCHMARKS := warp model_overhead train_step dataloader synth_render export_latency

bench: setup
	for b in $(BENCHMARKS); do $(BIN)/python benchmarks/$$b.py || exit 1; done

clean:
	rm -rf $(VENV) runs .pytest_cache
