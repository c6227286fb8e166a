"""The transient probe's verdicts: the step halving where a step fails, and no verdict from a failed probe.

`scenes.fabric_fixed_point.probe_transient` applies Arnoldi to the step map Φ of the coupled
transient. Here Φ is replaced by a linear map with known eigenvalues μ_k = 1/(1 - λ_k Δσ)
(BDF1 of δx' = λ δx), so the growth rate the probe must find is λ_max exactly; the map
refuses (raises the probe's step error) above a chosen strain step, as the staggered
coupling does in the box at large steps.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

pytestmark = pytest.mark.fem

pytest.importorskip("dolfinx")

from granular_fem.fem.stepping import TransientError  # noqa: E402
from granular_fem.scenes import fabric_fixed_point as ffp  # noqa: E402

N_W, NODES, DIM = 3, 2, 3
RATES = np.array([0.4, -0.3, -1.0, -2.0, 0.1, -0.6, -1.5, -0.2, -0.8, -0.05, -1.2, -0.4])  # λ per strain


def _fake_problem() -> SimpleNamespace:
    from mpi4py import MPI

    fabric = SimpleNamespace(num_owned=NODES, dim=DIM)
    return SimpleNamespace(domain=SimpleNamespace(comm=MPI.COMM_SELF), fabric=fabric)


def _install(monkeypatch: pytest.MonkeyPatch, largest_working_step: float | None) -> list[float]:
    """Replace the step map by BDF1 of δx' = diag(RATES) δx in a fixed orthonormal basis."""
    n = N_W + NODES * DIM * DIM
    rng = np.random.default_rng(7)
    Q, _ = np.linalg.qr(rng.standard_normal((n, n)))
    lam = np.resize(RATES, n)
    tried: list[float] = []

    def step_map(problem: object, rate: float, strain_step: float):  # noqa: ANN202 - the fake Φ
        tried.append(strain_step)
        M = Q @ np.diag(1.0 / (1.0 - lam * strain_step)) @ Q.T
        x_h = np.zeros(n)

        def phi(x: np.ndarray) -> np.ndarray:
            if largest_working_step is None or strain_step > largest_working_step + 1e-12:
                raise TransientError(f"the probe's step of strain {strain_step:g} failed")
            return M @ x

        return phi, x_h, lambda: None

    monkeypatch.setattr(ffp, "_step_map", step_map)
    monkeypatch.setattr(ffp, "_perturbation", lambda problem: np.ones((NODES, DIM, DIM)) * ffp.PROBE_EPSILON)
    return tried


def test_probe_finds_the_growth_rate_at_its_step(monkeypatch: pytest.MonkeyPatch) -> None:
    tried = _install(monkeypatch, largest_working_step=ffp.PROBE_STRAIN_STEP)
    probe = ffp.probe_transient(_fake_problem(), rate=2.0, krylov=N_W + NODES * DIM * DIM)
    assert tried == [ffp.PROBE_STRAIN_STEP]
    assert probe.failure is None and probe.strain_step == ffp.PROBE_STRAIN_STEP
    assert probe.growth_rate == pytest.approx(RATES.max(), rel=1e-6) and probe.stable is False


def test_probe_halves_its_step_where_a_step_fails(monkeypatch: pytest.MonkeyPatch) -> None:
    """Steps of 0.5 and 0.25 fail, 0.125 works: the probe's rate is found at 0.125."""
    tried = _install(monkeypatch, largest_working_step=ffp.PROBE_STRAIN_STEP / 4)
    probe = ffp.probe_transient(_fake_problem(), rate=2.0, krylov=N_W + NODES * DIM * DIM)
    assert tried == [0.5, 0.25, 0.125]
    assert probe.failure is None and probe.strain_step == 0.125
    assert probe.growth_rate == pytest.approx(RATES.max(), rel=1e-6) and probe.stable is False


def test_a_probe_that_fails_at_every_step_decides_nothing(monkeypatch: pytest.MonkeyPatch) -> None:
    """A failed probe is not an instability: stable is None, the rate NaN, the failure named."""
    tried = _install(monkeypatch, largest_working_step=None)
    probe = ffp.probe_transient(_fake_problem(), rate=2.0, krylov=4)
    assert len(tried) == ffp.PROBE_STEP_HALVINGS + 1
    assert probe.stable is None and np.isnan(probe.growth_rate)
    assert probe.failure is not None and "failed" in probe.failure
