"""The ``local`` backend: trials on worker processes of this machine, one trial per task."""

from __future__ import annotations

import signal
from collections.abc import Iterable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait

from experiments.runner.interrupts import sigint_blocked
from experiments.runner.trial import init_worker, run_one


def _worker_init() -> None:
    """Pool initializer: `init_worker`, and workers ignore SIGINT (Ctrl-C reaches the whole process
    group); the driver alone handles it and stops them."""
    init_worker()
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if hasattr(signal, "pthread_sigmask"):  # POSIX
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})


def _run_batch(specs: Sequence) -> list[dict]:
    return [run_one(spec) for spec in specs]


class LocalPool:
    """``jobs`` worker processes (a `ProcessPoolExecutor`); the driver saves what they return."""

    def __init__(self) -> None:
        self._pool: ProcessPoolExecutor | None = None

    def start(self, jobs: int) -> int:
        self._pool = ProcessPoolExecutor(max_workers=jobs, initializer=_worker_init)
        return jobs

    def batch_size(self, n_trials: int, workers: int) -> int:
        return 1  # a process pool's per-task cost (a pickled spec and record) is small beside a trial

    def submit(self, batch: Sequence) -> Future:
        assert self._pool is not None, "start() first"
        with sigint_blocked():  # a worker forked now starts with SIGINT blocked, until its initializer ignores it
            return self._pool.submit(_run_batch, list(batch))

    def wait(self, handles: Iterable[Future], timeout: float) -> list[Future]:
        done, _ = wait(list(handles), timeout=timeout, return_when=FIRST_COMPLETED)
        return list(done)

    def result(self, handle: Future) -> list[dict]:
        return handle.result()

    def cancel(self, handles: Iterable[Future]) -> None:
        """Cancel what is queued and end the worker processes now (not after their current trial)."""
        pool = self._pool
        if pool is None:
            return
        pool.shutdown(wait=False, cancel_futures=True)
        if hasattr(pool, "terminate_workers"):  # Python >= 3.14
            pool.terminate_workers()
        else:  # no public API before 3.14: the executor's own table of its processes
            processes = list((getattr(pool, "_processes", None) or {}).values())
            for process in processes:
                process.terminate()
            for process in processes:
                process.join(timeout=5)
                if process.is_alive():
                    process.kill()
                    process.join()

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None
