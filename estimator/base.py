"""The streaming estimator interface every method implements."""
from __future__ import annotations

import abc

from rigcore.batch import SampleBatch

from .estimates import Estimates


class Estimator(abc.ABC):
    """Consumes consecutive sample batches; the output does not depend on how they are chunked."""

    name: str
    params: object

    @abc.abstractmethod
    def update(self, batch: SampleBatch) -> Estimates:
        """Feed the next batch; returns the estimates that became available."""

    @abc.abstractmethod
    def finish(self) -> Estimates:
        """End of stream: returns whatever is still pending."""
