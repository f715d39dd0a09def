"""Lost answers of a drive that answers in order but numbers nothing (MIT mode, ODrive CAN Simple)."""

from __future__ import annotations

from collections import deque
from typing import Protocol


class InOrderMaster(Protocol):
    pending: deque[int]  # what each answer still to come answers, oldest first
    carry_run: int  # period starts in a row with earlier requests unanswered while the drive answers
    carry_least: int  # ... and the fewest such requests at any of them
    resync_periods: int
    lost_answers: int


def give_up_lost(m: InOrderMaster, answered_in_period: int) -> None:
    """Requests of earlier periods still unanswered as a period opens are late or lost: no answer says
    which. Late ones drain the count when their answers come; a lost one holds it up while the drive
    answers later requests. After ``resync_periods`` such period starts in a row the fewest requests
    held are given up (the oldest: the drive answers in order)."""
    carried = len(m.pending)
    if not (carried and answered_in_period):
        m.carry_run = 0
        return
    m.carry_least = carried if m.carry_run == 0 else min(m.carry_least, carried)
    m.carry_run += 1
    if m.carry_run >= m.resync_periods:
        for _ in range(m.carry_least):
            m.pending.popleft()
        m.lost_answers += m.carry_least
        m.carry_run = 0
