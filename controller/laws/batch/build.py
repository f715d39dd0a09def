"""``batch_law(laws)``: N scalar laws of one structure -> their batch form."""

from __future__ import annotations

from collections.abc import Sequence

from controller.laws.base import ControlLaw
from controller.laws.batch.base import BatchLaw, NotBatchable
from controller.laws.batch.compensators import BATCH_COMPENSATORS, BatchCompensated
from controller.laws.batch.open_loop import BatchOpenLoop
from controller.laws.batch.pid import BatchPID
from controller.laws.composite import CompensatedLaw
from controller.laws.open_loop import OpenLoop
from controller.laws.pid import PID


def batch_law(laws: Sequence[ControlLaw]) -> BatchLaw:
    """The batch form of N laws that differ only in numbers; NotBatchable says why not otherwise."""
    if not laws:
        raise ValueError("laws: need at least one law")
    kinds = {type(law) for law in laws}
    if len(kinds) != 1:
        raise NotBatchable(f"controller.law differs between points ({sorted(k.__name__ for k in kinds)})")
    first = laws[0]
    if isinstance(first, PID):
        return BatchPID(laws)  # type: ignore[arg-type]
    if isinstance(first, OpenLoop):
        return BatchOpenLoop(laws)  # type: ignore[arg-type]
    if isinstance(first, CompensatedLaw):
        comp_laws: Sequence[CompensatedLaw] = laws  # type: ignore[assignment]
        base = batch_law([law.base for law in comp_laws])
        shapes = {tuple(type(c) for c in law.compensators) for law in comp_laws}
        if len(shapes) != 1:
            raise NotBatchable("controller.compensation differs between points")
        batches = []
        for i, kind in enumerate(next(iter(shapes))):
            cls = BATCH_COMPENSATORS.get(kind)
            if cls is None:
                raise NotBatchable(f"compensator {kind.__name__} has no batch form")
            batches.append(cls([law.compensators[i] for law in comp_laws]))
        return BatchCompensated(base, batches)
    raise NotBatchable(f"law {type(first).__name__} has no batch form")
