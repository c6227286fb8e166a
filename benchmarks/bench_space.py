"""Item 2: spatial work-precision: error against DOFs and against solve time, by element degree.

Two steady verification cases with known solutions (:mod:`granular_fem.verification`,
the references the tests use):

* Bagnold flow down an incline (``verification.bagnold``): isotropic
  Jop μ(I), analytic profile ``u ∝ h^{3/2} - (h - y)^{3/2}``; its surface
  singularity limits every degree to about O(h²) in L2.
* Annular Couette (``verification.annular_couette``): power-law μ(I) between a
  turning inner wall and a confining outer wall, semi-analytic solution
  (``AnnularCouette``), smooth (H^{4-ε}); unstructured gmsh meshes with
  second-order (curved) geometry.

Each solved with Taylor-Hood P2/P1 and P3/P2 (``SolverOptions(degree=2|3)``),
Newton + MUMPS. Cost: the median over repeats of the wall and CPU time of the
nonlinear solve from the same initial guess (the mesh, the forms and their
JIT compilation are set up once, outside the timing).
"""

from __future__ import annotations

import math

import numpy as np
from bench_common import chart, g, log_slope, median_time, say, table, target_row

NAME = "wp_space"


def global_dofs(space) -> int:
    """Global number of DOFs of a (mixed) function space."""
    im = space.dofmap.index_map
    return int(im.size_global * space.dofmap.index_map_bs)


def bagnold_problem(ny: int, degree: int = 2, delta: float = 1e-4, initial_velocity: bool = True, comm=None):
    """The Bagnold case at any degree: (problem, initial state, error fn).

    The problem is :func:`granular_fem.verification.bagnold.bagnold_flow` (the one
    the test solves at degree 2); the relative L2 velocity error is computed
    against the analytic profile at quadrature degree 2k + 6.
    """
    import ufl
    from dolfinx import fem
    from mpi4py import MPI

    from granular_fem import _compat as C
    from granular_fem.verification import bagnold as vb

    comm = comm or MPI.COMM_WORLD
    problem = vb.bagnold_flow(ny, degree, delta=delta, initial_velocity=initial_velocity, comm=comm)
    dom = problem.domain
    H = vb.H
    pg = vb.G * math.cos(vb.THETA)
    w0 = problem.w.x.array.copy()
    x = ufl.SpatialCoordinate(dom.mesh)
    ue = 2.0 / 3.0 * vb.I_THETA / vb.D_G * math.sqrt(pg) * (H**1.5 - (H - x[1]) ** 1.5)
    dxq = ufl.dx(domain=dom.mesh, metadata={"quadrature_degree": 2 * degree + 6})
    v, _ = ufl.split(problem.w)
    err_form = C.form(((v[0] - ue) ** 2 + v[1] ** 2) * dxq)
    nrm_form = C.form(ue**2 * dxq)

    def error() -> float:
        e = comm.allreduce(fem.assemble_scalar(err_form), op=MPI.SUM)
        n = comm.allreduce(fem.assemble_scalar(nrm_form), op=MPI.SUM)
        return math.sqrt(e / n)

    return problem, w0, error


def _reset(problem, w0):
    problem.w.x.array[:] = w0
    problem.w.x.scatter_forward()


def annulus_problem(reference, h: float, degree: int = 2, comm=None):
    """The annular Couette case at any degree: (problem, w0, error).

    The problem is :func:`granular_fem.verification.annular_couette.annulus_flow`
    (curved, second-order geometry).
    """
    import ufl
    from mpi4py import MPI

    from granular_fem import _compat as C
    from granular_fem.verification.annular_couette import annulus_flow

    comm = comm or MPI.COMM_WORLD
    problem = annulus_flow(reference, h, degree, order=2, comm=comm)
    domain = problem.domain
    w0 = problem.w.x.array.copy()
    msh = domain.mesh
    X, weights = C.quadrature_points(msh, 2 * degree + 4)
    cells = np.arange(msh.topology.index_map(2).size_local, dtype=np.int32)
    n_q = len(weights)
    v, _ = ufl.split(problem.w)
    e_v = C.expression(v, X, msh)
    xq = C.eval_expression(C.expression(ufl.SpatialCoordinate(msh), X, msh), msh, cells).reshape(-1, n_q, 2)
    wq = C.eval_expression(C.expression(abs(ufl.JacobianDeterminant(msh)), X, msh), msh, cells)
    wq = wq.reshape(-1, n_q) * weights
    v_exact = reference.velocity(xq.reshape(-1, 2).T).T.reshape(-1, n_q, 2)
    norm2 = comm.allreduce(float(np.sum(wq * np.sum(v_exact**2, -1))), op=MPI.SUM)

    def error() -> float:
        vq = C.eval_expression(e_v, msh, cells).reshape(-1, n_q, 2)
        e2 = comm.allreduce(float(np.sum(wq * np.sum((vq - v_exact) ** 2, -1))), op=MPI.SUM)
        return math.sqrt(e2 / norm2)

    return problem, w0, error


def _measure(build, repeats: int) -> dict:
    """Build once (untimed), then time the nonlinear solve from the same start ``repeats`` times."""
    from bench_common import timed

    (problem, w0, error), w_setup, c_setup = timed(build)
    tm = median_time(lambda: problem.solve(), repeats, setup=lambda: _reset(problem, w0))
    res = tm["value"]
    return {
        "dofs": global_dofs(problem.W),
        "error": error(),
        "solve_wall": tm["wall"],
        "solve_cpu": tm["cpu"],
        "setup_wall": w_setup,
        "newton": list(res.newton_iterations),
    }


def run(quick: bool = False) -> dict:
    from granular_fem.verification import annular_couette as ta

    repeats = 3
    cases = {
        "Bagnold": {
            2: (4, 8, 16) if quick else (4, 8, 16, 32, 64),
            3: (2, 4, 8) if quick else (2, 4, 8, 16, 32),
        },
        "annular Couette": {
            2: (0.12, 0.085) if quick else ta.MESH_SIZES,
            3: (0.12, 0.085) if quick else ta.MESH_SIZES,
        },
    }
    reference = ta.AnnularCouette(ta.make_law(), ta.R_I, ta.R_O, ta.U, ta.P)
    data: dict = {"repeats": repeats, "cases": {}}
    for case, by_degree in cases.items():
        data["cases"][case] = {}
        for k, sizes in by_degree.items():
            rows = []
            for s in sizes:
                say(f"  space: {case} P{k}/P{k - 1} size {s}")
                if case == "Bagnold":
                    row = _measure(lambda s=s, k=k: bagnold_problem(s, k), repeats)
                    row["ny"] = s
                    row["h"] = 1.0 / s
                else:
                    row = _measure(lambda s=s, k=k: annulus_problem(reference, s, k), repeats)
                    row["h"] = s
                rows.append(row)
            data["cases"][case][k] = {
                "rows": rows,
                "rate_in_h": -log_slope([1.0 / r["h"] for r in rows], [r["error"] for r in rows]),
                "rate_in_dofs": -log_slope([r["dofs"] for r in rows], [r["error"] for r in rows]),
            }
    panels = []
    colours = {2: "tab:blue", 3: "tab:red"}
    for xkey, xlabel in (
        ("dofs", "DOFs (velocity + pressure)"),
        ("solve_wall", "solve wall time [s] (median)"),
    ):
        curves = []
        for case, style in (("Bagnold", "-"), ("annular Couette", "--")):
            for k, res in data["cases"][case].items():
                curves.append(
                    {
                        "x": [r[xkey] for r in res["rows"]],
                        "y": [r["error"] for r in res["rows"]],
                        "label": f"{case} P{k}/P{k - 1}",
                        "style": style,
                        "color": colours[k],
                        "marker": "o" if case == "Bagnold" else "s",
                    }
                )
        panels.append({"curves": curves, "xlabel": xlabel, "ylabel": "relative L2 velocity error"})
    fig = chart(NAME, panels, title="Space: error against DOFs and against solve time, by degree")

    md = [
        "## 2. Space: error against DOFs and wall time, by element degree",
        "",
        "Bagnold flow (Jop μ(I), analytic profile; 2 cells along the slope, ny across) and annular "
        "Couette (power-law μ(I), semi-analytic; unstructured gmsh meshes with curved, second-order "
        "geometry), each with Taylor-Hood P2/P1 and P3/P2. Error: relative L2 error of the velocity. "
        f"Time: median of {repeats} Newton solves (MUMPS) from the same initial guess, wall clock "
        "(setup and form compilation excluded; the CPU times are in the JSON).",
        "",
        f"![space work-precision]({fig})",
        "",
    ]
    for case in cases:
        tab = []
        for k, res in data["cases"][case].items():
            for r in res["rows"]:
                tab.append(
                    [
                        f"P{k}/P{k - 1}",
                        r.get("ny", r["h"]),
                        r["dofs"],
                        r["error"],
                        r["solve_wall"],
                        r["solve_cpu"],
                        "+".join(str(i) for i in r["newton"]),
                    ]
                )
        md += [
            f"**{case}**" + (" (ny cells across the layer)" if case == "Bagnold" else " (mesh size h)") + ":",
            "",
            table(
                [
                    "element",
                    "ny" if case == "Bagnold" else "h",
                    "DOFs",
                    "L2 error",
                    "solve wall [s]",
                    "solve CPU [s]",
                    "Newton its",
                ],
                tab,
            ),
            "",
            "Observed rates: "
            + "; ".join(
                f"P{k}/P{k - 1}: {g(res['rate_in_h'])} in h, {g(res['rate_in_dofs'])} in DOFs"
                for k, res in data["cases"][case].items()
            ),
            "",
        ]

    sentences = []
    for case in cases:
        p2, p3 = data["cases"][case][2], data["cases"][case][3]
        fine2 = min(p2["rows"], key=lambda r: r["error"])
        hit = [r for r in p3["rows"] if r["error"] <= fine2["error"]]
        text = f"{case}: L2 rates {g(p2['rate_in_h'])} (P2) and {g(p3['rate_in_h'])} (P3) in h"
        if hit:
            best3 = min(hit, key=lambda r: r["solve_wall"])
            text += (
                f"; P3 reaches the finest P2 error ({g(fine2['error'])}, {fine2['dofs']} DOFs, "
                f"{g(fine2['solve_wall'])} s) with {best3['dofs']} DOFs in {g(best3['solve_wall'])} s, "
                f"{g(fine2['solve_wall'] / best3['solve_wall'])}× the speed"
            )
        else:
            text += "; no P3 run reaches the finest P2 error"
        sentences.append(text)
    bag3 = data["cases"]["Bagnold"][3]["rate_in_h"]
    if bag3 < 2.7:
        md += [
            "The Bagnold surface singularity (h - y)^{3/2} caps both degrees near second order, so there P3 "
            "gains only a constant factor; the smooth annulus lets P3 converge faster (asymptotically its "
            "second-order curved geometry, the only one the mesh generator offers, would cap it at third "
            "order).",
            "",
        ]
    md += ["**Conclusion.** " + "; ".join(sentences) + ".", ""]
    targets = [
        target_row(
            f"space: observed L2 rate, {case} P{k}",
            "reported (no target)",
            g(res["rate_in_h"]),
            None,
        )
        for case in cases
        for k, res in data["cases"][case].items()
    ]
    return {"name": NAME, "markdown": "\n".join(md), "data": data, "targets": targets, "figures": [fig]}
