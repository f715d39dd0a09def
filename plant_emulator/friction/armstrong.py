"""Armstrong-Hélouvry seven-parameter model (1991/1994) with explicit stick/slip switching.

Stick (pre-sliding):  F = sigma0 xp + sigma1 v,  xp = pre-sliding displacement.
Slip:                 F = [Fc + Fs(gamma, t_d) / (1 + (v(t - tauL)/vs)^2)] sgn v + Fv v
                      Fs(gamma, t_d) = Fs_a + (Fs_inf - Fs_a) t_d / (t_d + gamma)

Fs_inf is the Stribeck (excess over Coulomb) magnitude after a long dwell, so the break-away force after
a dwell t_d is Fc + Fs(gamma, t_d); Fs_a is the Stribeck friction at the end of the previous slide; t_d
is the time stuck. The model breaks away when the pre-sliding spring force reaches that level and
sticks again when friction brings v through zero.

Extension beyond the seven parameters: sigma1 damps the pre-sliding spring (the original has none,
which rings at sqrt(sigma0/m) forever). Stick is integrated implicitly (stable at any step).
On reset the body is taken to be freshly at rest: t_d = 0 and Fs_a = 0.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

from plant_emulator.friction._params import check_fields, param, step_input_error
from plant_emulator.friction.base import FrictionModel


@dataclass(frozen=True, slots=True)
class ArmstrongParams:
    Fc: float = param(1.0, "N", "Coulomb friction", ge=0)
    Fv: float = param(0.4, "N s/m", "viscous friction", ge=0)
    Fs_inf: float = param(0.5, "N", "Stribeck magnitude after a long dwell (break-away = Fc + Fs_inf)", ge=0)
    vs: float = param(0.001, "m/s", "Stribeck velocity (Lorentzian shape)", gt=0)
    tauL: float = param(0.005, "s", "frictional memory: the Stribeck term sees v(t - tauL)", ge=0)
    gamma: float = param(1.0, "s", "dwell time at which static friction has risen half way", ge=0)
    sigma0: float = param(1e5, "N/m", "pre-sliding (tangential) stiffness", gt=0)
    sigma1: float = param(316.23, "N s/m", "pre-sliding damping (extension, 0 = undamped original)", ge=0)

    def __post_init__(self) -> None:
        check_fields(self)


class Armstrong(FrictionModel):
    name = "armstrong"
    Params = ArmstrongParams

    def __init__(self, params: ArmstrongParams | None = None) -> None:
        self.params = ArmstrongParams() if params is None else params
        self.reset()

    def reset(self, v0: float = 0.0) -> None:
        self.t = 0.0
        self.stuck = v0 == 0.0
        self.xp = 0.0
        self.t_dwell = 0.0
        self.Fs_a = 0.0
        self.Fs_slide = self.params.Fs_inf  # moving at reset: as after a long dwell
        self.Fs_last = 0.0  # Stribeck friction of the latest slip step
        self._hist: deque[tuple[float, float]] = deque([(-math.inf, v0)])

    def static_level(self) -> float:
        """Stribeck magnitude Fs(gamma, t_d) reached after the current dwell."""
        p = self.params
        td = self.t_dwell
        rise = 1.0 if p.gamma == 0.0 else td / (td + p.gamma)
        return self.Fs_a + (p.Fs_inf - self.Fs_a) * rise

    def breakaway_force(self) -> float:
        return self.params.Fc + self.static_level()

    def steady_state_force(self, v: float) -> float:
        p = self.params
        if v == 0.0:
            return 0.0
        c = p.Fc + p.Fs_inf / (1.0 + (v / p.vs) ** 2)
        return (c if v > 0 else -c) + p.Fv * v

    def _lagged_velocity(self, v: float) -> float:
        """v(t - tauL) by linear interpolation in the recorded history (v at step starts)."""
        tauL = self.params.tauL
        hist = self._hist
        hist.append((self.t, v))
        if tauL == 0.0:
            hist.popleft()
            return v
        target = self.t - tauL
        while len(hist) > 2 and hist[1][0] <= target:
            hist.popleft()
        (t0, v0), (t1, v1) = hist[0], hist[1]
        if target <= t0 or t0 == -math.inf:  # no mutate(<= -> <): before the history or at t0: v0 either way
            return v0
        if target >= t1:
            return v1
        return v0 + (v1 - v0) * (target - t0) / (t1 - t0)

    def step(self, v: float, f_ext: float, mass: float, dt: float) -> tuple[float, float]:
        if not (dt > 0.0 and mass > 0.0):
            raise step_input_error(mass, dt)
        p = self.params
        v_lag = self._lagged_velocity(v)
        self.t += dt
        if self.stuck:
            self.t_dwell += dt
            # implicit Euler on the pre-sliding spring-damper: stable for any sigma0*dt^2/m
            k = dt / mass
            v1 = (v + k * (f_ext - p.sigma0 * self.xp)) / (1.0 + k * p.sigma1 + k * dt * p.sigma0)
            self.xp += dt * v1
            F = p.sigma0 * self.xp + p.sigma1 * v1
            if abs(p.sigma0 * self.xp) > self.breakaway_force():  # no mutate(> -> >=): measure zero
                self.stuck = False
                self.Fs_slide = self.static_level()
                self.xp = 0.0
            return v1, F
        sg = 1.0 if v > 0 else -1.0 if v < 0 else (1.0 if f_ext > 0 else -1.0)
        r = v_lag / p.vs
        self.Fs_last = self.Fs_slide / (1.0 + r * r)
        fc = sg * (p.Fc + self.Fs_last)
        v1 = (v + dt * (f_ext - fc) / mass) / (1.0 + dt * p.Fv / mass)
        if v1 * sg <= 0.0 and (v != 0.0 or v1 != 0.0):  # no mutate(<= -> <): v1 == 0 exactly with v != 0: measure zero
            # friction brought the body to rest: stick, preloading the spring with the held force
            self.stuck = True
            self.t_dwell = 0.0
            self.Fs_a = self.Fs_last
            F = f_ext + mass * v / dt
            hold = min(abs(f_ext), p.Fc + self.Fs_a)
            self.xp = math.copysign(hold, f_ext) / p.sigma0
            return 0.0, F
        return v1, fc + p.Fv * v1

    def state(self) -> dict[str, float]:
        return {
            "stuck": float(self.stuck),
            "xp": self.xp,
            "t_dwell": self.t_dwell,
            "Fs_level": self.static_level() if self.stuck else self.Fs_slide,
        }
