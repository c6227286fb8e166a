# %% [markdown]
# # A geometry of your own: the annular shear cell, step by step
#
# A template to copy for a new geometry. It uses only the public API of
# granular_fem: build (or load) a mesh with named boundaries, choose grains
# and laws, set boundary conditions by name, solve a steady and a transient
# problem, and take the results back as dolfinx Functions, NumPy arrays, a
# ``summary.json``, XDMF files for ParaView and PNG quick-looks. Nothing
# here touches the solver's internals or writes a time loop.
#
# The cell: grains between an inner cylinder r = R_i, driven by a torque
# (a wall shear stress τ_w = ratio · P at confining pressure P), and an
# outer cylinder r = R_o at rest (no slip). Momentum and incompressibility,
#
#     ρ (∂v/∂t + (v·grad) v) = div T,   div v = 0,   T = -p 1 + τ(D, A, p),
#
# with the μ(I) friction law μ(I) = μ_s + μ_1 I^α (I = γ̇ d_g/sqrt(p/ρ_s)).
# The wall stress falls as 1/r² across the gap (torque balance), so only an
# inner band shears where τ/p exceeds the grains' yield ratio.
#
# * steady: spheres (isotropic μ(I), no fabric), τ_w = 0.6 P;
# * transient: elongated grains (r_g = 0.5, the thesis's 2-D law) spun up from
#   rest with an isotropic fabric, τ_w = 1.5 P; the fabric A evolves by
#   Nadler's equation and is carried round the cell by the flow
#   (``advect_fabric``). As the grains align, they become easier to shear and
#   the band widens.
#
# (The steady solver's local-equilibrium fabric A_ss(L) ignores the transport
# (v·grad)A; in a rotating flow that is not the steady state, so elongated
# grains are run transient here, and their steady state, which is
# one-dimensional, comes from the exact 1-D solution `granular_fem.annulus1d`
# for a well-posed configuration of the same grains: section 6.)
#
# Run: `.venv/bin/python demos/custom_geometry.py [--quick] [--out DIR]`, or in
# parallel `mpirun -n 2 .venv/bin/python demos/custom_geometry.py`. With
# `--mesh FILE` it reads your own mesh instead (a gmsh `.msh` whose boundary
# physical groups are named "inner" and "outer", or any meshio file with
# tagged boundary facets).

# %%
import json
import math
import pathlib
import time
from dataclasses import replace

import numpy as np
import ufl
from mpi4py import MPI

from granular_fem.annulus1d import ring_mean, steady_annulus
from granular_fem.cli import demo_parser, parse_demo_args, solver_options
from granular_fem.fem import ProgressLine, abort_on_error, fields, load_gmsh, load_mesh, quicklook, recorder
from granular_fem.fem.meshes import ANNULUS_H, ANNULUS_R_I, ANNULUS_R_O, annulus
from granular_fem.fem.output import FIELD_NAMES, XDMFSeries, inertial_number_field, output_fields
from granular_fem.fem.transient import TimeStepping, TransientFlow
from granular_fem.friction import BarkerGrayFriction, PowerLawFriction
from granular_fem.material import Material
from granular_fem.plots import history_chart
from granular_fem.scenes.annular_cell import AnnularCell, annular_cell_probes, build_annular_cell
from granular_fem.scenes.verdict import event_records, grid_dependent_from, steady_test
from granular_fem.shape import GrainShape
from granular_fem.stress import StressLaw

abort_on_error()  # under mpirun: an exception on one rank ends every rank

parser = demo_parser(
    description="The annular shear cell, a template for a geometry of your own: a steady solve (spheres) "
    "and a transient spin-up (rods, fabric advected) in the annulus 1 < r < 1.5 m. Writes "
    "results/custom_geometry/: summary.json, steady.xdmf, transient.xdmf, the history chart, PNG "
    "quick-looks. About 20 s of CPU time on one core (968 cells; --quick: 252 cells, two steps).",
    out_default="results/custom_geometry",
    mesh="your own mesh file (boundaries 'inner' and 'outer'); on the annulus the rods' transient runs "
    "to h = 0.07 and fails at h = 0.05 (README)",
    png=True,
)
args = parse_demo_args(parser)
quick, out, comm = args.quick, args.out, MPI.COMM_WORLD
options = solver_options(args)  # --linear-solver, --petsc-option: for both problems
t_start = time.perf_counter()


def say(*words) -> None:
    """Print on rank 0 only (every rank runs this script)."""
    if comm.rank == 0:
        print(*words, flush=True)


# %% [markdown]
# ## 1. The mesh and its boundary names
#
# A :class:`Domain` is a dolfinx mesh plus a map boundary name -> facet tag.
# The repository's geometries are gmsh builders in `granular_fem.fem.geometries`
# (`annulus`, `obstacle_channel`, `annular_cell_3d`), each callable from
# `granular_fem.fem.meshes`; they mesh on rank 0, with second-order (curved)
# cells, and name their boundaries by gmsh physical groups. For your own
# geometry write such a builder (like `annulus_model`), or load a file:
# `load_gmsh` keeps the physical-group names as boundary names, `load_mesh`
# reads any meshio format with tagged facets (pass `names={"inner": 1, ...}`
# if the file has tags but no names). `domain.require` fails early, naming
# the missing boundary, if the mesh lacks one the conditions need.

# %%
R_i, R_o = ANNULUS_R_I, ANNULUS_R_O  # wall radii (m): 1, 1.5, meshes/annulus.py's defaults too
h = 0.2 if quick else ANNULUS_H  # mesh size (m): 0.1
if args.mesh is None:
    domain = annulus(comm, R_i=R_i, R_o=R_o, h=h)
elif args.mesh.endswith((".msh", ".geo")):
    domain = load_gmsh(args.mesh, comm)
else:
    domain = load_mesh(args.mesh, comm)
domain.require(["inner", "outer"])
n_cells = comm.allreduce(domain.mesh.topology.index_map(domain.dim).size_local, op=MPI.SUM)
say(f"mesh: {n_cells} cells, boundaries {sorted(domain.boundaries)}, {comm.size} rank(s)")

# %% [markdown]
# ## 2. Grains and laws
#
# A :class:`GrainShape` (r_g = (l - d)/(l + d); 0 for spheres) gives the
# fabric's alignment λ(r_g) and relaxation ψ(r_g). A :class:`StressLaw`
# combines a friction law μ(I) with the anisotropy φ, η (ν = η in 2-D), the
# grain diameter d_g (m), grain density ρ_s (kg/m³) and the rate δ (1/s) of
# the regularisation |D|_δ = sqrt(D:D + δ²).

# %%
friction = PowerLawFriction(mu_s=0.4, mu_1=0.5, alpha=0.4)
d_g, rho_s, delta = 0.04, 1.0, 1e-3
spheres = StressLaw.isotropic(friction, d_g=d_g, rho_s=rho_s, delta=delta)
rods = GrainShape(0.5)  # aspect ratio Q = 3
rod_law = StressLaw.thesis_2d(friction, phi=2.836, eta=-0.26, d_g=d_g, rho_s=rho_s, delta=delta)

# %% [markdown]
# ## 3. Boundary conditions, by name, in a scene
#
# `Velocity(name, value)` fixes the velocity (a vector, or a callable
# x -> (d, n) array); `NormalStress(name, P)` pushes with T n = -P n;
# `Traction(name, t)` prescribes T n (a vector, or a callable of the UFL
# coordinates); `FreeSlip(name, axis)` for walls along a coordinate plane.
# Conditions on one boundary add up. Here the inner wall carries the
# confining pressure and the driving shear stress τ_w e_θ, the outer wall is
# at rest. The scene `granular_fem.scenes.annular_cell` (80 lines: copy it for
# your own geometry) holds them: a frozen configuration `AnnularCell`, its
# `conditions()`, and `build_annular_cell(config, material, stepping=None,
# domain=...)`, which returns the steady problem, or the transient one when
# given a `TimeStepping`. A `Material` is the stress law with the fabric model
# (Nadler's equation for the grain shape: `Material.of_shape(law, shape)`).

# %%
P = 1.0  # confining pressure (Pa)
cell = AnnularCell(R_i=R_i, R_o=R_o, h=h, P=P, tau_ratio=0.6)  # τ_w = 0.6 P for the spheres
print_conditions = [type(c).__name__ + f"({c.boundary!r})" for c in cell.conditions()]
say(f"conditions: {', '.join(print_conditions)}")


# %% [markdown]
# ## 4. Steady flow (spheres)
#
# `build_annular_cell` makes a `SteadyFlow(domain, material, conditions)`, then
# `solve()`: Newton (PETSc SNES) on Taylor-Hood P2/P1, with continuation in
# δ if needed. The result holds dolfinx Functions (velocity, pressure, and
# the fabric for elongated grains).

# %%
steady = build_annular_cell(cell, Material(spheres), options=options, domain=domain)
result = steady.solve()
say(f"steady: Newton iterations {result.newton_iterations}")

# The diagnostics as a dict (the same on every rank); boundary torques about the origin.
steady_diag = fields.diagnostics(steady)
v, p = ufl.split(steady.w)
steady_diag["inner_wall_angular_velocity"] = annular_cell_probes(Material(spheres))[0].evaluate(steady)
say(
    f"steady: inner wall turns at {steady_diag['inner_wall_angular_velocity']:.4f} rad/s, "
    f"max I {steady_diag['inertial_number_max']:.3f}, "
    f"torque on the grains from the inner wall {steady_diag['boundaries']['inner']['torque']:.4f} N m/m "
    f"(imposed 2π R_i² τ_w = {2 * math.pi * R_i**2 * 0.6 * P:.4f})"
)

# Fields as NumPy arrays: the owned nodes' coordinates and values (gathered on rank 0 here).
nodes = fields.nodal_values(result.velocity, gather=True)
I_cells = fields.sample(inertial_number_field(spheres, v, p, steady.delta, steady.p_min), domain.mesh)
I_nodes = fields.nodal_values(I_cells, gather=True)
if comm.rank == 0:
    r = np.hypot(nodes.x[:, 0], nodes.x[:, 1])
    speed = np.linalg.norm(nodes.values, axis=1)
    band = r[speed > 0.01 * speed.max()].max()
    say(f"steady: {len(r)} velocity nodes; the band (|v| > 1 % of max) reaches r = {band:.3f} m")
    steady_diag["band_edge_radius"] = float(band)
    steady_diag["inertial_number_cells_max"] = float(I_nodes.values.max())

# XDMF for ParaView: the standard fields (names with units, FIELD_NAMES) at t = 0.
XDMFSeries(out / "steady.xdmf", domain.mesh, output_fields(steady)).write(0.0)

# %% [markdown]
# ## 5. Transient flow (elongated grains)
#
# `TimeStepping` says how: BDF2, the fabric integrator (exact exponential),
# implicit momentum-fabric coupling, fabric transport by the flow. The time
# loop is `flow.run(t_end, callback=..., progress=...)`: the callback sees
# the problem after every step, so output and diagnostics go there.

# %%
dt, t_end = (0.1, 0.2) if quick else (0.1, 0.6)
stepping = TimeStepping(dt=dt, t_end=t_end, convection=True, advect_fabric=True, coupling_tol=1e-8)
rod_material = Material.of_shape(rod_law, rods)
flow = build_annular_cell(replace(cell, tau_ratio=1.5), rod_material, stepping, options, domain)  # A = 1/2

writer = XDMFSeries(out / "transient.xdmf", domain.mesh, output_fields(flow))
writer.write(0.0)
# probes: derived quantities with a time series (the scene's: the inner wall's ω, the fabric's λ1 - λ2)
probes = annular_cell_probes(rod_material)
record_probes = recorder(probes, writer)
max_I: list[float] = []


def after_step(f: TransientFlow, info) -> None:
    """Record the probes, write the fields, and keep the largest inertial number after every step."""
    record_probes(f, info)
    max_I.append(fields.diagnostics(f, boundaries=[])["inertial_number_max"])


flow.run(t_end, callback=after_step, progress=ProgressLine(t_end, quiet=quick))
transient_diag = fields.diagnostics(flow)
steps = fields.history_arrays(flow.history)  # StepInfo as arrays: t, dt, newton_iterations, ...
v_t, _ = ufl.split(flow.w)
record = {"t": probes[0].t} | {probe.name: probe.data for probe in probes} | {"max I [1]": max_I}
say(
    f"transient: {len(flow.history)} steps to t = {flow.t:.3g} s, inner wall at "
    f"{record['inner wall ω [rad/s]'][-1]:.4f} rad/s, "
    f"mean fabric λ1 - λ2 {record['mean λ1 - λ2 of A [1]'][-1]:.4f}"
)

# %% [markdown]
# ## 6. What the numbers are: steady or not, trusted or not
#
# A transient value is a steady result only if the history passes a stated
# test (here: ω and the mean λ1 - λ2 vary by less than 1e-3, relatively, over
# the last 0.2 s), and only up to the first grid-scale growth or ill-posedness
# the run recorded (`flow.events`). Whether a value converges in h is known
# only from a refinement (docs/validation.md, "The annular shear cell"):
#
# * the spheres' steady ω: 0.1293, 0.1297, 0.1310, 0.1312 on h = 0.2 … 0.071
#   (uniform), 0.13077, 0.13071, 0.13096, 0.13119 on meshes graded to the
#   inner wall; the differences (2e-4 on the finest steps) do not contract,
#   so ω = 0.131 ± 0.3 % with no observed order; the torque balance
#   M_inner = 2π R_i² τ_w = -M_outer holds to 1e-8 (steady);
# * the rods' spin-up: not converged (the law, φ = 2.836 with a power-law μ,
#   is ill-posed at fixed fabric in 62-70 % of the shearing cells) and not
#   steady: a spin-up at t ≤ 0.6 s is far from the steady state. For the
#   well-posed rods of docs/validation.md (φ = 1/(1 + η), Barker-Gray μ(I),
#   τ_w = 0.45 P) ω is 0.159 at t = 0.5 s and 0.0898 in steady flow.
#
# The steady state of elongated grains in the cell is one-dimensional and is
# computed exactly by `granular_fem.annulus1d.steady_annulus`: in the polar
# frame the fabric is the same simple-shear A_ss at every radius (the
# transport (v·∇)A turns Nadler's steady equation into simple shear's), the
# shear stress is -τ_w R_i²/r² (torque balance), and ω follows by
# integration. The 2-D march from rest reaches it only on the time scale
# 1/|D| of the creeping outer region (10²-10³ s), so here it is the 1-D
# reference that gives the converged steady number.

# %%
rods_steady = steady_test(record["t"], {probe.name: probe.data for probe in probes}, window=0.2, tol=1e-3)
well_posed_rods = Material.of_shape(
    StressLaw.thesis_2d(
        BarkerGrayFriction(0.342, 0.557, 0.05, 1.9, 0.069),
        phi=1 / 0.74,
        eta=-0.26,
        d_g=d_g,
        rho_s=rho_s,
        delta=delta,
    ),
    rods,
)
n_1d = 80 if quick else 640  # steps of the 1-D solve; ω's error O(1/n²), estimated from n/2
reference = steady_annulus(well_posed_rods, R_i, R_o, P, tau_ratio=0.45, n=n_1d)
coarser = steady_annulus(well_posed_rods, R_i, R_o, P, tau_ratio=0.45, n=n_1d // 2)
omega_error = abs(reference.omega[0] - coarser.omega[0]) / 3  # Richardson at order 2
A_polar = reference.fabric
steady_rods_1d = {
    "law": "thesis_2d phi = 1/(1 + eta), eta = -0.26, Barker-Gray mu(I), tau_w = 0.45 P",
    "inner_wall_angular_velocity": float(reference.omega[0]),
    "inner_wall_angular_velocity_error": float(omega_error),
    "pressure": float(reference.pressure.mean()),
    "fabric_polar": {"A_rr": float(A_polar[0, 0]), "A_rtheta": float(A_polar[0, 1])},
    "v_theta": {f"{r_j}": ring_mean(reference, reference.v_theta, r_j, 0.03) for r_j in (1.05, 1.1, 1.2)},
    "steps": n_1d,
    "converged": f"yes: the exact 1-D steady state; ω to {omega_error:.1g} (Richardson, n/2 and n steps)",
}
converged_in_h = {
    "steady_spheres": "omega 0.131 within 0.3 % on uniform and graded ladders (differences 2e-4, not "
    "contracting: no observed order); torque balance to 1e-8 (docs/validation.md)",
    "transient_rods": "not converged: the rods' law is ill-posed at fixed fabric in 62-70 % of the shearing "
    "cells; ω differences 0.037, 0.033, 0.010 on h = 0.2 ... 0.071 at t = 0.5 (docs/validation.md); and not "
    "steady: a spin-up value, not the steady state",
    "steady_rods_1d": steady_rods_1d["converged"],
}
say(
    f"transient: {'steady' if rods_steady['reached'] else 'NOT steady'} by the test "
    f"({rods_steady['test']}); state events: {[e.kind for e in flow.events] or 'none'}"
)
say(
    f"steady rods (well-posed law, 1-D reference): inner wall at {reference.omega[0]:.6f} "
    f"± {omega_error:.1g} rad/s, "
    f"fabric A_rr = {A_polar[0, 0]:.4f}, A_rθ = {A_polar[0, 1]:.4f} in the polar frame"
)

# %% [markdown]
# ## 7. Summary, charts and quick-looks
#
# `summary.json` holds the diagnostics and histories; the history chart is
# matplotlib (rank 0). The PNGs are rendered off-screen by pyvista
# (`granular_fem.fem.quicklook`; collective calls, rank 0 draws the gathered
# mesh); where pyvista cannot render, `quicklook.available()` says why and
# the run goes on without them.

# %%
pictures = []
reason = "--no-png" if args.no_png else quicklook.available(comm)
if reason is None:
    pictures.append(
        quicklook.render_field(
            inertial_number_field(spheres, v, p, steady.delta, steady.p_min),
            out / "steady_inertial_number.png",
            mesh=domain.mesh,
            title="steady, spheres: inertial number I",
            label=FIELD_NAMES["inertial_number"],
        )
    )
    pictures.append(
        quicklook.render_field(
            v_t,
            out / "transient_speed.png",
            mesh=domain.mesh,
            title=f"rods, t = {flow.t:.2f} s: |v|",
            label="|v| [m/s]",
        )
    )
    pictures.append(
        quicklook.render_fabric(
            flow.fabric.A,
            out / "transient_fabric.png",
            title=f"rods, t = {flow.t:.2f} s: fabric principal directions",
        )
    )
else:
    say(f"quick-looks skipped: {reason}")

if comm.rank == 0:
    series = {k: val for k, val in record.items() if k != "t"}
    series["Newton iterations per step"] = steps["newton_iterations"]
    history_chart(record["t"], series, out / "transient_history.png", title="spin-up of the rod-filled cell")
    summary = {
        "mesh": {
            "cells": n_cells,
            "h": None if args.mesh else h,
            "file": args.mesh,
            "ranks": comm.size,
            "boundaries": sorted(domain.boundaries),
        },
        "steady_spheres": steady_diag | {"newton_iterations": result.newton_iterations},
        "transient_rods": transient_diag
        | {
            "steps": len(flow.history),
            "dt": dt,
            "steady_state": rods_steady,
            "events": event_records(flow.events),
            "grid_dependent_from_t": grid_dependent_from(flow.events),
        },
        "steady_rods_1d": steady_rods_1d,
        "converged_in_h": converged_in_h,
        "history": record | {"newton_iterations": steps["newton_iterations"].tolist()},
        "fields": FIELD_NAMES,
        "outputs": ["steady.xdmf", "transient.xdmf", "transient_history.png"]
        + [pathlib.Path(pic).name for pic in pictures if pic is not None],
        "quicklook": reason or "rendered",
        "wall_time_s": time.perf_counter() - t_start,
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=float))
pngs = ", ".join(pathlib.Path(pic).name for pic in pictures if pic is not None) or "no quick-looks"
say(
    f"wrote {out}/: summary.json, steady.xdmf, transient.xdmf, {pngs} ({time.perf_counter() - t_start:.1f} s)"
)
