"""The upwind discontinuous-Galerkin operator of the fabric transport ∂A/∂t + v·∇A = 0.

A is in the DG0/DG1 tensor space of :class:`~granular_fem.fem.fabric_field.FabricField`,
and every component obeys the same scalar equation. The transport operator is
the upwind DG form of the *advective* (non-conservative) equation, for a trial
component a and a test function w of the scalar DG space::

    K(a, w) = Σ_K ∫_K (v·∇a) w dx
            + Σ_F ∫_F |v·n| (a_down - a_up) w_down dS
            + ∫_{∂Ω, v·n<0} |v·n| a w ds

    f(w)    = ∫_{∂Ω, v·n<0} |v·n| g w ds        (g: the inflow fabric)

(upwind: on an interior facet with normal n = n('+'), the downwind side is '+'
where v·n < 0 and '-' where v·n > 0). Written with u⁺ = max(v·n, 0),
u⁻ = min(v·n, 0) this is ``-u⁻ [a] w('+') - u⁺ [a] w('-')``, [a] = a('+') - a('-').
The advective form makes K annihilate constants whatever div v is (a discrete
P2 velocity is only weakly divergence free); the inflow terms of K and f are
integrated with one quadrature rule, so that K·1 = f(1) holds exactly also
where v·n changes sign inside a boundary facet. A uniform fabric fed by the
same inflow therefore stays exactly uniform, and since the scheme is linear
and the trace is a linear combination of components, ``tr A = 1`` is kept to
the accuracy of the linear solves (round-off with the default direct solver)
for any inflow with unit trace. Outflow boundaries need no data.

:class:`~granular_fem.fem.advection.FabricAdvection` steps it in time.
"""

from __future__ import annotations

from typing import Any

import ufl

__all__ = ["normal_parts", "transport_form", "inflow_form"]


def normal_parts(un: Any) -> tuple[Any, Any]:
    """(u⁺, u⁻) = (max(un, 0), min(un, 0)), written with abs (no conditional)."""
    return 0.5 * (un + abs(un)), 0.5 * (un - abs(un))


def transport_form(a: Any, w: Any, v: Any, n: Any, dx: Any, dS: Any, ds: Any) -> Any:
    """Upwind DG form of the advective transport v·∇a, for scalar trial a and test w.

    ::

        K(a, w) = Σ_K ∫_K (v·∇a) w dx
                - Σ_F ∫_F (u⁻ w('+') + u⁺ w('-')) (a('+') - a('-')) dS
                - ∫_∂Ω min(v·n, 0) a w ds

    with u⁺ = max(v·n('+'), 0), u⁻ = min(v·n('+'), 0) on interior facets: the
    jump term acts on the downwind side only. K·1 equals the inflow load of a
    unit inflow (:func:`inflow_form`) if both are integrated with the same
    quadrature rule on ds, so constants are transported exactly.

    Args:
        a: scalar trial function (DG).
        w: scalar test function (DG).
        v: velocity (UFL vector expression; continuous or not: avg(v) is used on facets).
        n: ``ufl.FacetNormal``.
        dx: cell measure.
        dS: interior-facet measure.
        ds: exterior-facet measure.
    """
    up, um = normal_parts(ufl.dot(ufl.avg(v), n("+")))
    jump_a = a("+") - a("-")
    _, ubm = normal_parts(ufl.dot(v, n))
    return ufl.dot(v, ufl.grad(a)) * w * dx - (um * w("+") + up * w("-")) * jump_a * dS - ubm * a * w * ds


def inflow_form(g: Any, W: Any, v: Any, n: Any, ds: Any) -> Any:
    """Inflow load of the transport, for all components at once (tensor test function W).

    ::

        f(W) = -∫_∂Ω min(v·n, 0) g : W ds

    Args:
        g: inflow fabric, a d x d UFL expression (may depend on x and on a time Constant).
        W: test function of the d x d tensor DG space.
        v: velocity.
        n: ``ufl.FacetNormal``.
        ds: exterior-facet measure.
    """
    _, ubm = normal_parts(ufl.dot(v, n))
    return -ubm * ufl.inner(g, W) * ds
