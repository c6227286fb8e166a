"""Stability where the theory says ill-posed, and methods pushed past their limits (issue items 8-10).

8. Well-posedness maps (mesh-free, ``granular_fem.wellposed``): Barker et al.'s
   C(I) for the isotropic μ(I) laws, and maps over (I, r_g) of the anisotropic
   2-D law for both ν weights, Jop's μ(I) with and without the Barker–Gray
   regularisation (``stab_maps.py``).
9. The FE channel under mesh refinement where the theory says ill-posed: the
   "rate" weight (from rest and from the linear start), the "unit" weight from
   rest (wall stress and band width vs h), and the growth of the homogeneous
   "unit" state: FE vs nx, ny (``stab_mesh.py``), the linearised 1-D equations and
   the independent 1-D code ``granular_fem.channel1d`` (``stab_homogeneous.py``).
10. Methods failing: explicit Euler beyond its step limit, Newton without δ
    continuation, BDF1/BDF2 at large Δt, and the NaN guard of the writer
    (``stab_methods.py``).

Writes ``results/benchmarks/stability_{maps,homogeneous,mesh,methods,summary}.json``
(what the report quotes, committed), ``results/raw/stability_*.json`` (the full results
with their series, ignored by git), the charts ``docs/figures/stab_*.png`` and
``docs/stability.md``. ``--quick`` (under a minute) runs reduced versions and writes
``stability_*_quick.json``, its charts and its report into one folder outside the
repository (a new temporary folder, or ``--out DIR``), so that the committed results
and report are not touched. ``--from-results`` (alias ``--doc-only``) rebuilds
docs/stability.md from the committed summaries; ``--from-raw`` rebuilds the summaries
and the report from ``results/raw`` (after a change to the report's code, where the
full run was made).

Run: ``.venv/bin/python benchmarks/stability.py [--quick | --from-results | --from-raw]``;
``main(quick=...)`` is what ``benchmarks/run_all.py`` calls.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import sys
import tempfile
import time

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent))

import results_io  # noqa: E402
import stab_common as common  # noqa: E402
import stab_doc  # noqa: E402


def _round_trip(data: dict) -> dict:
    """The JSON form of the results (lists, no NaN), the same object the report is built from."""
    return json.loads(json.dumps(common._clean(data), allow_nan=False))


def compute(quick: bool, figures: pathlib.Path) -> dict:
    """Run items 8-10; return their results (JSON form) and timings."""
    import logging

    logging.getLogger().setLevel(logging.WARNING)  # the form compiler's INFO lines
    import stab_homogeneous
    import stab_maps
    import stab_mesh
    import stab_methods

    figures.mkdir(parents=True, exist_ok=True)
    out, timings = {}, {}
    with common.Timer("maps") as t:
        out["maps"] = stab_maps.run(quick, figures)
    timings["maps"] = t.record()
    with common.Timer("homogeneous") as t:
        out["homogeneous"] = stab_homogeneous.run(quick, figures)
    timings["homogeneous"] = t.record()
    with common.Timer("mesh") as t:
        mesh = stab_mesh.run(quick)
        lay = mesh["D"]["layered_mode_fe"]
        law, shape = stab_homogeneous.channel_law("unit")
        N = 256
        end = float(lay["mode_strain"][-1])
        c1 = stab_homogeneous._mode_run(law, shape, lay["mode"], N, 1.0, 0.1, end, stab_homogeneous.EPS)
        import math

        k = lay["mode"] * math.pi / stab_homogeneous.H_CH
        k_eff = 2 * N / stab_homogeneous.H_CH * math.sin(0.5 * k * stab_homogeneous.H_CH / N)
        lin = stab_homogeneous.linear_response(law, shape, k_eff, 1.0, 0.1, end)
        mesh["D"]["channel1d_mode"] = {
            "n_cells": N,
            "strain": c1["strain"],
            "amp_v": c1["amp_v"],
            "linear_amp_v": lin["amp_v"][: len(c1["strain"])],
        }
        stab_mesh.figures(mesh, figures)
        out["mesh"] = mesh
    timings["mesh"] = t.record()
    with common.Timer("methods") as t:
        out["methods"] = stab_methods.run(quick, figures)
    timings["methods"] = t.record()
    out = {k: _round_trip(v) for k, v in out.items()}
    out["timings"] = timings
    return out


NAMES = ("maps", "homogeneous", "mesh", "methods")


def _render(figures_rel: str):
    return lambda res, summary: stab_doc.report(res, summary, figures_rel=figures_rel)


def main(quick: bool = False, out: pathlib.Path | None = None) -> dict:
    """Run the stability benchmark; write the results, charts and the report.

    The full results (with every series) go on one line to ``results/raw/stability_*.json``
    (ignored by git); ``results/benchmarks/stability_*.json`` keep the values the report
    reads (found by ``results_io.quoted``, checked to give the same report), from which
    ``--from-results`` rebuilds docs/stability.md.

    Args:
        quick: reduced runs; everything goes to ``out`` (default: a new temporary
            folder): ``out/results/stability_*_quick.json``, ``out/raw``, ``out/figures``,
            ``out/figures/stability.md``.
        out: the folder of a quick run (ignored by a full run, which writes
            results/benchmarks, results/raw, docs/figures and docs/stability.md).

    Returns:
        The summary (headline numbers, verdicts, wall times).
    """
    t0 = time.perf_counter()
    load0 = os.getloadavg()[0]
    if quick:
        out = pathlib.Path(out) if out is not None else pathlib.Path(tempfile.mkdtemp(prefix="stab_quick_"))
        common.RESULTS = out / "results"
        common.RAW = out / "raw"
        figures = out / "figures"
    else:
        figures = common.FIGURES
    res = compute(quick, figures)
    summary = stab_doc.summarise(res)
    summary["wall_time_s"] = round(time.perf_counter() - t0, 1)
    summary["load_average_start_end"] = [load0, os.getloadavg()[0]]
    summary["timings"] = res["timings"]
    summary = _round_trip(summary)
    for name in NAMES:
        common.write_json(name, res[name], quick, raw=True)
    common.write_json("summary", summary, quick, raw=True)
    doc = figures / "stability.md" if quick else common.DOC
    _write(res, summary, quick, "figures" if not quick else str(figures), doc)
    summary["report"] = str(doc)
    return summary


def _write(res: dict, summary: dict, quick: bool, figures_rel: str, doc: pathlib.Path) -> None:
    """Write the summaries (the values the report reads) and the report."""
    render = _render(figures_rel)
    text, parts = results_io.quoted(render, {k: res[k] for k in NAMES}, summary)
    if render(*parts) != text:
        raise RuntimeError("the values recorded as read do not rebuild docs/stability.md (results_io.quoted)")
    for name in NAMES:
        common.write_json(name, parts[0][name], quick)
    common.write_json("summary", parts[1], quick)
    doc.write_text(text)


def from_raw() -> None:
    """Summaries and docs/stability.md again from results/raw (after a change to the report's code).

    The raw files exist where the full benchmark ran; the wall times are those of that run.
    """

    def load(name: str) -> dict:
        data = json.loads((common.RAW / f"stability_{name}.json").read_text())
        return {k: v for k, v in data.items() if k not in ("benchmark", "quick")}

    res = {name: load(name) for name in NAMES}
    run = load("summary")
    summary = stab_doc.summarise(res)
    summary.update({k: run[k] for k in ("wall_time_s", "load_average_start_end", "timings")})
    _write(res, _round_trip(summary), False, "figures", common.DOC)


def from_results() -> str:
    """docs/stability.md from the committed summaries results/benchmarks/stability_*.json."""
    res = {name: json.loads((common.RESULTS / f"stability_{name}.json").read_text()) for name in NAMES}
    summary = json.loads((common.RESULTS / "stability_summary.json").read_text())
    return _render("figures")(res, summary)


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--quick", action="store_true", help="reduced runs (< 1 minute); report to a temporary folder"
    )
    ap.add_argument(
        "--from-results",
        "--doc-only",
        action="store_true",
        help="rebuild docs/stability.md from results/benchmarks/stability_*.json (no computation)",
    )
    ap.add_argument(
        "--from-raw",
        action="store_true",
        help="rebuild the summaries and docs/stability.md from results/raw (no computation)",
    )
    ap.add_argument(
        "--out", type=pathlib.Path, help="--quick only: the folder for its results, charts, report"
    )
    args = ap.parse_args()
    if args.from_results:
        common.DOC.write_text(from_results())
        print(f"wrote {common.DOC}")
    elif args.from_raw:
        from_raw()
        print(f"wrote {common.DOC} and the summaries from {common.RAW}")
    else:
        s = main(quick=args.quick or os.environ.get("GRANULAR_FEM_QUICK") == "1", out=args.out)
        print(json.dumps(s.get("verdicts", {}), indent=1))
        print(f"wall time {s['wall_time_s']} s; report {s['report']}")
