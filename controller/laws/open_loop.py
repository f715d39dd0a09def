"""Open-loop command for friction experiments (pre-sliding force ramp, break-away ramp, stick-slip with
zero drive torque): the command is zero, the reference itself, or a profile of its own."""

from __future__ import annotations

from collections.abc import Callable
from typing import Annotated

from controller.laws.base import ControlLaw, Measurement
from controller.laws.params import anything, choice, validated

COMMANDS = ("zero", "reference", "profile")


class OpenLoop(ControlLaw):
    """u = 0, u = r, or u = profile(t) with t the measurement's time stamp."""

    name = "open_loop"

    def __init__(
        self,
        dt: float,
        command: Annotated[str, choice(COMMANDS, "u = 0, u = r, or u = profile(t)")] = "zero",
        profile: Annotated[
            Callable[[float], float] | None, anything("N or Nm", "u(t) for command = 'profile' (a reference table)")
        ] = None,
    ) -> None:
        super().__init__(dt)
        self.command = validated(OpenLoop, locals())["command"]
        if (command == "profile") != (profile is not None):
            raise ValueError(
                f"profile: needed exactly when command = 'profile', got command={command!r}, profile={profile!r}"
            )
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
