"""Build step that puts the experiment configs and search spaces inside the package.

``conf/`` and ``sweeps/`` live at the repository root, where they are edited and where the
README's commands name them; a wheel carries copies under ``hdril/_shipped/`` so that an
installed hdril (``pip install .``) runs ``hdril reproduce`` from any directory. Everything else
is declared in ``pyproject.toml``.
"""

from __future__ import annotations

import shutil
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

ROOT = Path(__file__).resolve().parent
SHIPPED = ("conf", "sweeps")


class BuildWithConfigs(build_py):
    """The usual build, plus ``conf/`` and ``sweeps/`` copied to ``hdril/_shipped/``."""

    def run(self) -> None:
        super().run()
        target = Path(self.build_lib) / "hdril" / "_shipped"
        for name in SHIPPED:
            source = ROOT / name
            if source.is_dir():
                shutil.copytree(source, target / name, dirs_exist_ok=True)


setup(cmdclass={"build_py": BuildWithConfigs})
