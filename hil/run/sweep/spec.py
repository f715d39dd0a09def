"""What a sweep varies: ``--grid KEY=SPEC`` axes and ``--random KEY=DIST`` draws, as parameter points.

    --grid controller.Tt=0.1:3:30          30 values, evenly spaced, ends included
    --grid controller.Tt=0.05:5:40:log     40 values, log-spaced
    --grid controller.K=0.5,0.75,1         a list (numbers, or words: antiwindup=none,tracking)
    --random plant.friction.Fc=U(0.7,1.3)  uniform;  N(mu,sigma) normal;  LogU(a,b) log-uniform

Grid axes are crossed; with random keys every grid point gets ``samples`` draws (a Monte Carlo alone
when there is no grid). Draws come from numpy's seeded generator, so a sweep is reproducible.
"""

from __future__ import annotations

import itertools
import math
import re
from dataclasses import dataclass, field
from typing import Any

import numpy as np

TOP_LEVEL = ("scenario", "plant", "drive", "controller", "reference", "metrics", "realtime")
_KEY = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)+$")
_DIST = re.compile(r"^(U|N|LogU)\(\s*([^,()]+)\s*,\s*([^,()]+)\s*\)$")
Value = float | int | str | bool


class SweepSpecError(ValueError):
    """A --grid or --random argument that cannot be read; the message names it."""


@dataclass(frozen=True)
class Distribution:
    kind: str  # "U", "N", "LogU"
    a: float
    b: float

    def draw(self, rng: np.random.Generator, n: int) -> np.ndarray:
        if self.kind == "U":
            return rng.uniform(self.a, self.b, n)
        if self.kind == "N":
            return rng.normal(self.a, self.b, n)
        return np.exp(rng.uniform(math.log(self.a), math.log(self.b), n))

    def __str__(self) -> str:
        return f"{self.kind}({self.a:g},{self.b:g})"


@dataclass(frozen=True)
class SweepSpec:
    grid: tuple[tuple[str, tuple[Value, ...]], ...] = ()
    random: tuple[tuple[str, Distribution], ...] = ()
    samples: int = 0
    seed: int = 0
    keys: tuple[str, ...] = field(init=False)

    def __post_init__(self) -> None:
        keys = [k for k, _ in self.grid] + [k for k, _ in self.random]
        dup = sorted({k for k in keys if keys.count(k) > 1})
        if dup:
            raise SweepSpecError(f"key {dup[0]!r} is swept twice")
        if self.random and self.samples < 1:
            raise SweepSpecError(f"--samples: random keys need --samples >= 1, got {self.samples}")
        if not keys:
            raise SweepSpecError("nothing to sweep: give at least one --grid KEY=SPEC or --random KEY=DIST")
        object.__setattr__(self, "keys", tuple(keys))

    def points(self) -> list[dict[str, Value]]:
        """Every point in a fixed order: grid points in row-major order, each with its draws."""
        grid = list(itertools.product(*(values for _, values in self.grid))) or [()]
        draws = max(self.samples, 1) if self.random else 1
        rng = np.random.default_rng(self.seed)
        table = {key: dist.draw(rng, len(grid) * draws) for key, dist in self.random}
        out = []
        for g, combo in enumerate(grid):
            for d in range(draws):
                point: dict[str, Value] = {key: v for (key, _), v in zip(self.grid, combo, strict=True)}
                for key, _ in self.random:
                    point[key] = float(table[key][g * draws + d])
                out.append(point)
        return out

    def describe(self) -> dict[str, Any]:
        return {
            "grid": {k: list(v) for k, v in self.grid},
            "random": {k: str(d) for k, d in self.random},
            "samples": self.samples,
            "seed": self.seed,
        }


def _key(text: str, option: str) -> str:
    key = text.strip()
    if not _KEY.match(key) or key.split(".")[0] not in TOP_LEVEL:
        raise SweepSpecError(
            f"{option} {text!r}: the key must be a dotted scenario key starting with one of "
            f"{', '.join(TOP_LEVEL)} (e.g. controller.Tt)"
        )
    return key


def _number(text: str, what: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise SweepSpecError(f"{what}: {text!r} is not a number") from None
    if not math.isfinite(value):
        raise SweepSpecError(f"{what}: {text!r} is not a finite number")
    return value


def _scalar(token: str) -> Value:
    token = token.strip()
    if token in ("true", "false"):
        return token == "true"
    try:
        number = float(token)
    except ValueError:
        return token
    if not math.isfinite(number) and token.lower() not in ("inf", "+inf", "-inf"):
        raise SweepSpecError(f"value {token!r} is not a number")
    return int(number) if re.fullmatch(r"[+-]?\d+", token) else number


def parse_grid(arg: str) -> tuple[str, tuple[Value, ...]]:
    key, sep, spec = arg.partition("=")
    if not sep or not spec.strip():
        raise SweepSpecError(f"--grid {arg!r}: expected KEY=SPEC (a:b:n, a:b:n:log or v1,v2,...)")
    key = _key(key, "--grid")
    spec = spec.strip()
    what = f"--grid {key}"
    if ":" in spec:
        parts = spec.split(":")
        log = parts[-1] == "log"
        if log:
            parts = parts[:-1]
        if len(parts) != 3:
            raise SweepSpecError(f"{what}={spec}: a range is a:b:n or a:b:n:log")
        a, b = _number(parts[0], what), _number(parts[1], what)
        try:
            n = int(parts[2])
        except ValueError:
            raise SweepSpecError(f"{what}={spec}: n = {parts[2]!r} is not an integer") from None
        if n < 1:
            raise SweepSpecError(f"{what}={spec}: n must be >= 1, got {n}")
        if log and not (a > 0 and b > 0):
            raise SweepSpecError(f"{what}={spec}: log spacing needs a > 0 and b > 0")
        spaced = np.geomspace(a, b, n) if log else np.linspace(a, b, n)
        return key, tuple(float(v) for v in spaced)
    values = tuple(_scalar(t) for t in spec.split(","))
    if any(v == "" for v in values):
        raise SweepSpecError(f"{what}={spec}: empty value in the list")
    return key, values


def parse_random(arg: str) -> tuple[str, Distribution]:
    key, sep, spec = arg.partition("=")
    if not sep:
        raise SweepSpecError(f"--random {arg!r}: expected KEY=U(a,b), KEY=N(mu,sigma) or KEY=LogU(a,b)")
    key = _key(key, "--random")
    m = _DIST.match(spec.strip())
    if not m:
        raise SweepSpecError(f"--random {key}={spec}: expected U(a,b), N(mu,sigma) or LogU(a,b)")
    kind, a, b = m.group(1), _number(m.group(2), f"--random {key}"), _number(m.group(3), f"--random {key}")
    if kind in ("U", "LogU") and not a < b:
        raise SweepSpecError(f"--random {key}={spec}: needs a < b")
    if kind == "LogU" and not a > 0:
        raise SweepSpecError(f"--random {key}={spec}: log-uniform needs a > 0")
    if kind == "N" and not b > 0:
        raise SweepSpecError(f"--random {key}={spec}: sigma must be > 0")
    return key, Distribution(kind, a, b)
