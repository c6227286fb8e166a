"""Run the Yade simple-shear cases (shear_cell.py) that the DEM reference data need.

Each case is one steady state: a shape Q, an interparticle friction mu_p, a target
inertial number I. The cases of one (Q, mu_p) series form a ladder: the highest I
starts from a dilute random packing made from the series' seed, and each lower I
continues from the final state of the one above it (the fabric is already close to
steady, so the transient is short). A case's results live in RUN_DIR/<key>/ and are
a cache: a finished case (done.json, with the same case.json) is not run again, an
unfinished one resumes from its checkpoint.

    python3 benchmarks/dem/run_cases.py --list
    python3 benchmarks/dem/run_cases.py --smoke                 # tiny case, < 1 min
    python3 benchmarks/dem/run_cases.py --mu 0 --I 0.1 --jobs 2
    python3 benchmarks/dem/run_cases.py --cpu-budget 1800       # stop starting cases past this

Every Yade process runs under ``nice -n 19`` on one thread. RUN_DIR defaults to
$DEM_RUN_DIR or /work/dem-scratch/runs (outside the repository).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

HERE = Path(__file__).resolve().parent
SCRIPT = HERE / "shear_cell.py"
RUN_DIR = Path(os.environ.get("DEM_RUN_DIR", "/work/dem-scratch/runs"))

SHAPES = (1.0, 1.5, 2.0, 3.0, 4.0, 5.0)
FRICTIONS = (0.0, 0.5)
LADDER = (0.1, 0.03, 0.01, 0.003)
# Two generations of cases; every case of both stays in the cache and in production_cases().
# Generation 1 (the first runs): the I* = 0.1 rung from the isotropic packing, strain (2, 2), then
#   each lower I continued from the one above with STRAIN_CONTINUED. The fabric of elongated grains
#   relaxes over about 3-8 strain units, so most of these windows still drift (A11 by 0.02-0.07 per
#   strain): they are superseded by generation 2 and run only with --superseded.
# Generation 2: the I* = 0.1 state stays at I* = 0.1 for STAY (continuations, keys _ext, _ext2) to
#   strain 11, then a fresh ladder (keys _g2) starts from there with STRAIN_LADDER2 per rung.
STAY = ((0.0, 3.0), (1.0, 3.0))
LADDER2 = (0.03, 0.01, 0.003, 0.001)
STRAIN_LADDER2 = {0.03: (1.0, 2.0), 0.01: (1.0, 2.0), 0.003: (1.0, 2.0), 0.001: (1.0, 2.0)}
# Physical and numerical parameters shared by every production case (units d = rho = P = 1).
BASE = {
    "n_clumps": 300,
    "seed": 2024,
    "E_star": 5.0e4,  # Hertz pair modulus E* / P: overlap 1e-3 d at a force P d^2
    "poisson": 0.3,  # sets the Mindlin tangential stiffness
    "e_n": 0.5,  # normal restitution (and the tangential damping ratio of Mindlin's es)
    "spacing_max": 1.0 / 3.0,  # largest centre spacing of the clump's spheres, in d
    "phi_initial": 0.2,
    "control_every": 5,  # steps between updates of velGrad[1,1]
    "control_tau": 20.0,  # compression: relaxation time of the stress error above P, in time steps
    "control_gain": 0.5,  # shear: velGrad[1,1] = gain * gdot * (stress error / P)
    "flip_at": 0.55,  # flip the cell (O.cell.flipCell) when |hSize[0,1]/hSize[1,1]| exceeds this
    "compress_rate": 0.1,
    "max_dilation_rate": 0.5,  # |velGrad[1,1]| <= this * gdot
    "sample_strain": 0.02,
    "checkpoint_strain": 1.0,
    "max_cpu_s": 1800.0,
}
# strain sheared per case: (transient discarded, averaged); the first rung starts isotropic
STRAIN_FIRST = (2.0, 2.0)
STRAIN_CONTINUED = {0.03: (0.5, 1.0), 0.01: (0.5, 1.0), 0.003: (0.5, 1.0)}

SMOKE = dict(
    BASE,
    Q=2.0,
    mu_p=0.0,
    I=0.1,
    n_clumps=150,
    seed=7,
    strain_transient=0.3,
    strain_average=0.3,
    max_cpu_s=60.0,
    sample_strain=0.02,
    checkpoint_strain=0.3,
)


def key(case: dict) -> str:
    k = f"Q{case['Q']:g}_mu{case['mu_p']:g}_I{case['I']:g}_N{case['n_clumps']}_s{case['seed']}"
    if case.get("extension"):
        k += "_ext" + (f"{case['stay']}" if case.get("stay", 1) > 1 else "")
    if case.get("reverse"):
        k += "_rev"
    return k + ("_g2" if case.get("ladder") == 2 else "")


# the smoke case sheared back (CI: the reversal path of shear_cell.py)
SMOKE_REVERSE = dict(SMOKE, strain_transient=0.0, strain_average=0.3, parent=key(SMOKE), reverse=True)


def series_cases(Q: float, mu_p: float, **base) -> list[dict]:
    """One (Q, mu_p) series: the first rung, its generation-1 ladder, its stays, its _g2 ladder.

    base overrides BASE (the size and seed checks use other n_clumps and seed).
    """
    first = dict(BASE, **base, Q=Q, mu_p=mu_p, I=LADDER[0], parent=None)
    first["strain_transient"], first["strain_average"] = STRAIN_FIRST
    cases = [first]
    parent = key(first)
    for I in LADDER[1:]:  # generation 1 (the dicts of the cached runs: keep their fields)
        tr, av = STRAIN_CONTINUED[I]
        c = dict(first, I=I, strain_transient=tr, strain_average=av, parent=parent)
        cases.append(c)
        parent = key(c)
    parent = key(first)
    for k, (tr, av) in enumerate(STAY, start=1):
        c = dict(first, strain_transient=tr, strain_average=av, parent=parent, extension=True)
        if k > 1:
            c["stay"] = k
        cases.append(c)
        parent = key(c)
    for I in LADDER2:
        tr, av = STRAIN_LADDER2[I]
        c = dict(first, I=I, strain_transient=tr, strain_average=av, parent=parent, ladder=2)
        cases.append(c)
        parent = key(c)
    return cases


def superseded(case: dict) -> bool:
    """A generation-1 rung below the first (see LADDER's comment)."""
    return (
        bool(case.get("parent"))
        and not case.get("extension")
        and case.get("ladder") != 2
        and not case.get("reverse")
    )


def production_cases() -> list[dict]:
    return [c for mu_p in FRICTIONS for Q in SHAPES for c in series_cases(Q, mu_p)]


# The finite-size and seed checks: the first rung and its stays (strain 11 at I* = 0.1) for one
# short and one long grain, frictionless, with 1000 grains and with another seed of 300 grains.
CHECK_SHAPES = (2.0, 5.0)
CHECK_VARIANTS = ({"n_clumps": 1000}, {"seed": 2025})


# Shear reversal: the state at the end of the I* = 0.1 stay (strain 11) sheared the other way
# (v = -|gdot| x2 e1) for REVERSAL_STRAIN, every sample kept: how fast the fabric and mu turn.
REVERSAL_SHAPES = (2.0, 3.0, 5.0)
REVERSAL_STRAIN = 4.0


def reversal_cases() -> list[dict]:
    out = []
    for mu_p in FRICTIONS:
        for Q in REVERSAL_SHAPES:
            series = series_cases(Q, mu_p)
            stay = [c for c in series if c["I"] == LADDER[0] and c.get("extension")][-1]
            rev = dict(
                stay, strain_transient=0.0, strain_average=REVERSAL_STRAIN, parent=key(stay), reverse=True
            )
            rev.pop("extension", None)
            rev.pop("stay", None)
            out.extend([*[c for c in series if c["I"] == LADDER[0]], rev])
    return out


def check_cases() -> list[dict]:
    out = []
    for Q in CHECK_SHAPES:
        for var in CHECK_VARIANTS:
            out.extend(c for c in series_cases(Q, 0.0, **var) if c["I"] == LADDER[0])
    return out


def chain(case: dict, cases: list[dict]) -> list[dict]:
    """The case and its ancestors (each rung needs its parent's final state), top first."""
    by_key = {key(c): c for c in cases}
    out = [case]
    while out[0].get("parent"):
        out.insert(0, by_key[out[0]["parent"]])
    return out


def group_series(cases: list[dict], everything: list[dict]) -> dict[tuple, list[dict]]:
    """The selected cases with their ancestors (a rung needs its parent), one ordered list per series.

    A series is one (mu_p, Q, N, seed): its cases run one after the other, series side by side.
    """
    series: dict[tuple, list] = {}
    for c in cases:
        s = series.setdefault((c["mu_p"], c["Q"], c["n_clumps"], c["seed"]), [])
        s.extend(a for a in chain(c, everything) if a not in s)
    return series


def wall_per_cpu(run_dir: Path) -> float:
    """Wall time per CPU second of the most recently finished case (>= 1; the machine's load)."""
    done = sorted(run_dir.glob("*/done.json"), key=lambda p: p.stat().st_mtime)
    if not done:
        return 1.0
    d = json.loads(done[-1].read_text())
    return max(1.0, d.get("wall_s", 0.0) / max(d.get("cpu_s", 1.0), 1e-9))


def estimated_cpu(case: dict, run_dir: Path) -> float:
    """CPU seconds a case should take: its parent's CPU per strain, scaled by I_parent / I."""
    if not case.get("parent"):
        return 0.0
    d = run_dir / case["parent"]
    try:
        done = json.loads((d / "done.json").read_text())
        pc = json.loads((d / "case.json").read_text())
    except FileNotFoundError:
        return 0.0
    per_strain = done["cpu_s"] / (pc["strain_transient"] + pc["strain_average"])
    return per_strain * pc["I"] / case["I"] * (case["strain_transient"] + case["strain_average"])


def case_dir(case: dict, run_dir: Path) -> Path:
    return run_dir / key(case)


def materialise(case: dict, run_dir: Path) -> dict:
    """The case as shear_cell.py reads it: absolute directories."""
    c = dict(case)
    c["out_dir"] = str(case_dir(case, run_dir))
    c["parent"] = str(run_dir / case["parent"]) if case.get("parent") else None
    return c


RUN_CONTROL = ("max_cpu_s",)  # may change between attempts without invalidating the cache


def same_case(a: dict, b: dict) -> bool:
    return {k: v for k, v in a.items() if k not in RUN_CONTROL} == {
        k: v for k, v in b.items() if k not in RUN_CONTROL
    }


def is_done(case: dict, run_dir: Path) -> bool:
    d = case_dir(case, run_dir)
    if not (d / "done.json").exists():
        return False
    return same_case(json.loads((d / "case.json").read_text()), materialise(case, run_dir))


def yade_executable() -> str | None:
    return shutil.which("yade")


LOCK = "running.pid"


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _lock(d: Path) -> int | None:
    """Claim a case directory for this process: None, or the pid of the live process that holds it.

    A lock left by a process that no longer exists (a killed run) is taken over.
    """
    path = d / LOCK
    for _ in range(2):
        try:
            fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
        except FileExistsError:
            try:
                pid = int(path.read_text().strip() or 0)
            except (FileNotFoundError, ValueError):
                pid = 0
            if pid and _alive(pid):
                return pid
            path.unlink(missing_ok=True)
            continue
        os.write(fd, str(os.getpid()).encode())
        os.close(fd)
        return None
    raise RuntimeError(f"could not claim {d}: remove {path} if no run_cases.py is using it")


def run_case(case: dict, run_dir: Path, log=print) -> dict:
    """Run (or resume) one case to completion or to its CPU limit; returns its status.

    The case directory is locked (running.pid) for the run, so that two run_cases.py
    processes never run the same case: the second returns "running elsewhere".
    """
    d = case_dir(case, run_dir)
    d.mkdir(parents=True, exist_ok=True)
    holder = _lock(d)
    if holder is not None:
        return {"key": key(case), "status": f"running elsewhere (pid {holder})", "cpu_s": 0.0}
    try:
        return _run_locked(case, run_dir, d, log)
    finally:
        (d / LOCK).unlink(missing_ok=True)


def _run_locked(case: dict, run_dir: Path, d: Path, log) -> dict:
    c = materialise(case, run_dir)
    old = d / "case.json"
    if old.exists() and not same_case(json.loads(old.read_text()), c):
        # a changed case invalidates its cache: start afresh
        for f in d.iterdir():
            if f.name != LOCK:
                f.unlink()
    old.write_text(json.dumps(c, indent=1, sort_keys=True))
    if (d / "done.json").exists():
        return {"key": key(case), "status": "cached", "cpu_s": 0.0}
    if c["parent"] and not (Path(c["parent"]) / "done.json").exists():
        return {"key": key(case), "status": "parent missing", "cpu_s": 0.0}
    exe = yade_executable()
    if exe is None:
        raise FileNotFoundError("yade is not installed (Debian package 'yade')")
    env = dict(os.environ, OMP_NUM_THREADS="1")
    t0 = time.time()
    with open(d / "yade.log", "a") as fh:
        proc = subprocess.Popen(
            ["nice", "-n", "19", exe, "-n", "-j1", "-x", str(SCRIPT), str(old)],
            stdout=fh,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            cwd=d,
            env=env,
        )
        _, status, usage = os.wait4(proc.pid, 0)
    rc = os.waitstatus_to_exitcode(status)
    cpu = usage.ru_utime + usage.ru_stime
    res = {
        "key": key(case),
        "status": {0: "done", 3: "cpu limit (resumable)"}.get(rc, f"failed rc={rc}"),
        "cpu_s": cpu,
        "wall_s": time.time() - t0,
    }
    log(f"[run_cases] {res['key']}: {res['status']}, cpu {cpu:.0f} s, wall {res['wall_s']:.0f} s")
    return res


def run_series(cases: list[dict], run_dir: Path, budget: dict, log=print) -> list[dict]:
    """Run the rungs of one ladder in order, stopping at a failure or when the budget is spent.

    budget: "used" and "limit" CPU seconds; "deadline" (epoch seconds): no case starts whose
    estimated CPU time (estimated_cpu) times the wall time per CPU second of the last
    finished case (wall_per_cpu, the machine's load) would end past it.
    """
    out = []
    for c in cases:
        if is_done(c, run_dir):
            out.append({"key": key(c), "status": "cached", "cpu_s": 0.0})
            continue
        if budget["used"] >= budget["limit"]:
            out.append({"key": key(c), "status": "skipped (cpu budget)", "cpu_s": 0.0})
            continue
        est = estimated_cpu(c, run_dir) * wall_per_cpu(run_dir)
        if time.time() + est > budget.get("deadline", float("inf")):
            log(f"[run_cases] {key(c)}: skipped, estimated {est:.0f} s would end past the deadline")
            out.append({"key": key(c), "status": "skipped (deadline)", "cpu_s": 0.0})
            continue
        r = run_case(c, run_dir, log)
        budget["used"] += r["cpu_s"]
        out.append(r)
        if r["status"] != "done":
            break
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--run-dir", type=Path, default=RUN_DIR)
    ap.add_argument("--smoke", action="store_true", help="run the tiny CI case only")
    ap.add_argument("--list", action="store_true")
    ap.add_argument("--Q", type=float, nargs="*")
    ap.add_argument("--mu", type=float, nargs="*")
    ap.add_argument("--I", type=float, nargs="*")
    ap.add_argument("--jobs", type=int, default=1, help="series run side by side")
    ap.add_argument(
        "--superseded", action="store_true", help="the generation-1 rungs below I* = 0.1 (LADDER's comment)"
    )
    ap.add_argument(
        "--checks", action="store_true", help="the finite-size and seed checks (check_cases) instead"
    )
    ap.add_argument("--reversals", action="store_true", help="the shear reversals (reversal_cases) instead")
    ap.add_argument(
        "--deadline",
        help="UTC time HH:MM; no case starts whose estimated run time would end past it",
    )
    ap.add_argument(
        "--cpu-budget", type=float, default=float("inf"), help="CPU seconds; no case starts past it"
    )
    args = ap.parse_args(argv)
    if args.smoke:
        r = run_case(SMOKE, args.run_dir)
        return 0 if r["status"] in ("done", "cached") else 1
    everything = reversal_cases() if args.reversals else check_cases() if args.checks else production_cases()
    cases = [
        c
        for c in everything
        if (not args.Q or c["Q"] in args.Q)
        and (not args.mu or c["mu_p"] in args.mu)
        and (not args.I or c["I"] in args.I)
        and superseded(c) == args.superseded
    ]
    if args.list:
        for c in cases:
            print(key(c), "done" if is_done(c, args.run_dir) else "")
        return 0
    series = group_series(cases, everything)
    budget = {"used": 0.0, "limit": args.cpu_budget}
    if args.deadline:
        hh, mm = (int(x) for x in args.deadline.split(":"))
        now = time.gmtime()
        budget["deadline"] = time.mktime(now[:3] + (hh, mm, 0) + now[6:]) - time.timezone
    # the most expensive ladders first so that two jobs finish together
    order = sorted(series.values(), key=lambda cs: -cs[0]["Q"])
    with ThreadPoolExecutor(max_workers=args.jobs) as ex:
        results = [r for rs in ex.map(lambda cs: run_series(cs, args.run_dir, budget), order) for r in rs]
    total = sum(r["cpu_s"] for r in results)
    print(
        f"[run_cases] {len(results)} cases, cpu {total:.0f} s, children cpu "
        f"{resource.getrusage(resource.RUSAGE_CHILDREN).ru_utime:.0f} s"
    )
    ok = ("done", "cached", "skipped (cpu budget)", "skipped (deadline)")
    return 0 if all(r["status"] in ok for r in results) else 1


if __name__ == "__main__":
    sys.exit(main())
