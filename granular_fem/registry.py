"""Build a registered frozen dataclass (a friction law, a fabric model) by name, with clear errors.

The friction laws (:data:`granular_fem.friction.FRICTION_LAWS`) and the fabric
models (:data:`granular_fem.fabric.FABRIC_MODELS`) are registries of frozen
dataclasses keyed by a short name; :func:`build` is their one factory.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any, cast

__all__ = ["build", "registry_key"]


def registry_key(name: object) -> str:
    """The registry key of a name: case, surrounding blanks, "-" and inner blanks are ignored."""
    return str(name).strip().lower().replace("-", "_").replace(" ", "_")


def build(kind: str, registry: Mapping[str, type], name: str, params: Mapping[str, Any]) -> Any:
    """An instance of ``registry[name]`` from keyword parameters.

    Args:
        kind: what the registry holds, for messages ("friction law", "fabric model").
        registry: name -> frozen dataclass.
        name: the entry's name (see :func:`registry_key`).
        params: the dataclass's init fields by name; those without a default are required.

    Raises:
        ValueError: unknown name, or unknown or missing parameters (the dataclass's own
            validation raises for invalid values).
    """
    key = registry_key(name)
    if key not in registry:
        raise ValueError(f"unknown {kind} {name!r}; valid names: {', '.join(registry)}")
    cls = registry[key]
    fields = [f for f in dataclasses.fields(cast("Any", cls)) if f.init]
    accepted = [f.name for f in fields]
    required = [
        f.name
        for f in fields
        if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
    ]
    unknown = sorted(set(params) - set(accepted))
    missing = [p for p in required if p not in params]
    if unknown or missing:
        raise ValueError(
            f"{kind} {key!r} ({cls.__name__}) takes the parameters {', '.join(accepted)}"
            + (f"; unknown: {', '.join(unknown)}" if unknown else "")
            + (f"; missing: {', '.join(missing)}" if missing else "")
        )
    return cls(**params)
