import gymnasium as gym

import dock_env  # noqa: F401
from experiments.tools.bench import format_bench, steps_per_second


def test_steps_per_second_reports_a_median_within_its_range():
    result = steps_per_second(lambda: gym.make("CartDock-v0", scenario="SC"), n_steps=50, repeats=3)
    assert result["repeats"] == 3 and result["steps"] == 50
    assert 0 < result["min"] <= result["median"] <= result["max"]
    text = format_bench({"env_steps_per_s": {"reference": {"CartPole-v1": result}, "CartDock-v0 SC": result}})
    assert "CartPole-v1" in text and "CartDock-v0 SC" in text


def test_the_sweep_bench_table_shows_both_backends_and_the_estimate():
    from experiments.tools.sweep_bench import NODE_COUNTS, format_sweep_bench, sample_trials

    specs = sample_trials(16)
    assert len(specs) == 16 and len({(s.localizer, s.controller) for s in specs}) > 1
    result = {"trials": 16, "jobs": 2, "repeats": 2, "local_trials_per_s": 4.0, "ray_trials_per_s": 3.2,
              "ray_overhead": 0.25, "ray_startup_s": 5.0, "cpu_s_per_trial": 0.5, "driver_save_s_per_trial": 0.004,
              "cpus_per_node": 8,
              "estimated_trials_per_s_by_nodes": {str(n): 14.4 * n for n in NODE_COUNTS}}
    text = format_sweep_bench(result)
    assert "local pool  4.00 trials/s" in text and "+25 % wall time" in text and "16 nodes" in text


def test_the_startup_bench_times_each_command_beside_the_interpreter(monkeypatch):
    from experiments.tools import bench

    monkeypatch.setattr(bench, "STARTUP_CASES", {"python -c pass (reference)": "pass",
                                                 "cartdock --help": bench.STARTUP_CASES["cartdock --help"]})
    result = bench.cli_startup(repeats=2)
    assert set(result) == set(bench.STARTUP_CASES)
    assert result["python -c pass (reference)"]["ratio_to_reference"] == 1.0
    for value in result.values():
        assert value["min_s"] <= value["median_s"] <= value["max_s"]
    text = bench.format_bench({"env_steps_per_s": {}, "cli_startup": result})
    assert "cartdock --help" in text and "x1.0" in text


def test_the_policy_bench_times_predict_beside_the_reference_loop_and_restores_torch_threads():
    import torch

    from experiments.tools import bench

    threads = torch.get_num_threads()
    result = bench.bench_policies(calls=5, files=("ppo_period",))
    assert torch.get_num_threads() == threads
    assert set(result) == {"ppo_period", bench.POLICY_REFERENCE}
    for value in result.values():
        assert value["calls"] == 5 and 0 < value["median_ms"] <= value["p90_ms"]
        assert value["ratio_to_reference"] == value["median_ms"] / result[bench.POLICY_REFERENCE]["median_ms"]
    text = bench.format_bench({"env_steps_per_s": {}, "policy_predict_ms": result})
    assert "ppo_period" in text and "x1.00" in text
