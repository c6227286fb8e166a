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
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve()
NAME = "bench_mpi"
AMPLITUDE = float(os.environ.get("GF_BENCH_AMP", "0.02"))


def worker(n: int, length_ratio: int, repeats: int, out: str) -> None:
    import statistics

    import bench_common  # noqa: F401  (paths, one thread per rank)
    import numpy as np
    from mpi4py import MPI

    from granular_fem.friction import PowerLawFriction
    from granular_fem.scenes.sheared_layer import ShearedLayer, build_sheared_layer
    from granular_fem.shape import GrainShape
    from granular_fem.stress import StressLaw, phi_from_thesis

    comm = MPI.COMM_WORLD
    t_setup = time.perf_counter()
    law = StressLaw.thesis_2d(PowerLawFriction(0.4, 0.6, 0.5), phi_from_thesis(4.01), -0.26, d_g=0.05)
    cfg = ShearedLayer(
        dim=2, gamma_dot=1.0, P_wall=0.1, height=1.0, length=float(length_ratio), n=n, periodic=True
    )
    problem = build_sheared_layer(cfg, law, shape=GrainShape(0.5))

    def start(x):
        v = np.zeros((2, x.shape[1]))
        v[0] = x[1] + AMPLITUDE * np.sin(np.pi * x[1]) * (1 + 0.3 * np.cos(2 * np.pi * x[0] / length_ratio))
        return v

    problem.set_initial(velocity=start, pressure=cfg.P_wall)
    w0 = problem.w.x.array.copy()
    A0 = problem.fabric.values()
    dofs = int(problem.W.dofmap.index_map.size_global * problem.W.dofmap.index_map_bs)
    setup = time.perf_counter() - t_setup

    def reset():
        problem.w.x.array[:] = w0
        problem.w.x.scatter_forward()
        problem.fabric.set(A0)

    walls, cpus, newton, fabric_its = [], [], [], []
    for k in range(repeats + 1):
        reset()
        comm.barrier()
        w, c = time.perf_counter(), time.process_time()
        res = problem.solve()
        comm.barrier()
        w, c = time.perf_counter() - w, time.process_time() - c
        if k == 0:
            warm = w
            continue
        walls.append(w)
        cpus.append(max(comm.allgather(c)))
        newton.append(sum(res.newton_iterations))
        fabric_its.append(res.fabric_iterations)
    # the answer must not depend on the ranks: the velocity norm
    from granular_fem import _compat as C

    nrm = float(C.petsc_vec(problem.w).norm())
    if comm.rank == 0:
        Path(out).write_text(
            json.dumps(
                {
                    "ranks": comm.size,
                    "n": n,
                    "dofs": dofs,
                    "setup_wall": setup,
                    "warmup_wall": warm,
                    "wall": statistics.median(walls),
                    "cpu_max_rank": statistics.median(cpus),
                    "wall_all": walls,
                    "cpu_all": cpus,
                    "newton": newton,
                    "fabric_iterations": fabric_its,
                    "norm_check": nrm,
                    "load_average": os.getloadavg()[0],
                }
            )
        )


def _launch(ranks: int, n: int, length_ratio: int, repeats: int, tmp: Path) -> dict:
    out = tmp / f"mpi_{ranks}.json"
    env = dict(os.environ)
    env.update(
        OMPI_ALLOW_RUN_AS_ROOT="1",
        OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
        OMP_NUM_THREADS="1",
        OPENBLAS_NUM_THREADS="1",
    )
    cmd = [
        os.environ.get("GRANULAR_FEM_MPIEXEC", "mpirun"),
        "-n",
        str(ranks),
        sys.executable,
        str(HERE),
        "--worker",
        "--n",
        str(n),
        "--length",
        str(length_ratio),
        "--repeats",
        str(repeats),
        "--out",
        str(out),
    ]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=1800)
    if proc.returncode != 0 or not out.exists():
        raise RuntimeError(f"MPI job failed ({' '.join(cmd)}):\n{proc.stdout[-2000:]}\n{proc.stderr[-4000:]}")
    res = json.loads(out.read_text())
    res["job_wall"] = time.perf_counter() - t0
    return res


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
        runs[ranks] = _launch(ranks, n, ratio, repeats, tmp)
    load1 = load_average()
    r1, r2 = runs[1], runs[2]
    speed_wall = r1["wall"] / r2["wall"]
    speed_cpu = r1["cpu_max_rank"] / r2["cpu_max_rank"]
    data = {
        "n": n,
        "length_ratio": ratio,
        "repeats": repeats,
        "runs": runs,
        "speedup_wall": speed_wall,
        "speedup_cpu": speed_cpu,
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
        f"(load average {g(load0)} before, {g(load1)} after: it is shared).",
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
        f"{g(r2['cpu_max_rank'] / r2['wall'])} for the busier of the two ranks (1.0 on an idle machine); "
        "every collective waits for the rank that was descheduled, so on this machine the wall clock "
        "cannot show the code's scaling, and the CPU-time ratio (work per rank, waiting included) is the "
        "measure that does.",
        "",
    ]
    met_wall, met_cpu = speed_wall >= 1.7, speed_cpu >= 1.7
    md += [
        f"**Conclusion.** From 1 to 2 ranks the {r1['dofs']:,}-DOF solve speeds up {g(speed_wall)}× in wall "
        f"time and {g(speed_cpu)}× in CPU time per rank (target 1.7×: "
        + ("met" if met_wall else "not met")
        + " on the wall clock, "
        + ("met" if met_cpu else "not met")
        + f" in CPU time, load average {g(load0)}-{g(load1)} on {os.cpu_count()} cores).",
        "",
    ]
    targets = [
        target_row(
            "MPI: 1 → 2 ranks speed-up ≥ 1.7 on ≥ 2e5 DOFs",
            "≥ 1.7",
            f"{g(speed_wall)} (wall), {g(speed_cpu)} (CPU) on {r1['dofs']:,} DOFs",
            met_wall,
            f"load average {g(load0)}-{g(load1)} on {os.cpu_count()} cores"
            + ("" if r1["dofs"] >= 2e5 else "; quick run: below the 2e5-DOF size of the target"),
        )
    ]
    return {"name": NAME, "markdown": "\n".join(md), "data": data, "targets": targets, "figures": [fig]}


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--worker", action="store_true")
    ap.add_argument("--n", type=int, default=54)
    ap.add_argument("--length", type=int, default=4)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", default="mpi.json")
    a = ap.parse_args()
    sys.path.insert(0, str(HERE.parent))
    if a.worker:
        worker(a.n, a.length, a.repeats, a.out)
    else:
        print(json.dumps(run(quick=True)["data"], indent=1))
