"""Friction models of the lecture (static maps, model c, Karnopp, Armstrong, Dahl, bristle, reset
integrator, Bliman-Sorine, LuGre). ``build_friction(section)`` turns a scenario table into a model;
``build_batch_friction(name, params, n)`` steps one model over N parameter sets with numpy."""

from plant_emulator.friction._params import ParameterError
from plant_emulator.friction.armstrong import Armstrong, ArmstrongParams
from plant_emulator.friction.base import BatchFrictionModel, FrictionModel
from plant_emulator.friction.bliman_sorine import (
    BlimanSorine1,
    BlimanSorine1Params,
    BlimanSorine2,
    BlimanSorine2Params,
)
from plant_emulator.friction.bristle import Bristle, BristleParams
from plant_emulator.friction.dahl import BatchDahl, Dahl, DahlParams
from plant_emulator.friction.karnopp import Karnopp, KarnoppParams
from plant_emulator.friction.lugre import BatchLuGre, LuGre, LuGreParams
from plant_emulator.friction.registry import (
    BATCH_FRICTION_MODELS,
    FRICTION_MODELS,
    build_batch_friction,
    build_friction,
    make_friction,
    params_class,
)
from plant_emulator.friction.reset_integrator import ResetIntegrator, ResetIntegratorParams
from plant_emulator.friction.static import (
    Coulomb,
    CoulombParams,
    CoulombViscous,
    CoulombViscousParams,
    ModelC,
    ModelCParams,
    NoFriction,
    NoFrictionParams,
    Stribeck,
    StribeckParams,
    Viscous,
    ViscousParams,
)

__all__ = [
    "BATCH_FRICTION_MODELS",
    "FRICTION_MODELS",
    "Armstrong",
    "ArmstrongParams",
    "BatchDahl",
    "BatchFrictionModel",
    "BatchLuGre",
    "BlimanSorine1",
    "BlimanSorine1Params",
    "BlimanSorine2",
    "BlimanSorine2Params",
    "Bristle",
    "BristleParams",
    "Coulomb",
    "CoulombParams",
    "CoulombViscous",
    "CoulombViscousParams",
    "Dahl",
    "DahlParams",
    "FrictionModel",
    "Karnopp",
    "KarnoppParams",
    "LuGre",
    "LuGreParams",
    "ModelC",
    "ModelCParams",
    "NoFriction",
    "NoFrictionParams",
    "ParameterError",
    "ResetIntegrator",
    "ResetIntegratorParams",
    "Stribeck",
    "StribeckParams",
    "Viscous",
    "ViscousParams",
    "build_batch_friction",
    "build_friction",
    "make_friction",
    "params_class",
]
