# LeRobot peer: lerobot 0.4.4 from PyPI in its own virtual environment, used only by the
# `peers` tests (tests/peers/test_lerobot_loader.py) to open hdril's LeRobot exports with
# LeRobot's own `LeRobotDataset`. Its own venv because lerobot pins torch<2.11 and the main one
# has torch 2.13; see peers/lerobot/requirements.txt. hdril itself is not installed there: the
# test writes the export in the main venv and only reads it in this one.
# Included by the Makefile; also usable alone: `make -f peers/lerobot.mk peers-lerobot`.
LEROBOT_PYTHON ?= python3
LEROBOT_VENV := .venv-lerobot
LEROBOT_STAMP := $(LEROBOT_VENV)/.installed

.PHONY: peers-lerobot test-peers clean-peers-lerobot

peers-lerobot: $(LEROBOT_STAMP)

$(LEROBOT_STAMP): peers/lerobot/requirements.txt peers/lerobot.mk
	test -x $(LEROBOT_VENV)/bin/python || $(LEROBOT_PYTHON) -m venv $(LEROBOT_VENV)
	$(LEROBOT_VENV)/bin/python -m pip install --quiet --upgrade pip
	$(LEROBOT_VENV)/bin/python -m pip install --quiet -r peers/lerobot/requirements.txt
	HF_HUB_OFFLINE=1 $(LEROBOT_VENV)/bin/python -c "from lerobot.datasets.lerobot_dataset import CODEBASE_VERSION, LeRobotDataset; assert CODEBASE_VERSION == 'v3.0', CODEBASE_VERSION"
	touch $@

# peers/peers.mk's test-peers runs every peers test; this adds the LeRobot venv to what it needs.
test-peers: peers-lerobot

clean-peers-lerobot:
	rm -rf $(LEROBOT_VENV)
