"""The README's environment example runs as written and prints what it says."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def test_the_readme_example_replays_the_expert(
    table_lift_test: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    text = (ROOT / "README.md").read_text()
    section = text.split("## Use the tasks from other frameworks", 1)[1]
    code = re.search(r"```python\n(.*?)```", section, flags=re.S).group(1)
    assert 'gymnasium.make("hdril/TableLift-v0")' in code
    exec(
        compile(code.replace("data/table_lift/test.h5", str(table_lift_test)), "README", "exec"), {}
    )
    assert capsys.readouterr().out.split() == ["True", "1.0"]
