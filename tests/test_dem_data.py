"""The project's own DEM reference data (benchmarks/dem, Yade): schema, sanity, and a smoke run.

The shipped values are checked for what physics and the schema demand (T22 = -1,
0 < μ < 1, tr A = 1, A positive semi-definite, compressive normal stresses, a solid
fraction of a dense flow); they are not compared with an independent reference here
(there is none in reach; docs/dem.md compares them with the literature).
"""

from __future__ import annotations

import importlib.util
import json
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from granular_fem.calibration import DATA_DIR, load_dem_csv

REPO = Path(__file__).resolve().parent.parent
DEM_DIR = REPO / "benchmarks" / "dem"
MAIN_CSV = DATA_DIR / "dem_yade_clumps3d.csv"
STATS_CSV = DATA_DIR / "dem_yade_clumps3d_stats.csv"


def _module(name: str):
    spec = importlib.util.spec_from_file_location(f"dem_{name}", DEM_DIR / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    return mod


def _stats_rows():
    lines = [ln for ln in STATS_CSV.read_text().splitlines() if ln and not ln.startswith("#")]
    head = lines[0].split(",")
    return [dict(zip(head, ln.split(","), strict=True)) for ln in lines[1:]]


def test_shipped_csv_loads_with_the_calibration_schema():
    states = load_dem_csv(MAIN_CSV)
    assert len(states) >= 6
    for s in states:
        assert s.dim == 3
        assert s.T22 == -1.0 and s.pressure_scale == 1.0  # written normalised
        assert s.aspect_ratio is not None and math.isclose(
            s.r_g, (s.aspect_ratio - 1) / (s.aspect_ratio + 1), abs_tol=1e-5
        )
        assert s.mu_p in (0.0, 0.5)
        assert 0.0 < s.T12 < 1.0, "mu = T12/|T22| of a positive shear rate"
        assert s.T11 < 0.0 and s.T33 < 0.0, "all normal stresses compressive"
        assert 1e-3 <= s.I <= 0.2
        if s.aspect_ratio == 1.0:
            assert s.A is None  # spheres have no axis
        else:
            assert s.A is not None
            assert np.trace(s.A) == pytest.approx(1.0, abs=1e-5)
            assert np.linalg.eigvalsh(s.A).min() >= 0.0
            assert s.A[0, 1] > 0.0, "grains tilt towards the extension axis of v = gdot x2 e1"


def test_shipped_csv_has_provenance_and_covers_the_shapes():
    text = MAIN_CSV.read_text()
    for needed in (
        "Yade 2023",
        "shear_cell.py",
        "seed",
        "N = ",
        "Hertz-Mindlin",
        "e_n",
        "strain windows",
        "r_g = (Q-1)/(Q+1)",
    ):
        assert needed in text, needed
    frictionless = {s.aspect_ratio for s in load_dem_csv(MAIN_CSV) if s.mu_p == 0.0}
    assert frictionless == {1.0, 1.5, 2.0, 3.0, 4.0, 5.0}


def test_stats_table_matches_the_calibration_table():
    states = load_dem_csv(MAIN_CSV)
    rows = _stats_rows()
    assert len(rows) == len(states)
    for s, r in zip(states, rows, strict=True):
        assert float(r["aspect_ratio"]) == s.aspect_ratio and float(r["mu_p"]) == s.mu_p
        assert float(r["mu"]) == pytest.approx(s.T12, rel=1e-4)
        assert float(r["N1_over_P"]) == pytest.approx(s.T11 - s.T22, rel=1e-4, abs=1e-5)
        assert float(r["N2_over_P"]) == pytest.approx(s.T22 - s.T33, rel=1e-4, abs=1e-5)
        for q in ("mu", "N1_over_P", "N2_over_P", "phi", "I"):
            assert 0.0 < float(r[f"{q}_se"]) < 0.2, (q, r[f"{q}_se"])
        assert 0.4 < float(r["phi"]) < 0.75
        if s.A is not None:
            eig = [float(r[f"A_eig{k}"]) for k in (1, 2, 3)]
            assert sum(eig) == pytest.approx(1.0, abs=1e-5) and eig[0] >= eig[1] >= eig[2] >= 0.0
            assert 0.0 < float(r["theta_deg"]) < 50.0
            assert 0.0 < float(r["S"]) < 1.0


def test_calibration_table_carries_the_standard_errors():
    """The *_se columns of the calibration file load, are positive and equal the stats file's."""
    states = load_dem_csv(MAIN_CSV)
    for s, r in zip(states, _stats_rows(), strict=True):
        for q in ("I", "T11", "T12", "T33"):
            assert s.stderr(q) is not None and s.stderr(q) > 0.0, q
        assert s.stderr("T12") == pytest.approx(float(r["mu_se"]), rel=1e-4)
        assert s.stderr("T11") == pytest.approx(float(r["N1_over_P_se"]), rel=1e-4)
        assert s.stderr("T33") == pytest.approx(float(r["N2_over_P_se"]), rel=1e-4)
        if s.A is not None:
            assert all(s.stderr(a) > 0.0 for a in ("A11", "A12", "A22", "A33"))
        assert r["stationary"] in ("0", "1") and float(r["slope_mu_se"]) > 0.0


def test_calibration_scene_fits_the_dem_data_by_default():
    """The scene's default data are these files; the fit uses their errors and shows the N1 deficit."""
    from granular_fem.scenes import calibration_box as cb

    assert cb.CalibrationBox().data_file == MAIN_CSV and cb.data_source(MAIN_CSV)["kind"] == "DEM"
    friction, fitted, shapes = cb.calibrate(cb.CalibrationBox(law="thesis"))
    assert fitted and set(shapes) == {s.r_g for s in load_dem_csv(MAIN_CSV) if s.mu_p == 0.0}
    for sf in shapes.values():
        assert sf.fit.success and sf.fit.se_weighted and all(math.isfinite(e) for e in sf.stderr)
        # the thesis's 3-D law has T11 = T22: the T11 residual is minus the DEM's N1/P
        np.testing.assert_allclose(sf.model[:, 0, 0], -1.0, atol=1e-12)
        np.testing.assert_allclose(sf.fit.residuals[:, 0], [-(s.T11 - s.T22) for s in sf.states], atol=1e-12)


def test_trend_and_stationarity():
    """The block trend recovers a known slope within its error, and a flat series shows none."""
    analysis = _module("analysis")
    rng = np.random.default_rng(4)
    x = np.linspace(0.1, 0.9, 5)
    hits = 0
    for _ in range(200):
        t = analysis._trend(x, 0.3 + 0.05 * x + 0.002 * rng.normal(size=5), "mu")
        hits += abs(t["slope_mu"] - 0.05) < 3.182 * t["slope_mu_se"]
        assert t["drift_mu"] == pytest.approx(t["slope_mu"] * 1.0)
    assert 180 <= hits <= 200  # a 95 % interval (3 dof)


def test_block_average_standard_error():
    """Regression check of the block averaging on synthetic white noise: SE ≈ σ/sqrt(n)."""
    analysis = _module("analysis")
    rng = np.random.default_rng(3)
    n = 2000
    T = np.zeros((n, 3, 3))
    T[:, 1, 1] = -1.0
    T[:, 0, 1] = T[:, 1, 0] = 0.3 + 0.05 * rng.normal(size=n)
    A = np.tile(np.diag([0.5, 0.3, 0.2]), (n, 1, 1))
    blocks = [analysis.derived(T[k::5].mean(0), A[k::5].mean(0), 0.6, 0.1, 1.0, True)["mu"] for k in range(5)]
    se = np.std(blocks, ddof=1) / math.sqrt(5)
    assert 0.3 * 0.05 / math.sqrt(n) < se < 3.0 * 0.05 / math.sqrt(n)
    d = analysis.derived(T.mean(0), A.mean(0), 0.6, 0.1, 1.0, True)
    assert (
        d["A_eig1"] == pytest.approx(0.5)
        and d["S"] == pytest.approx(0.25)
        and d["theta_deg"] == pytest.approx(0.0)
    )


def test_case_ladders_are_chains_from_the_isotropic_start():
    """Every case's parent is a case; each series' generation-2 ladder starts after strain 11 at I* = 0.1.

    The generation-1 dicts keep exactly the fields of the cached runs (a changed dict would
    silently invalidate them and rerun about 1.5 h of CPU).
    """
    rc = _module("run_cases")
    cases = rc.production_cases()
    by_key = {rc.key(c): c for c in cases}
    assert len(by_key) == len(cases), "keys are unique"
    gen1_fields = set(rc.BASE) | {"Q", "mu_p", "I", "strain_transient", "strain_average", "parent"}
    for c in cases:
        chain = rc.chain(c, cases)
        assert chain[0]["parent"] is None and chain[0]["I"] == rc.LADDER[0]
        assert all(rc.key(a) == b["parent"] for a, b in zip(chain[:-1], chain[1:], strict=True))
        if rc.superseded(c) or c["parent"] is None:
            assert set(c) == gen1_fields, rc.key(c)
        if c.get("ladder") == 2:
            stay = [a for a in chain if a["I"] == rc.LADDER[0]]
            assert sum(a["strain_transient"] + a["strain_average"] for a in stay) == pytest.approx(11.0)
            assert not any(rc.superseded(a) for a in chain)
            assert [a["I"] for a in chain if a.get("ladder") == 2] == list(
                rc.LADDER2[: rc.LADDER2.index(c["I"]) + 1]
            )
    series = {(c["Q"], c["mu_p"]) for c in cases}
    assert series == {(q, m) for q in rc.SHAPES for m in rc.FRICTIONS}
    for c in rc.check_cases():
        assert c["I"] == rc.LADDER[0] and (c["n_clumps"], c["seed"]) != (rc.BASE["n_clumps"], rc.BASE["seed"])
    checks = rc.check_cases()
    series = rc.group_series([c for c in checks if c.get("stay") == 2], checks)
    assert len(series) == len(rc.CHECK_SHAPES) * len(rc.CHECK_VARIANTS), "N and seed variants run apart"
    assert all([c.get("stay", 1) for c in s] == [1, 1, 2] for s in series.values())
    revs = [c for c in rc.reversal_cases() if c.get("reverse")]
    assert len(revs) == len(rc.REVERSAL_SHAPES) * len(rc.FRICTIONS)
    for c in revs:
        parent = by_key[c["parent"]]
        assert parent.get("stay") == len(rc.STAY) and parent["I"] == c["I"], "from the end of the stay"
        assert rc.key(c).endswith("_rev") and not rc.superseded(c) and c["strain_transient"] == 0.0


def _fake_state(Q, I, offset, g1, **values):
    r = {q: (v, 0.01) for q, v in values.items()}
    r["stationary"] = True
    r["meta"] = {
        "case": {"Q": Q, "mu_p": 0.0, "I": I, "n_clumps": 300, "seed": 2024},
        "strain_window": (g1 - 2.0, g1),
        "ladder_offset": offset,
        "done": {"cpu_s": 1.0},
    }
    return r


def test_latest_states_keeps_the_window_furthest_along_the_ladder():
    analysis = _module("analysis")
    early = _fake_state(5.0, 0.03, 4.0, 1.5, mu=0.1)
    late = _fake_state(5.0, 0.03, 11.0, 3.0, mu=0.2)
    other = _fake_state(5.0, 0.01, 5.5, 1.5, mu=0.3)
    kept = analysis.latest_states([late, other, early])
    assert len(kept) == 2 and late in kept and other in kept
    assert analysis.latest_states([early, late]) == [late]


def test_check_table_reports_differences_in_units_of_the_joint_error():
    analysis = _module("analysis")
    base = _fake_state(2.0, 0.1, 7.0, 4.0, mu=0.20, N1_over_P=0.2, phi=0.66, A11=0.70, S=0.55)
    big = _fake_state(2.0, 0.1, 7.0, 4.0, mu=0.23, N1_over_P=0.2, phi=0.66, A11=0.70, S=0.55)
    big["meta"]["case"]["n_clumps"] = 1000
    md = analysis.check_markdown([base], [big])
    rows = [ln for ln in md.splitlines() if ln.startswith("| 2 ")]
    assert len(rows) == 2 and "reference" in rows[0]
    assert f"{0.03 / math.hypot(0.01, 0.01):+.1f}, +0.0, +0.0, +0.0, +0.0" in rows[1]
    assert len({ln.count("|") for ln in md.splitlines()}) == 1, "every row has the header's columns"


def test_a_case_held_by_a_live_process_is_not_run_twice(tmp_path):
    """Two run_cases.py processes never run one case: the second sees the lock; a dead one's is taken over."""
    rc = _module("run_cases")
    d = tmp_path / rc.key(rc.SMOKE)
    d.mkdir()
    (d / rc.LOCK).write_text(str(os.getpid()))
    res = rc.run_case(rc.SMOKE, tmp_path)
    assert res["status"] == f"running elsewhere (pid {os.getpid()})"
    assert not (d / "case.json").exists(), "nothing of the holder's directory is touched"
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    (d / rc.LOCK).write_text(str(dead.pid))
    assert rc._lock(d) is None and (d / rc.LOCK).read_text() == str(os.getpid())


def _write_stay(tmp_path, a11, strains=((2.0, 2.0), (0.0, 3.0), (1.0, 3.0))):
    """A first rung and its continuations at one I*, with samples of A11(strain along the stay)."""
    parent, off, rng = None, 0.0, np.random.default_rng(5)
    for k, (tr, av) in enumerate(strains):
        d = tmp_path / f"case{k}"
        d.mkdir()
        case = {"I": 0.1, "strain_transient": tr, "strain_average": av, "parent": parent, "Q": 5.0}
        (d / "case.json").write_text(json.dumps(case))
        g = np.arange(0.02, tr + av + 1e-9, 0.02)
        rows = ["strain,S12,K12,S22,K22,A11"]
        for x in g:
            mu = 0.1 + 0.002 * rng.normal()
            rows.append(f"{x},{mu},0,-1,0,{a11(off + x) + 0.003 * rng.normal()}")
        (d / "samples.csv").write_text("\n".join(rows) + "\n")
        parent, off = str(d), off + tr + av
    return Path(parent)


def test_relaxation_fit_recovers_a_known_exponential_and_flags_a_flat_series(tmp_path):
    analysis = _module("analysis")
    last = _write_stay(tmp_path, lambda g: 0.94 - 0.6 * math.exp(-g / 2.5))
    strain, _ = analysis.stay_samples(last)
    assert strain.min() == pytest.approx(0.02) and strain.max() == pytest.approx(11.0)
    f = analysis.relaxation(last, "A11")
    assert f["resolved"]
    assert abs(f["y_inf"] - 0.94) < 3 * f["y_inf_se"] + 1e-3 and abs(f["gamma_r"] - 2.5) < 0.1
    # the window (the last case's 3 averaged strain units, 8 to 11) sits below the asymptote
    exact = np.mean([0.94 - 0.6 * math.exp(-g / 2.5) for g in np.arange(8.02, 11.0, 0.02)])
    assert f["bias"] == pytest.approx(exact - 0.94, abs=2e-3)
    mu = analysis.relaxation(last, "mu")  # mu per sample is flat: nothing to extrapolate
    assert not mu["resolved"] and mu["window_mean"] == pytest.approx(0.1, abs=1e-3)


NO_YADE = pytest.mark.skipif(
    shutil.which("yade") is None, reason="the yade executable is not installed (Debian package 'yade')"
)


def _yade_check(script: str) -> subprocess.CompletedProcess:
    """Run ``benchmarks/dem/<script>`` in batch yade (one thread, low priority); it must exit 0."""
    out = subprocess.run(
        ["nice", "-n", "19", "yade", "-n", "-j1", "-x", str(DEM_DIR / script)],
        capture_output=True,
        text=True,
        timeout=300,
        stdin=subprocess.DEVNULL,
    )
    assert out.returncode == 0, out.stdout[-2000:] + out.stderr[-2000:]
    return out


@NO_YADE
def test_contact_law_is_consistent_across_the_sheared_periodic_boundary():
    """The production law (Mindlin) gives one force inside and across the boundary (ViscEl does not)."""
    out = _yade_check("check_periodic_law.py")
    lines = {
        ln.split(":")[0].split()[-1]: ln for ln in out.stdout.splitlines() if ln.startswith("[check_periodic")
    }
    assert set(lines) == {"mindlin", "cundall", "viscel"}


@NO_YADE
def test_contact_survives_yades_flip_of_a_flat_sheared_cell():
    """flipCell of a cell with H11 < 0.866 Lx leaves the upright basis; the contact force is unchanged."""
    out = _yade_check("check_flip.py")
    assert "(rotated: True)" in out.stdout


@pytest.mark.slow
@NO_YADE
def test_smoke_case_runs_through_yade(tmp_path):
    """The tiny CI case (150 grains Q = 2, strain 0.6, ~5 s CPU) runs, stops, resumes, flows densely."""
    run_cases = _module("run_cases")
    analysis = _module("analysis")
    d = tmp_path / run_cases.key(run_cases.SMOKE)
    # a CPU limit below the cost of the compression stops the run at its first sample, with a checkpoint
    first = run_cases.run_case(dict(run_cases.SMOKE, max_cpu_s=0.5), tmp_path)
    assert first["status"] == "cpu limit (resumable)", (d / "yade.log").read_text()[-2000:]
    assert (d / "state.yade.gz").exists() and not (d / "done.json").exists()
    res = run_cases.run_case(run_cases.SMOKE, tmp_path)
    assert res["status"] == "done", (d / "yade.log").read_text()[-2000:]
    assert "resumed" in (d / "yade.log").read_text()
    assert json.loads((d / "done.json").read_text())["yade"].startswith("20")
    assert run_cases.run_case(run_cases.SMOKE, tmp_path)["status"] == "cached"
    r = analysis.steady_state(d, n_blocks=3)
    assert 0.55 < r["phi"][0] < 0.75
    assert 0.03 < r["I"][0] < 0.2
    assert 0.0 < r["mu"][0] < 0.6
    assert r["A_eig1"][0] + r["A_eig2"][0] + r["A_eig3"][0] == pytest.approx(1.0, abs=1e-6)
    # sheared back from the smoke state: the shear stress changes sign at once, the fabric turns
    back = run_cases.run_case(run_cases.SMOKE_REVERSE, tmp_path)
    rd = tmp_path / run_cases.key(run_cases.SMOKE_REVERSE)
    assert back["status"] == "done", (rd / "yade.log").read_text()[-2000:]
    s0, s1 = analysis.load_samples(d / "samples.csv"), analysis.load_samples(rd / "samples.csv")
    assert np.all(s1["gdot"] < 0) and np.all(s0["gdot"] > 0)
    assert s1["strain"][-1] == pytest.approx(0.3, abs=0.03), "strain counts up in both directions"
    mu1 = (s1["S12"] + s1["K12"]) / -(s1["S22"] + s1["K22"])
    assert np.mean(mu1[len(mu1) // 2 :]) < -0.05, "the shear stress follows the reversed shear"
    assert s1["A12"][-1] < s0["A12"][-1] - 0.05, "the grains rotate back"


TRANSIENTS_CSV = DATA_DIR / "dem_yade_clumps3d_transients.csv"


def test_shipped_transients_start_isotropic_and_end_at_the_stated_windows():
    """I* = 0.1 stays: tr A = 1, isotropic at the start, the table's A11 at the end."""
    report = _module("calibration_report")
    series = report.load_transients(TRANSIENTS_CSV)
    assert "seed" in TRANSIENTS_CSV.read_text().split("mu_p,", 1)[0], "provenance header"
    elongated = {(s.mu_p, s.aspect_ratio) for s in load_dem_csv(MAIN_CSV) if s.aspect_ratio > 1.0}
    assert set(series) == elongated
    stats = {
        (float(r["mu_p"]), float(r["aspect_ratio"])): r for r in _stats_rows() if float(r["I_target"]) == 0.1
    }
    for k, d in series.items():
        tr = d["A11"] + d["A22"] + d["A33"]
        np.testing.assert_allclose(tr, 1.0, atol=1e-5)
        assert d["strain"][0] < 0.2 and abs(d["A11"][0] - 1 / 3) < 0.06, (k, d["A11"][0])
        assert np.all(np.diff(d["strain"]) > 0)
        # the last bins lie in the averaged window of the table's I* = 0.1 state
        r = stats[k]
        end = float(r["ladder_strain_from"]) + float(r["strain_to"]) - float(r["strain_from"])
        assert d["strain"][-1] == pytest.approx(end, abs=0.25)
        last = d["strain"] > end - (float(r["strain_to"]) - float(r["strain_from"]))
        assert d["A11"][last].mean() == pytest.approx(float(r["A11"]), abs=0.01)


def test_model_transient_ends_at_the_steady_fabric():
    """The report's integration of Nadler's equation from A = 1/3 reaches steady_fabric (Newton)."""
    from granular_fem.fabric import steady_fabric

    report = _module("calibration_report")
    L = np.zeros((3, 3))
    L[0, 1] = 1.0
    for lam, psi in ((0.95, 0.26), (0.85, 0.37)):
        A = report.model_transient(lam, psi, np.array([0.5, 5.0, 80.0]))
        np.testing.assert_allclose(A[-1], steady_fabric(L, lam, psi), atol=1e-7)
        assert A[0, 0, 0] < A[2, 0, 0] - 0.1, "the start is far from steady (the check is not vacuous)"


def test_reversal_model_and_zero_crossing():
    """Reversed, Nadler's equation from its steady fabric turns A12 through 0 and ends at the mirror state."""
    from granular_fem.fabric import steady_fabric

    report = _module("calibration_report")
    L = np.zeros((3, 3))
    L[0, 1] = 1.0
    A0 = steady_fabric(L, 0.9, 0.3)
    x = np.linspace(0.0, 60.0, 601)
    A = report.model_transient(0.9, 0.3, x, A0=A0, sign=-1.0)
    mirror = A0 * np.array([[1, -1, 1], [-1, 1, 1], [1, 1, 1]])
    np.testing.assert_allclose(A[-1], mirror, atol=1e-7)
    g0 = report.zero_crossing(x, A[:, 0, 1])
    assert 0.0 < g0 < 5.0
    k = np.searchsorted(x, g0)
    assert A[k - 1, 0, 1] > 0.0 >= A[k, 0, 1]
    assert math.isnan(report.zero_crossing(x, np.ones_like(x)))
