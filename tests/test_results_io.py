"""The benchmarks' result files: the committed summaries rebuild the committed documents.

``benchmarks/results_io.quoted`` keeps the values a generator reads; these tests
check that it drops what is not read, keeps what is, and that docs/benchmarks.md
and docs/stability.md are what their generators write from results/benchmarks/.
"""

from __future__ import annotations

import json
import pathlib
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

import results_io  # noqa: E402


def _render(res: dict) -> str:
    case = res["cases"]["a"]
    peak = max(case["series"])  # reads the whole series
    rows = ", ".join(f"{k}={v['n']}" for k, v in res["table"].items())
    flag = "yes" if "note" in res else "no"
    return f"{peak} {case['label']} {rows} {flag}"


def test_quoted_keeps_what_is_read_and_drops_the_rest():
    res = {
        "cases": {
            "a": {"series": [1.0, 3.0, 2.0], "label": "A", "raw": list(range(1000))},
            "b": {"series": [9.0] * 1000},
        },
        "table": {"x": {"n": 1, "unread": [0.0] * 50}, "y": {"n": 2}},
        "note": "present",
        "big": [[0.5] * 100] * 100,
    }
    text, (part,) = results_io.quoted(_render, res)
    assert text == _render(res) == "3.0 A x=1, y=2 yes"
    assert part["cases"] == {"a": {"series": [1.0, 3.0, 2.0], "label": "A"}}
    assert part["table"] == {"x": {"n": 1}, "y": {"n": 2}}
    assert "big" not in part and "note" in part
    assert _render(part) == text


def test_dumps_round_trips_and_puts_series_on_one_line():
    data = {
        "series": [1.5, 2.5, float(3)],
        "rows": [{"a": 1, "b": "x"}, {"a": 2, "b": "y"}],
        "nested": {"m": [[1, 2], [3, 4]]},
    }
    text = results_io.dumps(data)
    assert json.loads(text) == data
    assert '"series": [1.5, 2.5, 3.0]' in text
    assert len(text.splitlines()) == 10
    with pytest.raises(ValueError):
        results_io.dumps({"x": float("nan")})


def test_fill_refuses_missing_and_unused_fields(tmp_path, monkeypatch):
    monkeypatch.setattr(results_io, "TEMPLATES", tmp_path)
    (tmp_path / "t.md.in").write_text("a {x} b {{literal}}\n")
    assert results_io.fill("t.md.in", x=1) == "a 1 b {literal}\n"
    with pytest.raises(KeyError, match="missing"):
        results_io.fill("t.md.in")
    with pytest.raises(KeyError, match="unused"):
        results_io.fill("t.md.in", x=1, y=2)


def test_committed_documents_are_rebuilt_from_the_committed_summaries():
    import run_all
    import stability

    assert run_all.from_results() == (ROOT / "docs" / "benchmarks.md").read_text()
    assert stability.from_results() == (ROOT / "docs" / "stability.md").read_text()
