# Every target that needs Python depends on the virtual environment, so `make demo` and
# `make test` work on a fresh machine with nothing but python3.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
DEMO_DIR ?= runs/demo
WORKERS ?= 2

.PHONY: install demo test test-slow bench lint format clean

# Peer frameworks in their own virtual environments: make peers-robomimic, peers-lerobot,
# test-peers (the exports read back by robomimic's and LeRobot's own loaders).
include peers/peers.mk peers/lerobot.mk

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	# The CPU build of torch first, so no other requirement pulls a CUDA build.
	$(BIN)/python -m pip install --quiet torch==2.13.0
	$(BIN)/python -m pip install --quiet -e '.[dev,all]'
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	DEMO_DIR=$(DEMO_DIR) WORKERS=$(WORKERS) bash scripts/demo.sh

test: $(STAMP)
	$(BIN)/python -m pytest -q

test-slow: $(STAMP)
	$(BIN)/python -m pytest -q -m slow

bench: $(STAMP)
	$(BIN)/python bench/generation.py --task table_lift --demos 60 --repeats 3
	$(BIN)/python bench/generation.py --task peg_in_hole --demos 30 --repeats 3 --target 4700
	$(BIN)/hdril generate --task table_lift --split train --demos 64 --workers 2 --seed 0 \
		--out runs/bench/table_lift_train.h5 --quiet
	$(BIN)/python bench/training.py --data runs/bench/table_lift_train.h5 --repeats 3 --batches 3
	$(BIN)/python bench/sweep.py --data runs/bench/table_lift_train.h5 --trials 6 --repeats 3

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

format: $(STAMP)
	$(BIN)/ruff check --fix .
	$(BIN)/ruff format .

clean:
	rm -rf $(VENV) $(ROBOMIMIC_VENV) $(LEROBOT_VENV) runs .pytest_cache .ruff_cache
