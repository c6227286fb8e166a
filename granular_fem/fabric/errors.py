"""The errors raised by the fabric package (mesh-free)."""

from __future__ import annotations

__all__ = ["FabricError", "FabricStepError", "FabricSteadyStateError"]


class FabricError(ValueError):
    """A fabric tensor or fabric-equation input is invalid."""


class FabricStepError(FabricError):
    """An explicit step would leave the PSD cone (or produced non-finite values)."""


class FabricSteadyStateError(FabricError):
    """The steady fabric does not exist, did not converge or is not stable."""
