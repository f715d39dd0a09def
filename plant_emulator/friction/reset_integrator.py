"""Reset-integrator model (Haessig & Friedland 1991).

    dz/dt = 0 if (v > 0 and z >= z0) or (v < 0 and z <= -z0), else v
    F     = (1 + a(z)) sigma0 z + sigma1 dz/dt,   a(z) = a if |z| < z0 else 0

Stuck (|z| < z0) the bristle spring holds up to Fs = (1 + a) sigma0 z0; at |z| = z0 the integrator
stops and the force drops to the sliding level sigma0 z0 (a factor 1/(1 + a)).
"""

from __future__ import annotations

from dataclasses import dataclass

from plant_emulator.friction._params import check_fields, param, step_input_error
from plant_emulator.friction.base import FrictionModel


@dataclass(frozen=True, slots=True)
class ResetIntegratorParams:
    sigma0: float = param(1e5, "N/m", "bristle stiffness (sliding force sigma0*z0)", gt=0)
    sigma1: float = param(316.23, "N s/m", "damping of the stuck phase", ge=0)
    a: float = param(0.5, "-", "stiction boost while stuck: Fs = (1 + a) sigma0 z0", ge=0)
    z0: float = param(1e-5, "m", "bristle deflection at which the integrator stops", gt=0)

    def __post_init__(self) -> None:
        check_fields(self)


class ResetIntegrator(FrictionModel):
    name = "reset_integrator"
    Params = ResetIntegratorParams

    def __init__(self, params: ResetIntegratorParams | None = None) -> None:
        self.params = ResetIntegratorParams() if params is None else params
        self.z = 0.0

    def reset(self, v0: float = 0.0) -> None:
        z0 = self.params.z0
        self.z = z0 if v0 > 0 else -z0 if v0 < 0 else 0.0

    def steady_state_force(self, v: float) -> float:
        p = self.params
        return 0.0 if v == 0.0 else (p.sigma0 * p.z0 if v > 0 else -p.sigma0 * p.z0)

    def step(self, v: float, f_ext: float, mass: float, dt: float) -> tuple[float, float]:
        if not (dt > 0.0 and mass > 0.0):
            raise step_input_error(mass, dt)
        p = self.params
        z = self.z
        z1 = min(p.z0, max(-p.z0, z + dt * v))
        # the integrator only stops in the direction of motion; a reversal at |z| = z0 restarts it
        if (v > 0 and z >= p.z0) or (v < 0 and z <= -p.z0):
            z1 = z
        stuck = -p.z0 < z1 < p.z0
        F = (1.0 + p.a if stuck else 1.0) * p.sigma0 * z1 + p.sigma1 * (z1 - z) / dt
        self.z = z1
        return v + dt * (f_ext - F) / mass, F

    def state(self) -> dict[str, float]:
        return {"z": self.z}
