"""Every benchmark in one command: work-precision charts, cost breakdown, MPI; docs/benchmarks.md.

    .venv/bin/python benchmarks/run_all.py            # full run: 13 min at load 3 on 2 cores, with stability
    .venv/bin/python benchmarks/run_all.py --quick    # CI smoke run (< 2 min here; .ci/run runs it)
    .venv/bin/python benchmarks/run_all.py --only fabric time   # some items; the document is rebuilt
    .venv/bin/python benchmarks/run_all.py --only mpi # item 7 alone (~20 min): on a quiet machine
    .venv/bin/python benchmarks/run_all.py --from-results   # docs/benchmarks.md from the summaries

Items (one module ``benchmarks/bench_<name>.py`` each, with ``run(quick) -> dict``):

1. ``fabric``: the fabric integrators' error against CPU time, against scipy;
2. ``space``: error against DOFs and solve time by element degree (Bagnold, annular Couette);
3. ``time``: error against Δt and run time, BDF1 against BDF2, for the channel;
4. ``thesis``: the thesis's explicit finite-difference scheme against granular_fem at matched
   accuracy of the wall-stress history;
5. ``delta``: the regularisation δ: error against δ, Newton iterations with and without continuation;
6. ``breakdown``: the cost of one transient channel step, piece by piece, against a linear Stokes solve;
7. ``mpi``: 1 against 2 ranks on ≥ 2x10⁵ DOFs (MPI jobs launched from here);
8. ``krylov``: Krylov iterations per Newton step of the iterative solver against the mesh (3-D box,
   2-D channel), and the projection to a cluster (the full ladder takes hours on a loaded machine).

The full run writes ``results/benchmarks/<name>.json`` (what the document quotes: the
section's Markdown, the targets, the run's date and load), ``results/raw/<name>.json``
(the same with the item's ``data``, on one line, not committed), the charts
``docs/figures/wp_*.png`` / ``bench_*.png``, and assembles ``docs/benchmarks.md`` from
every stored result and the prose of ``docs/templates/benchmarks.md.in`` (so ``--only``
reruns some items and keeps the others; ``--from-results`` rebuilds the document from the
committed summaries alone). ``--quick`` writes everything (``results/<name>_quick.json``,
``raw/``, the document ``benchmarks.md``, the charts and the stability report) into one
folder outside the repository, a new temporary folder or ``--out DIR`` (printed), so a CI
run leaves the committed results and documents untouched. When ``benchmarks/stability.py``
exists, its ``main(quick)`` runs last, so the one command also regenerates
``docs/stability.md``. The exit code is 1 when any item (or the stability run) failed.
"""

from __future__ import annotations

import argparse
import datetime
import importlib
import json
import os
import platform
import sys
import tempfile
import time
import traceback
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import bench_common  # noqa: E402  (sets one thread per process before numpy loads)
from bench_common import ROOT, g, load_average, save_json, say  # noqa: E402
from results_io import fill  # noqa: E402

#: item -> (module, title, result name: results/benchmarks/<name>.json and the chart's stem)
ITEMS = {
    "fabric": ("bench_fabric", "1. Fabric integrators", "wp_fabric"),
    "space": ("bench_space", "2. Space", "wp_space"),
    "time": ("bench_time", "3. Time", "wp_time"),
    "thesis": ("bench_thesis", "4. The thesis's FD scheme", "wp_thesis"),
    "delta": ("bench_delta", "5. Regularisation δ", "wp_delta"),
    "breakdown": ("bench_breakdown", "6. Cost of one step", "bench_breakdown"),
    "mpi": ("bench_mpi", "7. MPI", "bench_mpi"),
    "krylov": ("bench_krylov", "8. Krylov iterations against the mesh", "bench_krylov"),
}


def _machine() -> dict:
    import numpy as np

    info = {
        "python": sys.version.split()[0],
        "numpy": np.__version__,
        "platform": platform.platform(),
        "cpu_count": os.cpu_count(),
        "threads_per_process": os.environ.get("OMP_NUM_THREADS"),
    }
    try:
        from granular_fem import _compat as C

        info.update(C.versions())
    except Exception:  # noqa: BLE001  (the mesh-free items still run)
        pass
    return info


def run_item(key: str, quick: bool) -> dict:
    """Run one item, never raising: a failure becomes a section that says what failed."""
    module, title, name = ITEMS[key]
    say(f"== {title} ({module}, {'quick' if quick else 'full'})")
    load0, t0, c0 = load_average(), time.perf_counter(), time.process_time()
    try:
        res = importlib.import_module(module).run(quick=quick)
        status = "ok"
    except Exception as exc:  # noqa: BLE001  (reported in the document, and in the exit code)
        tb = traceback.format_exc()
        say(tb)
        res = {
            "name": name,
            "markdown": f"## {title}\n\n**Not run to the end**: `{type(exc).__name__}: {exc}`\n\n"
            f"```\n{tb[-3000:]}\n```\n",
            "data": {},
            "targets": [],
            "figures": [],
        }
        status = f"failed: {type(exc).__name__}: {exc}"
    res.update(
        name=name,
        item=key,
        title=title,
        status=status,
        quick=quick,
        date=datetime.datetime.now().isoformat(timespec="seconds"),
        elapsed_wall_s=time.perf_counter() - t0,
        elapsed_cpu_s=time.process_time() - c0,
        load_average_before_after=[load0, load_average()],
    )
    save_json(res["name"] + ("_quick" if quick else ""), res)
    say(f"   {title}: {status} in {res['elapsed_wall_s']:.0f} s")
    return res


def _stored(key: str, quick: bool) -> dict | None:
    """The stored result of an item from an earlier run (None if there is none)."""
    path = bench_common.RESULTS / f"{ITEMS[key][2]}{'_quick' if quick else ''}.json"
    if not path.exists():
        return None
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError:
        return None
    return data if data.get("item") == key else None


def document(results: dict, quick: bool, run_line: str) -> str:
    """The text of docs/benchmarks.md: docs/templates/benchmarks.md.in filled with the tables and sections."""
    machine = next((r.get("machine") for r in results.values() if r and r.get("machine")), None)
    head = []
    if machine:
        head += ["Machine: " + ", ".join(f"{k} {v}" for k, v in machine.items()), ""]
    if run_line:
        head += [run_line, ""]
    targets = []
    for res in results.values():
        if res is None:
            continue
        for t in res.get("targets", []):
            met = {True: "**met**", False: "**not met**", None: "(report)"}[t["met"]]
            targets.append(
                f"| {res['title']} | {t['target']} | {t['asked']} | {t['measured']} | {met} | {t['note']} |"
            )
    runs = []
    for key, res in results.items():
        if res is None:
            runs.append(f"| {ITEMS[key][1]} | - | not run yet | - | - |")
            continue
        la = res.get("load_average_before_after", [float("nan")] * 2)
        runs.append(
            f"| {res['title']} | {res['date']}{' (quick)' if res.get('quick') else ''} | {res['status']} | "
            f"{g(res['elapsed_wall_s'])} | {g(la[0])} → {g(la[1])} |"
        )
    sections = "\n\n".join(res["markdown"].rstrip() for res in results.values() if res is not None)
    return fill(
        "benchmarks.md.in",
        quick_flag=" --quick" if quick else "",
        machine_and_run="".join(line + "\n" for line in head),
        targets="\n".join(targets),
        runs="\n".join(runs),
        sections=sections,
    )


def write_document(results: dict, quick: bool, doc: Path, run_line: str) -> None:
    """Write :func:`document` to ``doc``, and its run line to ``benchmarks_md.json`` (for --from-results)."""
    doc.parent.mkdir(parents=True, exist_ok=True)
    doc.write_text(document(results, quick, run_line))
    save_json("benchmarks_md" + ("_quick" if quick else ""), {"quick": quick, "run_line": run_line})


def from_results() -> str:
    """docs/benchmarks.md from the committed summaries results/benchmarks/*.json (no run)."""
    stored = bench_common.RESULTS / "benchmarks_md.json"
    run_line = json.loads(stored.read_text())["run_line"] if stored.exists() else ""
    return document({key: _stored(key, False) for key in ITEMS}, False, run_line)


def run_stability(quick: bool, out: Path | None = None) -> tuple[str, bool]:
    """Run benchmarks/stability.py's main(quick) if that module exists (docs/stability.md).

    Returns:
        (the sentence for the document, whether it succeeded).
    """
    if not (Path(__file__).resolve().parent / "stability.py").exists():
        return "", True
    say("== stability (benchmarks/stability.py)")
    t0 = time.perf_counter()
    try:
        stability = importlib.import_module("stability")
        stability.main(quick=quick, out=out)
        report = "its quick report" if quick else "docs/stability.md"
        return f"; benchmarks/stability.py regenerated {report} in {time.perf_counter() - t0:.0f} s", True
    except Exception as exc:  # noqa: BLE001
        say(traceback.format_exc())
        spent = time.perf_counter() - t0
        return f"; benchmarks/stability.py failed after {spent:.0f} s: {type(exc).__name__}: {exc}", False


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="CI smoke run (< 3 minutes)")
    ap.add_argument("--only", nargs="+", choices=list(ITEMS), help="run these items only")
    ap.add_argument("--no-stability", action="store_true", help="do not run benchmarks/stability.py")
    ap.add_argument(
        "--from-results",
        action="store_true",
        help="rebuild docs/benchmarks.md from results/benchmarks/*.json without running anything",
    )
    ap.add_argument(
        "--out",
        type=Path,
        help="--quick only: the folder for its results, charts and documents (default: new temp)",
    )
    args = ap.parse_args(argv)
    quick = args.quick or os.environ.get("GRANULAR_FEM_QUICK") == "1"
    if args.out is not None and not quick:
        ap.error("--out is for --quick runs; a full run writes results/benchmarks, docs/ and docs/figures")
    if args.from_results:
        if quick or args.only:
            ap.error("--from-results rebuilds the committed document alone (no --quick, no --only)")
        (ROOT / "docs" / "benchmarks.md").write_text(from_results())
        say(f"written {ROOT / 'docs' / 'benchmarks.md'} from {bench_common.RESULTS}")
        return 0
    t0 = time.perf_counter()
    out = None
    if quick:
        out = args.out.resolve() if args.out else Path(tempfile.mkdtemp(prefix="granular_fem_benchmarks_"))
        out.mkdir(parents=True, exist_ok=True)
        bench_common.FIGURES = out / "figures"
        bench_common.RESULTS = out / "results"
        bench_common.RAW = out / "raw"
        doc = out / "benchmarks.md"
    else:
        doc = ROOT / "docs" / "benchmarks.md"
    machine = _machine()
    keys = args.only or list(ITEMS)
    results = {}
    failed = []
    for key in ITEMS:
        if key in keys:
            res = run_item(key, quick)
            res["machine"] = machine
            save_json(res["name"] + ("_quick" if quick else ""), res)
            if res["status"] != "ok":
                failed.append(key)
            results[key] = res
        else:
            results[key] = _stored(key, quick)
    suffix = "_quick" if quick else ""
    if args.only:
        last = bench_common.RESULTS / f"run_all{suffix}.json"
        prev = json.loads(last.read_text()) if last.exists() else None
        run_line = (
            f"The last complete run ({prev['date']}) took {prev['total_wall_s'] / 60:.1f} min (wall clock)"
            f"{prev['stability']}; rerun alone since: {', '.join(ITEMS[k][1] for k in args.only)} "
            f"({time.perf_counter() - t0:.0f} s)."
            if prev
            else f"No complete run is recorded (results/benchmarks/run_all{suffix}.json); rerun alone now: "
            f"{', '.join(ITEMS[k][1] for k in args.only)} ({time.perf_counter() - t0:.0f} s); each item's "
            "date and load are in the table below."
        )
        write_document(results, quick, doc, run_line)
    else:
        write_document(results, quick, doc, "")
        stability, ok = ("", True) if args.no_stability else run_stability(quick, out)
        if not ok:
            failed.append("stability")
        total = time.perf_counter() - t0
        info = {
            "date": datetime.datetime.now().isoformat(timespec="seconds"),
            "total_wall_s": total,
            "stability": stability,
            "items_wall_s": {k: results[k]["elapsed_wall_s"] for k in ITEMS},
        }
        save_json(f"run_all{suffix}", info)
        write_document(results, quick, doc, f"This run took {total / 60:.1f} min (wall clock){stability}.")
    say(f"written {doc}" + (f" (results, figures and stability report in {out})" if quick else ""))
    say(f"total {time.perf_counter() - t0:.0f} s; failed items: {failed or 'none'}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
