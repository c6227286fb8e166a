"""Checks of configuration values, with messages that name the owner, the value and the fix.

Mesh-free (NumPy only). Every frozen configuration dataclass calls these from
``__post_init__`` so that bad input is refused before any work is done.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Iterable

import numpy as np

__all__ = ["real", "positive", "finite", "integer", "positive_int", "positive_fields"]


def real(owner: str, name: str, value) -> float:
    """``value`` as a float; a ValueError naming ``owner.name`` if it is not a real number."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ValueError(f"{owner}: {name} = {value!r} must be a real number")
    return float(value)


def positive(owner: str, name: str, value, allow_inf: bool = False) -> float:
    """``value`` > 0 and finite (or +inf when ``allow_inf``), as a float."""
    value = real(owner, name, value)
    if math.isnan(value) or value <= 0.0 or (math.isinf(value) and not allow_inf):
        raise ValueError(f"{owner}: {name} = {value!r} must be positive and finite")
    return value


def finite(owner: str, name: str, value) -> float:
    """``value`` finite, as a float."""
    value = real(owner, name, value)
    if not math.isfinite(value):
        raise ValueError(f"{owner}: {name} = {value!r} must be finite")
    return value


def integer(owner: str, name: str, value, minimum: int = 1) -> int:
    """``value`` an integer (int or NumPy integer, not a bool or a float) ≥ ``minimum``, as an int."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < minimum:
        raise ValueError(f"{owner}: {name} = {value!r} must be an integer >= {minimum}")
    return int(value)


def positive_int(owner: str, name: str, value) -> int:
    """``value`` a whole number ≥ 1 (1.0 is accepted), as an int."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise ValueError(f"{owner}: {name} = {value!r} must be a positive integer")
    if not math.isfinite(value) or int(value) != value or value < 1:
        raise ValueError(f"{owner}: {name} = {value!r} must be a positive integer")
    return int(value)


def positive_fields(obj, names: Iterable[str]) -> None:
    """Check that each named attribute of the dataclass ``obj`` is positive and finite."""
    owner = type(obj).__name__
    for name in names:
        positive(owner, name, getattr(obj, name))
