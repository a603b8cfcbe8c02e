"""Shared fixtures: one Ray instance per pytest worker process (2 CPUs, a small object store)."""

import pytest


@pytest.fixture(scope="session")
def ray_instance():
    """Ray, started once in this process and shared by its tests; skips when Ray is not installed."""
    ray = pytest.importorskip("ray")
    from experiments.runner.backends.ray_tasks import OBJECT_STORE_BYTES

    ray.init(address="local", num_cpus=2, object_store_memory=OBJECT_STORE_BYTES, include_dashboard=False,
             log_to_driver=False)
    yield ray
    ray.shutdown()
