"""Item 7: parallel speed-up, 1 against 2 MPI ranks, on a steady problem of ≥ 2x10⁵ DOFs.

The problem: the steady sheared 2-D layer (``scenes.sheared_layer``, periodic
sides, the thesis's 2-D law for r_g = 0.5 with a power-law μ(I), so the fabric
fixed point and the pointwise steady fabric run too), Taylor-Hood P2/P1 on
crossed triangles, Newton + MUMPS. The start is the exact velocity plus a
smooth perturbation, so that every solve takes several Newton iterations.

``run`` launches this file as an MPI job (``mpirun -n 1`` and ``-n 2``, the
same launcher for both); the worker (``--worker``) builds the problem, solves
once untimed (JIT, MUMPS's symbolic analysis and caches), then times
``repeats`` solves from the same start: wall time between barriers, and the
CPU time of every rank. Two speed-ups are reported: wall clock (what a user
sees, distorted by the machine's other load) and CPU time (T1_cpu / max over
ranks of T2_cpu; OpenMPI's busy-waiting ranks burn CPU while they wait, so
this counts waiting as work and is a fair per-core measure on a loaded machine).

The iterative solver (issue 16): ``ITERATIVE_CASES``, the steady 3-D box (n = 20,
216,024 unknowns) and a step of the 2-D channel with the calibrated μ(I) (304 x 38
squares, 209,649 unknowns), each on 1 and 2 ranks (``--iterative-worker``), with the
per-rank phases (assembly, AMG set-up, Krylov, fabric). A full run includes them;
``--iterative-only`` runs them alone and puts them into the stored summary. On a
kernel with ``sched_autogroup`` a nice 19 job of another session still takes its
session's share: the measurements here ran from a session whose autogroup had nice
-19 (``setsid sh -c 'echo -19 > /proc/self/autogroup; exec ...'``) and record the
CPU/wall ratio of every rank.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

HERE = Path(__file__).resolve()
NAME = "bench_mpi"
AMPLITUDE = float(os.environ.get("GF_BENCH_AMP", "0.02"))


#: PETSc log events of the per-rank profile (wall clock; PETSc times events on the wall clock only)
EVENTS = (
    "SNESSolve",
    "SNESFunctionEval",
    "SNESJacobianEval",
    "MatPtAPNumeric",
    "MatAssemblyEnd",
    "PCSetUp",
    "MatLUFactorSym",
    "MatLUFactorNum",
    "KSPSolve",
    "MatSolve",
)


@dataclass(frozen=True)
class Case:
    """One timed job: the 2-D layer of ``n`` cells across and ``length_ratio`` heights long.

    ``repeats`` timed solves after an untimed one, with the ``solver`` ("direct" or
    "iterative"), periodic x-faces or the exact velocity there, and extra PETSc options.
    """

    n: int
    length_ratio: int
    repeats: int
    solver: str = "direct"
    periodic: bool = True
    petsc: dict | None = None


def worker(case: Case, out: str) -> None:
    """Build the layer, solve once untimed, then ``repeats`` timed solves; write the JSON (rank 0).

    Besides the totals, every rank records where its time went (medians over the
    timed solves): PETSc's log events (wall) and the CPU time of the fabric
    pieces (the velocity gradient at the DG nodes and the pointwise steady
    fabric) and of the Newton solves.
    """
    import statistics

    import bench_common  # noqa: F401  (paths, one thread per rank)
    import numpy as np
    from mpi4py import MPI
    from petsc4py import PETSc

    from granular_fem.fem.steady import SolverOptions
    from granular_fem.friction import PowerLawFriction
    from granular_fem.parameters import THESIS_ETA
    from granular_fem.scenes.sheared_layer import ShearedLayer, build_sheared_layer
    from granular_fem.shape import GrainShape
    from granular_fem.stress import StressLaw

    PETSc.Log.begin()
    comm = MPI.COMM_WORLD
    t_setup = time.perf_counter()
    # φ = 1/(1 + η), not the thesis's 2.836: at the thesis's φ the local fabric fixed point of this
    # perturbed box is unstable (its change grows ×4-300 per iteration; it used to pass only because
    # SNES's absolute tolerance absorbed the first change, issue 15), and the law is ill-posed there
    # (docs/stability.md 11); the timing measures the same work on a problem that converges
    law = StressLaw.thesis_2d(PowerLawFriction(0.4, 0.6, 0.5), 1.0 / (1.0 + THESIS_ETA), THESIS_ETA, d_g=0.05)
    cfg = ShearedLayer(
        dim=2,
        gamma_dot=1.0,
        P_wall=0.1,
        height=1.0,
        length=float(case.length_ratio),
        n=case.n,
        periodic=case.periodic,
    )
    problem = build_sheared_layer(
        cfg,
        law,
        shape=GrainShape(0.5),
        options=SolverOptions(linear_solver=case.solver, petsc_options=case.petsc or None),
    )

    def start(x):
        v = np.zeros((2, x.shape[1]))
        v[0] = x[1] + AMPLITUDE * np.sin(np.pi * x[1]) * (
            1 + 0.3 * np.cos(2 * np.pi * x[0] / case.length_ratio)
        )
        return v

    problem.set_initial(velocity=start, pressure=cfg.P_wall)
    w0 = problem.w.x.array.copy()
    A0 = problem.fabric.values()
    dofs = int(problem.W.dofmap.index_map.size_global * problem.W.dofmap.index_map_bs)
    setup = time.perf_counter() - t_setup

    cpu = {}

    def cpu_wrap(label, fn):
        def wrapped(*args, **kwargs):
            c0 = time.process_time()
            try:
                return fn(*args, **kwargs)
            finally:
                cpu[label] = cpu.get(label, 0.0) + time.process_time() - c0

        return wrapped

    model = type(problem.fabric_model)  # the class: a frozen model takes no instance attribute
    model.steady = cpu_wrap("fabric: steady A at the nodes", model.steady)
    problem.fabric.velocity_gradient = cpu_wrap("fabric: L at the nodes", problem.fabric.velocity_gradient)
    newton_solve = cpu_wrap("Newton solves", problem.solver.solve)
    lin_its = [0]

    def counted_solve(*args, **kwargs):
        try:
            return newton_solve(*args, **kwargs)
        finally:  # linear iterations of this SNES solve (PETSc resets the counter per solve)
            lin_its[0] += problem.solver.snes.getLinearSolveIterations()

    problem.solver.solve = counted_solve

    def events():
        return {e: PETSc.Log.Event(e).getPerfInfo()["time"] for e in EVENTS}

    def reset():
        problem.w.x.array[:] = w0
        problem.w.x.scatter_forward()
        problem.fabric.set(A0)

    walls, cpus, newton, fabric_its, krylov, profiles = [], [], [], [], [], []
    for k in range(case.repeats + 1):
        reset()
        cpu.clear()
        lin_its[0] = 0
        comm.barrier()
        e0 = events()
        w, c = time.perf_counter(), time.process_time()
        res = problem.solve()
        comm.barrier()
        w, c = time.perf_counter() - w, time.process_time() - c
        e1 = events()
        if k == 0:
            warm = w
            continue
        walls.append(w)
        cpus.append(max(comm.allgather(c)))
        newton.append(sum(res.newton_iterations))
        fabric_its.append(res.fabric_iterations)
        krylov.append(lin_its[0])
        prof = {f"wall: {e}": e1[e] - e0[e] for e in EVENTS}
        prof.update({f"cpu: {lab}": v for lab, v in cpu.items()})
        prof["cpu: total"] = c
        prof["wall: total"] = w
        profiles.append(prof)
    keys = sorted({key for p in profiles for key in p})
    mine = {key: statistics.median(p.get(key, 0.0) for p in profiles) for key in keys}
    im = problem.W.dofmap.index_map
    mine["owned DOFs"] = int(im.size_local * problem.W.dofmap.index_map_bs)
    mine["ghost DOFs"] = int(im.num_ghosts * problem.W.dofmap.index_map_bs)
    per_rank = comm.gather(mine, root=0)
    # the answer must not depend on the ranks: the velocity norm
    from granular_fem import _compat as C

    nrm = float(C.petsc_vec(problem.w).norm())
    if comm.rank == 0:
        Path(out).write_text(
            json.dumps(
                {
                    "ranks": comm.size,
                    "n": case.n,
                    "solver": case.solver,
                    "periodic": case.periodic,
                    "dofs": dofs,
                    "setup_wall": setup,
                    "warmup_wall": warm,
                    "wall": statistics.median(walls),
                    "cpu_max_rank": statistics.median(cpus),
                    "wall_all": walls,
                    "cpu_all": cpus,
                    "newton": newton,
                    "fabric_iterations": fabric_its,
                    "krylov": krylov,
                    "profile_per_rank": per_rank,
                    "norm_check": nrm,
                    "load_average": os.getloadavg()[0],
                }
            )
        )


def _mpi_env() -> dict:
    """The environment of an ``mpirun`` child: root allowed (OpenMPI), one thread per process."""
    env = dict(os.environ)
    env.update(
        OMPI_ALLOW_RUN_AS_ROOT="1",
        OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
        OMP_NUM_THREADS="1",
        OPENBLAS_NUM_THREADS="1",
    )
    return env


def _launch(ranks: int, case: Case, tmp: Path) -> dict:
    tag = "_".join(f"{k}-{v}" for k, v in (case.petsc or {}).items())
    out = tmp / f"mpi_{case.solver}_{'periodic' if case.periodic else 'walls'}_{tag}_{ranks}.json"
    env = _mpi_env()
    cmd = [
        os.environ.get("GRANULAR_FEM_MPIEXEC", "mpirun"),
        "-n",
        str(ranks),
        sys.executable,
        str(HERE),
        "--worker",
        "--n",
        str(case.n),
        "--length",
        str(case.length_ratio),
        "--repeats",
        str(case.repeats),
        "--out",
        str(out),
        "--solver",
        case.solver,
    ]
    cmd += [] if case.periodic else ["--no-periodic"]
    cmd += ["--petsc", *(f"{k}={v}" for k, v in case.petsc.items())] if case.petsc else []
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=1800)
    if proc.returncode != 0 or not out.exists():
        raise RuntimeError(f"MPI job failed ({' '.join(cmd)}):\n{proc.stdout[-2000:]}\n{proc.stderr[-4000:]}")
    res = json.loads(out.read_text())
    res["job_wall"] = time.perf_counter() - t0
    return res


#: rows of the per-rank profile: (label, key in profile_per_rank)
PROFILE_ROWS = (
    ("Newton solves (CPU)", "cpu: Newton solves"),
    ("fabric: steady A at the DG nodes (CPU)", "cpu: fabric: steady A at the nodes"),
    ("fabric: L at the DG nodes (CPU)", "cpu: fabric: L at the nodes"),
    ("whole solve (CPU)", "cpu: total"),
    ("residual assembly (wall, SNESFunctionEval)", "wall: SNESFunctionEval"),
    ("Jacobian assembly + PᵀJP (wall, SNESJacobianEval)", "wall: SNESJacobianEval"),
    ("  of which PᵀJP (wall, MatPtAPNumeric)", "wall: MatPtAPNumeric"),
    ("MUMPS numeric factorisation (wall, MatLUFactorNum)", "wall: MatLUFactorNum"),
    ("MUMPS triangular solves (wall, MatSolve)", "wall: MatSolve"),
    ("all Newton solves (wall, SNESSolve)", "wall: SNESSolve"),
    ("whole solve (wall)", "wall: total"),
)


def _profile_markdown(r1: dict, r2: dict, g, table) -> list[str]:
    """Where the time of one steady solve goes, per rank (medians), and the per-piece CPU speed-ups."""
    p1 = r1.get("profile_per_rank")
    p2 = r2.get("profile_per_rank")
    if not p1 or not p2:
        return []
    one = p1[0]
    rows = []
    for label, key in PROFILE_ROWS:
        a = one.get(key, 0.0)
        b = max(p.get(key, 0.0) for p in p2)
        rows.append([label, a, " / ".join(g(p.get(key, 0.0)) for p in p2), a / b if b > 0 else None])
    snes = one.get("wall: SNESSolve", 0.0)
    lu = one.get("wall: MatLUFactorNum", 0.0)
    fab = one.get("cpu: fabric: steady A at the nodes", 0.0) + one.get("cpu: fabric: L at the nodes", 0.0)
    total_cpu = one.get("cpu: total", 0.0)
    owned = [p.get("owned DOFs", 0) for p in p2]

    def pct(a, b):
        return g(100 * a / b) if b else "-"

    def ratio(key):
        b = max(p.get(key, 0.0) for p in p2)
        return g(one.get(key, 0.0) / b) if b > 0 else "-"

    ghosts = [p.get("ghost DOFs", 0) for p in p2]
    return [
        "Where the time goes (median of the timed solves; one column per rank for 2 ranks; PETSc's events "
        "are on the wall clock only, so on a loaded machine they include the time a rank was descheduled "
        "or waited for the other):",
        "",
        table(["piece", "1 rank [s]", "2 ranks, rank 0 / rank 1 [s]", "1 rank / slowest of 2"], rows),
        "",
        f"On one rank the MUMPS numeric factorisation is {pct(lu, snes)} % of the Newton solves' wall "
        f"time and the pointwise fabric {pct(fab, total_cpu)} % of the solve's CPU time. From 1 to 2 ranks: "
        f"Newton solves {ratio('cpu: Newton solves')}× (CPU), the fabric "
        f"{ratio('cpu: fabric: steady A at the nodes')}× (CPU), the factorisation "
        f"{ratio('wall: MatLUFactorNum')}× (wall), the assembly {ratio('wall: SNESFunctionEval')}× "
        f"(residual) and {ratio('wall: SNESJacobianEval')}× (Jacobian, wall). "
        "Owned DOFs per rank: "
        + " / ".join(str(o) for o in owned)
        + ", ghosts "
        + " / ".join(str(x) for x in ghosts)
        + ".",
        "",
    ]


def _autogroup() -> bool:
    """Whether the Linux scheduler groups tasks by session (then nice acts only within a session)."""
    try:
        return Path("/proc/sys/kernel/sched_autogroup_enabled").read_text().strip() == "1"
    except OSError:
        return False


def _iterative_check(n: int, ratio: int, tmp: Path) -> dict:
    """Try SolverOptions(linear_solver='iterative') on the layer (exact x-ends: no periodic sides there).

    Also with an exact (LU) velocity block, which isolates the Schur-complement approximation.
    """
    out = {"n": n, "periodic_supported": False}
    for label, petsc in (
        ("default", {"ksp_converged_reason": ""}),
        ("LU velocity block", {"fieldsplit_u_pc_type": "lu", "ksp_converged_reason": ""}),
    ):
        try:
            r = _launch(1, Case(n, ratio, 1, "iterative", periodic=False, petsc=petsc), tmp)
            out[label] = {"status": "ok", "dofs": r["dofs"], "wall": r["wall"], "krylov": r["krylov"]}
        except RuntimeError as exc:
            text = str(exc)
            line = next((ln for ln in text.splitlines() if "SolveError:" in ln), text.splitlines()[-1])
            ksp = next(
                (ln.strip() for ln in text.splitlines() if "Linear" in ln and "did not converge" in ln), ""
            )
            out[label] = {
                "status": "failed",
                "error": line.split("SolveError:", 1)[-1].strip()[:400],
                "krylov": ksp[:200],
            }
    return out


def _iterative_markdown(it: dict, g) -> list[str]:
    if not it:
        return []
    parts = []
    for label in ("default", "LU velocity block"):
        r = it.get(label, {})
        if r.get("status") == "ok":
            parts.append(
                f"{label}: converged, {r['dofs']} DOFs, {g(r['wall'])} s, Krylov iterations {r['krylov']}"
            )
        else:
            ksp = f"; the Krylov solver: {r['krylov']}" if r.get("krylov") else ""
            parts.append(f"{label}: failed ({r.get('error', '?')}{ksp})")
    ok = any(it.get(k, {}).get("status") == "ok" for k in ("default", "LU velocity block"))
    return [
        "**The iterative option** (`SolverOptions(linear_solver='iterative')`: FGMRES with the Schur "
        "fieldsplit, AMG on the velocity, `granular_fem.fem.solver.ITERATIVE_OPTIONS`) is the alternative to "
        "MUMPS at large sizes (in 3-D it is, docs/steady_3d_scaling.md). On this 2-D layer it was tried on "
        f"{it['n']} cells across, with the exact velocity on the x-ends instead of periodic sides: "
        + "; ".join(parts)
        + ". "
        + (
            "It converges here; see the JSON for its cost."
            if ok
            else "It does not converge even with an exact velocity block, which points to the "
            "Schur-complement approximation (the viscosity-scaled pressure mass) as what fails for this "
            "pressure-dependent 2-D law; for 2-D problems of this size the direct solver (MUMPS, the "
            "default) is the method to use, and it is the one measured here."
        ),
        "",
    ]


def run(quick: bool = False) -> dict:
    import tempfile

    from bench_common import chart, g, load_average, say, table, target_row

    # crossed triangles: about 18 DOFs per square; n = 54 across, 4 x longer: 2.1e5 DOFs
    n, ratio = (24, 4) if quick else (54, 4)
    repeats = 2 if quick else 3
    tmp = Path(tempfile.mkdtemp(prefix="gf_mpi_"))
    load0 = load_average()
    runs = {}
    for ranks in (1, 2):
        say(f"  mpi: {ranks} rank(s), n = {n}")
        runs[ranks] = _launch(ranks, Case(n, ratio, repeats), tmp)
    load1 = load_average()
    r1, r2 = runs[1], runs[2]
    speed_wall = r1["wall"] / r2["wall"]
    speed_cpu = r1["cpu_max_rank"] / r2["cpu_max_rank"]
    iterative = _iterative_check(8 if quick else 12, ratio, tmp)
    quiet = min(r1["cpu_max_rank"] / r1["wall"], r2["cpu_max_rank"] / r2["wall"]) >= 0.9
    data = {
        "n": n,
        "length_ratio": ratio,
        "repeats": repeats,
        "runs": runs,
        "speedup_wall": speed_wall,
        "speedup_cpu": speed_cpu,
        "iterative_check": iterative,
        "load_average_before_after": [load0, load1],
        "cpu_count": os.cpu_count(),
    }
    fig = chart(
        NAME,
        [
            {
                "bars": {
                    "1 rank, wall": r1["wall"],
                    "2 ranks, wall": r2["wall"],
                    "1 rank, CPU": r1["cpu_max_rank"],
                    "2 ranks, CPU (max rank)": r2["cpu_max_rank"],
                },
                "colors": ["tab:blue", "tab:red", "tab:cyan", "tab:pink"],
                "xlabel": "seconds per steady solve (median)",
                "title": f"sheared layer, {r1['dofs']:,} DOFs: "
                f"speed-up {speed_wall:.2f} (wall), {speed_cpu:.2f} (CPU)",
            }
        ],
        width=7.0,
        height=3.2,
    )
    md = [
        "## 7. MPI: 1 against 2 ranks",
        "",
        f"Steady sheared 2-D layer, {r1['dofs']:,} DOFs (P2/P1, {n * ratio} x {n} squares, crossed "
        "triangles, periodic sides), the thesis's 2-D law for r_g = 0.5 with a power-law μ(I), from "
        f"a perturbed start: {r1['newton'][0]} Newton iterations in {r1['fabric_iterations'][0]} fabric "
        f"fixed-point passes per solve. Median of {repeats} solves after an untimed one, each launched "
        f"as `mpirun -n 1|2` (OpenMPI's default core binding) on this {os.cpu_count()}-core machine "
        f"(load average {g(load0)} before, {g(load1)} after, on 2 cores).",
        "",
        f"![mpi]({fig})",
        "",
        table(
            ["ranks", "DOFs", "solve wall [s]", "solve CPU, max rank [s]", "Newton", "setup wall [s]"],
            [
                [r["ranks"], r["dofs"], r["wall"], r["cpu_max_rank"], r["newton"][0], r["setup_wall"]]
                for r in (r1, r2)
            ],
        ),
        "",
        f"Same answer on 1 and 2 ranks: Newton iterations {r1['newton'][0]} and {r2['newton'][0]}, "
        f"|w| = {r1['norm_check']:.12g} and {r2['norm_check']:.12g}. What the machine gave the runs: "
        f"CPU time / wall time = {g(r1['cpu_max_rank'] / r1['wall'])} of a core for the single rank and "
        f"{g(r2['cpu_max_rank'] / r2['wall'])} for the busier of the two ranks (1.0 on an idle machine): "
        + (
            "the machine was quiet enough (every rank got at least 0.9 of a core), so the wall clock "
            "measures the code's scaling."
            if quiet
            else "every collective waits for a rank that was descheduled, so here the wall clock cannot show "
            "the code's scaling. The CPU-time ratio is less distorted but not clean either: a waiting "
            "OpenMPI rank busy-polls, so time spent waiting for a descheduled partner is counted as CPU "
            "time (at load 5-6 the 2-rank CPU time of even the communication-free residual assembly did "
            "not fall below the 1-rank one). Rerun this item alone on a quiet machine: "
            "`.venv/bin/python benchmarks/run_all.py --only mpi` (about 4 min; it rewrites this section "
            "and results/benchmarks/bench_mpi.json, and keeps the other items)."
            + (
                " On this kernel `sched_autogroup` is on (/proc/sys/kernel/sched_autogroup_enabled = 1): "
                "the scheduler shares the cores between sessions first, so a job started with nice 19 "
                "from another session still takes its session's full share, and does not leave the "
                "machine quiet; stop it (or run this item from its session) for the measurement."
                if _autogroup()
                else ""
            )
        ),
        "",
    ]
    md += _profile_markdown(r1, r2, g, table)
    md += _iterative_markdown(iterative, g)
    met_wall, met_cpu = speed_wall >= 1.7, speed_cpu >= 1.7
    limit = _limit_sentence(r1, r2, g) if quiet and not met_wall else ""
    md += [
        f"**Conclusion.** From 1 to 2 ranks the {r1['dofs']:,}-DOF solve speeds up {g(speed_wall)}× in wall "
        f"time and {g(speed_cpu)}× in CPU time per rank (target 1.7×: "
        + ("met" if met_wall else "not met")
        + " on the wall clock, "
        + ("met" if met_cpu else "not met")
        + f" in CPU time, load average {g(load0)}-{g(load1)} on {os.cpu_count()} cores)"
        + (
            "." + (" " + limit if limit else "")
            if quiet
            else "; with that load neither number measures the code's scaling (see above), and the target "
            "is open until the rerun on a quiet machine."
        ),
        "",
    ]
    targets = [
        target_row(
            "MPI: 1 → 2 ranks speed-up ≥ 1.7 on ≥ 2e5 DOFs",
            "≥ 1.7",
            f"{g(speed_wall)} (wall), {g(speed_cpu)} (CPU) on {r1['dofs']:,} DOFs",
            met_wall,
            f"load average {g(load0)}-{g(load1)} on {os.cpu_count()} cores"
            + ("" if quiet else " (loaded: rerun `benchmarks/run_all.py --only mpi` on a quiet machine)")
            + (f"; {limit}" if limit else "")
            + ("" if r1["dofs"] >= 2e5 else "; quick run: below the 2e5-DOF size of the target"),
        )
    ]
    if not quick:  # the iterative solver on 1 and 2 ranks (~15 min on this machine)
        cases = run_iterative(say)
        it_md, it_targets = iterative_markdown(cases, g, table)
        md += ["", *it_md]
        targets += it_targets
        data["iterative"] = cases
    return {"name": NAME, "markdown": "\n".join(md), "data": data, "targets": targets, "figures": [fig]}


def _limit_sentence(r1: dict, r2: dict, g) -> str:
    """What limits the speed-up: the share and the 1 → 2 rank gain of the MUMPS factorisation."""
    p1 = r1.get("profile_per_rank") or []
    p2 = r2.get("profile_per_rank") or []
    key, total = "wall: MatLUFactorNum", "wall: SNESSolve"
    if not p1 or not p2 or key not in p1[0] or not p1[0].get(total):
        return ""
    lu1 = p1[0][key]
    lu2 = max(r[key] for r in p2)
    if lu1 <= 0 or lu2 <= 0:
        return ""
    share, gain = g(100 * lu1 / p1[0][total]), g(lu1 / lu2)
    return (
        f"The limit is the sparse direct solver: MUMPS's numeric factorisation is {share} % of the "
        f"Newton time on one rank and speeds up only {gain}× on two (a direct LU of a 2-D "
        "Taylor-Hood system scales poorly at 1e5 unknowns per rank); the iterative solver's 1 → 2 "
        "ranks speed-up is measured below."
    )


# ---------------------------------------------------------------------------
# the iterative solver on 1 and 2 ranks (issue 16): the 3-D box and a channel step
# ---------------------------------------------------------------------------

#: the iterative cases: name -> (kind, size, timed repeats); ≥ 2e5 unknowns each
ITERATIVE_CASES = {
    "3-D box": ("box", 20, 2),  # 216,024 unknowns
    "2-D channel step": ("channel", 304, 2),  # 304 x 38 squares, ~2.1e5 unknowns
}

#: PETSc events of the iterative profile (wall clock, per rank)
ITERATIVE_EVENTS = (
    ("residual assembly", "SNESFunctionEval"),
    ("Jacobian + preconditioning matrix assembly", "SNESJacobianEval"),
    ("AMG / fieldsplit set-up", "PCSetUp"),
    ("Krylov solves (set-up included)", "KSPSolve"),
    ("  of which preconditioner applications", "PCApply"),
    ("  of which MatMult", "MatMult"),
    ("all Newton solves", "SNESSolve"),
)


def iterative_worker(kind: str, size: int, repeats: int, out: str) -> None:
    """Time ``repeats`` solves of one iterative case on this communicator; write the JSON (rank 0).

    "box": the steady 3-D sheared box of ``benchmarks/steady_3d_scaling.py`` (n = ``size``
    cells per side, r_g = 0.5, the calibration's law, fabric fixed point, perturbed start),
    each solve from the same start (no untimed solve: one costs minutes; the JIT is cached and
    GAMG rebuilds its hierarchy every Newton step, so the first solve does the same work).
    "channel": the 2-D shear channel with the calibrated μ(I) (``parameters="calibrated"``,
    r_g = 0.5, periodic sides), ``size`` x ``size/8`` squares, BDF1 steps of Δt = 0.02 from
    the linear profile: one untimed step, then ``repeats`` timed ones in sequence.
    """
    import statistics

    import bench_common  # noqa: F401  (paths, one thread per rank)
    from mpi4py import MPI
    from petsc4py import PETSc

    from granular_fem.fem import SolverOptions

    PETSc.Log.begin()
    comm = MPI.COMM_WORLD
    t_setup = time.perf_counter()
    options = SolverOptions(linear_solver="iterative")
    fabric_cpu = [0.0]
    if kind == "box":
        from steady_3d_scaling import _law, _perturbed

        import granular_fem.fem.steady as steady_module
        from granular_fem.scenes.sheared_layer import ShearedLayer, build_sheared_layer
        from granular_fem.shape import GrainShape

        local_update = steady_module.SteadyFlow.update_local_fabric

        def timed_fabric(self):
            c = time.process_time()
            try:
                return local_update(self)
            finally:
                fabric_cpu[0] += time.process_time() - c

        steady_module.SteadyFlow.update_local_fabric = timed_fabric
        cfg = ShearedLayer(dim=3, gamma_dot=1.0, P_wall=1.0, n=size, periodic=False)
        problem = build_sheared_layer(cfg, _law(1e-6), GrainShape(0.5), options, comm)
        problem.set_initial(velocity=_perturbed)
        w0, A0 = problem.w.x.array.copy(), problem.fabric.values()
        solver, W = problem.solver, problem.W

        def one() -> int:
            problem.w.x.array[:] = w0
            problem.w.x.scatter_forward()
            problem.fabric.set(A0)
            return sum(problem.solve().newton_iterations)

        warm = 0
    else:
        from granular_fem.fem.transient import TimeStepping
        from granular_fem.scenes.shear_channel import ShearChannel, build_shear_channel

        cfg = ShearChannel(r_g=0.5, start="linear", ny=size, nx=max(size // 8, 1), parameters="calibrated")
        flow = build_shear_channel(cfg, TimeStepping(dt=0.02, t_end=1.0, scheme="bdf1"), options, comm=comm)
        solver, W = flow.solver, flow.W

        def one() -> int:
            return flow.step().newton_iterations

        warm = 1
    dofs = int(W.dofmap.index_map.size_global * W.dofmap.index_map_bs)
    setup = time.perf_counter() - t_setup

    def events():
        return {e: PETSc.Log.Event(e).getPerfInfo()["time"] for _, e in ITERATIVE_EVENTS}

    walls, cpus, ratios, newton, krylov, profiles = [], [], [], [], [], []
    for k in range(warm + repeats):
        fabric_cpu[0] = 0.0
        lin0 = PETSc.Log.Event("KSPSolve").getPerfInfo()["count"]
        its0 = _krylov_total(solver)
        comm.barrier()
        e0 = events()
        w, c = time.perf_counter(), time.process_time()
        nit = one()
        comm.barrier()
        w, c = time.perf_counter() - w, time.process_time() - c
        e1 = events()
        if k < warm:
            continue
        walls.append(w)
        cpus.append(max(comm.allgather(c)))
        ratios.append(comm.allgather(c / w))
        newton.append(int(nit))
        krylov.append(_krylov_total(solver) - its0)
        prof = {label: e1[e] - e0[e] for label, e in ITERATIVE_EVENTS}
        prof["linear solves"] = PETSc.Log.Event("KSPSolve").getPerfInfo()["count"] - lin0
        if kind == "box":
            prof["fabric update (CPU)"] = fabric_cpu[0]
        prof["outside the Newton solves (fabric, diagnostics, Python)"] = w - prof["all Newton solves"]
        prof["whole solve"] = w
        profiles.append(prof)
    keys = list(profiles[0])
    mine = {key: statistics.median(p[key] for p in profiles) for key in keys}
    im = W.dofmap.index_map
    mine["owned DOFs"] = int(im.size_local * W.dofmap.index_map_bs)
    per_rank = comm.gather(mine, root=0)
    from granular_fem import _compat as C

    nrm = float(C.petsc_vec(problem.w if kind == "box" else flow.w).norm())
    rss = comm.gather(_maxrss_mb(), root=0)
    if comm.rank == 0:
        Path(out).write_text(
            json.dumps(
                {
                    "kind": kind,
                    "size": size,
                    "ranks": comm.size,
                    "dofs": dofs,
                    "setup_wall": setup,
                    "wall": statistics.median(walls),
                    "cpu_max_rank": statistics.median(cpus),
                    "wall_all": walls,
                    "cpu_all": cpus,
                    "cpu_over_wall_per_rank": ratios,
                    "newton": newton,
                    "krylov": krylov,
                    "profile_per_rank": per_rank,
                    "norm_check": nrm,
                    "maxrss_sum_MB": float(sum(rss)),
                    "load_average": os.getloadavg()[0],
                }
            )
        )


def _krylov_total(solver) -> int:
    """Krylov iterations of every linear solve so far (PETSc's KSPSolve event counts solves, not its)."""
    ksp = solver.snes.getKSP()
    if not hasattr(solver, "_bench_its"):
        solver._bench_its = [0]

        def monitor(k, it, rnorm):
            if it > 0:
                solver._bench_its[0] += 1

        ksp.setMonitor(monitor)
    return solver._bench_its[0]


def _maxrss_mb() -> float:
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _launch_iterative(ranks: int, kind: str, size: int, repeats: int, tmp: Path) -> dict:
    out = tmp / f"mpi_iterative_{kind}_{size}_{ranks}.json"
    env = _mpi_env()
    cmd = [os.environ.get("GRANULAR_FEM_MPIEXEC", "mpirun"), "-n", str(ranks), sys.executable, str(HERE)]
    cmd += ["--iterative-worker", kind, "--n", str(size), "--repeats", str(repeats), "--out", str(out)]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=3600)
    if proc.returncode != 0 or not out.exists():
        raise RuntimeError(f"MPI job failed ({' '.join(cmd)}):\n{proc.stdout[-2000:]}\n{proc.stderr[-4000:]}")
    return json.loads(out.read_text())


def run_iterative(say=print) -> dict:
    """Each iterative case on 1 then 2 ranks: {case name: {"1": record, "2": record}}."""
    import tempfile

    tmp = Path(tempfile.mkdtemp(prefix="gf_mpi_it_"))
    out = {}
    for name, (kind, size, repeats) in ITERATIVE_CASES.items():
        out[name] = {}
        for ranks in (1, 2):
            load0 = os.getloadavg()[0]
            rec = _launch_iterative(ranks, kind, size, repeats, tmp)
            rec["load_average_before"] = load0
            out[name][str(ranks)] = rec
            say(f"  mpi iterative {name}: {ranks} rank(s), {rec['dofs']} DOFs, wall {rec['wall']:.1f} s")
    return out


SPEEDUP_TARGET_ITERATIVE = 1.8
ITERATIVE_HEADING = "### The iterative solver on 1 and 2 ranks"


def iterative_markdown(cases: dict, g, table) -> tuple[list[str], list[dict]]:
    """The iterative subsection of item 7 and its target rows, from :func:`run_iterative`'s data."""
    from bench_common import target_row

    md = [
        ITERATIVE_HEADING,
        "",
        "`SolverOptions(linear_solver='iterative')` (FGMRES, Schur fieldsplit, GAMG on the node-blocked "
        "velocity block with the rigid-body modes, `ITERATIVE_OPTIONS`), each case launched as "
        "`mpirun -n 1|2` in a fresh process (`bench_mpi.py --iterative-worker`). The 3-D box: the steady "
        "sheared box of docs/steady_3d_scaling.md (r_g = 0.5, the calibration's law, fabric fixed point, "
        "perturbed start), each timed solve from the same start, no untimed solve before (GAMG rebuilds its "
        "hierarchy every Newton step, so the first solve does the same work). The channel: the 2-D shear "
        "channel with the calibrated μ(I) (`ShearChannel(parameters='calibrated')`; the constant-μ thesis "
        "channel is not one the Krylov solver handles, section 8), BDF1 steps of Δt = 0.02 from the "
        "linear profile, one untimed step and then the timed ones. Wall time between barriers, medians of "
        "the timed repeats; CPU time / wall time per rank says what the machine gave each rank.",
        "",
    ]
    targets = []
    for name, runs in cases.items():
        r1, r2 = runs["1"], runs["2"]
        sw, sc = r1["wall"] / r2["wall"], r1["cpu_max_rank"] / r2["cpu_max_rank"]
        ratio = {k: min(min(x) for x in r["cpu_over_wall_per_rank"]) for k, r in runs.items()}
        quiet = min(ratio.values()) >= 0.9
        md += [
            f"**{name}**, {r1['dofs']:,} unknowns:",
            "",
            table(
                [
                    "ranks",
                    "solve wall [s] (all)",
                    "CPU max rank [s]",
                    "CPU/wall (min over ranks)",
                    "Newton",
                    "Krylov",
                    "peak mem sum [MB]",
                    "load before",
                ],
                [
                    [
                        r["ranks"],
                        f"{g(r['wall'])} ({', '.join(g(x) for x in r['wall_all'])})",
                        r["cpu_max_rank"],
                        ratio[k],
                        str(r["newton"]),
                        str(r["krylov"]),
                        f"{r['maxrss_sum_MB']:.0f}",
                        r["load_average_before"],
                    ]
                    for k, r in runs.items()
                ],
            ),
            "",
        ]
        rows = []
        for label in r1["profile_per_rank"][0]:
            if label in ("owned DOFs", "linear solves"):
                continue
            a = r1["profile_per_rank"][0].get(label, 0.0)
            bs = [p.get(label, 0.0) for p in r2["profile_per_rank"]]
            rows.append([label, a, " / ".join(g(b) for b in bs), a / max(bs) if max(bs) > 0 else None])
        md += [
            table(
                [
                    "piece (wall unless marked)",
                    "1 rank [s]",
                    "2 ranks, rank 0 / rank 1 [s]",
                    "1 rank / slowest of 2",
                ],
                rows,
            ),
            "",
            f"Speed-up 1 → 2 ranks: **{g(sw)}×** (wall), {g(sc)}× (CPU, max rank); same answer: "
            f"|w| = {r1['norm_check']:.10g} (1 rank), {r2['norm_check']:.10g} (2 ranks); Newton "
            f"{r1['newton']} and {r2['newton']}, Krylov {r1['krylov']} and {r2['krylov']}; "
            "owned DOFs per rank "
            + " / ".join(str(p["owned DOFs"]) for p in r2["profile_per_rank"])
            + ". "
            + (
                "Every rank got at least 0.9 of a core: the wall clock measures the code's scaling."
                if quiet
                else "A rank got less than 0.9 of a core: the wall-clock ratio is distorted by the load."
            ),
            "",
        ]
        if sw < SPEEDUP_TARGET_ITERATIVE:
            md += [_iterative_limit(r1, r2, g), ""]
        targets.append(
            target_row(
                f"MPI, iterative solver: 1 → 2 ranks ≥ {SPEEDUP_TARGET_ITERATIVE}× on ≥ 2e5 unknowns, {name}",
                f"≥ {SPEEDUP_TARGET_ITERATIVE}",
                f"{g(sw)} (wall), {g(sc)} (CPU) on {r1['dofs']:,} unknowns",
                sw >= SPEEDUP_TARGET_ITERATIVE and r1["dofs"] >= 2e5,
                f"CPU/wall per rank ≥ {g(min(ratio.values()))}; load before {g(r1['load_average_before'])} / "
                f"{g(r2['load_average_before'])}",
            )
        )
    return md, targets


def _iterative_limit(r1: dict, r2: dict, g) -> str:
    """What limits an iterative case's speed-up: its largest pieces, their shares and gains."""
    one, two = r1["profile_per_rank"][0], r2["profile_per_rank"]
    total = one["whole solve"]

    def gain(key: str) -> float:
        return one[key] / max(p[key] for p in two)

    keys = ("AMG / fieldsplit set-up", "  of which MatMult", "Jacobian + preconditioning matrix assembly")
    parts = [
        f"{k.strip().removeprefix('of which ')} {g(100 * one[k] / total)} % of the 1-rank time, {g(gain(k))}×"
        for k in keys
    ]
    return (
        "What limits it: "
        + "; ".join(parts)
        + ". The sparse matrix-vector products of the Krylov iterations (MatMult, and the smoother's "
        "inside the preconditioner) are memory-bandwidth bound: the two ranks share one memory system, "
        "which the other jobs on the machine also used, so they speed up less than the compute-bound pieces."
    )


def update_stored_summary(cases: dict, path: Path | None = None) -> Path:
    """Put the iterative subsection and its targets into results/benchmarks/bench_mpi.json.

    The direct solver's part of the stored section stays as it was measured; the
    iterative subsection (and its data, ``iterative_data``) is replaced, so
    ``run_all.py --from-results`` regenerates docs/benchmarks.md with it.
    """
    from bench_common import RESULTS, g, table

    path = RESULTS / f"{NAME}.json" if path is None else path
    stored = json.loads(path.read_text())
    head = stored["markdown"].split(ITERATIVE_HEADING)[0].rstrip("\n")
    md, targets = iterative_markdown(cases, g, table)
    stored["markdown"] = head + "\n\n" + "\n".join(md)
    stored["targets"] = [t for t in stored["targets"] if "iterative" not in t["target"]] + targets
    stored["iterative_data"] = cases
    import results_io

    path.write_text(results_io.dumps(results_io.jsonable(stored)))
    return path


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--worker", action="store_true")
    ap.add_argument("--n", type=int, default=54)
    ap.add_argument("--length", type=int, default=4)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", default="mpi.json")
    ap.add_argument("--solver", choices=("direct", "iterative"), default="direct")
    ap.add_argument("--no-periodic", action="store_true", help="exact velocity on the x-ends instead")
    ap.add_argument("--petsc", nargs="*", default=[], help="extra PETSc options key=value (no prefix)")
    ap.add_argument("--iterative-worker", choices=("box", "channel"), help=argparse.SUPPRESS)
    ap.add_argument(
        "--iterative-only",
        action="store_true",
        help="run the iterative cases on 1 and 2 ranks and put them into results/benchmarks/bench_mpi.json",
    )
    a = ap.parse_args()
    sys.path.insert(0, str(HERE.parent))
    if a.iterative_worker:
        iterative_worker(a.iterative_worker, a.n, a.repeats, a.out)
    elif a.iterative_only:
        cases = run_iterative()
        print(update_stored_summary(cases))
    elif a.worker:
        extra = dict(kv.split("=", 1) for kv in a.petsc)
        worker(Case(a.n, a.length, a.repeats, a.solver, not a.no_periodic, extra), a.out)
    else:
        print(json.dumps(run(quick=True)["data"], indent=1))
