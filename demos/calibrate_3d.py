# %% [markdown]
# # The steady 3-D calibration (thesis section 2.3, MODEL.md 6.1)
#
# For each shape ratio r_g of a 3-D DEM data set (steady simple shear
# v = γ̇ x2 e1, stresses normalised by |T22|), fit φ(r_g), η(r_g) of the
# thesis's 3-D law (2.29, ν = 0; library normalisation c = √2)
#
#     τ = c p μ(I) φ [N + η (N A + A N - (2/3)(N:A) 1)],   0 = RHS(A) (steady Nadler fabric),
#
# by minimising the thesis's cost (2.34)
#
#     C = 3 (T12_m - T12_e)² + (T11_m - T11_e)² + (T33_m - T33_e)²,
#
# inside the exact dissipation region η ≥ -3/4 (docs/calibration.md; the
# unconstrained fit is reported beside it). Beside it the laws with N1 ≠ 0 of
# docs/calibration.md section 7 are fitted, and the FE box runs the default law:
# the admissible law of least AIC well-posed at every calibration state, for the
# Yade data at μ_p = 0 the potential law (granular_fem.n1_stress)
#
#     τ = c p μ(I) φ 𝒞[D]/sqrt(D:𝒞[D] + δ²),  𝒞[X] = 𝒜[X] + ν (A^dev:X) A^dev,
#
# (`--law thesis` runs the thesis law). Then solve the steady sheared 3-D
# box (periodic x-faces, confining stress e2·T e2 = -P_wall on the moving top
# wall) with that law at each DEM state's inertial number, from the 0-D
# fabric (the local fixed point A ← A_ss(L), or the pseudo-time march where that
# does not settle), check that its stress equals the 0-D calibration's, and probe
# the steady fabric fixed point there (perturbed by 1e-6: does it come back?) and,
# where pseudo-time gave the fabric, the coupled transient (its growth rate).
# With ν = 0 the thesis law has N1 = T11 - T22 = 0 for every fabric (MODEL.md section 7):
# T11 cannot be fitted, and its deficit is reported.
# For spheres only φ(1 + 2η/3) is identifiable (isotropic fabric).
#
# The data default to the project's Yade file (granular_fem/data/dem_yade_clumps3d.csv)
# if it exists, else the SYNTHETIC set of benchmarks/make_synthetic_dem.py;
# `--data FILE` picks another. Outputs in results/calibrate_3d/: the charts of
# thesis Figs. 2.1-2.4, summary.json, and the XDMF of one FE case.
#
# Run: `.venv/bin/python demos/calibrate_3d.py [--quick]`, or in parallel
# `mpirun -n 2 .venv/bin/python demos/calibrate_3d.py`.

# %%
import json
import time

from mpi4py import MPI

from granular_fem.cli import demo_parser, parse_demo_args
from granular_fem.fem import abort_on_error
from granular_fem.plots import plot_calibration
from granular_fem.scenes.calibration_box import CalibrationBox, run_calibration_box

abort_on_error()  # under mpirun: an exception on one rank ends every rank

parser = demo_parser(
    description="The steady 3-D calibration (thesis 2.3): fits phi(r_g), eta(r_g) of the thesis's 3-D law "
    "to the DEM data with the thesis's cost (2.34) and the laws with N1 beside it, then solves the "
    "steady FE sheared box with the default law (the AIC choice) at every DEM state "
    "and checks its stresses against the 0-D model (a box that does not converge is reported FAILED, and "
    "that shape's other states are skipped). Writes results/calibrate_3d/: summary.json, the charts of "
    "thesis Figs. 2.1-2.4, the XDMF of one FE case. About 110 s serially with the shipped data "
    "(21 boxes of 2312 unknowns; --quick: one coarse box per shape).",
    out_default="results/calibrate_3d",
    solver=False,  # the box's solver is the scene's own (CalibrationBox.linear_solver, BOX_PETSC_OPTIONS)
)
parser.add_argument("--data", default=None, help="DEM CSV (default: the Yade data if there, else synthetic)")
parser.add_argument("--mu-p", type=float, default=0.0, help="interparticle friction of the rows to fit")
parser.add_argument(
    "--law",
    default="aic",
    choices=["aic", "thesis", "nu", "work_free", "potential"],
    help="the law of the FE box: the AIC choice (default; docs/calibration.md 7) or a named one",
)
args = parse_demo_args(parser)
quick, out, comm = args.quick, args.out, MPI.COMM_WORLD

# %% parameters: a 4-cell box (2 312 unknowns, P2/P1) at every DEM state; --quick: 2 cells, median I only
n, fe_states = (2, "one") if quick else (4, "all")
config = CalibrationBox(data=args.data, mu_p=args.mu_p, n=n, fe_states=fe_states, law=args.law)

# %% fit, FE box per state, comparison
t0 = time.perf_counter()
say = print if comm.rank == 0 else None
result = run_calibration_box(config, comm, xdmf_path=out / "box_fe.xdmf", progress=say)
wall = time.perf_counter() - t0

# %% outputs
if comm.rank == 0:
    summary = result.summary() | {"wall_time_s": wall, "ranks": comm.size, "quick": quick}
    plot_calibration(result, out)
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=float))
    methods = [c.fabric_method for c in result.cases]
    pairs = [(c, c.transient) for c in result.cases if c.transient is not None]
    probes = [t for _, t in pairs]
    deficit = max(abs(r["T11_deficit"]) for s in summary["shapes"].values() for r in s["states"])
    box_deficit = max(  # the box's law: the N1 law's own model stresses, else the thesis fit's
        abs(r["data"]["T11"] - m["T11"]) if m else abs(r["T11_deficit"])
        for s in summary["shapes"].values()
        for r, m in zip(s["states"], s["box_law"].get("model") or [None] * len(s["states"]), strict=True)
    )
    print(
        f"{result.source['kind']} data: max |FE - 0-D| = {result.max_stress_difference:.1e} P_wall over "
        f"{sum(c.failure is None for c in result.cases)} FE cases"
        + "".join(
            f"; FE FAILED at r_g = {c.r_g:g}, I = {c.I:.3g}" for c in result.cases if c.failure is not None
        )
        + f"; steady fabric by the local fixed point at {methods.count('local')} states, by pseudo-time "
        f"at {methods.count('pseudo_time')}, not converged at "
        f"{sum(c.fixed_point_converged is False for c in result.cases)} (their stresses are at "
        "the 0-D fabric); fixed point unstable (probe gain > 1) at "
        f"{sum(c.fixed_point_stable is False for c in result.cases)} of "
        f"{sum(c.fixed_point_stable is not None for c in result.cases)} probed states; steady state "
        f"unstable under the coupled transient at {sum(t.stable is False for t in probes)} of {len(probes)} "
        f"probed states, not decided at {sum(t.stable is None for t in probes)}"
        + "".join(
            f" (r_g = {c.r_g:g}, I = {c.I:.3g}: "
            + (
                f"probe failed: {t.failure}"
                if t.failure
                else f"λ = {t.growth_rate:+.3g} ± {t.uncertainty:.1g} at strain step {t.strain_step:g}"
            )
            + ")"
            for c, t in pairs
        )
        + f"; largest T11 deficit (N1/P the law cannot give): thesis-law fit {deficit:.3f}, "
        f"the box's law {box_deficit:.3f}; "
        f"fit {result.fit_time:.2f} s, FE {result.fe_time:.1f} s, total {wall:.1f} s"
    )
    print(f"wrote {out}/summary.json, the charts fig2_*.png and box_fe.xdmf")
