"""The fabric tensor A: Nadler's evolution equation, its fast integrators, and the fabric-model interface.

The structure tensor A (symmetric, tr A = 1, positive semi-definite) of a grain
population evolves by (Nadler, Guillard & Einav 2018; thesis eq. 2.9 and 3.32,
``MODEL.md`` section 4), for d = 2 or 3::

    dA/dt = W A - A W + λ (D A + A D - 2 (A:D) A) - ψ |D| (A - 1/d)

Callers hold a :class:`FabricModel` (``rhs``, ``advance``, ``steady``,
``needs_fabric``); :class:`NadlerFabric` is the equation above and
:class:`RateFactorFabric` the same equation with its rate scaled by k. The
modules, bottom up:

* :mod:`~granular_fem.fabric.layout`: the component storage of symmetric tensors;
* :mod:`~granular_fem.fabric.equation`: the right-hand side (NumPy and UFL), the
  linear operator 𝓛 whose normalised flow is the equation, fabric checks;
* :mod:`~granular_fem.fabric.explicit`: the Euler/SSPRK3/RK4 block kernels and
  the PSD guarantee;
* :mod:`~granular_fem.fabric.exponential`: the exact exponential update;
* :mod:`~granular_fem.fabric.advance`: :func:`advance_fabric`, the public integrator;
* :mod:`~granular_fem.fabric.steady`: :func:`steady_fabric`;
* :mod:`~granular_fem.fabric.model`: :class:`FabricModel`, :class:`NadlerFabric`,
  the registry :data:`FABRIC_MODELS`; one file per further model
  (:mod:`~granular_fem.fabric.rate_factor`).

All of it is mesh-free (NumPy only; the right-hand sides also accept UFL).
"""

from __future__ import annotations

from .advance import (
    FABRIC_METHODS,
    METHOD_ORDERS,
    FabricMethod,
    advance_fabric,
    advance_fabric_components,
)
from .equation import (
    PSD_TOL,
    check_fabric,
    fabric_linear_operator,
    fabric_rhs,
    isotropic_fabric,
    project_psd,
    smallest_eigenvalue,
)
from .errors import FabricError, FabricSteadyStateError, FabricStepError
from .explicit import EXP_ROUNDOFF_TOL, psd_safe_timestep
from .exponential import _EXP_ACTION_MAX as _EXP_ACTION_MAX
from .exponential import _exp_action_plan as _exp_action_plan
from .exponential import _exp_generator as _exp_generator
from .layout import SYM_COMPONENTS, pack_fabric, unpack_fabric
from .model import FABRIC_MODELS, FabricModel, NadlerFabric, fabric_model
from .rate_factor import RateFactorFabric
from .steady import SteadyFabric, steady_fabric

__all__ = [
    "FABRIC_METHODS",
    "METHOD_ORDERS",
    "PSD_TOL",
    "EXP_ROUNDOFF_TOL",
    "SYM_COMPONENTS",
    "FabricMethod",
    "FabricError",
    "FabricStepError",
    "FabricSteadyStateError",
    "SteadyFabric",
    "fabric_rhs",
    "fabric_linear_operator",
    "advance_fabric",
    "advance_fabric_components",
    "pack_fabric",
    "unpack_fabric",
    "isotropic_fabric",
    "check_fabric",
    "project_psd",
    "smallest_eigenvalue",
    "psd_safe_timestep",
    "steady_fabric",
    "FabricModel",
    "NadlerFabric",
    "RateFactorFabric",
    "FABRIC_MODELS",
    "fabric_model",
]
