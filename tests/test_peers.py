"""The peer race (benchmarks/peers.py): its analytic reference, its reading of Basilisk, its skip paths.

The reference is checked against Basilisk's printed check value (u(h) = 2.06631)
and against the equations it solves: τ = μ(I) p with I = d (du/dy)/sqrt(p/ρ),
τ = ρ g sin θ (h - y), p = ρ g cos θ (h - y). No peer is needed: the skip paths
are exercised with a directory that is not Basilisk and a PATH without wmake.
"""

from __future__ import annotations

import importlib.util
import math
import pathlib
import sys

import numpy as np
import pytest

_PATH = pathlib.Path(__file__).resolve().parents[1] / "benchmarks" / "peers.py"
_spec = importlib.util.spec_from_file_location("peers", _PATH)
peers = importlib.util.module_from_spec(_spec)
sys.modules.setdefault("peers", peers)  # dataclasses look the module up
_spec.loader.exec_module(peers)


def test_reference_matches_basilisk_check_value():
    assert peers.LAYER.I_theta == pytest.approx(0.13004, abs=5e-6)
    assert peers.LAYER.u_surface == pytest.approx(2.06631, abs=5e-6)


def test_reference_satisfies_mu_of_I_balance():
    L = peers.LAYER
    y = np.linspace(0.05, 0.95, 7)
    eps = 1e-6
    dudy = (L.u(y + eps) - L.u(y - eps)) / (2 * eps)
    p = L.g * math.cos(L.theta) * (L.h - y)
    inertial = L.d * dudy / np.sqrt(p)
    mu = L.mu_s + L.delta_mu * inertial / (L.I_0 + inertial)
    tau = L.g * math.sin(L.theta) * (L.h - y)
    np.testing.assert_allclose(mu * p, tau, rtol=1e-8)
    assert L.u(0.0) == 0.0


def test_reference_rejects_a_slope_without_steady_flow():
    with pytest.raises(ValueError, match="steady flow"):
        peers.BagnoldLayer(theta=0.3)


def test_basilisk_case_edits_apply_once_and_refuse_other_files():
    text = "#define LEVEL 4\n  L0 = 1.;\n    u.x[] = Ub(y);\n"
    out = peers.basilisk_case_source(text, 32)
    assert "N = 32;" in out and "#define LEVEL 6" in out and "0.5*Ub(y)" in out
    with pytest.raises(ValueError, match="not the known test"):
        peers.basilisk_case_source("int main() {}", 32)


def test_basilisk_output_is_read_at_cell_centres():
    L = peers.LAYER
    n = 4
    ys = np.arange(2 * n) / (2 * n)
    xprof = "\n".join(f"{y} {L.u(y)} 0 0" for y in ys)
    stdout = f"t= 10 0.9 1.5\nt= 11 0.99 {L.u_surface * 0.99}\n"
    row = peers.basilisk_read(stdout, xprof)
    assert row["l2_error"] < 1e-12
    assert row["surface_error"] == pytest.approx(0.01)
    assert row["t_end"] == 11.0


def test_absent_peers_are_skipped_with_the_reason(tmp_path):
    assert "no source" in peers.basilisk_ladder(None, None, (8,))["skipped"]
    case = tmp_path / "bagnold_periodic.c"
    case.write_text("x")
    assert "not Basilisk's src" in peers.basilisk_ladder(tmp_path, case, (8,))["skipped"]
    assert "absent" in peers.basilisk_ladder(tmp_path, tmp_path / "none.c", (8,))["skipped"]
    assert "no etc/bashrc" in peers.openfoam_ladder(None, (8,))["skipped"]
    assert "no blockMesh" in peers.openfoam_ladder({"PATH": str(tmp_path)}, (8,))["skipped"]
    status = peers.openfoam_mui_status({"PATH": str(tmp_path)}, tmp_path)
    assert "no wmake and no OpenFOAM headers" in status["skipped"]
    assert "no OpenFOAM-muI checkout" in peers.openfoam_mui_status(None, None)["skipped"]


def test_power_law_surrogate_has_the_bagnold_profile():
    """ν = k γ̇ with the surrogate's k: k (du/dy)² = g sin θ (h - y) on the reference profile."""
    L = peers.LAYER
    y = np.linspace(0.05, 0.95, 7)
    eps = 1e-6
    dudy = (L.u(y + eps) - L.u(y - eps)) / (2 * eps)
    k = peers.power_law_surrogate_k(L)
    np.testing.assert_allclose(k * dudy**2, L.g * math.sin(L.theta) * (L.h - y), rtol=1e-8)


def test_openfoam_case_starts_from_half_the_profile():
    files = peers.openfoam_case(8)
    u0 = files["0/U"].split("List<vector> 8 (")[1].split(")\n);")[0]
    ux = [float(line.strip("()").split()[0]) for line in u0.split("\n") if line.strip()]
    yc = (np.arange(8) + 0.5) / 8
    np.testing.assert_allclose(ux, 0.5 * peers.LAYER.u(yc), rtol=1e-10)


def test_document_names_the_cheapest_run_per_accuracy_and_the_skipped_peers():
    def run(err, cpu, unknowns):
        return {"surface_error": err, "l2_error": err, "cpu": cpu, "unknowns": unknowns}

    ours = [run(1e-2, 1.0, 10) | {"ny": 4, "cpu_solve": 0.1, "newton": [3], "u_surface": 2.0}]
    theirs = [
        run(2e-2, 0.1, 10) | {"N": 8, "t_end": 100, "warnings": 0, "u_surface": 2.0},
        run(5e-3, 4.0, 40) | {"N": 16, "t_end": 100, "warnings": 0, "u_surface": 2.0},
    ]
    results = {
        "load": {"all": {"load_average": 1.0, "load_average_end": 2.0}},
        "granular_fem": {"runs": ours},
        "basilisk": {"runs": theirs},
        "openfoam": {"skipped": "OpenFOAM: absent"},
        "openfoam_mui": {"skipped": "OpenFOAM mu(I): absent"},
    }
    assert peers.cheapest(theirs, "surface_error", 1e-2)["N"] == 16
    assert peers.cheapest(theirs, "surface_error", 1e-3) is None
    text = peers.document_tables(results)
    assert "| 0.01 | 1 (10) | 4 (40) | not reached | yes, 4× less CPU than Basilisk |" in text
    assert "OpenFOAM mu(I): absent" in text and "OpenFOAM: absent" in text
