"""The README's Python example runs as written (a claim of the README, checked)."""

from __future__ import annotations

import pathlib
import re

import pytest

pytestmark = pytest.mark.fem

pytest.importorskip("dolfinx")


def test_readme_python_example_runs():
    text = (pathlib.Path(__file__).resolve().parents[1] / "README.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    assert blocks, "the README has no Python example"
    namespace: dict = {}
    exec(compile(blocks[0], "README.md", "exec"), namespace)
    result = namespace["result"]
    # the homogeneous answer: the fabric is the steady fabric of simple shear
    A = result.fabric.x.array.reshape(-1, 2, 2)
    assert abs(A[:, 0, 0].mean() - 0.8244) < 1e-3
