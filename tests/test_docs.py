"""Execute every ```python block of every docs/*.md file, in order, one namespace per file."""

import re
from pathlib import Path

import matplotlib
import pytest

matplotlib.use("Agg")

DOCS = Path(__file__).resolve().parents[1] / "docs"
BLOCK = re.compile(r"^```python\n(.*?)^```", re.MULTILINE | re.DOTALL)
TUTORIALS = sorted(DOCS.glob("*.md"))


def test_docs_have_tutorials():
    assert TUTORIALS, f"no tutorials found in {DOCS}"


@pytest.mark.parametrize("path", TUTORIALS, ids=lambda p: p.name)
def test_tutorial_runs(path, tmp_path, monkeypatch):
    blocks = BLOCK.findall(path.read_text())
    assert blocks, f"{path.name} has no python code blocks"
    monkeypatch.chdir(tmp_path)  # files a tutorial writes land in a temporary folder
    namespace: dict = {"__name__": f"docs_{path.stem}"}
    for number, code in enumerate(blocks, start=1):
        try:
            exec(compile(code, f"{path.name}[block {number}]", "exec"), namespace)
        except Exception as exc:  # name the block that failed
            raise AssertionError(f"{path.name}, code block {number} failed: {exc!r}") from exc
