"""Run the 2-D Yade simple-shear cases (shear_cell_2d.py): the data of the channel's 2-D calibration.

A case is one steady state (shape Q, friction mu_p, target inertial number I*) of a
monolayer of N rods in a periodic cell, the grains kept in the plane (docs/dem.md, "2-D
data"). The cases of one (Q, mu_p) form a ladder: I* = 0.1 starts from a dilute random
packing made from the seed; each lower I* continues from the final state above it. The
run machinery (cache keyed by case, resume from checkpoints, nice -n 19, one thread, the
--deadline estimate) is run_cases.py's; only the cases and the script differ.

    python3 benchmarks/dem/run_cases_2d.py --list
    python3 benchmarks/dem/run_cases_2d.py --smoke                 # tiny case, a few seconds
    python3 benchmarks/dem/run_cases_2d.py --I 0.01 --deadline 01:10

RUN_DIR defaults to $DEM_RUN_DIR_2D or /work/dem-scratch/runs2d (outside the repository).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
import run_cases  # noqa: E402

SCRIPT_2D = HERE / "shear_cell_2d.py"
RUN_DIR = Path(os.environ.get("DEM_RUN_DIR_2D", "/work/dem-scratch/runs2d"))

SHAPES = (1.0, 1.5, 3.0)  # r_g = 0, 0.2, 0.5
FRICTIONS = (0.0, 0.5, 0.4)  # 0.4 (Trulsson 2018's friction): run for Q = 1 and 3 only
LADDER = (0.1, 0.03, 0.01, 0.003)
STRAIN_FIRST = (3.0, 3.0)  # (discarded, averaged) from the isotropic start
STRAIN_RUNG = (1.0, 2.0)  # each lower rung, from the final state above
BASE = dict(
    run_cases.BASE,
    n_clumps=400,
    polydispersity=0.2,  # each grain scaled by a factor uniform in [0.8, 1.2]
    phi_initial=0.3,  # area fraction of the initial random packing
    max_cpu_s=1800.0,
)
SMOKE = dict(
    BASE,
    Q=3.0,
    mu_p=0.0,
    I=0.1,
    n_clumps=60,
    seed=7,
    strain_transient=0.1,
    strain_average=0.1,
    max_cpu_s=60.0,
    checkpoint_strain=0.1,
    parent=None,
)


def series_cases(Q: float, mu_p: float) -> list[dict]:
    """The ladder of one (Q, mu_p): I* = 0.1 from the packing, then each lower I* from the one above."""
    first = dict(BASE, Q=Q, mu_p=mu_p, I=LADDER[0], parent=None)
    first["strain_transient"], first["strain_average"] = STRAIN_FIRST
    cases = [first]
    for I in LADDER[1:]:
        tr, av = STRAIN_RUNG
        cases.append(
            dict(first, I=I, strain_transient=tr, strain_average=av, parent=run_cases.key(cases[-1]))
        )
    return cases


def production_cases() -> list[dict]:
    return [c for mu_p in FRICTIONS for Q in SHAPES for c in series_cases(Q, mu_p)]


def use_2d_script() -> None:
    """Point run_cases' runner at the 2-D script (run_cases.run_case reads the module's SCRIPT)."""
    run_cases.SCRIPT = SCRIPT_2D


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    options = (
        ("--run-dir", dict(type=Path, default=RUN_DIR)),
        ("--smoke", dict(action="store_true", help="run the tiny CI case only")),
        ("--list", dict(action="store_true", help="list the selected cases, and which are done")),
        ("--Q", dict(type=float, nargs="*", help="aspect ratios (default: all)")),
        ("--mu", dict(type=float, nargs="*", help="interparticle frictions (default: all)")),
        ("--I", dict(type=float, nargs="*", help="the rungs wanted (their parents run first)")),
        (
            "--deadline",
            dict(help="UTC time HH:MM; no case starts whose estimated run time would end past it"),
        ),
    )
    for flag, kw in options:
        ap.add_argument(flag, **kw)
    args = ap.parse_args(argv)
    use_2d_script()
    if args.smoke:
        r = run_cases.run_case(SMOKE, args.run_dir)
        return 0 if r["status"] in ("done", "cached") else 1
    everything = production_cases()
    cases = [
        c
        for c in everything
        if (not args.Q or c["Q"] in args.Q)
        and (not args.mu or c["mu_p"] in args.mu)
        and (not args.I or c["I"] in args.I)
    ]
    if args.list:
        for c in cases:
            print(run_cases.key(c), "done" if run_cases.is_done(c, args.run_dir) else "")
        return 0
    budget: dict = {"used": 0.0, "limit": float("inf")}
    if args.deadline:
        hh, mm = (int(x) for x in args.deadline.split(":"))
        now = time.gmtime()
        deadline = time.mktime(now[:3] + (hh, mm, 0) + now[6:]) - time.timezone
        # a time of day earlier than now is tomorrow's (run_cases.main has no such roll-over)
        budget["deadline"] = deadline + 86400.0 if deadline < time.time() else deadline
    # one job at a time (the machine is shared): the cheap ladders first, frictionless first
    series = run_cases.group_series(cases, everything)
    results = []
    for cs in sorted(series.values(), key=lambda cs: (cs[0]["mu_p"], cs[0]["Q"])):
        results += run_cases.run_series(cs, args.run_dir, budget)
    print(f"[run_cases_2d] {len(results)} cases, cpu {sum(r['cpu_s'] for r in results):.0f} s")
    ok = ("done", "cached", "skipped (deadline)")
    return 0 if all(r["status"] in ok for r in results) else 1


if __name__ == "__main__":
    sys.exit(main())
