"""granular_fem.validate: what is refused, and that the message names owner, field and value."""

from __future__ import annotations

import math

import numpy as np
import pytest

from granular_fem.validate import finite, instance_of, integer, positive, positive_int


@pytest.mark.parametrize("bad", [0.0, -1.0, math.nan, math.inf, True, "1", None])
def test_positive_refuses(bad):
    with pytest.raises(ValueError, match=r"Owner: x = "):
        positive("Owner", "x", bad)


def test_positive_accepts_and_converts():
    assert positive("Owner", "x", 2) == 2.0 and isinstance(positive("Owner", "x", 2), float)
    assert positive("Owner", "x", math.inf, allow_inf=True) == math.inf


@pytest.mark.parametrize("bad", [0, -3, 1.5, math.nan, math.inf, False, "2"])
def test_positive_int_refuses(bad):
    with pytest.raises(ValueError, match="must be a positive integer"):
        positive_int("Owner", "n", bad)


def test_positive_int_accepts_whole_floats():
    assert positive_int("Owner", "n", 4.0) == 4


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, "0"])
def test_finite_refuses(bad):
    with pytest.raises(ValueError, match="Owner: v"):
        finite("Owner", "v", bad)
    assert finite("Owner", "v", -2.5) == -2.5


@pytest.mark.parametrize("bad", [1, 0, -3, 2.0, 2.5, math.nan, True, np.float64(3.0), "3"])
def test_integer_refuses(bad):
    with pytest.raises(ValueError, match=r"Owner: n = .* must be an integer >= 2"):
        integer("Owner", "n", bad, 2)


def test_integer_accepts_numpy_integers():
    assert integer("Owner", "n", np.int64(4), 2) == 4 and type(integer("Owner", "n", np.int64(4))) is int
    assert integer("Owner", "n", 1) == 1


def test_instance_of_names_the_class_and_the_hint():
    instance_of("Owner", "x", 2.0, float)
    with pytest.raises(ValueError, match=r"Owner: x = 'a' must be a float \(e\.g\. 1\.0\)"):
        instance_of("Owner", "x", "a", float, "e.g. 1.0")
