"""The Stribeck curve shared by the static maps, Karnopp, Armstrong and LuGre.

Magnitude of the velocity-weakening part:  C(|v|) = Fc + (Fs - Fc) * shape(|v|/vs), with
shape = exp(-r^d) (exponential; d = 2 Gaussian, d = 1 Tustin) or 1/(1 + r^d) (Lorentzian, Armstrong).
"""

from __future__ import annotations

import math

import numpy as np

STRIBECK_FORMS = ("exponential", "lorentzian")


def stribeck_magnitude(speed: float, Fc: float, Fs: float, vs: float, d: float, lorentzian: bool = False) -> float:
    """C(|v|) for a speed >= 0 (scalar, math only: this runs in the 1 kHz loop)."""
    r = speed / vs
    rd = r * r if d == 2.0 else r**d
    if lorentzian:
        return Fc + (Fs - Fc) / (1.0 + rd)
    return Fc + (Fs - Fc) * math.exp(-rd)  # underflows harmlessly to Fc at high speed


def stribeck_magnitude_np(
    speed: np.ndarray,
    Fc: np.ndarray,
    Fs: np.ndarray,
    vs: np.ndarray,
    d: np.ndarray,
    lorentzian: np.ndarray | bool = False,
) -> np.ndarray:
    """C(|v|) elementwise over arrays (batched sweeps)."""
    rd = (speed / vs) ** d
    return np.where(lorentzian, Fc + (Fs - Fc) / (1.0 + rd), Fc + (Fs - Fc) * np.exp(-rd))
