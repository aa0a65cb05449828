"""robomimic's own BC-RNN trainer (robomimic/scripts/train.py) runs on hdril's export with the
shipped config, shrunk to a few steps: the config's keys are ones robomimic 0.3 accepts, the
filter keys exist, and the networks take the export's shapes.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from hdril.data.export.demos import read_export
from hdril.data.export.robomimic import write_robomimic
from tests.peers.test_robomimic_loader import ROOT, peer_env, peer_python

pytestmark = pytest.mark.peers

MAKE_CONFIG = ROOT / "peers" / "robomimic" / "make_config.py"
EPOCHS = 2


def test_bc_rnn_trains_a_few_epochs(table_lift_train: Path, tmp_path: Path) -> None:
    python = peer_python()
    info, demos = read_export(table_lift_train, val_fraction=0.25, split_seed=0)
    export = write_robomimic(info, demos, tmp_path / "export.hdf5")
    config = tmp_path / "bc_rnn.json"
    runs = tmp_path / "runs"
    where = ["--out", str(config), "--output-dir", str(runs)]
    shrink = ["--epochs", str(EPOCHS), "--steps", "5", "--valid-steps", "2", "--batch-size", "8"]
    subprocess.run([sys.executable, str(MAKE_CONFIG), *where, *shrink, "--cpu"], check=True)
    train = ["-m", "robomimic.scripts.train", "--config", str(config), "--dataset", str(export)]
    run = subprocess.run(
        [str(python), *train],
        stdin=subprocess.DEVNULL,  # robomimic asks on stdin before replacing a run folder
        capture_output=True,
        text=True,
        env=peer_env(),
        timeout=400,
        check=False,
    )
    output = run.stdout + run.stderr
    # train.py catches its own errors, prints them and exits 0: its last words are the verdict.
    if run.returncode != 0 or "finished run successfully!" not in output:
        sys.stderr.write(output[-6000:])
        pytest.fail("robomimic's train.py did not finish on the export")
    assert f"Train Epoch {EPOCHS}" in output and f"Validation Epoch {EPOCHS}" in output
    checkpoints = list(runs.glob("hdril_bc_rnn/*/models/*.pth"))
    assert checkpoints, "no checkpoint saved"
