"""The annular shear cell R_i < r < R_o: a torque-driven inner cylinder, the outer one at rest.

The inner wall carries T n = -P n + τ_w e_θ, the outer wall v = 0; in steady flow the torque on the
grains is M = 2π R_i² τ_w, whatever the law. The scene contract (config, build, probes), public API only.
"""

from __future__ import annotations

from dataclasses import dataclass

import ufl
from mpi4py import MPI

from ..fem import Domain, SolverOptions, SteadyFlow, TimeStepping, TransientFlow
from ..fem.boundary import NormalStress, Traction, Velocity
from ..fem.meshes import ANNULUS_H, ANNULUS_R_I, ANNULUS_R_O, annulus
from ..fem.probes import BoundaryMean, Probe, VolumeMean
from ..material import Material
from ..validate import positive_fields

__all__ = ["AnnularCell", "build_annular_cell", "annular_cell_probes"]


@dataclass(frozen=True)
class AnnularCell:
    """The cell's geometry and loading (m, Pa); ``tau_ratio`` = τ_w / P on the inner wall."""

    R_i: float = ANNULUS_R_I
    R_o: float = ANNULUS_R_O
    h: float = ANNULUS_H
    P: float = 1.0
    tau_ratio: float = 0.6

    def __post_init__(self) -> None:
        positive_fields(self, ("R_i", "R_o", "h", "P", "tau_ratio"))
        if not self.R_o > self.R_i:
            raise ValueError(f"AnnularCell: R_o = {self.R_o} must exceed R_i = {self.R_i}")

    def conditions(self) -> list:
        """The inner wall pushed with P and driven with τ_w e_θ; the outer wall at rest."""

        def drive(x: ufl.core.expr.Expr) -> ufl.core.expr.Expr:
            return self.tau_ratio * self.P * ufl.as_vector([-x[1], x[0]]) / ufl.sqrt(x[0] ** 2 + x[1] ** 2)

        return [NormalStress("inner", self.P), Traction("inner", drive), Velocity("outer", (0.0, 0.0))]


def build_annular_cell(
    cfg: AnnularCell,
    material: Material,
    stepping: TimeStepping | None = None,
    options: SolverOptions | None = None,
    domain: Domain | None = None,
    comm: MPI.Comm = MPI.COMM_WORLD,
) -> SteadyFlow | TransientFlow:
    """The cell's problem: steady without ``stepping``, else transient from rest at p = P."""
    domain = annulus(comm, R_i=cfg.R_i, R_o=cfg.R_o, h=cfg.h) if domain is None else domain
    domain.require(["inner", "outer"])
    if stepping is None:
        return SteadyFlow(domain, material, cfg.conditions(), options=options)
    flow = TransientFlow(domain, material, cfg.conditions(), stepping, options=options)
    flow.set_initial(pressure=cfg.P)
    return flow


def annular_cell_probes(material: Material) -> list[Probe]:
    """The inner wall's angular velocity v_θ/r, and the mean anisotropy λ1 - λ2 of A if there is a fabric."""

    def omega(flow: SteadyFlow | TransientFlow) -> ufl.core.expr.Expr:
        x, v = ufl.SpatialCoordinate(flow.domain.mesh), ufl.split(flow.w)[0]
        return (x[0] * v[1] - x[1] * v[0]) / (x[0] ** 2 + x[1] ** 2)

    def anisotropy(flow: SteadyFlow | TransientFlow) -> ufl.core.expr.Expr:
        assert flow.fabric is not None  # the probe is made only for a material with fabric
        A = flow.fabric.A
        return 2 * ufl.sqrt(((A[0, 0] - A[1, 1]) / 2) ** 2 + A[0, 1] ** 2)

    fabric = [VolumeMean("mean λ1 - λ2 of A [1]", expression=anisotropy)] if material.needs_fabric else []
    return [BoundaryMean("inner wall ω [rad/s]", boundary="inner", expression=omega), *fabric]
