"""Shared pieces of the work-precision benchmarks (benchmarks/run_all.py): clocks, charts, JSON.

Timing on a shared machine: every time is the median of repeats, reported
beside a baseline measured in the same run (a ratio survives the load better
than an absolute time), on two clocks: the wall clock and the CPU time of this
process (``time.process_time``, which a loaded machine inflates far less; the
BLAS and OpenMP thread pools are pinned to one thread so that CPU time is
per-core work). Each item says which clock its conclusion uses.
"""

from __future__ import annotations

import math
import os
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):  # one core per process
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
BENCH = ROOT / "benchmarks"
FIGURES = ROOT / "docs" / "figures"
RESULTS = ROOT / "results" / "benchmarks"
RAW = ROOT / "results" / "raw"
for _p in (str(ROOT), str(BENCH)):
    if _p not in sys.path:
        sys.path.insert(0, _p)

import results_io  # noqa: E402

DPI = 100


def load_average() -> float:
    """The 1-minute load average (the machine is shared; every result records it)."""
    return float(os.getloadavg()[0])


def timed(fn: Callable[[], object]) -> tuple[object, float, float]:
    """Run fn once; return (its value, wall seconds, CPU seconds of this process)."""
    w0, c0 = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - w0, time.process_time() - c0


def median_time(fn: Callable[[], object], repeats: int, setup: Callable[[], object] | None = None) -> dict:
    """Median wall and CPU time of fn() over ``repeats`` runs (``setup()`` before each, untimed).

    Returns:
        {"wall": median wall s, "cpu": median CPU s, "wall_all": [...], "cpu_all": [...], "value": last fn()}.
    """
    walls, cpus = [], []
    value = None
    for _ in range(max(1, repeats)):
        if setup is not None:
            setup()
        value, w, c = timed(fn)
        walls.append(w)
        cpus.append(c)
    return {
        "wall": statistics.median(walls),
        "cpu": statistics.median(cpus),
        "wall_all": walls,
        "cpu_all": cpus,
        "value": value,
    }


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def chart(
    name: str,
    panels: list[dict],
    title: str | None = None,
    width: float = 6.4,
    height: float = 4.4,
) -> str:
    """Write docs/figures/<name>.png (dpi 100) and return its path relative to docs/.

    ``granular_fem.plots.work_precision`` draws one panel with one marker style;
    these charts need several panels, marked failures and slope guides, hence this helper.

    Args:
        name: file stem (``wp_...`` or ``bench_...``).
        panels: one dict per panel: ``curves`` (list of dicts with ``x``, ``y``,
            ``label`` and optional ``style``, ``color``, ``marker``), ``xlabel``,
            ``ylabel``, optional ``title``, ``logx``/``logy`` (default True),
            ``slopes`` (list of (order, x0, y0, text): a guide y = y0 (x/x0)^order),
            ``hlines`` (list of (y, text)), ``bars`` (instead of curves: a dict
            label -> value drawn as horizontal bars).
        title: figure title.
        width: inches per panel.
        height: inches.
    """
    plt = _plt()
    fig, axes = plt.subplots(1, len(panels), figsize=(width * len(panels), height), squeeze=False)
    for ax, p in zip(axes[0], panels, strict=True):
        if "bars" in p:
            labels = list(p["bars"])
            vals = [p["bars"][k] for k in labels]
            ax.barh(range(len(labels)), vals, color=p.get("colors"))
            ax.set_yticks(range(len(labels)), labels, fontsize=8)
            ax.invert_yaxis()
            for i, v in enumerate(vals):
                ax.text(v, i, f" {v:.3g}", va="center", fontsize=8)
        for c in p.get("curves", []):
            x, y = np.asarray(c["x"], dtype=float), np.asarray(c["y"], dtype=float)
            ax.plot(
                x,
                y,
                c.get("style", "-"),
                marker=c.get("marker", "o"),
                ms=c.get("ms", 4),
                color=c.get("color"),
                label=c.get("label"),
                alpha=c.get("alpha", 1.0),
            )
        for order, x0, y0, text in p.get("slopes", []):
            xs = np.array([x0, x0 * 10 ** (1.0 / max(abs(order), 1.0))])
            ax.plot(xs, y0 * (xs / x0) ** order, "k:", lw=1)
            ax.annotate(text, (xs[-1], y0 * (xs[-1] / x0) ** order), fontsize=7)
        for y, text in p.get("hlines", []):
            ax.axhline(y, color="k", lw=0.7, ls="--", alpha=0.5)
            ax.annotate(text, (0.02, y), xycoords=("axes fraction", "data"), fontsize=7, va="bottom")
        if "bars" not in p:
            if p.get("logx", True):
                ax.set_xscale("log")
            if p.get("logy", True):
                ax.set_yscale("log")
        ax.set_xlabel(p.get("xlabel", ""))
        ax.set_ylabel(p.get("ylabel", ""))
        if p.get("title"):
            ax.set_title(p["title"], fontsize=10)
        ax.grid(alpha=0.3, which="both")
        if p.get("curves") and any(c.get("label") for c in p["curves"]):
            ax.legend(fontsize=7, loc=p.get("legend", "best"))
    if title:
        fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    FIGURES.mkdir(parents=True, exist_ok=True)
    path = FIGURES / f"{name}.png"
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return f"figures/{name}.png"


def save_json(name: str, data: dict) -> Path:
    """Write results/benchmarks/<name>.json without ``data``, and with it results/raw/<name>.json.

    NumPy values are converted, inf/nan become strings. The committed file holds
    what docs/benchmarks.md quotes (``results_io.dumps``); the item's ``data`` (its
    series and tables) go on one line to the ignored folder results/raw.
    """
    data = results_io.jsonable(data)
    if "data" in data:
        results_io.write_raw(RAW / f"{name}.json", data)
        data = {k: v for k, v in data.items() if k != "data"}
    return results_io.write_summary(RESULTS / f"{name}.json", data)


def g(v, digits: int = 3) -> str:
    """A number in ``digits`` significant digits for the document ('-' for None/NaN)."""
    if v is None:
        return "-"
    if isinstance(v, (bool, np.bool_)):
        return "yes" if v else "no"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    v = float(v)
    if not math.isfinite(v):
        return "∞" if v > 0 else ("-∞" if v < 0 else "-")
    return f"{v:.{digits}g}"


def table(header: list[str], rows: list[list]) -> str:
    """A Markdown table (numbers formatted with :func:`g`)."""
    cells = [[c if isinstance(c, str) else g(c) for c in r] for r in rows]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(r) + " |" for r in cells]
    return "\n".join(lines)


def target_row(name: str, target: str, measured: str, met: bool | None, note: str = "") -> dict:
    """One target of the issue: what it asks, what was measured, whether it is met, and why not."""
    return {"target": name, "asked": target, "measured": measured, "met": met, "note": note}


def log_slope(x, y) -> float:
    """Least-squares slope of log y against log x (NaN with fewer than two positive points)."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    ok = (x > 0) & (y > 0) & np.isfinite(x) & np.isfinite(y)
    if ok.sum() < 2:
        return math.nan
    return float(np.polyfit(np.log(x[ok]), np.log(y[ok]), 1)[0])


#: PETSc log events every solver benchmark reports, as (name in the result, event)
SOLVE_PHASES = (
    ("residual", "SNESFunctionEval"),
    ("jacobian", "SNESJacobianEval"),
    ("pc_setup", "PCSetUp"),
    ("ksp_solve", "KSPSolve"),
)


def count_krylov(solver, newton: list[int] | None = None) -> list[int]:
    """Wrap ``solver.solve`` so that each solve appends its Krylov iterations to the list returned.

    With ``newton`` given, each solve's return value (its Newton iterations) is appended there too.
    """
    krylov, inner = [], solver.solve

    def counted():
        try:
            its = inner()
            if newton is not None:
                newton.append(its)
            return its
        finally:
            krylov.append(solver.snes.getLinearSolveIterations())

    solver.solve = counted
    return krylov


def iteration_totals(newton: list[int], krylov: list[int]) -> dict:
    """The Newton total and the Krylov iterations per solve and in total, for a result record."""
    return {"newton_total": int(sum(newton)), "krylov_per_solve": krylov, "krylov_total": int(sum(krylov))}


def petsc_phases(extra: tuple[tuple[str, str], ...] = ()) -> dict:
    """PETSc's performance record of the :data:`SOLVE_PHASES` (and ``extra``) events on this rank."""
    from petsc4py import PETSc

    return {name: PETSc.Log.Event(event).getPerfInfo() for name, event in SOLVE_PHASES + extra}


def say(*args) -> None:
    """Progress line on stdout (flushed: run_all's log is read while it runs)."""
    print(*args, flush=True)
