"""The N1 laws (granular_fem.n1_stress) in the finite-element forms and in the calibration box.

* the FE forms' stress and dissipation of the potential and work-free laws (UFL, with δ
  held by a ``fem.Constant`` as the problems hold it) equal the NumPy law at a point to
  round-off, and the UFL Jacobian of the stress work equals a centred difference of the
  residual;
* the sheared 3-D box with the potential law fitted to the Yade data equals the
  independent 0-D model (stress, fabric, and its N1 ≠ 0) at one DEM state, and the
  box on 2 ranks equals the serial one (each rank also solves it alone).
"""

from __future__ import annotations

import numpy as np
import pytest

from granular_fem.friction import PowerLawFriction
from granular_fem.n1_stress import N1StressLaw, law_cauchy_stress, law_dissipation_density
from granular_fem.stress import StressLaw

pytestmark = pytest.mark.fem

pytest.importorskip("dolfinx")

L0 = np.array([[0.1, 1.3, -0.2], [0.4, -0.3, 0.5], [0.0, -0.6, 0.2]])  # tr L = 0
A0 = np.array([[0.55, 0.18, 0.02], [0.18, 0.27, -0.03], [0.02, -0.03, 0.18]])  # tr A = 1, PD
P0, DELTA = 1.7, 1e-3


def _law(form):
    base = StressLaw(
        PowerLawFriction(0.3, 0.4, 0.4), phi=0.8, eta=-0.6, d_g=0.05, rho_s=2.0, delta=DELTA, dim=3
    )
    return N1StressLaw(base, nu=7.5 if form == "potential" else 0.9, form=form)


def _fields(comm):
    from dolfinx import fem, mesh

    import granular_fem._compat as C

    msh = mesh.create_unit_cube(comm, 1, 1, 1)
    V = C.functionspace(msh, C.element("Lagrange", msh, 1, (3,)))  # v = L x is exact in P1
    v = fem.Function(V)
    v.interpolate(lambda x: L0 @ x)
    Q = C.functionspace(msh, C.element("Lagrange", msh, 1))
    p = fem.Function(Q)
    p.x.array[:] = P0
    T = C.functionspace(msh, C.element("DG", msh, 0, (3, 3)))
    A = fem.Function(T)
    A.interpolate(lambda x: np.tile(A0.reshape(9, 1), (1, x.shape[1])))
    return msh, V, v, p, A


@pytest.mark.parametrize("form", ["potential", "work_free"])
def test_fe_stress_and_dissipation_equal_the_numpy_law(form):
    from dolfinx import fem
    from mpi4py import MPI

    import granular_fem._compat as C
    from granular_fem.fem import forms
    from granular_fem.fem.output import dissipation_field

    law = _law(form)
    msh, _, v, p, A = _fields(MPI.COMM_SELF)
    delta = fem.Constant(msh, C.ScalarType(DELTA))
    T = forms.cauchy_stress(law, v, p, A, delta, 1e-12)
    X = np.array([[0.25, 0.25, 0.25]])
    cells = np.arange(msh.topology.index_map(3).size_local, dtype=np.int32)
    T_fe = C.eval_expression(C.expression(T, X, msh), msh, cells).reshape(-1, 3, 3)
    diss = dissipation_field(law, v, p, A, delta, 1e-12)
    d_fe = C.eval_expression(C.expression(diss, X, msh), msh, cells).ravel()
    T_np = law_cauchy_stress(law, L0, A0, P0)
    assert abs(T_np[0, 0] - T_np[1, 1]) > 0.05  # an N1 ≠ 0 to compare
    np.testing.assert_allclose(T_fe, np.broadcast_to(T_np, T_fe.shape), rtol=0, atol=1e-13)
    np.testing.assert_allclose(d_fe, law_dissipation_density(law, L0, A0, P0), rtol=1e-13)
    assert float(np.einsum("ij,ij", T_np, 0.5 * (L0 + L0.T))) == pytest.approx(d_fe[0], rel=1e-13)


@pytest.mark.parametrize("form", ["potential", "work_free"])
def test_ufl_jacobian_of_the_stress_work_equals_a_centred_difference(form):
    import ufl
    from dolfinx import fem
    from mpi4py import MPI

    import granular_fem._compat as C
    from granular_fem.fem import forms

    law = _law(form)
    msh, V, v, p, A = _fields(MPI.COMM_SELF)
    delta = fem.Constant(msh, C.ScalarType(DELTA))
    w = ufl.TestFunction(V)
    dx = ufl.dx(domain=msh, metadata={"quadrature_degree": 1})  # grad v is constant per cell
    F = forms.stress_work(forms.cauchy_stress(law, v, p, A, delta, 1e-12), w, dx)
    J = C.form(ufl.derivative(F, v))
    Fc = C.form(F)
    rng = np.random.default_rng(3)
    dv = fem.Function(V)
    dv.x.array[:] = rng.standard_normal(dv.x.array.size)
    mat = C.create_matrix(J)
    C.assemble_matrix(mat, J, [])
    mat.assemble()
    Jdv = mat.createVecLeft()
    mat.mult(C.petsc_vec(dv), Jdv)

    def residual(shift):
        v0 = v.x.array.copy()
        v.x.array[:] = v0 + shift * dv.x.array
        b = mat.createVecLeft()
        C.assemble_vector(b, Fc)
        v.x.array[:] = v0
        return b.getArray().copy()

    eps = 1e-6
    fd = (residual(eps) - residual(-eps)) / (2 * eps)
    assert np.all(np.isfinite(Jdv.getArray()))
    np.testing.assert_allclose(Jdv.getArray(), fd, atol=1e-6 * np.abs(fd).max())


@pytest.mark.mpi
def test_potential_law_box_equals_the_0d_model_and_serial():
    from mpi4py import MPI

    from granular_fem.calibration import model_stress
    from granular_fem.scenes import calibration_box as cb

    config = cb.CalibrationBox(data=cb.REAL_DEM, n=2, law="potential", probe_fixed_point=False)
    _, _, shapes = cb.calibrate(config)
    s = shapes[0.2]
    assert isinstance(s.box_law, N1StressLaw) and s.box_law.form == "potential" and s.box_admissible
    assert s.n1_fit is not None and s.n1_fit.well_posed_states
    state = sorted(s.states, key=lambda t: t.I)[len(s.states) // 2]
    case = cb.solve_box(s.box_law, state, config, MPI.COMM_WORLD)
    assert case.failure is None and case.fixed_point_converged
    # FE = 0-D: the stress to round-off, the fabric to the fixed point's tolerance
    assert case.stress_difference < 1e-10 and case.fabric_difference < 10 * cb.BOX_FABRIC_TOL
    assert case.T_fe[1, 1] == pytest.approx(-1.0, abs=1e-10)
    T_0d = model_stress(s.box_law, state)  # the fit's own model at this state: the box's reference
    np.testing.assert_allclose(case.T_0d, T_0d, atol=1e-12)
    assert case.T_fe[0, 0] - case.T_fe[1, 1] > 0.05  # N1 > 0 on the mesh, as in the DEM
    if MPI.COMM_WORLD.size > 1:
        alone = cb.solve_box(s.box_law, state, config, MPI.COMM_SELF)
        np.testing.assert_allclose(case.T_fe, alone.T_fe, rtol=0, atol=1e-11)
        assert case.newton_iterations == alone.newton_iterations
