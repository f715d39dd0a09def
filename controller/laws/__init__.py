"""Control laws: PID with anti-windup, state-space, observer, RST, cascade, friction compensation.
``build_law(section, dt)`` turns a scenario table into a law."""

from controller.laws.base import ControlLaw, Measurement
from controller.laws.cascade import Cascade
from controller.laws.composite import CompensatedLaw, Compensator
from controller.laws.open_loop import OpenLoop
from controller.laws.pid import PID
from controller.laws.registry import COMPENSATORS, LAWS, build_law
from controller.laws.rst import RST
from controller.laws.state_feedback import StateFeedbackObserver
from controller.laws.statespace import StateSpaceController

__all__ = [
    "COMPENSATORS",
    "LAWS",
    "PID",
    "RST",
    "Cascade",
    "CompensatedLaw",
    "Compensator",
    "ControlLaw",
    "Measurement",
    "OpenLoop",
    "StateFeedbackObserver",
    "StateSpaceController",
    "build_law",
]
