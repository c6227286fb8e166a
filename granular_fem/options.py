"""String options: each is a ``Literal`` type, checked at run time against that same type.

A setting such as ``TimeStepping.scheme`` is typed ``Scheme = Literal["bdf1", "bdf2"]``
so a type checker catches a misspelt word in the caller's code, and
:func:`check_choice` catches it at run time (configurations also come from
files and command lines) with the list of valid words read from the ``Literal``
itself, so the two can never disagree.
"""

from __future__ import annotations

from typing import Any, Literal, get_args

__all__ = ["choices", "check_choice", "NuWeight"]


def choices(options: Any) -> tuple[str, ...]:
    """The words of a ``Literal`` type, in their declared order (``typing.get_args``)."""
    words = get_args(options)
    if not words or not all(isinstance(w, str) for w in words):
        raise TypeError(f"{options!r} is not a Literal of strings")
    return words


def check_choice(owner: str, name: str, value: object, options: Any) -> None:
    """Raise ValueError unless ``value`` is one of the words of the ``Literal`` type ``options``.

    Args:
        owner: who holds the setting (class or function name), for the message.
        name: the setting's name.
        value: the value given.
        options: the ``Literal`` type of the setting.
    """
    words = choices(options)
    if not isinstance(value, str) or value not in words:
        listed = ", ".join(repr(w) for w in words)
        raise ValueError(f"{owner}: {name} = {value!r} is not a valid choice; use one of {listed}")


NuWeight = Literal["unit", "rate"]
"""Weight of the viscous part of the stress law (:class:`granular_fem.stress.StressLaw`)."""
