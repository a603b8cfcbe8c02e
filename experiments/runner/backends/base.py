"""The `Backend` interface every place trials run implements, and `BackendLostError`."""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any, Protocol


class BackendLostError(RuntimeError):
    """The workers or the cluster went away and the run cannot go on (what was saved stays saved)."""


class Backend(Protocol):
    """The shape of SB3's ``VecEnv.step_async`` / ``step_wait``: submit work, wait for some of it."""

    def start(self, jobs: int) -> int:
        """Start the workers; return how many trials can run at once."""

    def batch_size(self, n_trials: int, workers: int) -> int:
        """How many trials go into one submitted unit of work."""

    def submit(self, batch: Sequence) -> Any:
        """Start running ``batch`` (TrialSpecs); return a handle."""

    def wait(self, handles: Iterable[Any], timeout: float) -> list[Any]:
        """The handles among ``handles`` that finished within ``timeout`` s (maybe none)."""

    def result(self, handle: Any) -> list[dict]:
        """The records of a finished handle, in its batch's order; raises what the work raised."""

    def cancel(self, handles: Iterable[Any]) -> None:
        """Stop the work of ``handles`` now, and the workers with it."""

    def close(self) -> None:
        """Release the workers (after the last result, or after `cancel`)."""
