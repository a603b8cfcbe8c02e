"""The ``ray`` backend: trials as Ray Core tasks, a batch of trials per task.

Trials are grouped into batches, one Ray task per batch, so Ray's per-task cost (scheduling,
serialising the spec and the record, about a millisecond) stays small beside a batch's run time
(a trial takes 0.2-1 s). At most ``2 x workers`` batches are in flight (the Ray docs' pattern
"Using ray.wait to limit the number of pending tasks"): the driver submits, waits for any batch with
``ray.wait``, saves its records (atomically, in the driver, as the local pool does) and submits the
next one (`experiments.runner.run.drive`). A trial's outcome depends on its spec alone (its seed
included), so batching, worker count and node placement never change a row.

Ray itself: with ``address`` the driver joins an existing cluster (``ray start --head`` on one node,
``ray start --address HEAD:6379`` on the others) and uses the cluster's CPUs; without it, a local
Ray instance is started with ``num_cpus=jobs`` and an object store of :data:`OBJECT_STORE_BYTES`,
and shut down afterwards. A Ray instance already running in this process (``ray.init`` called
before, e.g. by a test fixture) is used as it is and left running.

Workers import the project as an installed package: every node needs ``pip install -e '.[ray]'``
of the same source (a local instance's workers inherit the driver's environment, PYTHONPATH
included). No ``runtime_env`` is shipped: results folders and virtual environments beside the
source would be uploaded with it.

Faults: a task whose worker process dies (killed, out of memory) is retried by Ray, up to
:data:`TASK_RETRIES` times, on any worker, so a lost worker or node costs its batch, not the run.
When the cluster itself goes away (its head node, the local instance's raylet, a ``ray stop`` on
the machine), the run ends with `BackendLostError`: one message, every record already back saved.
An address where nothing answers is refused at once (ValueError), not retried.
"""

from __future__ import annotations

import contextlib
import math
import socket
from collections.abc import Iterator
from types import ModuleType

from experiments.runner.backends.base import BackendLostError

OBJECT_STORE_BYTES = 200 * 1024**2  # a local instance's object store: records are small (a trajectory each)
MAX_BATCH = 8  # trials per task at most: a few seconds of work, so an interrupt or a lost node costs little
INSTALL_HINT = "the ray backend needs Ray, which is not installed: pip install -e '.[ray]'"


def import_ray():
    """The ``ray`` module, or ValueError with the install command."""
    try:
        import ray
    except ImportError:
        raise ValueError(INSTALL_HINT) from None
    return ray


def check_reachable(address: str, timeout: float = 5.0) -> None:
    """ValueError unless something answers at a ``HOST:PORT`` address (a cluster's head, its GCS
    port): Ray itself retries an unreachable address for minutes. Other forms ("auto",
    "ray://...") are left to Ray."""
    host, sep, port = address.rpartition(":")
    if not sep or "/" in address or not port.isdigit():
        return
    try:
        socket.create_connection((host, int(port)), timeout=timeout).close()
    except OSError as error:
        raise ValueError(f"no Ray cluster answers at {address} ({error.strerror or error}): start one with "
                         "`ray start --head`, or check --address") from None


@contextlib.contextmanager
def ray_session(address: str | None, num_cpus: int) -> Iterator:
    """Ray, connected: to ``address``, to the instance already running in this process, or to a new
    local instance of ``num_cpus`` CPUs (shut down on leaving). ValueError for an address where no
    cluster answers."""
    ray = import_ray()
    if ray.is_initialized():
        yield ray
        return
    if address:
        check_reachable(address)
        try:
            ray.init(address=address, log_to_driver=False)
        except ConnectionError as error:  # e.g. "auto" with no cluster on this machine
            raise ValueError(f"no Ray cluster at {address}: {error}") from None
    else:
        # "local": a new instance of this process's own, never one found on the machine (another
        # study's, a test worker's, a `ray start` without --address given): that needs --address
        ray.init(address="local", num_cpus=num_cpus, object_store_memory=OBJECT_STORE_BYTES,
                 include_dashboard=False, log_to_driver=False)
    try:
        yield ray
    finally:
        ray.shutdown()


def batch_size(n_trials: int, workers: int) -> int:
    """ceil(n / (4 workers)), within [1, MAX_BATCH]: about four batches per worker, so the last
    batches to finish are short and the workers end together."""
    return max(1, min(MAX_BATCH, math.ceil(n_trials / (4 * max(1, workers)))))


TASK_RETRIES = 3  # Ray retries a task whose worker died this many times (not a task that raised)


def run_batch(specs: list) -> list[dict]:
    """One Ray task: run each trial (one torch thread per worker, as in the local pool)."""
    from experiments.runner.trial import init_worker, run_one

    init_worker()
    return [run_one(spec) for spec in specs]


class RayTasks:
    """Batches of trials as Ray tasks, on a local instance of ``jobs`` CPUs or the cluster at ``address``."""

    def __init__(self, address: str | None = None) -> None:
        self.address = address
        self._session: contextlib.ExitStack | None = None
        self._ray: ModuleType | None = None  # the ray module, connected, from start()
        self._task = None

    def start(self, jobs: int) -> int:
        self._session = contextlib.ExitStack()
        self._ray = ray = self._session.enter_context(ray_session(self.address, jobs))
        self._task = ray.remote(num_cpus=1, max_retries=TASK_RETRIES, retry_exceptions=False)(run_batch)
        return max(1, int(ray.cluster_resources().get("CPU", jobs)))

    def batch_size(self, n_trials: int, workers: int) -> int:
        return batch_size(n_trials, workers)

    def submit(self, batch):
        return self._task.remote(list(batch))

    def wait(self, handles, timeout: float) -> list:
        assert self._ray is not None  # start() came first
        with self._lost():
            done, _ = self._ray.wait(list(handles), num_returns=1, timeout=timeout)
        return done

    def result(self, handle) -> list[dict]:
        assert self._ray is not None  # start() came first
        with self._lost():
            return self._ray.get(handle)

    @contextlib.contextmanager
    def _lost(self) -> Iterator[None]:
        """A trial's own exception (a ``RayTaskError``, also an instance of what the trial raised)
        passes; any other Ray error means the cluster could not give the batch back, after Ray's
        retries of a lost worker: `BackendLostError`, naming it."""
        from ray import exceptions

        try:
            yield
        except exceptions.RayTaskError:
            raise
        except exceptions.RayError as error:
            reason = next(iter(str(error).strip().splitlines()), "")  # its first line
            raise BackendLostError(f"the Ray cluster lost a batch of trials ({type(error).__name__}"
                                   f"{': ' + reason if reason else ''})") from None

    def cancel(self, handles) -> None:
        for ref in handles:
            with contextlib.suppress(Exception):  # the cluster may be gone already
                assert self._ray is not None  # start() came first
                self._ray.cancel(ref, force=True)

    def close(self) -> None:
        if self._session is not None:
            self._session.close()
            self._session = None
