"""Model names used in scenario files and the builders that turn parameters into models.

Scenario table::

    [plant.friction]
    model = "lugre"
    sigma0 = 1e5
    Fs = 1.5

Keys are the field names of the model's parameter dataclass; missing keys take the documented
defaults; unknown keys and out-of-range values raise a ConfigError naming the dotted key. Defaults,
units and bounds are the fields' own (``plant_emulator.params``): this module restates none of them.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import fields
from typing import Any

import numpy as np

from plant_emulator.friction._params import ParameterError
from plant_emulator.friction.armstrong import Armstrong
from plant_emulator.friction.base import BatchFrictionModel, FrictionModel
from plant_emulator.friction.bliman_sorine import BlimanSorine1, BlimanSorine2
from plant_emulator.friction.bristle import Bristle
from plant_emulator.friction.dahl import BatchDahl, Dahl
from plant_emulator.friction.karnopp import Karnopp
from plant_emulator.friction.lugre import BatchLuGre, LuGre
from plant_emulator.friction.reset_integrator import ResetIntegrator
from plant_emulator.friction.sliding import BatchSlidingStickModel
from plant_emulator.friction.static import (
    Coulomb,
    CoulombViscous,
    ModelC,
    NoFriction,
    Stribeck,
    Viscous,
)
from plant_emulator.params import ConfigError, Section

_MODELS: dict[str, type[FrictionModel]] = {
    cls.name: cls
    for cls in (
        NoFriction,
        Coulomb,
        Viscous,
        CoulombViscous,
        Stribeck,
        ModelC,
        Karnopp,
        Armstrong,
        Dahl,
        Bristle,
        ResetIntegrator,
        BlimanSorine1,
        BlimanSorine2,
        LuGre,
    )
}

#: every name accepted as ``plant.friction.model``
FRICTION_MODELS: tuple[str, ...] = tuple(_MODELS)

#: models that also have a numpy batch implementation (``build_batch_friction``)
_SLIDING_FAMILY = ("none", "coulomb", "viscous", "coulomb_viscous", "stribeck", "model_c", "karnopp")
BATCH_FRICTION_MODELS: tuple[str, ...] = (*_SLIDING_FAMILY, "dahl", "lugre")


def params_class(name: str) -> type:
    """The parameter dataclass of model ``name``."""
    if name not in _MODELS:
        raise ValueError(f"friction model: expected one of {', '.join(FRICTION_MODELS)}, got {name!r}")
    return _MODELS[name].Params  # type: ignore[attr-defined]


def make_friction(name: str, **params: Any) -> FrictionModel:
    """Build a model from keyword parameters (code and tests); ValueError names a bad parameter."""
    cls = _MODELS.get(name)
    if cls is None:
        params_class(name)  # raises the error listing the names
    pcls = cls.Params  # type: ignore[union-attr]
    _reject_unknown(name, pcls, params)
    return cls(pcls(**params))  # type: ignore[call-arg, misc]


def _reject_unknown(name: str, pcls: type, params: Mapping[str, Any]) -> None:
    known = sorted(f.name for f in fields(pcls))
    unknown = sorted(set(params) - set(known))
    if unknown:
        raise ValueError(f"{name}: unknown parameter(s) {', '.join(unknown)}; known: {', '.join(known)}")


def build_friction(section: Section) -> FrictionModel:
    """The model described by a ``[plant.friction]`` table (``model`` plus that model's parameters)."""
    name = section.choice("model", FRICTION_MODELS)
    cls = _MODELS[name]
    params = section.build(cls.Params)  # type: ignore[attr-defined]
    section.done()
    return cls(params)  # type: ignore[call-arg]


def _expand(name: str, pcls: type, params: Mapping[str, Any], n: int) -> list[Any]:
    """One validated params object per batch element (scalars broadcast to all N)."""
    _reject_unknown(name, pcls, params)
    cols: dict[str, np.ndarray] = {}
    for key, value in params.items():
        arr = np.asarray(value)
        if arr.ndim == 0:
            arr = np.broadcast_to(arr, (n,))
        elif arr.shape != (n,):
            raise ValueError(f"{name}.{key}: expected a scalar or an array of shape ({n},), got {arr.shape}")
        cols[key] = arr
    out = []
    for i in range(n):
        try:
            out.append(pcls(**{k: col[i].item() for k, col in cols.items()}))
        except ParameterError as e:
            raise ParameterError(e.owner, f"{e.param}[{i}]", e.value, e.rule) from e
    return out


def build_batch_friction(
    name: str, params: Mapping[str, np.ndarray | float | str] | None = None, n: int = 1
) -> BatchFrictionModel:
    """The model ``name`` over N parameter sets; each parameter is a scalar or an array of shape (N,)."""
    if not (isinstance(n, int) and n >= 1):
        raise ValueError(f"n: must be an integer >= 1, got {n!r}")
    if name not in BATCH_FRICTION_MODELS:
        raise ValueError(f"batch friction model: expected one of {', '.join(BATCH_FRICTION_MODELS)}, got {name!r}")
    pcls = params_class(name)
    plist = _expand(name, pcls, params or {}, n)
    if name in _SLIDING_FAMILY:
        model: BatchFrictionModel = BatchSlidingStickModel([p.coefficients() for p in plist])
    else:
        arrays = {f.name: np.array([getattr(p, f.name) for p in plist], dtype=float) for f in fields(pcls)}
        model = (BatchLuGre if name == "lugre" else BatchDahl)(arrays, n)
    model.name = name
    return model


__all__ = [
    "BATCH_FRICTION_MODELS",
    "FRICTION_MODELS",
    "ConfigError",
    "build_batch_friction",
    "build_friction",
    "make_friction",
    "params_class",
]
