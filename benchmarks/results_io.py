"""How the benchmarks store their results: a committed summary, an ignored raw file, a template.

* ``results/benchmarks/<name>.json``: what a document quotes (committed, a few kB),
  written by :func:`dumps` (one key per line, a list of numbers on one line);
* ``results/raw/<name>.json``: the full result with its series (ignored by git),
  one line (``json.dumps`` without indentation);
* ``docs/templates/<doc>.md.in``: the prose of a document, with ``{placeholders}``
  that the generator fills (:func:`fill`).

:func:`quoted` finds what a document quotes by running its generator on proxies
of the results that record every value read; the recorded subset is the summary,
and the caller checks that the generator gives the same text from it.
"""

from __future__ import annotations

import json
import math
import pathlib
import string
from collections.abc import Callable
from typing import Any

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
TEMPLATES = ROOT / "docs" / "templates"


def jsonable(obj: Any, nan: str | None = "nan") -> Any:
    """``obj`` in JSON's types: NumPy arrays and scalars as Python values, keys as strings.

    The writers refuse NaN and Infinity (``allow_nan=False``), so ±inf (a legitimate
    value: no confined pressure, an unbounded growth rate) becomes "inf"/"-inf" and NaN
    becomes ``nan`` (the string "nan", or ``None`` where a NaN only marks an undefined number).
    """
    if isinstance(obj, dict):
        return {str(k): jsonable(v, nan) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v, nan) for v in obj]
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist(), nan)
    if isinstance(obj, (np.floating, float)):
        x = float(obj)
        if math.isinf(x):
            return "inf" if x > 0 else "-inf"
        return nan if math.isnan(x) else x
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj


def _scalar(x: Any) -> bool:
    return not isinstance(x, (dict, list, tuple))


#: the longest dict of scalars written on one line by :func:`dumps`
ROW = 400


def dumps(obj: Any, indent: int = 1, _level: int = 0) -> str:
    """JSON with one dict key per line, each list of scalars and each short dict of scalars on one line.

    ``allow_nan=False``: the callers store ±inf and NaN as strings or null.
    """
    pad, inner = " " * (indent * _level), " " * (indent * (_level + 1))
    if isinstance(obj, dict):
        if not obj:
            return "{}"
        if all(_scalar(v) for v in obj.values()):  # a table row, a small record
            line = json.dumps(obj, allow_nan=False, ensure_ascii=False)
            if len(line) <= ROW:
                return line
        items = [f"{inner}{json.dumps(str(k))}: {dumps(v, indent, _level + 1)}" for k, v in obj.items()]
        return "{\n" + ",\n".join(items) + "\n" + pad + "}"
    if isinstance(obj, (list, tuple)):
        if all(_scalar(v) for v in obj) or all(
            isinstance(v, (list, tuple)) and all(_scalar(u) for u in v) for v in obj
        ):
            return json.dumps(obj, allow_nan=False, ensure_ascii=False)
        items = [inner + dumps(v, indent, _level + 1) for v in obj]
        return "[\n" + ",\n".join(items) + "\n" + pad + "]"
    return json.dumps(obj, allow_nan=False, ensure_ascii=False)


def write_summary(path: pathlib.Path, data: dict) -> pathlib.Path:
    """Write a committed summary with :func:`dumps` (and a final newline)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(dumps(data) + "\n")
    return path


def write_raw(path: pathlib.Path, data: dict) -> pathlib.Path:
    """Write a raw result on one line (the folder results/raw is ignored by git)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(data, allow_nan=False, separators=(",", ":")) + "\n")
    return path


def fill(template: str, **values: Any) -> str:
    """``docs/templates/<template>`` with its ``{name}`` fields filled (``{{``, ``}}`` are braces).

    Every field must be given and every value used, so a renamed field fails here
    instead of leaving a hole in the document.
    """
    text = (TEMPLATES / template).read_text()
    fields = {f for _, f, _, _ in string.Formatter().parse(text) if f is not None}
    missing, unused = fields - values.keys(), values.keys() - fields
    if missing or unused:
        raise KeyError(f"{template}: fields missing {sorted(missing)}, unused {sorted(unused)}")
    return text.format(**values)


# ---------------------------------------------------------------------------
# what a generator reads
# ---------------------------------------------------------------------------

_ALL = "all"  # the whole value was read (iterated, converted, printed)
_KEYS = "keys"  # a dict's keys were listed (every key is kept)


class _Reads:
    """The set of paths read, with how each was read."""

    def __init__(self) -> None:
        self.marks: dict[tuple, set[str]] = {}

    def mark(self, path: tuple, how: str) -> None:
        self.marks.setdefault(path, set()).add(how)


class _Dict(dict):
    """A dict that records the keys read and wraps the values it returns."""

    def __init__(self, data: dict, path: tuple, reads: _Reads):
        super().__init__(data)
        self._path, self._reads = path, reads

    def _child(self, k):
        return _wrap(dict.__getitem__(self, k), self._path + (k,), self._reads)

    def __getitem__(self, k):
        return self._child(k)

    def get(self, k, default=None):
        return self._child(k) if dict.__contains__(self, k) else default

    def __contains__(self, k):
        if dict.__contains__(self, k):
            self._reads.mark(self._path + (k,), "present")
            return True
        return False

    def _keys(self) -> list:
        self._reads.mark(self._path, _KEYS)
        return list(dict.keys(self))

    def keys(self):
        return self._keys()

    def __iter__(self):
        return iter(self._keys())

    def __len__(self):
        return len(self._keys())

    def items(self):
        return [(k, self._child(k)) for k in self._keys()]

    def values(self):
        return [self._child(k) for k in self._keys()]

    def __repr__(self):
        self._reads.mark(self._path, _ALL)
        return dict.__repr__(self)

    __str__ = __repr__


class _List(list):
    """A list that records being read (any read keeps the whole list) and wraps its items."""

    def __init__(self, data: list, path: tuple, reads: _Reads):
        super().__init__(data)
        self._path, self._reads = path, reads

    def _all(self) -> None:
        self._reads.mark(self._path, _ALL)

    def _items(self) -> list:
        self._all()
        return [_wrap(v, self._path + (i,), self._reads) for i, v in enumerate(list.__iter__(self))]

    def __getitem__(self, i):
        self._all()
        items = self._items()
        return items[i]

    def __iter__(self):
        return iter(self._items())

    def __reversed__(self):
        return reversed(self._items())

    def __len__(self):
        self._all()
        return list.__len__(self)

    def __contains__(self, x):
        self._all()
        return list.__contains__(self, x)

    def __eq__(self, other):
        self._all()
        return list(list.__iter__(self)) == other

    __hash__ = None

    def __add__(self, other):
        return self._items() + list(other)

    def index(self, *args):
        self._all()
        return list.index(self, *args)

    def count(self, x):
        self._all()
        return list.count(self, x)

    def __array__(self, dtype=None, copy=None):
        import numpy as np

        self._all()
        return np.array(_plain(self), dtype=dtype)

    def __repr__(self):
        self._all()
        return list.__repr__(self)

    __str__ = __repr__


def _wrap(v: Any, path: tuple, reads: _Reads) -> Any:
    if isinstance(v, dict):
        return _Dict(v, path, reads)
    if isinstance(v, list):
        return _List(v, path, reads)
    reads.mark(path, _ALL)
    return v


def _plain(v: Any) -> Any:
    if isinstance(v, dict):
        return {k: _plain(u) for k, u in dict.items(v)}
    if isinstance(v, list):
        return [_plain(u) for u in list.__iter__(v)]
    return v


def _prune(v: Any, path: tuple, marks: dict[tuple, set[str]], below: set[tuple]) -> Any:
    """The part of ``v`` that was read (a list read at all is kept whole, its dict items pruned)."""
    how = marks.get(path, set())
    if _ALL in how and not isinstance(v, (dict, list)):
        return v
    if isinstance(v, list):
        if _ALL not in how:
            return None  # only its presence was tested
        if not any(isinstance(u, dict) for u in v):
            return v
        return [_prune(u, path + (i,), marks, below) for i, u in enumerate(v)]
    if isinstance(v, dict):
        if _ALL in how:
            return v
        keep = list(v) if _KEYS in how else [k for k in v if path + (k,) in below]
        return {k: _prune(v[k], path + (k,), marks, below) for k in keep}
    return None  # a value listed but never read


def quoted(render: Callable[..., str], *trees: dict) -> tuple[str, list[dict]]:
    """Run ``render(*trees)`` on recording proxies; return its text and the parts of the trees read.

    The parts read are the summary a document needs: given the same values the
    generator takes the same branches, so ``render(*parts)`` gives the same text
    (the caller checks it).
    """
    reads = _Reads()
    text = render(*(_wrap(t, (i,), reads) for i, t in enumerate(trees)))
    below = {p[:n] for p in reads.marks for n in range(1, len(p) + 1)}
    parts = [_prune(t, (i,), reads.marks, below) for i, t in enumerate(trees)]
    return text, parts
