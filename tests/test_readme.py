"""The README's commands are accepted as written (parsed, not run: several take hours)."""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import pytest

from hdril.cli import LIGHTNING_COMMANDS, build_parser
from hdril.sweep.command import default_action
from hdril.training import main as lightning_main

ROOT = Path(__file__).resolve().parents[1]


def readme_commands() -> list[list[str]]:
    """Every ``.venv/bin/hdril ...`` line of the README's bash blocks, continuations joined."""
    text = (ROOT / "README.md").read_text()
    commands = []
    for block in re.findall(r"```bash\n(.*?)```", text, flags=re.S):
        joined = block.replace("\\\n", " ")
        for line in joined.splitlines():
            line = line.split("#", 1)[0].strip()
            if line.startswith(".venv/bin/hdril "):
                line = line.replace('"$HDRIL_STORAGE"', "postgresql+psycopg://u:p@h/db")
                commands.append(shlex.split(line)[1:])
    return commands


COMMANDS = readme_commands()
# Files an earlier README command writes (``sweep best --out``), read by a later one.
MADE = {a[a.index("--out") + 1] for a in COMMANDS if a[:2] == ["sweep", "best"]}


def test_the_readme_has_commands() -> None:
    assert len(COMMANDS) > 20


@pytest.mark.parametrize("argv", COMMANDS, ids=[" ".join(a)[:60] for a in COMMANDS])
def test_readme_command_parses(argv: list[str], monkeypatch: pytest.MonkeyPatch, capsys) -> None:
    monkeypatch.chdir(ROOT)
    if any(a in MADE for a in argv) and argv[:2] != ["sweep", "best"]:
        pytest.skip("reads the file the README's `sweep best` writes")
    if argv[0] in LIGHTNING_COMMANDS:
        # The whole LightningCLI schema, config files included, without training anything.
        rest = [a for a in argv[1:] if a not in ("--print_config",)]
        assert lightning_main([argv[0], *rest, "--print_config"]) == 0, capsys.readouterr().err
        return
    args = build_parser().parse_args(default_action(argv))
    assert callable(args.func)
