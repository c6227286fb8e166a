"""The project's 2-D DEM data (benchmarks/dem/shear_cell_2d.py) and the 2-D calibration fitted to them.

The shipped table is checked for what the schema and the physics demand (dim = 2, T22 = -1,
standard errors, positive pressure, grains in the plane, a stationarity flag consistent
with its trend test); the calibration is checked to reproduce the parameter sets shipped in
granular_fem.parameters; a tiny case runs through Yade when it is installed.
"""

from __future__ import annotations

import importlib.util
import json
import math
import shutil
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from granular_fem.calibration_2d import DEM_2D_CSV, DEM_2D_STATS_CSV, calibrate_2d, load_dem_2d, products
from granular_fem.friction import ConstantFriction
from granular_fem.parameters import CALIBRATED_2D, CALIBRATED_2D_FRICTION, CALIBRATED_2D_FRICTIONLESS
from granular_fem.stress import cauchy_stress, is_dissipative

DEM_DIR = Path(__file__).resolve().parent.parent / "benchmarks" / "dem"


def _module(name: str):
    sys.path.insert(0, str(DEM_DIR))
    spec = importlib.util.spec_from_file_location(f"dem_{name}", DEM_DIR / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    return mod


def _stats_rows() -> list[dict[str, str]]:
    lines = [ln for ln in DEM_2D_STATS_CSV.read_text().splitlines() if ln and not ln.startswith("#")]
    head = lines[0].split(",")
    return [dict(zip(head, ln.split(","), strict=True)) for ln in lines[1:]]


def test_shipped_2d_table_has_the_schema_and_standard_errors():
    states = load_dem_2d(DEM_2D_CSV)
    shapes = {(s.mu_p, s.r_g) for s in states}
    assert {r for _, r in shapes} == {0.0, 0.2, 0.5}
    for mu_p, r_g in shapes:
        n_I = len({s.I for s in states if (s.mu_p, s.r_g) == (mu_p, r_g)})
        assert n_I >= 3, f"mu_p = {mu_p}, r_g = {r_g}: {n_I} inertial numbers"
    # mu_p = 0.4 (Trulsson's friction) only for disks and r_g = 0.5
    assert {s.mu_p for s in states} == {0.0, 0.4, 0.5}
    assert {s.r_g for s in states if s.mu_p == 0.4} == {0.0, 0.5}
    for s in states:
        assert s.dim == 2 and s.T33 is None
        assert s.T22 == -1.0 and s.pressure_scale == 1.0
        assert 0.0 < s.T12 < 1.0 and s.T11 < 0.0, "positive shear, compressive normal stress"
        assert 1e-3 <= s.I <= 0.2
        for q in ("I", "T11", "T12"):
            assert s.stderr(q) is not None and s.stderr(q) > 0.0
        if s.r_g == 0.0:
            assert s.A is None
        else:
            assert s.A.shape == (2, 2) and np.trace(s.A) == pytest.approx(1.0, abs=1e-6)
            assert s.A[0, 0] > 0.5 and s.A[0, 1] > 0.0, "rods align near the flow direction"
            assert all(s.stderr(q) > 0.0 for q in ("A11", "A12", "A22"))


def test_shipped_2d_stats_pressure_planarity_and_stationarity_flags():
    rows = _stats_rows()
    assert len(rows) == len(load_dem_2d(DEM_2D_CSV))
    for r in rows:
        assert float(r["P"]) == pytest.approx(1.0, abs=0.05), "the controller holds |T22| = P = 1"
        assert float(r["P_se"]) > 0.0 and float(r["mu_se"]) > 0.0
        assert float(r["A33_max"]) < 1e-9, "grains stay in the plane"
        assert abs(float(r["asym_T12_T21"])) < 0.02, "torque balance: T12 = T21 on average"
        assert 0.7 < float(r["phi"]) < 0.92, "area fraction of a dense 2-D flow"
        qs = ("mu", "A11") if r["A11"] else ("mu",)
        steady = all(abs(float(r[f"slope_{q}"])) < 3.182 * float(r[f"slope_{q}_se"]) for q in qs)
        assert r["stationary"] == str(int(steady))


@pytest.mark.parametrize("mu_p", [0.5, 0.0], ids=["mu_p=0.5", "mu_p=0"])
def test_2d_calibration_reproduces_the_stored_parameter_sets(mu_p):
    cal = calibrate_2d(load_dem_2d(DEM_2D_CSV), mu_p)
    friction = CALIBRATED_2D_FRICTION[mu_p]
    assert (cal.friction.mu_s, cal.friction.mu_1, cal.friction.alpha) == pytest.approx(friction, rel=1e-6)
    got, stored = (
        (cal.thesis_parameters(), CALIBRATED_2D) if mu_p else (cal.parameters(), CALIBRATED_2D_FRICTIONLESS)
    )
    assert set(got) == set(stored) == {0.2, 0.5}
    for r_g, (phi, eta, nu) in stored.items():
        assert got[r_g] == pytest.approx((phi, eta, nu), rel=1e-5, abs=1e-7)
        assert nu == eta if mu_p else eta == 0.0, "the thesis's form nu = eta; else the point eta = 0"
        assert is_dissipative(eta, nu, 2) and cal.fits[r_g].dissipative
        assert cal.fits[r_g].se_weighted and math.isfinite(cal.fits[r_g].reduced_chi2)
        # the stored point is the fitted law (the same products)
        p1, p2, _ = products(cal.fits[r_g])
        assert (phi * (1.0 + eta), phi * nu) == pytest.approx((p1, p2), rel=1e-5, abs=1e-6)


def test_2d_law_depends_only_on_the_products():
    """φ(1 + η) and φν set the 2-D stress for every fabric and flow: the canonical point is the same law."""
    cal = calibrate_2d(load_dem_2d(DEM_2D_CSV), 0.0)
    fit = cal.fits[0.5]
    p1, p2, cov = products(fit)
    assert p1 == pytest.approx(fit.phi * (1.0 + fit.eta)) and np.all(np.linalg.eigvalsh(cov) > 0.0)
    rng = np.random.default_rng(3)
    for _ in range(5):
        L = rng.normal(size=(2, 2))
        L -= 0.5 * np.trace(L) * np.eye(2)
        B = rng.normal(size=(2, 2))
        A = B @ B.T / np.trace(B @ B.T)
        T_fit = cauchy_stress(replace(fit.law, friction=ConstantFriction(0.3)), L, A, 1.0)
        T_can = cauchy_stress(replace(cal.law(0.5), friction=ConstantFriction(0.3)), L, A, 1.0)
        assert np.allclose(T_fit, T_can, atol=1e-12)


@pytest.mark.skipif(shutil.which("yade") is None, reason="the yade executable is not installed")
def test_2d_smoke_case_runs_through_yade(tmp_path):
    """60 rods Q = 3, strain 0.2: the grains stay in the plane and the normal stress is held."""
    rc = _module("run_cases_2d")
    analysis = _module("analysis")
    rc.use_2d_script()
    res = rc.run_cases.run_case(rc.SMOKE, tmp_path)
    d = tmp_path / rc.run_cases.key(rc.SMOKE)
    assert res["status"] == "done", (d / "yade.log").read_text()[-2000:]
    done = json.loads((d / "done.json").read_text())
    assert done["z_spread"] == 0.0 and done["n_grains"] == 60 and done["n_members"] == 7
    s = analysis.load_samples(d / "samples.csv")
    assert np.all(np.isfinite(s["S12"])) and np.max(np.abs(s["A33"])) < 1e-12
    assert np.all(np.abs(s["S13"]) + np.abs(s["S23"]) < 1e-9), "no out-of-plane shear stress"
    r = analysis.steady_state(d, n_blocks=3)
    assert r["P"][0] == pytest.approx(1.0, abs=0.25)
    assert 0.6 < r["phi"][0] < 0.95 and 0.0 < r["mu"][0] < 0.6
    assert math.isclose(r["A11"][0] + r["A22"][0], 1.0, abs_tol=1e-9)
