"""The law's steady simple-shear stress at a DEM state, normalised like the data (thesis 2.3).

For each DEM state (steady simple shear of grains of shape r_g) the model is:

1. the fabric: the measured one if the data give it, else the steady fabric of
   simple shear ``v = ±γ̇ x2 e1`` (thesis eq. 2.30, solved directly by
   :func:`granular_fem.fabric.steady_fabric` with Nadler's λ(r_g), ψ(r_g));
   the shear direction is the sign of the data's T12;
2. the stress T/p of the law (:mod:`granular_fem.stress`, ``MODEL.md``
   section 3), with μ = μ(I) of the law's friction at the state's inertial
   number (I = 0, the quasi-static limit, when the data give none);
3. **normalisation**: the model stress is divided by its own |T22|, so that the
   model has ``T22 = -1`` exactly like the data (which are normalised by
   ``|T22| = P_applied``). Model and data are then compared at the same
   confining stress, as in the experiment; the thesis instead compared the
   model at p = 1 (its Table 3.1 lists a model T22 of -0.80).
"""

from __future__ import annotations

import warnings
from dataclasses import replace
from typing import Any, Literal, overload

import numpy as np

from ..friction import ConstantFriction
from ..n1_stress import AnyStressLaw, N1StressLaw, law_cauchy_stress, law_with_friction
from ..shape import GrainShape
from ..stress import NonDissipativeWarning, StressLaw
from .dem import DemState

__all__ = ["Normalisation", "model_stress"]

Normalisation = Literal["T22", "p"]
"""How the model stress is compared with the data (:func:`model_stress`)."""


def _quiet_replace(law: StressLaw, **changes: Any) -> StressLaw:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NonDissipativeWarning)
        return replace(law, **changes)


def _state_flow(state: DemState, gamma_dot: float) -> np.ndarray:
    L = np.zeros((state.dim, state.dim))
    L[0, 1] = state.shear_sign * abs(gamma_dot)
    return L


def _state_fabric(state: DemState, L: np.ndarray, shape: GrainShape | None) -> np.ndarray:
    if state.A is not None:
        return np.array(state.A)
    s = shape if shape is not None else GrainShape(state.r_g)
    A = s.fabric_model().steady(L)
    assert isinstance(A, np.ndarray)  # full_output=False
    return A


def model_stress(
    law: AnyStressLaw,
    state: DemState,
    gamma_dot: float = 1.0,
    shape: GrainShape | None = None,
    normalisation: Normalisation = "T22",
) -> np.ndarray:
    """The law's steady simple-shear stress for a DEM state, normalised like the data.

    Args:
        law: the stress law, a StressLaw or an N1 form (:class:`~granular_fem.n1_stress.N1StressLaw`);
            its friction is evaluated at ``state.I``, or I = 0.
        state: the DEM state (dimension, r_g, shear direction, optional fabric).
        gamma_dot: |∂v1/∂x2| of the model flow (1/s); matters only for the
            ``"rate"`` weight of the ν-term (w = |D|/γ̇_ref = γ̇/(sqrt(2) γ̇_ref)).
        shape: λ, ψ of the fabric equation; default Nadler's for ``state.r_g``.
        normalisation: ``"T22"`` (default): T/|T22| of the model, so that the
            model's T22 = -1 like the data's; ``"p"``: T/p, the model at
            p = |T22_DEM| (the thesis's Table 3.1 convention, model T22 ≠ -1).

    Returns:
        (dim, dim) array, ``T/|T22|`` or ``T/p``.

    Raises:
        ValueError: the model's T22 is not compressive (τ22/p ≥ 1).
    """
    _check_normalisation(normalisation)
    L = _state_flow(state, gamma_dot)
    A = _state_fabric(state, L, shape)
    return _law_stress(law, state, L, A, normalisation)


def _check_normalisation(normalisation: Normalisation) -> None:
    if normalisation not in ("T22", "p"):
        raise ValueError(
            f"normalisation = {normalisation!r}; use 'T22' (model T22 = -1) or 'p' (model at p = |T22|)"
        )


@overload
def _law_at_state(law: StressLaw, state: DemState) -> StressLaw: ...
@overload
def _law_at_state(law: N1StressLaw, state: DemState) -> N1StressLaw: ...
@overload
def _law_at_state(law: AnyStressLaw, state: DemState) -> AnyStressLaw: ...


def _law_at_state(law: AnyStressLaw, state: DemState) -> AnyStressLaw:
    """The law with μ frozen at μ(I) of the state (I = 0 if not given)."""
    mu = float(law.friction.mu(0.0 if state.I is None else state.I))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NonDissipativeWarning)
        return law_with_friction(law, ConstantFriction(mu))


def _law_stress(
    law: AnyStressLaw, state: DemState, L: np.ndarray, A: np.ndarray, normalisation: Normalisation = "T22"
) -> np.ndarray:
    T = law_cauchy_stress(_law_at_state(law, state), L, A, 1.0)
    if normalisation == "p":
        return T
    if not T[1, 1] < 0.0:
        raise ValueError(
            f"model_stress: the model's T22/p = {T[1, 1]:.3g} is not compressive; it cannot be normalised"
        )
    return T / -T[1, 1]
