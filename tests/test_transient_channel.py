"""The transient solver on the 2-D shear channel.

* Linear start (homogeneous flow): the FE history of A and of the wall
  stress equals the core's 0-D model. With the exponential fabric integrator
  a frozen velocity gradient is integrated exactly, so the agreement is to
  the solver tolerances (Newton and coupling, 1e-10): there is no time
  discretisation error to measure; with explicit Euler inside, the coupled
  scheme shows Euler's order.
* A smooth inhomogeneous start (inertia matters, every point flowing, a
  rate-dependent power-law μ(I) so the problem is well-posed;
  :mod:`granular_fem.verification.smooth_start`): the temporal order of BDF1
  and BDF2 by self-convergence against a small-step solution.
* r_g = 0 carries no fabric and reduces to isotropic μ(I).
* The thesis's "rate" weight started from rest is detected as ill-posed.
* 1 and 2 ranks give the same history.
"""

from __future__ import annotations

import numpy as np
import pytest
from helpers import counter_sheared_strip

from granular_fem.verification.smooth_start import smooth_start, states_at

pytestmark = pytest.mark.fem

pytest.importorskip("dolfinx")


def _history(flow, every=1):
    rows = []

    def record(f, info):
        if f.step_count % every == 0:
            rows.append(
                (f.t, *f.boundary_traction("top"), *(f.fabric.values()[0].ravel() if f.has_fabric else ()))
            )

    flow.run(callback=record)
    return np.array(rows)


def _reference(cfg, t_end, dt, method="exp"):
    from granular_fem.homogeneous import HomogeneousConfig, SimpleShear, run_homogeneous
    from granular_fem.scenes.shear_channel import channel_law

    law, shape = channel_law(cfg)
    return run_homogeneous(
        HomogeneousConfig(
            law,
            shape.fabric_model(),
            SimpleShear(cfg.shear_rate, 2),
            t_end,
            dt,
            wall_pressure=cfg.P_wall,
            method=method,
        )
    )


@pytest.mark.parametrize("nu_weight", ["unit", "rate"])
def test_linear_start_equals_zero_d(nu_weight):
    import warnings

    from granular_fem.fem.transient import TimeStepping
    from granular_fem.scenes.shear_channel import ShearChannel, build_shear_channel

    cfg = ShearChannel(r_g=0.5, ny=4, nx=1, nu_weight=nu_weight)
    t_end, dt = cfg.time_of_strain(2.0), 0.1
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        flow = build_shear_channel(cfg, TimeStepping(dt=dt, t_end=t_end, on_ill_posed="warn"))
        hist = _history(flow)
    ref = _reference(cfg, t_end, dt)
    assert np.allclose(hist[:, 0], ref.t[1:], atol=1e-12)
    err_T12 = np.abs(hist[:, 1] - ref.T[1:, 0, 1])
    err_A = np.abs(hist[:, 3:] - ref.A[1:].reshape(-1, 4)).max(axis=1)
    half = len(hist) // 2
    # up to strain 1 the FE history is the 0-D one to the solver tolerances (1e-10)
    assert err_T12[:half].max() < 1e-10 and err_A[:half].max() < 1e-9
    assert np.abs(hist[:, 2] - ref.T[1:, 1, 1])[:half].max() < 1e-9  # wall T22 = -P_wall
    assert hist[-1, 3] > 0.75  # the fabric aligned (A11 -> 0.8244 at steady state)
    # the rate mechanism (dτ/dγ̇ < 0) is named apart from the construction-time notice that a
    # rate-independent μ is ill-posed for oblique waves (shown once per process: test_quiet_output)
    ill = [w for w in caught if "dτ/dγ̇ < 0" in str(w.message)]
    assert not any("dτ/dγ̇" in str(w.message) and "rate-independent: in 2-D" in str(w.message) for w in caught)
    if nu_weight == "unit":
        assert not ill
        assert err_T12.max() < 1e-10 and err_A.max() < 1e-9
    else:
        # the "rate" weight is ill-posed even here: round-off departures from the
        # homogeneous state grow exponentially (hidden by the homogeneous start)
        assert ill
        assert err_T12[-1] > 100 * max(err_T12[:half].max(), 1e-14)


def test_coupled_scheme_keeps_the_integrator_order():
    """With explicit Euler inside, the FE fabric error against the exact 0-D solution is O(dt)."""
    from granular_fem.fem.transient import TimeStepping
    from granular_fem.scenes.shear_channel import ShearChannel, build_shear_channel

    cfg = ShearChannel(r_g=0.5, ny=2, nx=1)
    t_end = cfg.time_of_strain(1.0)
    exact = _reference(cfg, t_end, t_end / 4).A[-1]
    errors = []
    dts = [t_end / 8, t_end / 16, t_end / 32]
    for dt in dts:
        flow = build_shear_channel(cfg, TimeStepping(dt=dt, t_end=t_end, fabric_method="euler"))
        flow.run()
        errors.append(np.abs(flow.fabric.values()[0] - exact).max())
    rates = np.diff(np.log(errors)) / np.diff(np.log(dts))
    assert np.all(np.abs(rates - 1.0) < 0.15), (errors, rates)


def test_spheres_carry_no_fabric_and_give_mu_p():
    from granular_fem.fem.transient import TimeStepping
    from granular_fem.scenes.shear_channel import ShearChannel, build_shear_channel

    cfg = ShearChannel(r_g=0.0, ny=4, nx=1)
    flow = build_shear_channel(cfg, TimeStepping(dt=0.25, t_end=cfg.time_of_strain(1.0)))
    assert flow.fabric is None
    hist = _history(flow)
    # isotropic law in plane shear: tau22 = 0, so p = P_wall and T12 = mu_s P_wall sqrt(2) D12/|D|_delta
    g = cfg.shear_rate
    T12 = cfg.mu_s * cfg.P_wall * np.sqrt(2.0) * (g / 2) / np.sqrt(g**2 / 2 + cfg.delta**2)
    assert np.allclose(hist[:, 1], T12, rtol=1e-9)
    assert np.allclose(hist[:, 2], -cfg.P_wall, rtol=1e-9)


@pytest.mark.parametrize("scheme, order", [("bdf1", 1.0), ("bdf2", 2.0)])
def test_bdf_order_on_a_smooth_inhomogeneous_transient(scheme, order):
    t_end = 0.4
    ref = smooth_start("bdf2", t_end / 128, t_end).velocity().x.array
    dts = [t_end / 4, t_end / 8, t_end / 16]
    errors = [np.abs(smooth_start(scheme, dt, t_end).velocity().x.array - ref).max() for dt in dts]
    rates = np.diff(np.log(errors)) / np.diff(np.log(dts))
    assert np.all(rates > order - 0.2), (errors, rates)


def test_bdf2_fabric_order_on_the_smooth_transient():
    """The coupled update is second order in the fabric too, once the initial layer is behind.

    From the raw initial data the fabric's BDF2 order is about 1.2 (docs/benchmarks.md
    section 3): the stiff initial layer near the walls (time scales of 1e-4 to 1e-3 s,
    far below these steps) is stepped over by the first step; the L-stable BDF2
    velocity forgets that step's error (5-fold smaller by t = 0.1), but the fabric,
    which integrates L and relaxes only at the rate ψ|D|, keeps it (82 % of its error
    at t = 0.1 is already there after the first step of Δt = t_end/32). Started from a
    state past the layer (t = 0.05), the same scheme (BDF1 first step included)
    converges at order 2 in the velocity and > 1.8 in the fabric (measured: 2.02,
    2.02; 1.86, 1.94).
    """
    t_end = 0.4
    relaxed = smooth_start("bdf2", t_end / 256, 0.05)
    horizon = relaxed.t + 0.2
    ref = smooth_start("bdf2", t_end / 512, horizon, relaxed_from=relaxed)
    dts = [t_end / 16, t_end / 32, t_end / 64]
    runs = [smooth_start("bdf2", dt, horizon, relaxed_from=relaxed) for dt in dts]
    e_v = [np.abs(r.velocity().x.array - ref.velocity().x.array).max() for r in runs]
    e_A = [np.abs(r.fabric.values() - ref.fabric.values()).max() for r in runs]
    rates_v = np.diff(np.log(e_v)) / np.diff(np.log(dts))
    rates_A = np.diff(np.log(e_A)) / np.diff(np.log(dts))
    assert np.all(rates_v > 1.8), (e_v, rates_v)
    assert np.all(rates_A > 1.8), (e_A, rates_A)

    # from the raw initial data: the fabric keeps the first step's error, the velocity forgets it
    t1, t_short = t_end / 32, 0.1
    ref_states = states_at("bdf2", t_end / 1024, t_short, (t1, t_short))
    states = states_at("bdf2", t1, t_short, (t1, t_short))
    e_A1, e_Aend = (np.abs(states[t][1] - ref_states[t][1]).max() for t in (t1, t_short))
    e_v1, e_vend = (np.abs(states[t][0] - ref_states[t][0]).max() for t in (t1, t_short))
    assert e_A1 > 0.7 * e_Aend, (e_A1, e_Aend)
    assert e_vend < 0.3 * e_v1, (e_v1, e_vend)
    raw = [
        np.abs(states_at("bdf2", dt, t_short, (t_short,))[t_short][1] - ref_states[t_short][1]).max()
        for dt in dts
    ]
    rates_raw = np.diff(np.log(raw)) / np.diff(np.log(dts))
    assert np.all((rates_raw > 1.0) & (rates_raw < 1.5)), (raw, rates_raw)


def test_rate_weight_from_rest_is_detected_as_ill_posed():
    from granular_fem.fem.transient import IllPosedError, TimeStepping
    from granular_fem.scenes.shear_channel import ShearChannel, build_shear_channel

    cfg = ShearChannel(r_g=0.5, ny=8, nx=1, start="rest", nu_weight="rate")
    flow = build_shear_channel(cfg, TimeStepping(dt=0.05, t_end=cfg.time_of_strain(1.0)))
    with pytest.raises(IllPosedError, match="ill-posed"):
        flow.run()
    # nothing non-finite was left in the solution
    assert np.all(np.isfinite(flow.w.x.array))


def test_rate_weight_failure_names_the_lost_confinement():
    """In warn mode Newton fails at the walls; the message says why (τ outgrows p there)."""
    import warnings

    from granular_fem.fem.transient import IllPosedError, TimeStepping
    from granular_fem.scenes.shear_channel import ShearChannel, build_shear_channel

    cfg = ShearChannel(r_g=0.5, ny=8, nx=1, start="rest", nu_weight="rate")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        flow = build_shear_channel(
            cfg, TimeStepping(dt=0.05, t_end=cfg.time_of_strain(1.0), on_ill_posed="warn")
        )
        with pytest.raises(
            IllPosedError, match=r"largest principal deviatoric stress reached [0-9.]+ p"
        ) as info:
            flow.run()
    ratio = float(str(info.value).split("stress reached ")[1].split(" p")[0])
    assert ratio >= 1.0  # a non-compressive principal stress: tension the grains cannot carry
    assert flow._diag.confinement()[0] == pytest.approx(ratio, rel=1e-2)


def test_unit_weight_growth_is_reported_once():
    """Round-off growth without the rate mechanism (fabric softening) warns once; the run continues."""
    import warnings

    from granular_fem.fem.transient import TimeStepping
    from granular_fem.scenes.shear_channel import ShearChannel, build_shear_channel

    cfg = ShearChannel(r_g=0.5, ny=16, nx=2, nu_weight="unit")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        flow = build_shear_channel(cfg, TimeStepping(dt=0.1, t_end=cfg.time_of_strain(3.5)))
        flow.run()
    growth = [w for w in caught if "grid-scale growth" in str(w.message)]
    assert len(growth) == 1
    rough = [h.roughness for h in flow.history]
    assert rough[-1] > 1e-3 > 100 * min(rough)  # it grew from round-off past the threshold
    assert flow.t == pytest.approx(cfg.time_of_strain(3.5))


@pytest.mark.mpi
def test_parallel_history_equals_serial():
    from mpi4py import MPI

    from granular_fem.fem.transient import TimeStepping
    from granular_fem.scenes.shear_channel import ShearChannel, build_shear_channel

    cfg = ShearChannel(r_g=0.5, ny=8, nx=2, start="linear", reversal_strain=None)
    runs = []
    for comm in (MPI.COMM_WORLD, MPI.COMM_SELF):
        flow = build_shear_channel(cfg, TimeStepping(dt=0.1, t_end=cfg.time_of_strain(1.0)), comm=comm)
        runs.append(_history(flow)[:, :3])
    assert np.abs(runs[0] - runs[1]).max() < 1e-10


def test_negative_dissipation_is_reported_with_its_location():
    """A law with eta < -1/2 (allowed explicitly) dissipates negatively: the run says so."""
    import warnings

    from granular_fem.fem.transient import TimeStepping
    from granular_fem.friction import ConstantFriction
    from granular_fem.shape import GrainShape
    from granular_fem.stress import StressLaw

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        law = StressLaw.thesis_2d(ConstantFriction(0.4), 1.0, -0.9, delta=1e-3, allow_non_dissipative=True)
    stepping = TimeStepping(dt=0.2, t_end=3.0)
    flow = counter_sheared_strip(law, GrainShape(0.5), stepping, width=0.25, height=2.0, ny=4)
    flow.set_initial(velocity=lambda x: np.vstack([1 - x[1], 0 * x[0]]), pressure=0.1)
    with pytest.warns(RuntimeWarning, match="negative dissipation"):
        flow.run()
    assert min(h.min_dissipation for h in flow.history) < 0
    assert len(flow.history[-1].min_dissipation_at) == 2
