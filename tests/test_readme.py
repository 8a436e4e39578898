"""Every Python snippet of the README and of docs/ runs as written (each in a fresh interpreter)."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SNIPPETS = [code for page in [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
            for code in re.findall(r"```python\n(.*?)```", page.read_text(), flags=re.S)]


def test_the_readme_has_snippets():
    assert len(SNIPPETS) >= 2


@pytest.mark.parametrize("code", [
    pytest.param(code, id=f"snippet{i}", marks=[pytest.mark.slow] if "collect(" in code else [])
    for i, code in enumerate(SNIPPETS)])
def test_snippet_runs(code, tmp_path):
    env = {**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1"}
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True,
                         timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
