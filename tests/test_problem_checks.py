"""Problem checks before any solve (granular_fem.fem.checks), the fabric check, NumPy scalars.

Each case was accepted before (and failed late, in Newton, or silently gave an
arbitrary answer); now it is refused when the problem is built, with the
cause named. The refusals come before any form is compiled, so these tests
are fast.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from granular_fem.validate import fabric, finite_vector, index, is_real

# -- mesh-free ------------------------------------------------------------------


@pytest.mark.parametrize("value", [np.float32(0.5), np.float64(0.5), np.int64(2), 3, 0.25])
def test_numpy_scalars_are_real(value):
    assert is_real(value)


@pytest.mark.parametrize("value", [True, np.bool_(True), "1", None, 1j, [1.0]])
def test_non_reals_are_not(value):
    assert not is_real(value)


def test_index_and_vector_checks():
    assert index("Owner", "k", np.int64(1), 2) == 1
    with pytest.raises(ValueError, match=r"out of range; valid: 0\.\.1"):
        index("Owner", "k", 5, 2)
    with pytest.raises(ValueError, match="integer index"):
        index("Owner", "k", 0.5, 2)
    assert finite_vector("Owner", "v", (np.float32(1), 2), (2,)).tolist() == [1.0, 2.0]
    with pytest.raises(ValueError, match="NaN or Inf"):
        finite_vector("Owner", "v", (math.nan, 0.0), (2,))
    with pytest.raises(ValueError, match="3 entries; it needs 2"):
        finite_vector("Owner", "v", (0.0, 0.0, 1.0), (2,))


def test_numpy_scalars_accepted_by_configurations():
    """np.float32 / np.int64 are accepted wherever a float or int is (GrainShape said 'outside (-1, 1)')."""
    from granular_fem.shape import GrainShape

    assert GrainShape(np.float32(0.5)).lam == pytest.approx(GrainShape(0.5).lam, rel=1e-7)
    assert GrainShape(np.float64(0.25)) == GrainShape(0.25)
    with pytest.raises(ValueError, match="outside"):
        GrainShape(np.float32(1.5))
    pytest.importorskip("dolfinx")
    from granular_fem.fem import NormalStress
    from granular_fem.fem.transient import TimeStepping

    st = TimeStepping(dt=np.float32(0.1), t_end=np.int64(1), fabric_substeps=np.int64(2))
    assert st.t_end == 1 and st.fabric_substeps == 2
    assert NormalStress("top", np.float32(2.0)).P == 2.0


def test_homogeneous_and_dem_configurations_take_numpy_scalars():
    from granular_fem.friction import ConstantFriction
    from granular_fem.homogeneous import HomogeneousConfig, SimpleShear
    from granular_fem.shape import GrainShape
    from granular_fem.stress import StressLaw

    cfg = HomogeneousConfig(
        law=StressLaw(ConstantFriction(0.4)),
        fabric=GrainShape(0.5).fabric_model(),
        flow=SimpleShear(np.float32(1.0)),
        t_end=np.float32(1.0),
        dt=np.float64(0.1),
        pressure=np.float32(2.0),
        substeps=np.int64(1),
    )
    assert cfg.dt == pytest.approx(0.1)


@pytest.mark.parametrize(
    ("A", "match"),
    [
        (np.eye(2), "tr A ≠ 1"),
        (np.array([[1.2, 0.0], [0.0, -0.2]]), "positive semi-definite"),
        (np.array([[0.5, 0.1], [0.0, 0.5]]), "symmetric"),
        (np.array([[np.nan, 0.0], [0.0, 0.5]]), "NaN"),
        (np.eye(3) / 3, "shape"),
    ],
)
def test_fabric_check_refuses(A, match):
    with pytest.raises(ValueError, match=match):
        fabric("set_initial", A, 2)


def test_fabric_check_names_the_point_and_accepts_fabrics():
    A = np.broadcast_to(np.eye(2) / 2, (4, 2, 2)).copy()
    assert fabric("x", A, 2).shape == (4, 2, 2)
    assert fabric("x", np.array([[0.9, 0.3], [0.3, 0.1]]), 2).shape == (2, 2)  # eigenvalue 0 (PSD edge)
    A[2] = [[0.7, 0.0], [0.0, 0.7]]
    with pytest.raises(ValueError, match="at point 2 of 4"):
        fabric("x", A, 2)


# -- problems -------------------------------------------------------------------


def _law():
    from granular_fem.friction import PowerLawFriction
    from granular_fem.stress import StressLaw

    return StressLaw.isotropic(PowerLawFriction(0.4, 0.5, 0.4), d_g=0.02, delta=1e-3)


def _square(n=2):
    from mpi4py import MPI

    from granular_fem.fem import rectangle

    return rectangle(MPI.COMM_WORLD, 1.0, 1.0, n, n)


def _steady(conditions, **kwargs):
    from granular_fem.fem import SteadyFlow

    return SteadyFlow(kwargs.pop("domain", None) or _square(), _law(), conditions, **kwargs)


@pytest.mark.fem
@pytest.mark.mpi
def test_channel_without_pressure_datum_is_refused():
    """Periodic channel, both walls fully prescribed: p is arbitrary (6e-4 ... 1e6 Pa before), refused."""
    pytest.importorskip("dolfinx")
    from granular_fem.fem import Velocity
    from granular_fem.fem.transient import TimeStepping, TransientFlow

    walls = [Velocity("bottom", (0.0, 0.0)), Velocity("top", (1.0, 0.0))]
    periodic = ("right", "left", (-1.0, 0.0))
    with pytest.raises(ValueError, match="no pressure datum.*NormalStress"):
        _steady(walls, periodic=periodic)
    with pytest.raises(ValueError, match="no pressure datum"):
        TransientFlow(_square(), _law(), walls, TimeStepping(dt=0.1, t_end=1.0), periodic=periodic)


@pytest.mark.fem
def test_confined_cavity_and_prescribed_normal_are_refused():
    """A closed cavity; a NormalStress on a wall whose normal velocity is prescribed gives no datum."""
    pytest.importorskip("dolfinx")
    from granular_fem.fem import FreeSlip, NormalStress, Velocity

    walls = [Velocity(name, (0.0, 0.0)) for name in ("left", "right", "bottom")]
    with pytest.raises(ValueError, match="no pressure datum"):
        _steady([*walls, Velocity("top", (1.0, 0.0))], body_force=(0.0, -1.0))
    # the lid's normal component (y) prescribed, its tangential one free: the stress cannot fix p
    with pytest.raises(ValueError, match="no pressure datum"):
        _steady([*walls, Velocity("top", (0.0,), components=(1,)), NormalStress("top", 1.0)])
    with pytest.raises(ValueError, match="no pressure datum"):
        _steady([*walls, FreeSlip("top", 1), NormalStress("top", 1.0)])


@pytest.mark.fem
def test_pressure_datum_found():
    """A free normal velocity (partial Velocity, no condition, curved wall with components) is a datum."""
    pytest.importorskip("dolfinx")
    from mpi4py import MPI

    from granular_fem.fem import NormalStress, Velocity
    from granular_fem.fem.checks import has_pressure_datum

    dom = _square()
    walls = [Velocity(name, (0.0, 0.0)) for name in ("left", "right", "bottom")]
    lid = [Velocity("top", (1.0,), components=(0,)), NormalStress("top", 1.0)]
    assert has_pressure_datum(dom, walls + lid)
    assert has_pressure_datum(dom, walls)  # the top carries no condition: T n = 0
    periodic = ("right", "left", (-1.0, 0.0))
    assert not has_pressure_datum(
        dom, [Velocity("bottom", (0.0, 0.0)), Velocity("top", (0.0, 0.0))], periodic
    )
    from granular_fem.fem.meshes import annulus

    ring = annulus(MPI.COMM_WORLD, R_i=1.0, R_o=1.5, h=0.5)
    # the x component fixed on a circle: the normal velocity is free where n_y != 0
    assert has_pressure_datum(
        ring, [Velocity("inner", (0.0, 0.0)), Velocity("outer", (0.0,), components=(0,))]
    )
    assert not has_pressure_datum(ring, [Velocity("inner", (0.0, 0.0)), Velocity("outer", (0.0, 0.0))])


LID = ("top", (1.0,), (0,))


def _lid_problem(extra):
    from granular_fem.fem import NormalStress, Velocity

    return [Velocity("bottom", (0.0, 0.0)), Velocity(*LID), NormalStress("top", 1.0), *extra]


@pytest.mark.fem
@pytest.mark.parametrize(
    ("extra", "match"),
    [
        (["V", "bottom", (0.5, 0.0)], "component 0 is prescribed twice"),
        (["V", "top", (2.0,), (0,)], "component 0 is prescribed twice"),
        (["F", "bottom", 0, None], None),  # FreeSlip on x = the wall's 0: the same value, accepted
        (["V", "bottom", (math.nan, 0.0)], "NaN or Inf"),
        (["V", "left", (0.0,), (5,)], r"components = 5 is out of range; valid: 0\.\.1"),
        (["V", "left", (0.0, 0.0), (0, 0)], "lists a component twice"),
        (["V", "left", (0.0, 0.0, 0.0)], "3 entries; it needs 2"),
        (["T", "left", (0.0, math.inf)], "NaN or Inf"),
        (["F", "left", 2, None], r"axis = 2 is out of range"),
    ],
)
def test_bad_conditions_are_refused_before_the_solve(extra, match):
    pytest.importorskip("dolfinx")
    from granular_fem.fem import FreeSlip, Traction, Velocity

    kind, name, value, *comps = extra
    bc = {
        "V": lambda: Velocity(name, value, comps[0] if comps else None),
        "T": lambda: Traction(name, value),
        "F": lambda: FreeSlip(name, value),
    }[kind]()
    if match is None:
        _steady(_lid_problem([bc]))
        return
    with pytest.raises(ValueError, match=match):
        _steady(_lid_problem([bc]))


@pytest.mark.fem
def test_bad_body_force_and_unknown_condition():
    pytest.importorskip("dolfinx")
    with pytest.raises(ValueError, match="body_force: g = .* NaN or Inf"):
        _steady(_lid_problem([]), body_force=(0.0, -math.inf))
    with pytest.raises(ValueError, match="1 entries; it needs 2"):
        _steady(_lid_problem([]), body_force=(1.0,))
    with pytest.raises(TypeError, match="unknown boundary condition"):
        _steady(_lid_problem([("top", 1.0)]))
    with pytest.raises(ValueError, match="slave and master"):
        _steady(_lid_problem([]), periodic=("left", "left", (1.0, 0.0)))


@pytest.mark.fem
def test_nan_from_a_callable_velocity_is_refused():
    pytest.importorskip("dolfinx")
    from granular_fem.fem import Velocity

    def bad(x):
        return np.vstack([np.where(x[1] > 0.99, np.nan, 0.0), 0 * x[0]])

    with pytest.raises(ValueError, match="Velocity on 'top'.*NaN or Inf"):
        _steady([Velocity("bottom", (0.0, 0.0)), Velocity("top", bad)])


@pytest.mark.fem
def test_components_with_one_value_each():
    """Velocity(name, (a, b), components=(0, 2)) in 3-D: component 2 gets b (it got a before)."""
    pytest.importorskip("dolfinx")
    from mpi4py import MPI

    from granular_fem.fem import NormalStress, SteadyFlow, Velocity, box

    dom = box(MPI.COMM_WORLD, (1.0, 1.0, 1.0), (1, 1, 1))
    flow = SteadyFlow(
        dom,
        _law(),
        [Velocity("bottom", (0.0, 0.0, 0.0)), Velocity("top", (0.3, 0.7), (0, 2)), NormalStress("top", 1.0)],
    )
    values = flow.boundary.velocity_values
    assert np.allclose(values["top[0]"].x.array, 0.3) and np.allclose(values["top[2]"].x.array, 0.7)


@pytest.mark.fem
def test_initial_fabric_must_be_a_fabric():
    """set_initial(fabric=...) with tr A = 2 or an eigenvalue < 0 was accepted; now refused."""
    pytest.importorskip("dolfinx")
    from granular_fem.fem.transient import TimeStepping, TransientFlow
    from granular_fem.friction import PowerLawFriction
    from granular_fem.shape import GrainShape
    from granular_fem.stress import StressLaw

    law = StressLaw.thesis_2d(PowerLawFriction(0.4, 0.5, 0.4), phi=1.0, eta=-0.2, d_g=0.02, delta=1e-3)
    flow = TransientFlow(
        _square(1), law, _lid_problem([]), TimeStepping(dt=0.1, t_end=1.0), shape=GrainShape(0.5)
    )
    with pytest.raises(ValueError, match="tr A ≠ 1"):
        flow.set_initial(fabric=np.eye(2))
    with pytest.raises(ValueError, match="positive semi-definite"):
        flow.set_initial(fabric=np.array([[1.1, 0.0], [0.0, -0.1]]))
    flow.set_initial(fabric=np.array([[0.6, 0.1], [0.1, 0.4]]))
    assert np.allclose(flow.fabric.values()[:, 0, 1], 0.1)
