"""Verification of the upwind-DG fabric transport and of its splitting with the source.

Solid-body rotation v = ω(-y, x) on the square [-1, 1]²: L = ω[[0, -1], [1, 0]],
D = 0, so the full fabric equation (any λ, ψ) reduces to
∂A/∂t + v·∇A = W A - A W, whose solution is the rotated initial field

    A(x, t) = R(ωt) A0(R(ωt)ᵀ x) R(ωt)ᵀ.

A0 = 1/2 + (a/2) Q(θ), Q(θ) = [[cos 2θ, sin 2θ], [sin 2θ, -cos 2θ]], is PSD with
unit trace (eigenvalues (1 ± a)/2) and varies in magnitude (a: a C³ bump of
compact support) and direction (θ = π/6 + 2y); rotating it by φ adds φ to θ.
The bump stays inside the unit disk, so the inflow through the square's
boundary is exactly isotropic (the default inflow) for the split problem.
Transport and the (spatially uniform) rotation commute here, so this test
measures the transport's error; the splitting order is measured separately
on a cellular flow with D ≠ 0, where they do not commute.
"""

from __future__ import annotations

import numpy as np
import pytest

from granular_fem.fabric import NadlerFabric

pytestmark = pytest.mark.fem

dolfinx = pytest.importorskip("dolfinx")

OMEGA = 1.0
QUARTER = 0.5 * np.pi / OMEGA
LAM, PSI = 0.77, 0.31  # r_g = 0.5; they do not act where D = 0


def _square(comm, n: int):
    from dolfinx import mesh

    return mesh.create_rectangle(comm, [np.array([-1.0, -1.0]), np.array([1.0, 1.0])], [n, n])


def _exact(x, t, rotate: bool, center=(0.4, 0.0), radius=0.5, amplitude=0.9):
    """The rotated (rotate=True) or only transported field at time t (a UFL Constant), in UFL."""
    import ufl

    c, s = ufl.cos(OMEGA * t), ufl.sin(OMEGA * t)
    xr = ufl.as_vector([c * x[0] + s * x[1], -s * x[0] + c * x[1]])  # R(ωt)ᵀ x
    r2 = (xr[0] - center[0]) ** 2 + (xr[1] - center[1]) ** 2
    a = ufl.min_value(amplitude * ufl.max_value(1.0 - r2 / radius**2, 0.0) ** 4, 1.0)  # a plateau if > 1
    theta = np.pi / 6 + 2.0 * xr[1] + (OMEGA * t if rotate else 0.0)
    c2, s2 = ufl.cos(2 * theta), ufl.sin(2 * theta)
    return 0.5 * ufl.Identity(2) + 0.5 * a * ufl.as_matrix([[c2, s2], [s2, -c2]])


def _rotation_velocity(msh):
    from dolfinx import fem

    from granular_fem import _compat as C

    V = C.functionspace(msh, C.element("Lagrange", msh, 2, (2,)))
    v = fem.Function(V)
    v.interpolate(lambda x: np.vstack([-OMEGA * x[1], OMEGA * x[0]]))
    return v


def _l2(comm, e):
    import ufl
    from dolfinx import fem
    from mpi4py import MPI

    from granular_fem import _compat as C

    dx = ufl.dx(metadata={"quadrature_degree": 6})
    return np.sqrt(comm.allreduce(fem.assemble_scalar(C.form(ufl.inner(e, e) * dx)), op=MPI.SUM))


def _rotate(
    n: int, steps: int, scheme: str = "sdirk2", comm=None, msh=None, psd="project", petsc_options=None, **kw
):
    """Full equation by Strang splitting; returns (L2 error, max trace defect, PSD points, fabric)."""
    import ufl
    from dolfinx import fem
    from mpi4py import MPI

    from granular_fem import _compat as C
    from granular_fem.fem.advection import FabricAdvection, strang_step
    from granular_fem.fem.fabric_field import FabricField

    comm = comm or MPI.COMM_WORLD
    msh = msh or _square(comm, n)
    x = ufl.SpatialCoordinate(msh)
    t = fem.Constant(msh, C.ScalarType(0.0))
    fabric = FabricField(msh, 1)
    fabric.A.interpolate(C.expression(_exact(x, t, True, **kw), C.interpolation_points(fabric.space), msh))
    fabric.A.x.scatter_forward()
    v = _rotation_velocity(msh)
    fabric.bind_velocity(v)
    L = fabric.velocity_gradient()
    dt = QUARTER / steps
    adv = FabricAdvection(fabric, v, dt, scheme=scheme, psd=psd, petsc_options=petsc_options)
    defect, points = 0.0, 0
    for _ in range(steps):
        d = strang_step(adv, fabric, L, dt, NadlerFabric(LAM, PSI), method="exp")
        defect, points = max(defect, d["trace_defect"]), points + d["psd_points"]
    t.value = QUARTER
    err = _l2(comm, fabric.A - _exact(x, t, True, **kw))
    adv.destroy()
    return err, defect, points, fabric


def _rates(errors, sizes):
    return np.diff(np.log(errors)) / np.diff(np.log(sizes))


def test_solid_body_rotation_converges_at_second_order():
    # space and time refined together (Courant number ~ 2): DG1 + SDIRK2 → order 2
    ns, steps = [12, 24, 48], [6, 12, 24]
    runs = [_rotate(n, s) for n, s in zip(ns, steps, strict=True)]
    errors = [r[0] for r in runs]
    rates = _rates(errors, [1 / n for n in ns])
    print("rotation, sdirk2: n", ns, "steps", steps, "L2 errors", errors, "rates", rates)
    assert np.all(rates > 1.8), (errors, rates)
    assert errors[-1] < 4e-3
    for _, defect, _, fabric in runs:
        assert defect < 1e-12  # tr A = 1 kept by the linear transport itself (before renormalising)
        A = fabric.values()
        assert np.abs(np.einsum("nii->n", A) - 1.0).max() < 1e-14
        assert np.allclose(A, np.swapaxes(A, 1, 2), atol=0, rtol=0)
        assert np.linalg.eigvalsh(A)[:, 0].min() >= -1e-12


BROAD = {"center": (0.1, 0.0), "radius": 0.85}  # the asymptotic range starts at a few steps


@pytest.fixture(scope="module")
def rotation_reference():
    """A mesh and the fine-step (128 steps of SDIRK2) solution on it, shared by the time-order tests."""
    from mpi4py import MPI

    msh = _square(MPI.COMM_WORLD, 12)
    return msh, _rotate(12, 128, "sdirk2", msh=msh, **BROAD)[3].A


@pytest.mark.parametrize(
    "scheme, order, steps",
    [("bdf1", 1.0, [16, 32, 64]), ("cn", 2.0, [4, 8, 16]), ("sdirk2", 2.0, [4, 8, 16])],
)
def test_time_order_of_each_scheme(rotation_reference, scheme, order, steps):
    # fixed mesh: the error against a fine-step solution is the time error alone
    msh, ref = rotation_reference
    errors = [_l2(msh.comm, _rotate(12, s, scheme, msh=msh, **BROAD)[3].A - ref) for s in steps]
    rates = -_rates(errors, steps)
    print(f"time order {scheme}: steps {steps}, errors {errors}, rates {rates}")
    assert np.all(rates > order - 0.2), (errors, rates)


def _cellular(steps: int, splitting: str, msh, t_end: float = 0.5):
    """Cellular flow on [0, 1]² (v·n = 0 on the walls), D ≠ 0: transport and source do not commute."""
    import ufl
    from dolfinx import fem

    from granular_fem import _compat as C
    from granular_fem.fem.advection import FabricAdvection, lie_step, strang_step
    from granular_fem.fem.fabric_field import FabricField

    V = C.functionspace(msh, C.element("Lagrange", msh, 2, (2,)))
    v = fem.Function(V)
    v.interpolate(
        lambda x: np.vstack(
            [np.sin(np.pi * x[0]) * np.cos(np.pi * x[1]), -np.cos(np.pi * x[0]) * np.sin(np.pi * x[1])]
        )
    )
    x = ufl.SpatialCoordinate(msh)
    fabric = FabricField(msh, 1)
    a = 0.6 * ufl.sin(np.pi * x[0]) * ufl.sin(np.pi * x[1])
    th = 0.5 + x[0]
    c2, s2 = ufl.cos(2 * th), ufl.sin(2 * th)
    A0 = 0.5 * ufl.Identity(2) + 0.5 * a * ufl.as_matrix([[c2, s2], [s2, -c2]])
    fabric.A.interpolate(C.expression(A0, C.interpolation_points(fabric.space), msh))
    fabric.bind_velocity(v)
    L = fabric.velocity_gradient()
    dt = t_end / steps
    adv = FabricAdvection(fabric, v, dt, scheme="sdirk2")
    step = {"strang": strang_step, "lie": lie_step}[splitting]
    for _ in range(steps):
        step(adv, fabric, L, dt, NadlerFabric(LAM, PSI))
    adv.destroy()
    return fabric


@pytest.fixture(scope="module")
def cellular_reference():
    """A 12 x 12 unit square and the 128-step Strang solution of the cellular flow on it."""
    from dolfinx import mesh
    from mpi4py import MPI

    msh = mesh.create_unit_square(MPI.COMM_WORLD, 12, 12)
    return msh, _cellular(128, "strang", msh).A


@pytest.mark.parametrize("splitting, order", [("lie", 1.0), ("strang", 2.0)])
def test_splitting_order_where_transport_and_source_do_not_commute(cellular_reference, splitting, order):
    msh, ref = cellular_reference
    steps = [4, 8, 16]
    errors = [_l2(msh.comm, _cellular(s, splitting, msh).A - ref) for s in steps]
    rates = -_rates(errors, steps)
    print(f"splitting {splitting}: steps {steps}, errors {errors}, rates {rates}")
    assert np.all(rates > order - 0.2), (errors, rates)


def test_time_dependent_inflow_from_the_exact_solution():
    # pure transport of a bump that leaves and re-enters the square: the inflow
    # data are the exact solution, evaluated at the stage times via a time Constant
    import ufl
    from dolfinx import fem
    from mpi4py import MPI

    from granular_fem import _compat as C
    from granular_fem.fem.advection import FabricAdvection
    from granular_fem.fem.fabric_field import FabricField

    comm = MPI.COMM_WORLD
    ns, errors = [12, 24, 48], []
    kw = {"center": (0.75, 0.0), "radius": 0.8}  # part of the bump starts outside, enters at x = 1
    for n in ns:
        msh = _square(comm, n)
        x = ufl.SpatialCoordinate(msh)
        t = fem.Constant(msh, C.ScalarType(0.0))
        fabric = FabricField(msh, 1)
        fabric.A.interpolate(
            C.expression(_exact(x, t, False, **kw), C.interpolation_points(fabric.space), msh)
        )
        steps = n
        adv = FabricAdvection(
            fabric, _rotation_velocity(msh), QUARTER / steps, inflow=_exact(x, t, False, **kw), time=t
        )
        for _ in range(steps):
            d = adv.apply()
            assert d["trace_defect"] < 1e-12
        assert t.value == pytest.approx(QUARTER)
        errors.append(_l2(comm, fabric.A - _exact(x, t, False, **kw)))
        adv.destroy()
    rates = _rates(errors, [1 / n for n in ns])
    print("time-dependent inflow: errors", errors, "rates", rates)
    assert np.all(rates > 1.8), (errors, rates)


def test_zero_velocity_is_the_identity():
    from dolfinx import fem
    from mpi4py import MPI

    from granular_fem import _compat as C
    from granular_fem.fem.advection import ADVECTION_SCHEMES, FabricAdvection
    from granular_fem.fem.fabric_field import FabricField

    msh = _square(MPI.COMM_WORLD, 6)
    fabric = FabricField(msh, 1)
    rng = np.random.default_rng(3)
    X = rng.normal(size=(fabric.num_nodes, 2, 2))
    A = X @ np.swapaxes(X, 1, 2) + 0.1 * np.eye(2)
    fabric.set(A / np.einsum("nii->n", A)[:, None, None])
    A0 = fabric.values()
    zero = fem.Constant(msh, np.zeros(2, dtype=C.ScalarType))
    for scheme in ADVECTION_SCHEMES:
        adv = FabricAdvection(fabric, zero, 0.3, scheme=scheme)
        for _ in range(3):
            d = adv.apply()
        assert d["psd_points"] == 0
        assert np.abs(fabric.values() - A0).max() < 1e-14, scheme
        adv.destroy()


@pytest.mark.parametrize("dim, degree", [(2, 0), (2, 1), (3, 1)])
def test_uniform_fabric_is_transported_exactly_by_a_compressible_velocity(dim, degree):
    # the advective form annihilates constants whatever div v is; inflow = the same fabric
    from dolfinx import fem, mesh
    from mpi4py import MPI

    from granular_fem import _compat as C
    from granular_fem.fem.advection import FabricAdvection
    from granular_fem.fem.fabric_field import FabricField

    comm = MPI.COMM_WORLD
    if dim == 2:
        msh = _square(comm, 8)
        A_in = np.array([[0.8, 0.3], [0.3, 0.2]])
        velocity = lambda x: np.vstack([1.0 + x[0] ** 2, 0.5 - x[0] * x[1]])  # noqa: E731
    else:
        msh = mesh.create_unit_cube(comm, 3, 3, 3)
        A_in = np.array([[0.5, 0.1, 0.05], [0.1, 0.3, -0.1], [0.05, -0.1, 0.2]])
        velocity = lambda x: np.vstack([1.0 + x[0] ** 2, 0.5 - x[0] * x[1], x[2] - 0.3])  # noqa: E731
    V = C.functionspace(msh, C.element("Lagrange", msh, 2, (dim,)))
    v = fem.Function(V)
    v.interpolate(velocity)
    fabric = FabricField(msh, degree)
    fabric.set(np.broadcast_to(A_in, (fabric.num_nodes, dim, dim)))
    for scheme in ("bdf1", "cn", "sdirk2"):
        adv = FabricAdvection(fabric, v, 0.2, scheme=scheme, inflow=A_in)
        for _ in range(3):
            d = adv.apply()
            assert d["trace_defect"] < 1e-13
            assert d["psd_points"] == 0
        assert np.abs(fabric.values() - A_in).max() < 1e-13, scheme
        adv.destroy()


def test_iterative_solver_agrees_with_the_direct_one():
    from mpi4py import MPI

    from granular_fem.fem.advection import ITERATIVE_OPTIONS

    msh = _square(MPI.COMM_WORLD, 12)
    direct = _rotate(12, 6, "sdirk2", msh=msh)
    iterative = _rotate(12, 6, "sdirk2", msh=msh, petsc_options=ITERATIVE_OPTIONS)
    assert iterative[1] < 1e-10  # trace defect: to the Krylov tolerance
    assert _l2(msh.comm, direct[3].A - iterative[3].A) < 1e-10


def test_undershoot_is_projected_and_counted_not_hidden():
    # a plateau of fully aligned (rank-one) fabric with a steep edge: DG1 undershoots there
    from granular_fem.fabric import FabricStepError
    from granular_fem.fem.advection import AdvectionError

    _, defect, points, fabric = _rotate(12, 3, "cn", amplitude=3.0, radius=0.35)
    assert points > 0
    assert defect < 1e-12
    A = fabric.values()
    assert np.linalg.eigvalsh(A)[:, 0].min() >= -1e-12
    assert np.abs(np.einsum("nii->n", A) - 1.0).max() < 1e-14
    # unprojected, the undershoot reaches the exponential source step, which refuses it
    with pytest.raises(FabricStepError, match="PSD cone"):
        _rotate(12, 3, "cn", amplitude=3.0, radius=0.35, psd="report")
    with pytest.raises(AdvectionError, match="PSD cone"):
        _rotate(12, 3, "cn", amplitude=3.0, radius=0.35, psd="raise")


def test_failed_step_leaves_fabric_and_time_untouched():
    # an inflow expression without unit trace: the trace check refuses the step
    import ufl
    from dolfinx import fem
    from mpi4py import MPI

    from granular_fem import _compat as C
    from granular_fem.fabric import FabricError
    from granular_fem.fem.advection import AdvectionError, FabricAdvection
    from granular_fem.fem.fabric_field import FabricField

    msh = _square(MPI.COMM_WORLD, 6)
    t = fem.Constant(msh, C.ScalarType(0.25))
    fabric = FabricField(msh, 1)
    A0 = fabric.values()
    adv = FabricAdvection(fabric, _rotation_velocity(msh), 0.1, inflow=(1 + t) * ufl.Identity(2) / 2, time=t)
    with pytest.raises(AdvectionError, match="tr A") as info:
        adv.apply()
    assert isinstance(info.value, FabricError)  # caught by the transient solver's step halving
    assert np.array_equal(fabric.values(), A0)
    assert t.value == 0.25
    adv.destroy()


def test_invalid_arguments_are_refused():
    from mpi4py import MPI

    from granular_fem.fem.advection import FabricAdvection
    from granular_fem.fem.fabric_field import FabricField

    msh = _square(MPI.COMM_WORLD, 2)
    fabric = FabricField(msh, 1)
    v = _rotation_velocity(msh)
    with pytest.raises(ValueError, match="scheme"):
        FabricAdvection(fabric, v, 0.1, scheme="bdf2")
    with pytest.raises(ValueError, match="unit trace"):
        FabricAdvection(fabric, v, 0.1, inflow=np.eye(2))
    with pytest.raises(ValueError, match="psd"):
        FabricAdvection(fabric, v, 0.1, psd="clip")


@pytest.mark.mpi
def test_parallel_equals_serial():
    from mpi4py import MPI

    world = _rotate(16, 8, comm=MPI.COMM_WORLD)
    serial = _rotate(16, 8, comm=MPI.COMM_SELF)
    assert world[0] == pytest.approx(serial[0], rel=1e-10, abs=1e-14)
    # the fields themselves: component integrals and L2 norms agree
    import ufl

    for i, j in [(0, 0), (0, 1), (1, 1)]:
        norms = [_l2(f.mesh.comm, f.A[i, j]) for f in (world[3], serial[3])]
        assert norms[0] == pytest.approx(norms[1], rel=1e-10)
    del ufl
