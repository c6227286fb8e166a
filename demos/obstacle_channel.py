# %% [markdown]
# # A cylinder towed through elongated grains: the fabric carried round an obstacle
#
# In the cylinder's frame, grains enter on the left at the towing speed U
# with the isotropic fabric of the undisturbed packing, the walls slide at U
# (they are at rest in the laboratory), the cylinder is fixed, and the grains
# leave on the right at the ambient pressure P (granular_fem.scenes.obstacle_channel
# says why this set-up):
#
#     ρ Dv/Dt = div T,  div v = 0,  T = -p 1 + τ(D, A, p),
#     ∂A/∂t + (v·∇)A = W A - A W + λ (D A + A D - 2 (A:D) A) - ψ |D| (A - 1/2).
#
# The steady flow of the fresh material is solved first, then the fabric is
# advected (upwind DG, Strang-split with Nadler's source) together with the
# flow until it is steady round the cylinder. Away from the cylinder the
# flow is a plug (D = 0): the fabric the grains acquire round the cylinder
# is carried unchanged to the outlet, a wake of aligned grains.
#
# Outputs in results/obstacle_channel/: fields.xdmf (velocity, pressure,
# fabric, its eigenvalues and principal direction, stress, dissipation),
# fabric.png (the fabric map), summary.json (drag, window means of the
# fabric, Newton iterations, timing), and where pyvista renders off-screen
# fabric_glyphs.png, pressure.png, speed.png.
#
# Run: `.venv/bin/python demos/obstacle_channel.py [--quick] [--friction barker-gray]`, or in
# parallel `mpirun -n 2 .venv/bin/python demos/obstacle_channel.py`; the solver options
# `--linear-solver iterative --petsc-option ksp_rtol=1e-8` reach every problem. The default
# friction (a power law) is ill-posed at fixed fabric in part of the flow, so its drag is
# grid-dependent; `--friction barker-gray` (Barker & Gray's μ(I)) is well-posed there and its
# drag converges in h (docs/validation.md, the towed cylinder).

# %%
import json
import time

from mpi4py import MPI

from granular_fem.cli import demo_parser, parse_demo_args, solver_options
from granular_fem.fem import abort_on_error, quicklook
from granular_fem.fem.output import ProgressLine
from granular_fem.fem.transient import TimeStepping
from granular_fem.plots import fabric_figure
from granular_fem.scenes.obstacle_channel import (
    FRICTIONS,
    ObstacleChannel,
    fabric_samples,
    run_obstacle_channel,
)

abort_on_error()  # under mpirun: an exception on one rank ends every rank

parser = demo_parser(
    description="A cylinder towed through elongated grains (r_g = 0.5): the steady flow of the fresh "
    "material, then the transient with the fabric advected round the cylinder into an aligned wake. Writes "
    "results/obstacle_channel/: fields.xdmf, fabric.png, summary.json (drag, fabric window means, whether "
    "they are steady and converged in h, Newton iterations, timing) and, where pyvista renders, "
    "fabric_glyphs.png, pressure.png, speed.png.",
    out_default="results/obstacle_channel",
    png=True,
)
parser.add_argument("--quiet", action="store_true", help="no progress lines")
parser.add_argument(
    "--friction",
    choices=sorted(FRICTIONS),
    default="power",
    help="μ(I): power (0.4 + 0.5 I^0.4, the default; ill-posed in part of the flow, the drag is "
    "grid-dependent) or barker-gray (well-posed; the drag converges in h, docs/validation.md)",
)
args = parse_demo_args(parser)
quick, out, comm = args.quick, args.out, MPI.COMM_WORLD

# %% parameters: the channel, the grains (r_g = 0.5, η = ν = -0.26), the time steps
# The fabric changes slowly against a step (it follows the strain), so the
# lagged coupling (one momentum solve per step) is enough: on the quick case
# the implicit fixed point (10 passes per step) changes the drag by 2e-5 and
# the window means of the fabric by 1e-5, relatively.
friction = FRICTIONS[args.friction]
if quick:
    cfg = ObstacleChannel(friction=friction)  # L = 2, H = 1, R = 0.1, h = 0.1 (0.03 on the cylinder)
    dt, t_end = 0.1, 2.0
else:
    cfg = ObstacleChannel(length=3.0, centre_x=0.8, h=0.05, h_obstacle=0.015, friction=friction)
    dt, t_end = 0.05, 3.5
stepping = TimeStepping(dt=dt, t_end=t_end, convection=True, advect_fabric=True, coupling="lagged")

# %% run: steady start, then the transient with the fabric advected
t0 = time.perf_counter()
progress = ProgressLine(stepping.t_end, every=5, quiet=args.quiet)
progress.phase("steady start, then the transient (forms compiled on a first run)", comm)
options = solver_options(args)  # the scene sets p_min = p_floor P on them
run, flow = run_obstacle_channel(
    cfg, stepping, options=options, writer_path=out / "fields.xdmf", write_every=5, progress=progress
)
summary = run.summary() | {"wall_time_s": time.perf_counter() - t0, "ranks": comm.size, "quick": quick}
summary["friction"] = args.friction

# %% outputs: the fabric map (matplotlib), pyvista quick-looks where VTK can render off-screen
progress.phase("fabric map and quick-looks", comm)
samples = fabric_samples(flow)
reason = "--no-png" if args.no_png else quicklook.available(comm)
if reason is None:
    quicklook.render_fabric(flow.fabric.A, out / "fabric_glyphs.png", title="fabric principal directions")
    quicklook.render_field(flow.pressure(), out / "pressure.png", title="pressure [Pa]")
    quicklook.render_field(flow.velocity(), out / "speed.png", title="speed |v| [m/s]")
elif comm.rank == 0:
    print(f"no pyvista quick-looks: {reason}")
if comm.rank == 0:
    fabric_figure(*samples, cfg, out / "fabric.png", f"fabric round a towed cylinder, t = {flow.t:.2f} s")
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=float))
    print(
        f"{run.status}: drag F_x = {summary['drag_N_per_m'][0]:.4g} N/m "
        f"(F/(2RP) = {summary['drag_coefficient_F_over_2RP']:.3g}; in h: "
        f"{summary['converged_in_h']['drag'].split(':')[0]}); order parameter S upstream "
        f"{summary['upstream_S']:.3f}, wake {summary['wake_S']:.3f}, outlet {summary['outlet_S']:.3f}; "
        f"{summary['values_are']}; {summary['wall_time_s']:.1f} s. Wrote {out}/fields.xdmf, fabric.png, "
        "summary.json"
    )
