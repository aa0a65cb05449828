"""The analysis notebooks run top to bottom on tiny data (nbclient).

One kernel serves the three notebooks, each started from a clean namespace (``%reset -f``), so
torch and Lightning are imported once instead of three times: on 2 shared cores that import is
most of a notebook's run time. The kernel inherits this process's environment, which is how the
notebooks are pointed at the fixtures' files.
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Iterator
from pathlib import Path

import nbformat
import pytest
from jupyter_client.manager import KernelManager
from nbclient import NotebookClient

from tests.report.conftest import BuiltReport, TrainedRun

NOTEBOOKS = Path(__file__).resolve().parents[2] / "notebooks"


class Kernel:
    def __init__(self, km: KernelManager, cwd: Path) -> None:
        self.km, self.cwd = km, cwd

    def run(self, name: str) -> nbformat.NotebookNode:
        """Execute a copy of ``notebooks/<name>``; an error in any cell fails the test."""
        path = self.cwd / name
        shutil.copy(NOTEBOOKS / name, path)
        book = nbformat.read(path, as_version=4)
        book.cells.insert(0, nbformat.v4.new_code_cell("%reset -f"))
        client = NotebookClient(book, km=self.km, timeout=240, kernel_name="python3")
        try:
            client.execute()  # the kernel is ours: nbclient leaves it running
        finally:
            if client.kc is not None:
                client.kc.stop_channels()
        nbformat.write(book, path)  # kept in the test's folder for a look after a failure
        return book


@pytest.fixture(scope="module")
def kernel(
    model_report: BuiltReport,
    trained_int: TrainedRun,
    table_lift_train: Path,
    tmp_path_factory: pytest.TempPathFactory,
) -> Iterator[Kernel]:
    cwd = tmp_path_factory.mktemp("notebooks")
    env = {
        "MPLBACKEND": "Agg",
        "OMP_NUM_THREADS": "1",
        "WANDB_MODE": "disabled",
        "HDRIL_DATASET": str(table_lift_train),
        "HDRIL_RUNS": str(model_report.study),
        "HDRIL_CHECKPOINT": str(trained_int.checkpoint),
        "HDRIL_PRIMITIVE": "lift",
        "HDRIL_STEP": "2",
    }
    km = KernelManager(kernel_name="python3")
    km.start_kernel(cwd=str(cwd), env={**os.environ, **env})
    try:
        yield Kernel(km, cwd)
    finally:
        km.shutdown_kernel(now=True)


def _outputs(book: nbformat.NotebookNode) -> list[dict]:
    return [o for cell in book.cells if cell.cell_type == "code" for o in cell.get("outputs", [])]


def _text(book: nbformat.NotebookNode, mime: str) -> str:
    return " ".join(str(o.get("data", {}).get(mime, "")) for o in _outputs(book))


def _images(book: nbformat.NotebookNode) -> int:
    return sum("image/png" in o.get("data", {}) for o in _outputs(book))


def test_dataset_tour(kernel: Kernel) -> None:
    book = kernel.run("dataset_tour.ipynb")
    assert _images(book) == 3
    markdown = _text(book, "text/markdown")
    assert "table_lift / train" in markdown and "| grasp | 10 |" in markdown


def test_compare_variants(kernel: Kernel) -> None:
    book = kernel.run("compare_variants.ipynb")
    markdown = _text(book, "text/markdown")
    assert "| primitive | grasp |" in markdown and "**" in markdown  # the table, best in bold
    assert "Expert" in markdown and "HDR-IL" in markdown
    assert _images(book) == 1 + 1 + 1 + 3  # errors, success, curves, a trajectory per run


def test_attention(kernel: Kernel) -> None:
    book = kernel.run("attention.ipynb")
    assert _images(book) == 2
    assert "uniform 1/N = 4.76 %" in _text(book, "text/plain")
    assert "attends to v" in _text(book, "text/markdown")
