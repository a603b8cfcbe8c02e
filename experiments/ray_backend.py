"""The ``ray`` execution backend of `experiments.protocol.run_trials`: trials as Ray Core tasks.

Trials are grouped into batches, one Ray task per batch, so Ray's per-task cost (scheduling,
serialising the spec and the record, about a millisecond) stays small beside a batch's run time
(a trial takes 0.2-1 s). At most ``2 x workers`` batches are in flight (the Ray docs' pattern
"Using ray.wait to limit the number of pending tasks"): the driver submits, waits for any batch with
``ray.wait``, saves its records (atomically, in the driver, as the local pool does) and submits the
next one. A trial's outcome depends on its spec alone (its seed included), so batching, worker count
and node placement never change a row.

Ray itself: with ``address`` the driver joins an existing cluster (``ray start --head`` on one node,
``ray start --address HEAD:6379`` on the others) and uses the cluster's CPUs; without it, a local
Ray instance is started with ``num_cpus=jobs`` and an object store of :data:`OBJECT_STORE_BYTES`,
and shut down afterwards. A Ray instance already running in this process (``ray.init`` called
before, e.g. by a test fixture) is used as it is and left running.

Workers import the project as an installed package: every node needs ``pip install -e '.[ray]'``
of the same source (a local instance's workers inherit the driver's environment, PYTHONPATH
included). No ``runtime_env`` is shipped: results folders and virtual environments beside the
source would be uploaded with it.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Callable, Iterator, Sequence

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


@contextlib.contextmanager
def ray_session(address: str | None, num_cpus: int) -> Iterator:
    """Ray, connected: to ``address``, to the instance already running in this process, or to a new
    local instance of ``num_cpus`` CPUs (shut down on leaving)."""
    ray = import_ray()
    if ray.is_initialized():
        yield ray
        return
    if address:
        ray.init(address=address, log_to_driver=False)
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


def batches(items: Sequence, size: int) -> list[list]:
    return [list(items[i:i + size]) for i in range(0, len(items), size)]


def run_batch(specs: list) -> list[dict]:
    """One Ray task: run each trial (one torch thread per worker, as in the local pool)."""
    from experiments.protocol import init_worker, run_one

    init_worker()
    return [run_one(spec) for spec in specs]


def run_on_ray(todo: Sequence, jobs: int, save: Callable[[dict], None], guard, address: str | None = None) -> None:
    """Run ``todo`` (TrialSpecs) as batches of Ray tasks, saving every record in the driver as its
    batch finishes; on a SIGINT (``guard.requested``) or an error, cancel what is in flight and raise."""
    with ray_session(address, jobs) as ray:
        workers = max(1, int(ray.cluster_resources().get("CPU", jobs)))
        queue = iter(batches(todo, batch_size(len(todo), workers)))
        task = ray.remote(num_cpus=1, max_retries=0)(run_batch)
        running: set = set()

        def fill() -> None:
            while len(running) < 2 * workers:
                batch = next(queue, None)
                if batch is None:
                    return
                running.add(task.remote(batch))

        try:
            fill()
            while running:
                done, _ = ray.wait(list(running), num_returns=1, timeout=0.2)
                for ref in done:
                    running.discard(ref)
                    try:
                        records = ray.get(ref)
                    except Exception:
                        if guard.requested:  # the worker got the process group's SIGINT too
                            raise KeyboardInterrupt from None
                        raise
                    for record in records:
                        save(record)
                if guard.requested:
                    raise KeyboardInterrupt
                fill()
        except BaseException:
            for ref in running:
                ray.cancel(ref, force=True)
            raise
