"""Batch forms of the control laws: the same law over N parameter sets, stepped together with numpy.

``batch_law(laws)`` takes N scalar laws built by the registry (so defaults and checks stay where they
are stated once) and returns one batch law whose arrays hold their parameters. Each batch law mirrors
its scalar law operation for operation, so a batched sweep point equals its scalar offline run.
Laws without a batch form raise :class:`NotBatchable`; a sweep then runs those points one by one.
"""

from controller.laws.batch.base import BatchLaw, BatchMeasurement, NotBatchable
from controller.laws.batch.build import batch_law

__all__ = ["BatchLaw", "BatchMeasurement", "NotBatchable", "batch_law"]
