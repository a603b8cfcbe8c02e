"""GR's sensor-bound parameters follow the LidarSpec, and the env hands its own spec to the localizer."""

import math

import gymnasium as gym
import pytest

import dock_env
import localizers
from dock_env.lidar_presets import lidar_preset
from dock_env.specs import LidarSpec
from localizers.gr.sensor import sensor_params


def test_default_lidar_derives_todays_constants():
    derived = sensor_params(LidarSpec())
    defaults = localizers.GRParams()
    assert derived == {"votes": defaults.votes, "leg_votes": defaults.leg_votes, "band": defaults.band,
                       "lidar": LidarSpec()}


@pytest.mark.parametrize("n_beams, votes, leg_votes", [(360, 4, 2), (1600, 20, 12), (3200, 40, 24), (100, 2, 2),
                                                        (300, 3, 2), (1000, 12, 7)])
def test_votes_scale_with_the_beam_density(n_beams, votes, leg_votes):
    # 10 (leg pass: 6) votes at 800 beams per turn; the points on a segment scale with the beams per radian
    derived = sensor_params(LidarSpec(n_beams=n_beams))
    assert (derived["votes"], derived["leg_votes"]) == (votes, leg_votes)


def test_band_holds_four_sigmas_of_range_noise_at_1_5_m():
    s2 = lidar_preset("rplidar_s2")  # sigma 10 mm at every range
    assert sensor_params(s2)["band"] == pytest.approx(0.04)
    noisy = LidarSpec(range_sigma=0.005, range_sigma_per_m=0.005)
    assert sensor_params(noisy)["band"] == pytest.approx(4 * (0.005 + 0.0075))


def test_make_with_a_lidar_derives_and_explicit_keywords_override():
    coarse = LidarSpec(n_beams=360)
    assert localizers.make("gr", lidar=coarse).params.votes == 4
    assert localizers.make("gr_faithful", lidar=coarse, votes=7).params.votes == 7
    assert localizers.make("gr_faithful_start", lidar=coarse).params.complete_anchor == "start"
    with pytest.raises(ValueError, match="takes no lidar"):
        localizers.make("cl", lidar=coarse)
    with pytest.raises(ValueError, match="lidar must be a LidarSpec"):
        localizers.make("gr", lidar="coarse")


def test_the_env_passes_its_lidar_to_a_localizer_named_by_string():
    env = gym.make(dock_env.ENV_ID, scenario="SC", localizer="gr", lidar=LidarSpec(n_beams=360))
    assert env.unwrapped is not env
    stage = env
    while not hasattr(stage, "localizer") or isinstance(stage.localizer, str):
        stage = stage.env
    assert stage.localizer.params.votes == 4
    assert math.isclose(stage.localizer.params.band, 0.02)
    env.close()
