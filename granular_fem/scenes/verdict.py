"""What a scene's summary may call a result: a stated steady-state test and the state events.

A transient scene's value is a steady result only where its history passes a
stated steady-state test, and only up to the first breakdown (grid-scale
growth or ill-posedness, the criteria of
:data:`granular_fem.scenes.shear_channel.BREAKDOWN_KINDS` recorded in the
flow's ``events``); after it the values depend on the mesh. Whether a value
converges in h is known only from a refinement: a summary says so, or "not
checked" (:data:`NOT_CHECKED`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from ..fem.monitors import StateEvent
from .shear_channel import BREAKDOWN_KINDS

__all__ = ["NOT_CHECKED", "steady_test", "event_records", "grid_dependent_from"]

#: The convergence flag of a quantity no refinement has measured.
NOT_CHECKED = "not checked"


def steady_test(t: Sequence[float], series: Mapping[str, Any], window: float, tol: float) -> dict:
    """Steady when every series varies by less than ``tol`` (relative) over the last ``window`` seconds.

    The relative variation of a series y over the window is (max y - min y) / max(|y_end|, 1e-12).

    Args:
        t: the times of the history (s).
        series: name -> values at those times.
        window: the length of the window (s), ending at the last time.
        tol: the tolerance on each relative variation.
    """
    t_arr = np.asarray(t, dtype=float)
    test = f"relative variation over the last {window:g} s < {tol:g}"
    if len(t_arr) < 2 or t_arr[-1] - t_arr[0] < window - 1e-12:
        return {"reached": False, "test": test, "reason": "history shorter than the window"}
    inside = t_arr >= t_arr[-1] - window - 1e-12
    variation = {}
    for name, values in series.items():
        y = np.asarray(values, dtype=float)[inside]
        variation[name] = float(np.ptp(y) / max(abs(y[-1]), 1e-12))
    return {
        "reached": bool(all(v < tol for v in variation.values())),
        "test": test,
        "window": [float(t_arr[-1] - window), float(t_arr[-1])],
        "relative_variation": variation,
    }


def event_records(events: Sequence[StateEvent]) -> list[dict]:
    """The state events of a run (each criterion's first firing), JSON-ready."""
    return [{"t": e.t, "criterion": e.kind, "message": e.message} for e in events]


def grid_dependent_from(events: Sequence[StateEvent]) -> float | None:
    """The time of the first breakdown (grid-scale growth or ill-posedness), None if none fired."""
    times = [e.t for e in events if e.kind in BREAKDOWN_KINDS]
    return min(times) if times else None
