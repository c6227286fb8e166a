"""The steady 3-D calibration scene (granular_fem/scenes/calibration_box.py, MODEL.md 6.1).

* the synthetic data round trip: the core's fit gives back the generating φ(r_g), η(r_g)
  exactly from noise-free data, and within 4 standard errors (linearised least
  squares with the stated σ) from the shipped noisy file; the μ(I) fit to the
  spheres likewise;
* the structural facts the scene reports: the 3-D law's T11 = T22 (no N1), and
  only φ(1 + 2η/3) for spheres;
* the FE box (quick mode) equals the 0-D calibration to solver tolerance for every
  r_g, on 1 and 2 ranks (verification against the independent 0-D model).
"""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest

from granular_fem.calibration import fit_by_shape, model_stress
from granular_fem.scenes import calibration_box as cb
from granular_fem.verification import synthetic_dem as GEN

PARAMS = GEN.SyntheticParameters()


def _standard_errors(law_of, theta, states, sigma, weights=(3.0, 1.0, 1.0)):
    """σ of the weighted least-squares estimate of θ for independent noise σ on T11, T12, T33 (linearised)."""
    a, b, k = weights
    w = np.tile([b, a, k], len(states))

    def m(th):
        stresses = [model_stress(law_of(th), s) for s in states]
        return np.concatenate([[T[0, 0], T[0, 1], T[2, 2]] for T in stresses])

    h = 1e-6
    G = np.column_stack(
        [(m(theta + h * e) - m(theta - h * e)) / (2 * h) for e in np.eye(len(theta))]
    )  # d model / d θ
    JtWJ = G.T @ (w[:, None] * G)
    inv = np.linalg.inv(JtWJ)
    cov = sigma**2 * inv @ (G.T @ (w[:, None] ** 2 * G)) @ inv
    return np.sqrt(np.diag(cov))


def test_synthetic_file_is_what_the_generator_writes():
    """Regression check: the shipped CSV is reproducible from the stated parameters."""
    text = cb.SYNTHETIC_DEM.read_text()
    assert text == GEN.csv_text()
    assert text.startswith("# SYNTHETIC")
    assert cb.data_source(cb.SYNTHETIC_DEM)["kind"] == "SYNTHETIC"


def test_default_data_is_the_real_dem_file_when_it_exists():
    expected = cb.REAL_DEM if cb.REAL_DEM.exists() else cb.SYNTHETIC_DEM
    assert cb.default_data_file() == expected
    assert cb.CalibrationBox().data_file == expected


def test_noise_free_round_trip_is_exact():
    states = GEN.noiseless_states(PARAMS)
    friction, fitted, shapes = cb.calibrate(cb.CalibrationBox(friction=PARAMS.friction), states)
    assert not fitted
    for r_g, s in shapes.items():
        if r_g == 0.0:  # only φ(1 + 2η/3) is identifiable; the generating η(0) = 0
            assert not s.identifiable and s.law.eta == 0.0
            assert s.law.phi == pytest.approx(PARAMS.phi(0.0), abs=1e-8)
        else:
            assert s.law.phi == pytest.approx(PARAMS.phi(r_g), abs=1e-7)
            assert s.law.eta == pytest.approx(PARAMS.eta(r_g), abs=1e-7)
        np.testing.assert_allclose(s.model[:, 0, 1], [st.T12 for st in s.states], atol=1e-9)
    # the friction fit to the spheres is exact without noise
    mu = cb.fit_friction(states, PARAMS.alpha)
    assert (mu.mu_s, mu.mu_1) == pytest.approx((PARAMS.mu_s, PARAMS.mu_1), abs=1e-10)


def test_noisy_round_trip_within_the_noise():
    states = cb.load_states(cb.CalibrationBox(data=cb.SYNTHETIC_DEM))
    _, _, shapes = cb.calibrate(cb.CalibrationBox(data=cb.SYNTHETIC_DEM, friction=PARAMS.friction), states)
    assert sorted(shapes) == list(PARAMS.r_g)
    for r_g, s in shapes.items():
        if r_g == 0.0:
            theta = np.array([PARAMS.phi(0.0)])
            se = _standard_errors(lambda th, s=s: replace(s.law, phi=th[0]), theta, s.states, PARAMS.sigma)
            assert abs(s.law.phi - theta[0]) < 4 * se[0]
            continue
        theta = np.array([PARAMS.phi(r_g), PARAMS.eta(r_g)])
        se = _standard_errors(
            lambda th, s=s: replace(s.law, phi=th[0], eta=th[1]), theta, s.states, PARAMS.sigma
        )
        assert abs(s.law.phi - theta[0]) < 4 * se[0], (r_g, s.law.phi, theta[0], se[0])
        assert abs(s.law.eta - theta[1]) < 4 * se[1], (r_g, s.law.eta, theta[1], se[1])
        if r_g >= 0.33:  # the data do pin η down for elongated grains (the test is not vacuous)
            assert se[1] < 0.05
    # μ_s, μ_1 from the three sphere states: linear least squares, covariance σ² (MᵀM)⁻¹
    spheres = [s for s in states if s.r_g == 0.0]
    I = np.array([s.I for s in spheres])
    M = np.column_stack([np.ones_like(I), I**PARAMS.alpha])
    se = PARAMS.sigma * np.sqrt(np.diag(np.linalg.inv(M.T @ M)))
    mu = cb.fit_friction(states, PARAMS.alpha)
    assert abs(mu.mu_s - PARAMS.mu_s) < 4 * se[0] and abs(mu.mu_1 - PARAMS.mu_1) < 4 * se[1]


def test_the_3d_law_has_no_n1_so_t11_is_the_deficit():
    """MODEL.md section 7: T11 = T22 for every fitted law and fabric; the data's N1 is left over."""
    result = cb.CalibrationBoxResult(
        cb.CalibrationBox(data=cb.SYNTHETIC_DEM),
        {},
        PARAMS.friction,
        False,
        cb.calibrate(cb.CalibrationBox(data=cb.SYNTHETIC_DEM, friction=PARAMS.friction))[2],
    )
    summary = result.summary()
    for key, s in summary["shapes"].items():
        for row in s["states"]:
            assert row["model"]["T11"] == pytest.approx(-1.0, abs=1e-12)
            expected = PARAMS.n1(float(key))  # the stated N1/P, up to the noise
            assert row["T11_deficit"] == pytest.approx(expected, abs=4 * PARAMS.sigma)


def test_fit_by_shape_on_the_shipped_file_is_fast():
    """The fit is not the slow part of the scene (a few least-squares problems per r_g)."""
    import time

    states = cb.load_states(cb.CalibrationBox(data=cb.SYNTHETIC_DEM))
    t0 = time.perf_counter()
    fits = fit_by_shape(states, PARAMS.law(0.0))
    assert time.perf_counter() - t0 < 10.0
    assert all(f.success for f in fits.values())


def test_config_is_validated():
    with pytest.raises(ValueError, match="periodic"):
        cb.CalibrationBox(linear_solver="iterative")
    with pytest.raises(ValueError, match="fe_states"):
        cb.CalibrationBox(fe_states="some")
    with pytest.raises(ValueError, match="probe_transient"):
        cb.CalibrationBox(probe_transient="some")
    with pytest.raises(ValueError, match="krylov"):
        cb.CalibrationBox(krylov=0)
    with pytest.raises(ValueError, match="two or more"):
        cb.fit_friction([s for s in GEN.noiseless_states(PARAMS) if s.r_g == 0.0][:1])


@pytest.mark.fem
@pytest.mark.mpi
def test_quick_scene_fe_box_equals_the_0d_calibration(mpi_tmp_path):
    pytest.importorskip("dolfinx")
    from mpi4py import MPI

    config = cb.CalibrationBox(data=cb.SYNTHETIC_DEM, n=2, fe_states="one", law="thesis")
    result = cb.run_calibration_box(config, MPI.COMM_WORLD, xdmf_path=mpi_tmp_path / "box.xdmf")
    assert [c.r_g for c in result.cases] == sorted(result.shapes)  # one FE box per r_g
    for c in result.cases:
        assert c.stress_difference < 1e-9, (c.r_g, c.stress_difference)
        assert c.T_fe[1, 1] == pytest.approx(-1.0, abs=1e-9)  # T22 = -P_wall
        assert c.T_fe[0, 0] == pytest.approx(c.T_fe[1, 1], abs=1e-9)  # N1 = 0 on the mesh too
        assert sum(c.newton_iterations) > 1  # it started away from the answer
        if c.r_g == 0.0:
            assert c.fabric_difference is None
        else:
            assert c.fabric_difference < 1e-9
        # the inertial number of the box is the DEM state's
        delta = result.shapes[c.r_g].law.delta
        I = math.sqrt(c.gamma_dot**2 + 2 * delta**2) * result.config.d_g / math.sqrt(c.pressure)
        assert I == pytest.approx(c.I, rel=1e-12)
    summary = json.loads(json.dumps(result.summary(), default=float))
    assert summary["data_source"]["kind"] == "SYNTHETIC"
    assert summary["max_fe_minus_0d"] < 1e-9
    assert (mpi_tmp_path / "box.xdmf").exists()


@pytest.mark.fem
@pytest.mark.mpi
def test_iterative_solver_on_the_box_equals_the_0d_calibration():
    """The "iterative" linear solver (exact velocity on the x-faces) reaches the same state."""
    pytest.importorskip("dolfinx")
    from mpi4py import MPI

    config = cb.CalibrationBox(
        data=cb.SYNTHETIC_DEM, n=3, periodic=False, linear_solver="iterative", law="thesis"
    )
    _, _, shapes = cb.calibrate(config)
    s = shapes[0.5]
    case = cb.solve_box(s.law, s.states[1], config, MPI.COMM_WORLD)
    assert case.stress_difference < 1e-8
    assert case.fabric_difference < 1e-8


@pytest.mark.fem
@pytest.mark.mpi
def test_iterative_krylov_count_regression():
    """Regression check of the iterative defaults (docs/steady_3d_scaling.md) on the perturbed box, n = 4.

    With the Schur sign and the SOR smoother of the current defaults it takes ~35 Krylov
    iterations per Newton iteration; the previous defaults took ~120.
    """
    pytest.importorskip("dolfinx")
    from granular_fem.fem import SolverOptions
    from granular_fem.scenes.sheared_layer import ShearedLayer, build_sheared_layer
    from granular_fem.shape import GrainShape

    law = PARAMS.law(0.5)
    law = replace(law, friction=PARAMS.friction, d_g=0.01)
    cfg = ShearedLayer(dim=3, n=4, periodic=False)
    problem = build_sheared_layer(cfg, law, GrainShape(0.5), SolverOptions(linear_solver="iterative"))
    problem.set_initial(
        velocity=lambda x: np.vstack(
            [
                x[1] + 0.3 * np.sin(np.pi * x[0]) * np.sin(np.pi * x[1]) * np.sin(np.pi * x[2]),
                0 * x[0],
                0 * x[0],
            ]
        )
    )
    solver, krylov = problem.solver, []
    inner = solver.solve

    def counted():
        its = inner()
        krylov.append(solver.snes.getLinearSolveIterations())
        return its

    solver.solve = counted
    result = problem.solve()
    newton = sum(result.newton_iterations)
    assert newton >= 3
    assert sum(krylov) / newton < 60, (krylov, result.newton_iterations)


def _fake_calibrate(eta):
    """calibrate() on the synthetic data, with the elongated shapes' η replaced by ``eta``."""
    real = cb.calibrate

    def fake(config, states=None):
        friction, fitted, shapes = real(config, states)
        for s in shapes.values():
            if s.identifiable:
                s.law = replace(s.law, eta=eta, allow_non_dissipative=eta < -0.75)
        return friction, fitted, shapes

    return fake


@pytest.mark.parametrize("eta", [-0.9, -0.3])
def test_a_failed_fe_box_is_recorded_and_non_dissipative_fits_skip_their_shape(monkeypatch, eta):
    """Every failed box is reported; for η < -3/4 its other states are skipped."""
    pytest.importorskip("dolfinx")
    import warnings

    from mpi4py import MPI

    from granular_fem.fem.solver import SolveError

    calls = []

    def failing_box(law, state, config, comm, out):
        calls.append(state.r_g)
        if law.eta != 0.0:
            raise SolveError("the fabric fixed point did not converge (test)")
        return real_box(law, state, config, comm, out)

    real_box = cb.solve_box
    monkeypatch.setattr(cb, "calibrate", _fake_calibrate(eta))
    monkeypatch.setattr(cb, "solve_box", failing_box)
    lines = []
    config = cb.CalibrationBox(data=cb.SYNTHETIC_DEM, n=2, fe_states="all", law="thesis")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = cb.run_calibration_box(config, MPI.COMM_WORLD, progress=lines.append)
    failed = [c for c in result.cases if c.failure is not None]
    elongated = sorted(r for r, s in result.shapes.items() if s.identifiable)
    n_states = {r: len(s.states) for r, s in result.shapes.items()}
    assert all("test" in c.failure for c in failed)
    if eta < -0.75:
        assert sorted(c.r_g for c in failed) == elongated  # one failure per elongated shape
        assert sorted(r for r in calls if r in elongated) == elongated  # its other states skipped
        assert any("FAILED for the non-dissipative fit" in line for line in lines)
    else:
        assert len(failed) == sum(n_states[r] for r in elongated)  # every state tried and reported
        assert any("FAILED (dissipative law)" in line for line in lines)
        assert all(
            fe["converged"] is False for r in elongated for fe in result.summary()["shapes"][f"{r:g}"]["fe"]
        )
    ok = [c for c in result.cases if c.failure is None]
    assert ok and result.max_stress_difference == max(c.stress_difference for c in ok) < 1e-9
    summary = result.summary()
    assert any(fe["failure"] for s in summary["shapes"].values() for fe in s["fe"])


def test_the_scene_fits_inside_the_exact_bound_and_reports_the_free_fit():
    """On the Yade data the free fits of the long grains have η < -3/4; the scene's default law does not."""
    config = cb.CalibrationBox(data=cb.REAL_DEM, law="thesis")
    _, _, shapes = cb.calibrate(config)
    below = [r for r, s in shapes.items() if s.identifiable and s.unconstrained.eta < -0.75]
    assert below  # the data want η below the bound for some shapes (regression on the data)
    for r, s in shapes.items():
        assert s.dissipative and s.fit.constrained
        if s.identifiable:
            assert s.law.eta >= -0.75 - 1e-12
            # a constraint cannot lower the cost; two minimisations of this flat cost agree only to
            # their own precision (where the bound is inactive they are one minimum: on the 0.11 lane's
            # SciPy the free one stopped 1.1e-9 of the cost above it, parameters 3e-8 apart)
            assert s.fit.cost >= s.unconstrained.cost * (1 - 1e-8)
            assert s.fit.at_bound == (r in below)
    free = cb.calibrate(replace(config, constraint="none"))[2]
    assert all(free[r].law.eta == shapes[r].unconstrained.eta for r in below)


@pytest.mark.fem
def test_box_starts_from_the_0d_fabric_and_the_probe_tells_stable_from_unstable():
    """The box converges from the 0-D fabric, a Newton step after each fabric update; the probe's verdict.

    A weakly anisotropic law (η = -0.05) is a contracting fixed point: the 1e-6 perturbation
    dies out. The constrained fit of r_g = 0.6 (η = -3/4) is not: the deviation grows each
    iteration with a positive multiplier > 1, i.e. the local-equilibrium homogeneous state
    is unstable, which the core's default loop (isotropic start, absolute SNES tolerance)
    never sees.
    """
    config = cb.CalibrationBox(data=cb.REAL_DEM, n=2, probe_iterations=8, law="thesis")
    _, _, shapes = cb.calibrate(config)
    s = shapes[max(r for r in shapes if r < 0.61)]
    state = sorted(s.states, key=lambda t: t.I)[len(s.states) // 2]
    weak = cb.solve_box(replace(s.law, eta=-0.05), state, config)
    # FE = 0-D: the stress to round-off, the fabric to the fixed point's tolerance (change/(1 - gain))
    assert weak.stress_difference < 1e-10 and weak.fabric_difference < 10 * cb.BOX_FABRIC_TOL
    assert weak.fixed_point_converged and weak.fabric_changes[-1] <= cb.BOX_FABRIC_TOL
    assert min(weak.newton_iterations) >= 1  # no fabric update absorbed by the SNES tolerance
    assert weak.fixed_point_stable and weak.fixed_point_gain < 1.0
    assert weak.probe_deviations[-1] < 1e-3 * weak.probe_deviations[0]  # it came back
    fit = cb.solve_box(s.law, state, config)
    assert s.law.eta == pytest.approx(-0.75) and fit.stress_difference < 1e-10
    assert fit.fixed_point_stable is False and fit.fixed_point_gain > 1.5 and fit.fixed_point_multiplier > 1.0


def _median_box(config, r_g, eta=None):
    """The box at the median-I state of the shape nearest ``r_g`` (its law's η replaced by ``eta``)."""
    from granular_fem.material import Material
    from granular_fem.shape import GrainShape

    _, _, shapes = cb.calibrate(config)
    s = shapes[min(shapes, key=lambda r: abs(r - r_g))]
    law = s.law if eta is None else replace(s.law, eta=eta)
    state = sorted(s.states, key=lambda t: t.I)[len(s.states) // 2]
    problem = cb.build_calibration_box(config, Material.of_shape(law, GrainShape(state.r_g)), state)
    _, gamma_w = cb.box_rate(law, state, config.P_wall)
    return problem, law, state, abs(gamma_w)


# serial values of the transient probe at r_g = 0.6, median I, n = 2, 12 Krylov steps (regression:
# the 2-rank run must give them too; docs/validation.md checks the method against a long march)
TRANSIENT_GROWTH = {"unstable": 0.52068455, "weak": -0.28831406}


@pytest.mark.fem
@pytest.mark.mpi
def test_pseudo_time_fallback_converges_and_the_transient_probe_measures_the_growth():
    """Where the local fixed point does not settle, the pseudo-time march gives the steady fabric.

    Forced here (no local iteration) at the r_g = 0.6 fit (η = -3/4): the march from the
    homogeneous flow at the 0-D fabric passes its steady-state test, the stress equals the 0-D
    model's to round-off. The transient probe (Arnoldi on the linearised BDF1 step) finds a
    growing mode there (the steady state is unstable under the coupled dynamics), and none for
    the weakly anisotropic law (η = -0.05); the rates are those of the serial run on any ranks.
    """
    pytest.importorskip("dolfinx")
    from mpi4py import MPI

    config = cb.CalibrationBox(data=cb.REAL_DEM, n=2, law="thesis")
    problem, law, state, rate = _median_box(config, 0.6)
    fixed = cb.box_fixed_point(problem, max_it=0)
    assert fixed.method == "pseudo_time" and fixed.converged and fixed.pseudo_time_steps >= 1
    assert fixed.failure is None and min(fixed.newton_iterations) >= 1
    T_0d = model_stress(law, state, gamma_dot=rate)
    assert np.abs(problem.mean_stress() / config.P_wall - T_0d).max() < 1e-10
    A = problem.fabric.values()[: problem.fabric.num_owned]
    A0 = np.asarray(
        problem.material.fabric.steady(np.array([[0, state.shear_sign * rate, 0], [0, 0, 0], [0, 0, 0]]))
    )
    deviation = MPI.COMM_WORLD.allreduce(float(np.abs(A - A0).max()), op=MPI.MAX)
    assert deviation < 1e-9
    unstable = cb.probe_transient(problem, rate, krylov=12)
    assert unstable.failure is None and unstable.steps == 13
    assert unstable.stable is False and unstable.growth_rate > 0.1 and unstable.residual < 0.1
    problem.solver.destroy()
    weak_problem, _, _, weak_rate = _median_box(config, 0.6, eta=-0.05)
    assert cb.box_fixed_point(weak_problem).method == "local"
    weak = cb.probe_transient(weak_problem, weak_rate, krylov=12)
    assert weak.stable is True and weak.growth_rate < 0.0
    weak_problem.solver.destroy()
    assert unstable.growth_rate == pytest.approx(TRANSIENT_GROWTH["unstable"], rel=1e-4)
    assert weak.growth_rate == pytest.approx(TRANSIENT_GROWTH["weak"], rel=1e-4)


def test_the_scene_default_law_is_the_aic_choice_and_keeps_the_thesis_fit_beside_it():
    """CalibrationBox() runs the law of least AIC among the admissible laws well-posed at the states.

    On the Yade data at μ_p = 0 that is the potential law for every elongated shape
    (docs/calibration.md section 7; a regression on the data); the thesis-law fit is the
    same as with law="thesis", and spheres keep the isotropic law.
    """
    from granular_fem.calibration.n1_laws import fit_n1_law
    from granular_fem.n1_stress import N1StressLaw

    _, _, shapes = cb.calibrate(cb.CalibrationBox(data=cb.REAL_DEM))
    friction, _, thesis = cb.calibrate(cb.CalibrationBox(data=cb.REAL_DEM, law="thesis"))
    for r, s in shapes.items():
        assert s.law == thesis[r].law and thesis[r].box_law is thesis[r].law
        if not s.identifiable:
            assert s.box_law is s.law and s.n1_fit is None
            continue
        assert s.variant == ("potential", "admissible")
        assert isinstance(s.box_law, N1StressLaw) and s.box_law.form == "potential"
        assert s.box_admissible and s.box_law.dissipation_margin >= 0.0 and s.n1_fit.well_posed_states
        assert s.n1_fit.objective < thesis[r].fit.objective  # what ν buys, per shape
        alone = fit_n1_law(s.states, friction, "potential", check_reachable=False)
        assert (s.box_law.phi, s.box_law.eta, s.box_law.nu) == (alone.phi, alone.eta, alone.nu)
