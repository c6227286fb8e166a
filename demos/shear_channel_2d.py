# %% [markdown]
# # The 2-D shear channel with shear reversal (thesis chapter 3)
#
# Grains between two walls moving at V_bottom = +1 and V_top = -1 (no slip),
# confined by the normal stress e2·T e2 = -P_wall (P_wall = 0.1) on the walls,
# no gravity, μ = μ_s = 0.4, isotropic initial fabric, periodic sides:
#
#     ρ ∂v/∂t = div T,  div v = 0,  T = -p 1 + τ(D, A, p),
#     dA/dt = W A - A W + λ (D A + A D - 2 (A:D) A) - ψ |D| (A - 1/2),
#
# with τ the thesis's 2-D law (3.12, ν = η) in the library's normalisation
# (MODEL.md 3). r_g ∈ {0, 0.2, 0.5}; both ν weights ("unit", the default,
# and the thesis's "rate"); two starts (the thesis's linear profile, and
# rest); after steady state the shear is reversed. Every number is flagged
# where it is not a converged, steady value (see the summary's "breakdown",
# "steady_state" and "mesh_check"). Outputs go to
# results/shear_channel_2d/: XDMF per case, the charts (thesis Figs.
# 3.5-3.10), summary.json.
#
# r_g = 0.2 has no published 2-D parameters. The stand-in used here
# (granular_fem.channel1d.channel_parameters, docs/validation.md) interpolates
# φ and η linearly in r_g between spheres (φ = 1, η = 0) and the thesis's
# r_g = 0.5 values: φ = 1.734, η = -0.104.
#
# Run: `.venv/bin/python demos/shear_channel_2d.py [--quick]`, or in parallel
# `mpirun -n 2 .venv/bin/python demos/shear_channel_2d.py`.

# %%
import json
import pathlib
import time

from mpi4py import MPI

from granular_fem.cli import demo_parser, parse_demo_args, solver_options
from granular_fem.fem import abort_on_error
from granular_fem.fem.transient import TimeStepping
from granular_fem.plots import channel_figure
from granular_fem.scenes.shear_channel import (
    ShearChannel,
    mesh_check,
    reference_1d,
    run_channel,
    summarise,
    verdict,
)

abort_on_error()  # under mpirun: an exception on one rank ends every rank

OUT_DEFAULT = "results/shear_channel_2d"
parser = demo_parser(
    description="The thesis's transient 2-D shear channel with shear reversal (chapter 3): ten cases, "
    "r_g = 0, and 0.2, 0.5 with both nu weights, from a linear and from a rest start, sheared to a "
    "steady state (at most strain 12) and reversed; each value flagged where it is not steady or not "
    "converged. Writes results/shear_channel_2d/: an XDMF per case (velocity, pressure, fabric, "
    "stress, dissipation; ParaView), the charts of thesis Figs. 3.5-3.10 and summary.json. About 7 minutes "
    "serially on a 2-core machine (--quick: a coarser, shorter run of the same cases).",
    out_default=OUT_DEFAULT,
)
parser.add_argument(
    "--parameters",
    choices=("thesis", "calibrated"),
    default="thesis",
    help="the law's parameters: the thesis's Table 3.2 with constant mu_s (default), or the 2-D DEM "
    "calibration (docs/calibration.md section 9) with the disks' mu(I); calibrated writes to "
    f"{OUT_DEFAULT}_calibrated unless --out is given",
)
args = parse_demo_args(parser)
quick, out, comm = args.quick, args.out, MPI.COMM_WORLD
options = solver_options(args)
if args.parameters == "calibrated" and args.out == pathlib.Path(OUT_DEFAULT):
    out = out.with_name(out.name + "_calibrated")

# %% parameters
# The forward shear runs until the steady-state test passes (T12/P and the
# mean fabric vary by less than 1e-3 over one strain unit), at most to
# `forward` strain units, then reverses for `after` strain units. From rest
# the first half strain unit is run with a step h/H times smaller, which
# resolves the early transient in the wall cells. Every value is taken from
# the history before the first grid-scale growth or ill-posedness (the
# breakdown); the case r_g = 0.5 "unit" is repeated on a mesh twice as fine,
# and the linear starts are compared with the independent 1-D reference.
ny, dt = (8, 0.1) if quick else (16, 0.05)
forward, after = (3.0, 1.0) if quick else (12.0, 4.0)
cases = [(0.0, "unit")] + [(r, w) for r in (0.2, 0.5) for w in ("unit", "rate")]
refined = [] if quick else [(0.5, "unit")]


def run_case(r_g: float, weight: str, start: str, ny: int) -> dict:
    """One channel run; its summary (values before the breakdown, steady only where the test passes)."""
    cfg = ShearChannel(
        r_g=r_g, nu_weight=weight, start=start, ny=ny, reversal_strain=forward, parameters=args.parameters
    )
    # the homogeneous linear start hides the rate weight's ill-posedness: continue and report it
    stepping = TimeStepping(dt=dt, t_end=1.0, on_ill_posed="warn" if start == "linear" else "stop")
    label = (f"r_g={r_g} {weight} {start}" if r_g else f"r_g=0 {start}") + (
        f" ny={ny}" if ny != base_ny else ""
    )
    xdmf = out / f"{label.replace(' ', '_').replace('=', '')}.xdmf"
    t0 = time.perf_counter()
    run = run_channel(
        cfg,
        stepping,
        after,
        options=options,
        writer_path=xdmf,
        write_every=4,
        until_steady=True,
        start_dt=dt / ny if start == "rest" else None,
    )
    s = summarise(run) | {"wall_time_s": time.perf_counter() - t0, "ny": ny, "dt": dt}
    if start == "linear" and r_g > 0 and not quick:
        s["reference_1d"] = reference_1d(cfg, 25.0)  # the 1-D reference is cheap: run it to its steady state
    runs.setdefault(start, {})[label] = run
    summary[label] = s
    if comm.rank == 0:
        print(f"{label:28s} {verdict(s):70s} {s['wall_time_s']:6.1f} s", flush=True)
        ref = s.get("reference_1d")
        if ref:
            steady = "steady" if ref["steady_state"]["reached"] else "NOT steady"
            print(
                f"{'':28s} 1-D reference: {steady} T12/P {ref['wall_T12_over_P']:+.4f}",
                f"by strain {ref['strain']:.0f}",
            )
    return s


# %% runs
base_ny = ny
summary, runs = {}, {}
for start in ("linear", "rest"):
    for r_g, weight in cases:
        run_case(r_g, weight, start, ny)
    for r_g, weight in refined:
        coarse = summary[f"r_g={r_g} {weight} {start}"]
        fine = run_case(r_g, weight, start, 2 * ny)
        check = summary[f"r_g={r_g} {weight} {start}"]["mesh_check"] = mesh_check(coarse, fine, 2 * ny)
        if comm.rank == 0:
            print(
                f"{'':28s} mesh check against ny={2 * ny}:",
                "converged" if check["converged"] else "NOT converged",
            )

# %% outputs
if comm.rank == 0:
    for start, rs in runs.items():
        channel_figure(
            rs,
            out / f"channel_{start}_start.png",
            f"shear channel, {start} start, reversal at steady state (at most strain {forward})",
        )
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=float))
    print(f"wrote {out}/summary.json and the charts")
