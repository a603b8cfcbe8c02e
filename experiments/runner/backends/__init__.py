"""Where a study's trials run: one `Backend` interface, so the loop that fills, waits, saves and
stops (`experiments.runner.run.drive`) is written once.

| backend | where trials run                                                                         |
|---------|------------------------------------------------------------------------------------------|
| local   | ``jobs`` worker processes on this machine (`local.LocalPool`; one job: in the driver)    |
| ray     | Ray Core tasks over batches of trials (`ray_tasks.RayTasks`), a local instance or a cluster |

Either way the driver saves every record, so the files and rows do not depend on the backend.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any, Protocol

BACKENDS = ("local", "ray")


class BackendLost(RuntimeError):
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


def check_backend(backend: str, address: str | None = None) -> None:
    """ValueError for an unknown backend, an address without Ray, or Ray not installed."""
    if backend not in BACKENDS:
        raise ValueError(f"unknown backend {backend!r}; valid: {', '.join(BACKENDS)}")
    if address and backend != "ray":
        raise ValueError("an address (of a Ray cluster) needs the ray backend")
    if backend == "ray":
        from experiments.runner.backends.ray_tasks import import_ray

        import_ray()


def make_backend(backend: str, address: str | None = None) -> Backend:
    """The backend of that name (``address``: a Ray cluster's, for ``ray``)."""
    check_backend(backend, address)
    if backend == "ray":
        from experiments.runner.backends.ray_tasks import RayTasks

        return RayTasks(address)
    from experiments.runner.backends.local import LocalPool

    return LocalPool()
