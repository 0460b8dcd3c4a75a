"""The examples of docs/python.md run as written."""

import pathlib
import re

from conftest import ROOT

DOC = ROOT / "docs" / "python.md"


def blocks():
    return re.findall(r"```python\n(.*?)```", DOC.read_text(), flags=re.S)


def test_the_worked_example_writes_its_figure(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    example = blocks()[0]
    assert "savefig" in example
    exec(compile(example, str(DOC), "exec"), {"__name__": "docs_example"})
    png = pathlib.Path("targets.png")
    assert png.exists() and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert png.stat().st_size > 20_000
