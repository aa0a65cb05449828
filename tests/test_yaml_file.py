"""``hdril.yaml_file.read_yaml``: a missing, broken or binary YAML file is one named error."""

from __future__ import annotations

from pathlib import Path

import pytest

from hdril.errors import HdrilError
from hdril.yaml_file import read_yaml


def test_a_yaml_file_is_read_as_its_document(tmp_path: Path) -> None:
    path = tmp_path / "c.yaml"
    path.write_text("model:\n  init_args: {hidden_size: 8}\n")
    assert read_yaml(path, "-c c.yaml") == {"model": {"init_args": {"hidden_size": 8}}}
    path.write_text("")
    assert read_yaml(path, "-c c.yaml") is None  # empty: the caller says what it expected


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (None, r"^--opt x: no such file$"),
        ("a: [\n", r"^--opt x: invalid YAML \("),
        (b"\xff\xfe\x00binary", r"^--opt x: invalid YAML \("),
    ],
)
def test_a_missing_broken_or_binary_file_is_named(
    tmp_path: Path, content: str | bytes | None, message: str
) -> None:
    path = tmp_path / "x.yaml"
    if isinstance(content, bytes):
        path.write_bytes(content)
    elif content is not None:
        path.write_text(content)
    with pytest.raises(HdrilError, match=message):
        read_yaml(path, "--opt x")
    if content is None:  # the caller's own wording of a missing file
        with pytest.raises(HdrilError, match=r"^w: gone$"):
            read_yaml(path, "w", missing="gone")
