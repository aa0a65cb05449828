# Peer frameworks, each in its own virtual environment, used only by the `peers` tests
# (tests/peers, deselected by default) to read hdril's exports with the peer's own code.
# Included by the Makefile; also usable alone: `make -f peers/peers.mk peers-robomimic`.
#
# robomimic peer: robomimic 0.3.0 from PyPI with the torch/torchvision pair that works here,
# plus hdril itself (editable, --no-deps) so the tests can import hdril.envs in that venv.
ROBOMIMIC_PYTHON ?= python3
ROBOMIMIC_VENV := .venv-robomimic
ROBOMIMIC_STAMP := $(ROBOMIMIC_VENV)/.installed
ROBOMIMIC_VERSION := 0.3.0
# The main venv's interpreter, which runs the peers tests (they start the peer venvs themselves).
PEERS_MAIN_PYTHON ?= .venv/bin/python

.PHONY: peers-robomimic test-peers clean-peers-robomimic

peers-robomimic: $(ROBOMIMIC_STAMP)

$(ROBOMIMIC_STAMP): peers/robomimic/requirements.txt peers/peers.mk
	test -x $(ROBOMIMIC_VENV)/bin/python || $(ROBOMIMIC_PYTHON) -m venv $(ROBOMIMIC_VENV)
	$(ROBOMIMIC_VENV)/bin/python -m pip install --quiet --upgrade pip
	$(ROBOMIMIC_VENV)/bin/python -m pip install --quiet -r peers/robomimic/requirements.txt
	# --no-deps: its requirements are in requirements.txt, less egl_probe (see there).
	$(ROBOMIMIC_VENV)/bin/python -m pip install --quiet --no-deps robomimic==$(ROBOMIMIC_VERSION)
	$(ROBOMIMIC_VENV)/bin/python -m pip install --quiet --no-deps -e .
	$(ROBOMIMIC_VENV)/bin/python -c "import robomimic.utils.dataset, robomimic.utils.file_utils, robomimic.algo, hdril.envs, hdril.data.reader"
	touch $@

# $(STAMP) is the Makefile's main-venv stamp (empty when this file is used alone). Another peer
# adds its venv with a recipe-less rule, e.g. `test-peers: peers-lerobot`.
test-peers: $(STAMP) peers-robomimic
	$(PEERS_MAIN_PYTHON) -m pytest -q -m peers tests/peers

clean-peers-robomimic:
	rm -rf $(ROBOMIMIC_VENV)
