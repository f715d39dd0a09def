"""Open-loop command for friction experiments (pre-sliding force ramp, break-away ramp, stick-slip with
zero drive torque): the command is zero, the reference itself, or a profile of its own."""

from __future__ import annotations

from collections.abc import Callable

from controller.laws.base import ControlLaw, Measurement
from controller.laws.checks import check_choice

COMMANDS = ("zero", "reference", "profile")


class OpenLoop(ControlLaw):
    """u = 0, u = r, or u = profile(t) with t the measurement's time stamp."""

    name = "open_loop"

    def __init__(self, dt: float, command: str = "zero",
                 profile: Callable[[float], float] | None = None) -> None:
        super().__init__(dt)
        self.command = check_choice("command", command, COMMANDS)
        if (command == "profile") != (profile is not None):
            raise ValueError(f"profile: needed exactly when command = 'profile', got command={command!r}, "
                             f"profile={profile!r}")
        self.profile = profile
        self.reset()

    def reset(self) -> None:
        self._u = 0.0

    def update(self, reference: float, meas: Measurement) -> float:
        if self.command == "reference":
            self._u = float(reference)
        elif self.command == "profile":
            assert self.profile is not None
            self._u = float(self.profile(meas.t))
        else:
            self._u = 0.0
        return self._u

    def signals(self) -> dict[str, float]:
        return {"u": self._u}
