"""Where a study's trials run: one `Backend` interface, so the loop that fills, waits, saves and
stops (`experiments.runner.run.drive`) is written once.

| backend | where trials run                                                                         |
|---------|------------------------------------------------------------------------------------------|
| local   | ``jobs`` worker processes on this machine (`local.LocalPool`; one job: in the driver)    |
| ray     | Ray Core tasks over batches of trials (`ray_tasks.RayTasks`), a local instance or a cluster |

Either way the driver saves every record, so the files and rows do not depend on the backend.
"""

from __future__ import annotations

from experiments.runner.backends.base import Backend, BackendLostError

BACKENDS = ("local", "ray")
__all__ = ["BACKENDS", "Backend", "BackendLostError", "check_backend", "make_backend"]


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
