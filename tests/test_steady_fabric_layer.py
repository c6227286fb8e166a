"""The anisotropic inclined layer (Bagnold flow of elongated grains): the steady fabric on triangles.

2-D thesis law (3.12) with r_g = 0.5: φ_thesis = 4.01 (φ = 4.01/sqrt(2)), η = ν = -0.26,
'unit' weight, Jop friction (the isotropic Bagnold test's μ_s, μ_2, I_0), slope 45°, depth h,
no-slip base, free surface; x down the slope, y normal to it.

1-D reference. In plane shear v = (u(y), 0) the direction of L is the same at every depth,
so the steady fabric is uniform, A = A_ss(simple shear) = [[a, b], [b, 1 - a]]. In 2-D
N A + A N - (N:A) 1 = N for N = (e1 e2 + e2 e1)/sqrt(2), so (c = sqrt(2), w = 1)

    τ12 = p μ φ (1 + η + sqrt(2) ν b),    τ11 = -τ22 = sqrt(2) p μ φ ν (a - 1/2) = s p.

Balance: T12 = ρ g sin θ (h - y), -T22 = p (1 + s) = ρ g cos θ (h - y), s = sqrt(2) μ φ ν (a - 1/2).
The ratio T12/(-T22) = tan θ fixes μ (uniform, hence I uniform):

    μ = tan θ / (φ (1 + η + sqrt(2) ν b) - sqrt(2) φ ν (a - 1/2) tan θ),

and with γ̇ = u' = I sqrt(p/ρ_s)/d_g, p = ρ g cos θ (h - y)/(1 + s):

    u(y) = (2/3) (I/d_g) sqrt(g cos θ/(1 + s)) [h^{3/2} - (h - y)^{3/2}],
    T11 = -ρ g cos θ (h - y) (1 - s)/(1 + s),  T22 = -ρ g cos θ (h - y).

The lateral sides carry this exact traction, so the 1-D solution solves the 2-D problem.

The local-equilibrium fixed point diverges from this exact state (max |ΔA| grows from the
surface down, docs/stability.md "Steady fabric"); the pseudo-time mode converges.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

pytestmark = pytest.mark.fem

pytest.importorskip("dolfinx")

THETA, D_G, G, H, WIDTH = math.pi / 4, 0.04, 1.0, 1.0, 0.25
MU_S, MU_2, I_0 = 0.38, 0.64, 0.3
R_G, PHI_THESIS, ETA = 0.5, 4.01, -0.26


def material(delta: float = 1e-4):
    from granular_fem.friction import JopFriction
    from granular_fem.material import Material
    from granular_fem.shape import GrainShape
    from granular_fem.stress import StressLaw, phi_from_thesis

    law = StressLaw.thesis_2d(
        JopFriction(MU_S, MU_2, I_0), phi_from_thesis(PHI_THESIS), ETA, d_g=D_G, rho_s=1.0, delta=delta
    )
    return Material.of_shape(law, GrainShape(R_G))


def reference():
    """(A_ss, μ, s, I) of the 1-D solution (module docstring)."""
    from granular_fem.stress import phi_from_thesis

    phi = phi_from_thesis(PHI_THESIS)
    A = material().fabric.steady(np.array([[0.0, 1.0], [0.0, 0.0]]))
    a, b, t = A[0, 0], A[0, 1], math.tan(THETA)
    mu = t / (phi * (1 + ETA + math.sqrt(2) * ETA * b) - math.sqrt(2) * phi * ETA * (a - 0.5) * t)
    s = math.sqrt(2) * mu * phi * ETA * (a - 0.5)
    return A, mu, s, I_0 * (mu - MU_S) / (MU_2 - mu)


A_SS, MU, S, I_REF = reference()
LADDER, LADDER_UNSTRUCTURED = (8, 16, 32), (8, 12, 16, 24)
# left diagonals: u_s is pre-asymptotic below 40 cells (orders 1.33 ... 1.40 from 16 to 40,
# e ≈ a h^1.5 + b h² with b < 0; docs/validation.md); at 64 the march meets the growing mode
LADDER_LEFT = (40, 48, 56)
U_SCALE = 2.0 / 3.0 * I_REF / D_G * math.sqrt(G * math.cos(THETA) / (1 + S))


def u_exact(y):
    depth = np.maximum(H - np.asarray(y, dtype=float), 0.0)
    return U_SCALE * (H**1.5 - depth**1.5)


def test_reference_balances_the_law():
    """The 1-D state's stress from the library's law: T12/(-T22) = tan θ, T11/T22 = (1 - s)/(1 + s)."""
    from granular_fem.stress import cauchy_stress

    law = material(delta=1e-12).law
    p = 0.3
    gd = I_REF * math.sqrt(p) / D_G
    T = cauchy_stress(law, np.array([[0.0, gd], [0.0, 0.0]]), A_SS, p)
    assert T[0, 1] / -T[1, 1] == pytest.approx(math.tan(THETA), rel=1e-12)
    assert -T[1, 1] == pytest.approx(p * (1 + S), rel=1e-12)
    assert T[0, 0] / T[1, 1] == pytest.approx((1 - S) / (1 + S), rel=1e-12)
    assert MU_S < MU < MU_2  # the layer flows


def _layer_model(h: float) -> None:
    """gmsh builder: the layer [0, WIDTH] x [0, H], Frontal-Delaunay triangles of size h."""
    import gmsh

    from granular_fem.fem.meshes import mesh_options

    gmsh.model.add("layer")
    mesh_options(h, order=1)
    surface = gmsh.model.occ.addRectangle(0.0, 0.0, 0.0, WIDTH, H)
    gmsh.model.occ.synchronize()
    names = {
        "bottom": (0.5 * WIDTH, 0.0),
        "right": (WIDTH, 0.5 * H),
        "top": (0.5 * WIDTH, H),
        "left": (0.0, 0.5 * H),
    }
    for _, curve in gmsh.model.getEntities(1):
        cx, cy, _ = gmsh.model.occ.getCenterOfMass(1, curve)
        tag = 1 + next(i for i, c in enumerate(names.values()) if np.allclose((cx, cy), c))
        gmsh.model.addPhysicalGroup(1, [curve], tag)
        gmsh.model.setPhysicalName(1, tag, list(names)[tag - 1])
    gmsh.model.addPhysicalGroup(2, [surface], 1)
    gmsh.model.setPhysicalName(2, 1, "granular")
    gmsh.model.mesh.generate(2)


def build_layer(
    ny: int, cell: str = "triangle", diagonal: str = "crossed", fabric_solver="pseudo_time", comm=None
):
    import ufl
    from mpi4py import MPI

    from granular_fem.fem import SolverOptions, SteadyFlow, Traction, Velocity, rectangle
    from granular_fem.fem.steady import PseudoTime

    comm = comm or MPI.COMM_WORLD
    if cell == "unstructured":
        from granular_fem.fem.meshes import gmsh_domain

        dom = gmsh_domain(_layer_model, comm, gdim=2, h=H / ny)
    else:
        dom = rectangle(comm, WIDTH, H, max(2, ny // 4), ny, cell=cell, diagonal=diagonal)
    Pg, f = G * math.cos(THETA), (1 - S) / (1 + S)

    def t_right(x):
        return ufl.as_vector([-f * Pg * (H - x[1]), math.tan(THETA) * Pg * (H - x[1])])

    def t_left(x):
        return ufl.as_vector([f * Pg * (H - x[1]), -math.tan(THETA) * Pg * (H - x[1])])

    problem = SteadyFlow(
        dom,
        material(),
        [Velocity("bottom", (0.0, 0.0)), Traction("right", t_right), Traction("left", t_left)],
        body_force=(G * math.sin(THETA), -G * math.cos(THETA)),
        density=1.0,
        options=SolverOptions(p_min=1e-8, fabric_solver=fabric_solver),
        pseudo_time=PseudoTime(inflow_fabric=A_SS),
    )
    problem.set_initial(
        velocity=lambda x: np.vstack([u_exact(x[1]), 0 * x[0]]),
        pressure=lambda x: Pg * (H - x[1]) / (1 + S),
        fabric=A_SS,
    )
    return problem


def errors(problem, res) -> dict[str, float]:
    """Relative L2 errors of v and of (T11, T22), the L2 error of A, and the surface velocity."""
    import ufl
    from dolfinx import fem
    from mpi4py import MPI

    from granular_fem import _compat as C

    comm = problem.domain.comm
    x = ufl.SpatialCoordinate(problem.domain.mesh)
    ue = U_SCALE * (H**1.5 - (H - x[1]) ** 1.5)
    Pn = G * math.cos(THETA) * (H - x[1])
    T11e, T22e = -Pn * (1 - S) / (1 + S), -Pn
    T = problem.stress
    Ae = ufl.as_matrix(A_SS.tolist())
    parts = [
        (res.velocity[0] - ue) ** 2 + res.velocity[1] ** 2,
        ue**2,
        (T[0, 0] - T11e) ** 2 + (T[1, 1] - T22e) ** 2,
        T11e**2 + T22e**2,
        ufl.inner(res.fabric - Ae, res.fabric - Ae),
    ]
    vals = [comm.allreduce(fem.assemble_scalar(C.form(e * ufl.dx)), op=MPI.SUM) for e in parts]
    X = res.velocity.function_space.tabulate_dof_coordinates()
    top = np.isclose(X[:, 1], H)
    u_top = res.velocity.x.array.reshape(-1, 2)[top, 0]
    u_top = comm.allreduce(float(u_top.mean()) if u_top.size else -np.inf, op=MPI.MAX)
    return {
        "velocity": math.sqrt(vals[0] / vals[1]),
        "stress": math.sqrt(vals[2] / vals[3]),
        "fabric": math.sqrt(vals[4]),
        "surface": abs(u_top / u_exact(H) - 1),
    }


def assert_orders(runs: list[dict[str, float]], ny: tuple[int, ...]) -> None:
    """Observed orders between successive meshes: >= 1.4 for v, T11/T22, A and u_s."""
    for key, bound in (("velocity", 1.4), ("stress", 1.4), ("fabric", 1.4), ("surface", 1.4)):
        e = np.array([r[key] for r in runs])
        rates = np.diff(-np.log(e)) / np.diff(np.log(ny))
        assert np.all(rates > bound), (key, e, rates)


def test_local_fixed_point_refuses_from_the_exact_state():
    """The defect: from the exact state the local-equilibrium fixed point diverges; it says so early."""
    from granular_fem.fem.solver import SolveError

    problem = build_layer(8, fabric_solver="local")
    with pytest.raises(SolveError, match="diverges.*fabric_solver='pseudo_time'"):
        problem.solve()


@pytest.mark.parametrize(
    ("cell", "diagonal"),
    [("triangle", "crossed"), ("triangle", "right"), ("triangle", "left"), ("quadrilateral", "crossed")],
)
def test_pseudo_time_converges_on_structured_meshes(cell, diagonal):
    """Pseudo-time steady fabric: v, T11/T22, A and u_s converge to the 1-D solution (order >= 1.4).

    8, 16, 32 cells across the depth: on 4 the stress error is pre-asymptotic (rate 1.2 from
    4 to 8 on crossed triangles, docs/validation.md). Left diagonals: 40, 48, 56 cells, where
    the surface velocity's order has reached 1.4 (LADDER_LEFT).
    """
    ladder = LADDER_LEFT if diagonal == "left" else LADDER
    runs = []
    for ny in ladder:
        problem = build_layer(ny, cell=cell, diagonal=diagonal)
        res = problem.solve()
        assert res.pseudo_time.velocity_change < 1e-6 and res.pseudo_time.fabric_change < 1e-6
        runs.append(errors(problem, res))
    assert_orders(runs, ladder)
    assert runs[-1]["velocity"] < 2e-5 and runs[-1]["surface"] < 2e-4, runs


def test_pseudo_time_converges_on_an_unstructured_mesh():
    """The same on gmsh's Frontal-Delaunay triangles of size h = H/8 ... H/24.

    Not H/32: there the march meets a growing mode (docs/validation.md: a mode of the
    semi-discrete transient, growing at about 100/s there and 50/s on H/24, as the
    law is ill-posed at fixed fabric in this state) and stops with a SolveError.
    """
    runs = []
    for ny in LADDER_UNSTRUCTURED:
        problem = build_layer(ny, cell="unstructured")
        res = problem.solve()
        assert res.pseudo_time.velocity_change < 1e-6 and res.pseudo_time.fabric_change < 1e-6
        runs.append(errors(problem, res))
    assert_orders(runs, LADDER_UNSTRUCTURED)


@pytest.mark.mpi
@pytest.mark.parametrize("cell", ["triangle", "unstructured"])
def test_pseudo_time_layer_on_ranks(cell):
    """The same errors on any number of ranks (compared with a serial solve on COMM_SELF).

    Crossed triangles and gmsh's unstructured triangles (h = H/8: the same gmsh mesh,
    partitioned over the ranks or not).
    """
    from mpi4py import MPI

    problem = build_layer(8, cell=cell)
    here = errors(problem, problem.solve())
    serial = build_layer(8, cell=cell, comm=MPI.COMM_SELF)
    ref = errors(serial, serial.solve())
    for key in here:
        assert here[key] == pytest.approx(ref[key], rel=1e-6, abs=1e-12), (key, here, ref)


def test_pseudo_time_stops_where_the_state_moves_away():
    """On unstructured h = H/32 the march meets a growing mode: it stops early and says so."""
    from granular_fem.fem.solver import SolveError

    problem = build_layer(32, cell="unstructured")
    with pytest.raises(SolveError, match="grew over 12 successive steps"):
        problem.solve()


def test_the_layer_state_is_ill_posed_at_fixed_fabric():
    """Why a march can leave the steady state: at fixed fabric short waves grow (Hadamard), every depth.

    docs/validation.md cites this: the transient that pseudo-time marches is ill-posed
    here, so its growth appears first on fine meshes.
    """
    from granular_fem.wellposed import short_wave_stability

    law = material().law
    for depth in (0.9, 0.5, 0.1):
        p = G * math.cos(THETA) * depth / (1 + S)
        rate = I_REF * math.sqrt(p) / D_G
        r = short_wave_stability(law, np.array([[0.0, rate], [0.0, 0.0]]), A_SS, p)
        assert not r.well_posed and r.min_modulus == pytest.approx(-0.203, abs=5e-3)


def test_settings_are_validated():
    from granular_fem.fem import SolverOptions
    from granular_fem.fem.steady import PseudoTime

    with pytest.raises(ValueError, match="fabric_solver"):
        SolverOptions(fabric_solver="transport")
    for bad in ({"tol": 0.0}, {"max_strain_step": -1.0}, {"max_steps": 0}, {"max_rising": 1.5}):
        with pytest.raises(ValueError, match="PseudoTime"):
            PseudoTime(**bad)
