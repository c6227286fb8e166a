"""The graded annulus marched to steady state: ω, the velocity profile and the fabric under refinement.

The well-posed rods of docs/validation.md ("The annulus on meshes graded towards
the inner wall": r_g = 0.5, φ = 1/(1 + η), Barker & Gray's μ(I), δ = 10⁻³,
τ_w = 0.45 P), on the mesh graded to the inner wall (h/8 there, h from 0.25 on).
Start: the steady momentum solve at the isotropic fabric; then the BDF1
transient twin of :func:`granular_fem.fem.pseudo_time.transient_twin`
(implicit coupling, fabric advected) with a fixed strain step Δσ = Δt max|L|,
to ``t_end``. Every step records ω of the inner wall, the torques and the
Gaussian-weighted profile samples of ``benchmarks/convergence.py``.

Steady-state test (:func:`granular_fem.scenes.verdict.steady_test`): ω,
v_θ(1.05) and A_rθ(1.05) vary by less than ``tol`` relatively over the last
``window`` seconds. The slowly creeping outer region (|D| ~ 10⁻², below the
yield ratio) is not in the test: its fabric aligns on a time scale 1/|D| of
10²–10³ s; its rate at the end is reported (``outer_fabric_rate``).

Run: ``PYTHONPATH=. .venv/bin/python benchmarks/annulus_steady.py --hs 0.2 0.1414 0.1 --t_end 60``.
"""

from __future__ import annotations

import argparse
import json
import math
import pathlib
import sys
import time

import numpy as np
from mpi4py import MPI

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
import convergence as bench  # noqa: E402

from granular_fem.annulus1d import polar_fabric  # noqa: E402
from granular_fem.fem import SolverOptions  # noqa: E402
from granular_fem.fem.meshes import annulus  # noqa: E402
from granular_fem.fem.pseudo_time import transient_twin  # noqa: E402
from granular_fem.scenes.annular_cell import AnnularCell, build_annular_cell  # noqa: E402
from granular_fem.scenes.verdict import steady_test  # noqa: E402

#: The graded ladder: size h·INNER_RATIO on the inner wall, h from GRADING on; the law's φ and τ_w/P.
INNER_RATIO, GRADING, PHI, TAU = 0.125, 0.25, 1 / 0.74, 0.45
#: The quantities of the steady-state test, and the outer region's fabric samples (not in the test).
TESTED = ("omega_inner", "v_theta(1.05)", "A_rt(1.05)")
OUTER = ("A_rt(1.2)", "A_rr(1.3)")


def march(
    h: float,
    t_end: float = 60.0,
    strain_step: float = 2.0,
    window: float = 10.0,
    tol: float = 1e-3,
    inner_ratio: float = INNER_RATIO,
    polar_start: bool = False,
    comm: MPI.Comm = MPI.COMM_WORLD,
) -> dict:
    """March the graded annulus to ``t_end``; return the final functionals, the history and the test."""
    cfg = AnnularCell(h=h, tau_ratio=TAU)
    material = bench.rods_material(phi=PHI, friction=bench.WELL_POSED_FRICTION)
    domain = annulus(comm, R_i=cfg.R_i, R_o=cfg.R_o, h=h, h_inner=inner_ratio * h, grading=GRADING)
    cpu = time.process_time()
    steady = build_annular_cell(
        cfg, material, options=SolverOptions(fabric_solver="pseudo_time"), domain=domain
    )
    if polar_start:  # the 1-D reference's steady fabric, uniform in the polar frame
        set_polar_fabric(steady, polar_fabric(material))
    steady.solver.solve()  # momentum at the initial fabric: the march's start
    twin = transient_twin(steady, advect=True)
    hist: dict[str, list[float]] = {"t": []}
    t = 0.0
    while t < t_end - 1e-9:
        rate = _rate(twin)
        info = twin.step(strain_step / rate)
        t += info.dt
        row = bench.annulus_functionals(twin, cfg)
        hist["t"].append(t)
        for key in (*TESTED, *OUTER, "torque_inner", "torque_outer", "v_theta(1.2)"):
            hist.setdefault(key, []).append(row[key])
    n_cells = comm.allreduce(domain.mesh.topology.index_map(2).size_local, op=MPI.SUM)
    out = {"h": h, "h_inner": inner_ratio * h, "cells": n_cells, "t": t, "steps": len(hist["t"])}
    out |= row
    out["steady_state"] = steady_test(hist["t"], {k: hist[k] for k in TESTED}, window=window, tol=tol)
    dt_last = hist["t"][-1] - hist["t"][-2]
    out["omega_rate"] = (hist["omega_inner"][-1] - hist["omega_inner"][-2]) / dt_last  # 1/s²
    out["outer_fabric_rate"] = {k: (hist[k][-1] - hist[k][-2]) / dt_last for k in OUTER}  # 1/s
    out["verdict"] = bench.state_verdict(twin, material.law)
    out["cpu_s"] = comm.allreduce(time.process_time() - cpu, op=MPI.SUM)
    out["history"] = hist
    twin.solver.destroy()
    return out


def set_polar_fabric(flow, A_polar) -> None:
    """Set the fabric at every DG node to R(θ) A_polar R(θ)ᵀ, θ the node's polar angle about the origin.

    In the steady axisymmetric flow of the cell the fabric is one constant tensor in the polar
    frame (:mod:`granular_fem.annulus1d`): this starts a march at the exact steady fabric.
    """
    x = flow.fabric.space.tabulate_dof_coordinates()[: flow.fabric.num_nodes]
    theta = np.arctan2(x[:, 1], x[:, 0])
    c, s = np.cos(theta), np.sin(theta)
    R = np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)
    flow.set_initial(fabric=np.einsum("nij,jk,nlk->nil", R, np.asarray(A_polar), R))


def _rate(flow) -> float:
    """γ̇_c = max nodal |L| (1/s), at least δ: the strain step's scale."""
    from granular_fem.fem.pseudo_time import _rate_scale

    return max(_rate_scale(flow), float(flow.law.delta))


def cauchy(rows: list[dict], key: str, ratio: float = math.sqrt(2)) -> dict:
    """Differences of ``key`` between successive rungs, their observed orders, and Richardson (last three)."""
    q = [r[key] for r in rows]
    diffs = [abs(b - a) for a, b in zip(q[:-1], q[1:], strict=True)]
    orders = [
        math.log(d0 / d1) / math.log(ratio) for d0, d1 in zip(diffs[:-1], diffs[1:], strict=True) if d1 > 0
    ]
    out: dict = {"values": q, "differences": diffs, "orders": orders}
    if len(rows) >= 3:
        out["richardson"] = bench.richardson(rows, key, ratio)
    return out


def main() -> None:
    """Run the ladder and print (and with ``--out`` write) its rows and Cauchy sequences."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--hs", type=float, nargs="+", default=[0.2, 0.1414, 0.1])
    parser.add_argument("--t_end", type=float, default=60.0)
    parser.add_argument("--strain_step", type=float, default=2.0)
    parser.add_argument("--window", type=float, default=10.0)
    parser.add_argument("--tol", type=float, default=1e-3)
    parser.add_argument("--polar_start", action="store_true", help="start from the 1-D steady fabric")
    parser.add_argument("--out", type=pathlib.Path, default=None)
    args = parser.parse_args()
    rows = []
    for h in args.hs:
        row = march(h, args.t_end, args.strain_step, args.window, args.tol, polar_start=args.polar_start)
        rows.append(row)
        if MPI.COMM_WORLD.rank == 0:
            brief = {k: v for k, v in row.items() if k != "history"}
            print(json.dumps(brief, default=float), flush=True)
            if args.out is not None:
                args.out.write_text(json.dumps(rows, indent=1, default=float))
    if MPI.COMM_WORLD.rank == 0 and len(rows) >= 2:
        keys = (*TESTED, "v_theta(1.1)", "A_rt(1.1)", "A_rr(1.05)", "torque_inner", "torque_outer")
        print(json.dumps({k: cauchy(rows, k) for k in keys}, indent=1, default=float))


if __name__ == "__main__":
    main()
