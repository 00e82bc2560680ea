"""The streaming estimator interface every method implements."""
from __future__ import annotations

import abc

from rigcore.batch import SampleBatch

from .estimates import Estimates


class Estimator(abc.ABC):
    """Consumes consecutive sample batches; the output does not depend on how they are chunked."""

    name: str
    params: object
    notices: list[str]
    """One-line messages for the user about the whole run (e.g. why there is no rate); the
    command line prints each once after `finish()`."""

    def __new__(cls, *args, **kwargs):
        obj = super().__new__(cls)
        obj.notices = []
        return obj

    @abc.abstractmethod
    def update(self, batch: SampleBatch) -> Estimates:
        """Feed the next batch; returns the estimates that became available."""

    @abc.abstractmethod
    def finish(self) -> Estimates:
        """End of stream: returns whatever is still pending."""
