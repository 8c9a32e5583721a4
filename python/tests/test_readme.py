"""The example of python/README.md runs against a `uop farm local` dataset (with matplotlib
stubbed where it is not installed, so the data part is always checked)."""

from __future__ import annotations

import os
import re
import sys
from pathlib import Path
from unittest import mock

README = Path(__file__).resolve().parents[1] / "README.md"


def example_code() -> str:
    text = README.read_text()
    m = re.search(r"<!-- example -->\s*```python\n(.*?)```", text, re.S)
    assert m, "python/README.md lost its marked example"
    return m.group(1)


def test_readme_example_runs(farm_dir, tmp_path, monkeypatch):
    code = example_code()
    assert len(code.strip().splitlines()) <= 12
    monkeypatch.chdir(farm_dir.parent)
    try:
        import matplotlib
        matplotlib.use("Agg")
        stub = None
    except ImportError:
        stub = mock.MagicMock()
    with mock.patch.dict(sys.modules, {} if stub is None else
                         {"matplotlib": stub, "matplotlib.pyplot": stub.pyplot}):
        with mock.patch.dict(os.environ, {"MPLBACKEND": "Agg"}):
            scope = {}
            exec(compile(code, str(README), "exec"), scope)
    assert scope["view"].points.shape[1] == 3


def test_top_level_readme_shows_the_same_example():
    top = (README.parents[1] / "README.md").read_text()
    section = top[top.index("## Python"):]
    m = re.search(r"```python\n(.*?)```", section, re.S)
    assert m and m.group(1) == example_code()
