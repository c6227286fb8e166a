"""Shared pieces of the stability benchmark (benchmarks/stability.py): paths, JSON, charts, laws.

The JSON writer never writes NaN or Infinity (``allow_nan=False``): ±inf (a
legitimate value: no confined pressure, an unbounded growth rate) becomes the
string "inf"/"-inf", and an undefined number (no fit possible) becomes ``null``.
Solver states are checked for finiteness where they are produced.
"""

from __future__ import annotations

import math
import os
import pathlib
import time
import warnings

import numpy as np

from granular_fem.parameters import THESIS_ETA, THESIS_PHI_LIBRARY

try:
    import results_io
except ImportError:  # imported as benchmarks.stab_common
    from . import results_io

ROOT = pathlib.Path(__file__).resolve().parents[1]
RESULTS = ROOT / "results" / "benchmarks"
RAW = ROOT / "results" / "raw"
FIGURES = ROOT / "docs" / "figures"
DOC = ROOT / "docs" / "stability.md"

#: Thesis 2-D values (Table 3.2) in the library's normalisation, at r_g = 0.5.
PHI_05 = THESIS_PHI_LIBRARY
ETA_05 = THESIS_ETA


def scaled_parameters(r_g: float) -> tuple[float, float]:
    """φ, η = ν of the anisotropic 2-D law scaled linearly in r_g (demos/shear_channel_2d.py).

    φ = 1 + (r_g/0.5)(2.836 - 1), η = ν = -0.26 r_g/0.5: spheres at r_g = 0, the
    thesis's Table 3.2 at r_g = 0.5 (an interpolation below, an extrapolation above).
    """
    return 1.0 + r_g / 0.5 * (PHI_05 - 1.0), ETA_05 * r_g / 0.5


def finite_or_none(x):
    """A float, or None where it is not finite (for JSON)."""
    x = float(x)
    return x if math.isfinite(x) else None


def _clean(obj):
    """``obj`` for JSON: NumPy values converted, ±inf as "inf"/"-inf", NaN as ``None``."""
    return results_io.jsonable(obj, nan=None)


def write_json(name: str, data: dict, quick: bool, raw: bool = False) -> pathlib.Path:
    """Write results/benchmarks/stability_<name>[_quick].json, or with ``raw`` results/raw/ (NaN refused).

    The committed file holds what docs/stability.md quotes (``results_io.dumps``); the raw
    file, on one line in the ignored folder results/raw, the full result with its series.
    """
    folder = RAW if raw else RESULTS
    path = folder / f"stability_{name}{'_quick' if quick else ''}.json"
    data = _clean({"benchmark": f"stability_{name}", "quick": quick, **data})
    return (results_io.write_raw if raw else results_io.write_summary)(path, data)


def plt():
    """Matplotlib with the Agg backend (no display)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as pyplot

    return pyplot


def save_figure(fig, path, axes=(), grid: str = "both") -> None:
    """Lay out, write (100 dpi) and close a chart; each of ``axes`` first gets its legend and a grid."""
    for a in axes:
        a.legend(fontsize=7)
        a.grid(alpha=0.3, which=grid)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt().close(fig)


class Timer:
    """Wall-clock timer of a named part, with the load average (the machine is shared)."""

    def __init__(self, name: str):
        self.name = name

    def __enter__(self):
        self.t0 = time.perf_counter()
        self.load0 = os.getloadavg()[0]
        return self

    def __exit__(self, *exc):
        self.seconds = time.perf_counter() - self.t0
        self.load1 = os.getloadavg()[0]
        return False

    def record(self) -> dict:
        """Wall time and load averages, for the JSON."""
        return {"wall_time_s": round(self.seconds, 2), "load_average": [self.load0, self.load1]}


def quiet():
    """A context that silences the solver's RuntimeWarnings (the results record them instead)."""
    ctx = warnings.catch_warnings()
    ctx.__enter__()
    warnings.simplefilter("ignore")
    return ctx


def growth_rate(t, y, window=None) -> float | None:
    """Least-squares slope of ln y against t (over window = (t0, t1)), or None with too few points."""
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    keep = np.isfinite(y) & (y > 0)
    if window is not None:
        keep &= (t >= window[0]) & (t <= window[1])
    if keep.sum() < 3:
        return None
    return float(np.polyfit(t[keep], np.log(y[keep]), 1)[0])
