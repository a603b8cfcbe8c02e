import gymnasium as gym

import dock_env  # noqa: F401
from experiments.bench import format_bench, steps_per_second


def test_steps_per_second_reports_a_median_within_its_range():
    result = steps_per_second(lambda: gym.make("CartDock-v0", scenario="SC"), n_steps=50, repeats=3)
    assert result["repeats"] == 3 and result["steps"] == 50
    assert 0 < result["min"] <= result["median"] <= result["max"]
    text = format_bench({"env_steps_per_s": {"reference": {"CartPole-v1": result}, "CartDock-v0 SC": result}})
    assert "CartPole-v1" in text and "CartDock-v0 SC" in text
