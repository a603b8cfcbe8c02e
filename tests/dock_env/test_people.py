"""A walking person (dock_env.people): the gait, what the lidar sees of it and when, and that
touching it is a collision."""

import math

import gymnasium as gym
import numpy as np
import pytest

import dock_env  # noqa: F401  (registers CartDock-v0)
from dock_env.people import WalkingPerson
from dock_env.specs import LidarSpec

STEP, SPEED, T0, R, WIDTH = 0.7, 1.0, 0.5, 0.05, 0.2
PATH = ((-1.0, -1.5), (-1.0, 1.5))  # across the view, 0.96 m ahead of the robot's centre
NOISE_5SIGMA = 5 * (0.002 + 0.002 * 1.2)  # m: LidarSpec's range noise at the legs' ~1.2 m, times 5
PERSON = {"start": PATH[0], "end": PATH[1], "speed": SPEED, "start_time": T0, "step_length": STEP,
          "stance_width": WIDTH, "leg_radius": R}


def _feet(t, start=PATH[0], speed=SPEED, t0=T0, s=STEP, width=WIDTH, length=3.0):
    """Leg centres (2, 2) at time t, from the gait's foot positions: leg 0 (left) stands at s/2,
    5s/2, ... along the path while the body walks d in [0, s), [2s, 3s), ... and swings to its next
    stand in between; leg 1 does the same half a cycle later (it starts mid-swing at -s/2)."""
    d = min(max(speed * (t - t0), 0.0), length)
    knots = np.arange(0.0, 12.0) * s
    leg0 = np.interp(d, knots, [s / 2 + 2 * s * (k // 2) for k in range(12)])
    leg1 = np.interp(d, knots, [-s / 2 + 2 * s * ((k + 1) // 2) for k in range(12)])
    # the path runs along +y, so the left normal is -x
    return np.array([(start[0] - width / 2, start[1] + leg0), (start[0] + width / 2, start[1] + leg1)])


def test_the_gait_stands_one_foot_while_the_other_swings_and_the_legs_straddle_the_body():
    person = WalkingPerson(**PERSON)
    times = np.linspace(0.0, 4.5, 451)
    centres = person.leg_centres(times)
    expected = np.array([_feet(t) for t in times])
    np.testing.assert_allclose(centres, expected, atol=1e-12)
    body = np.clip(SPEED * (times - T0), 0.0, 3.0)
    np.testing.assert_allclose(centres.mean(axis=1)[:, 1], PATH[0][1] + body, atol=1e-12)
    np.testing.assert_allclose(centres[:, :, 0], np.tile([-1.1, -0.9], (len(times), 1)))
    moving = (times > T0) & (times < T0 + 3.0 / SPEED)
    speeds = np.abs(np.diff(centres[:, :, 1], axis=0)) / np.diff(times)[:, None]
    walking = moving[1:] & moving[:-1]
    # away from the switches, one foot rests and the other moves at twice the walking speed
    steady = walking & (np.abs(speeds - 2 * SPEED).min(axis=1) < 1e-9)
    assert steady.mean() > 0.9 * walking.mean()
    np.testing.assert_allclose(np.sort(speeds[steady], axis=1), np.tile([0.0, 2 * SPEED], (steady.sum(), 1)),
                               atol=1e-9)


def _env(**kwargs):
    return gym.make("CartDock-v0", scenario="SC", localizer=None, scenario_params={"people": [PERSON]}, **kwargs)


def _distance_to_legs(points_world, centres):
    return np.min(np.abs(np.linalg.norm(points_world[:, None, :] - centres[None], axis=2) - R), axis=1)


def _near_path(points_world):
    return (np.abs(points_world[:, 0] - PATH[0][0]) < 0.25) & (np.abs(points_world[:, 1]) < 1.5)


def test_the_lidar_sees_the_legs_where_the_path_puts_them():
    env = _env()
    env.reset(seed=0, options={"start_offset": (0.0, 0.0)})
    seen = 0
    for k in range(1, 30):
        env.step(np.zeros(2))
        base = env.unwrapped
        points = base.world.pose.transform_points(base.scan.points)
        near = points[_near_path(points)]
        centres = _feet(0.1 * k)
        assert np.all(_distance_to_legs(near, centres) < NOISE_5SIGMA), k  # every return there lies on a leg
        seen += len(near) > 5
    assert seen >= 25  # the legs are seen in (nearly) every scan of the crossing


def test_a_rotating_lidar_sees_each_leg_where_it_was_at_the_beam_time():
    env = _env(lidar=LidarSpec(scan_period=0.1))
    env.reset(seed=0, options={"start_offset": (0.0, 0.0)})
    off_at_end = 0
    for k in range(1, 25):
        env.step(np.zeros(2))
        scan = env.unwrapped.scan
        points = env.unwrapped.world.pose.transform_points(scan.points)
        near = _near_path(points)
        times = scan.stamp + scan.point_times[near]
        at_own_time = np.array([_distance_to_legs(p[None], _feet(t))[0]
                                for p, t in zip(points[near], times, strict=True)])
        assert np.all(at_own_time < NOISE_5SIGMA), k
        off_at_end += np.sum(_distance_to_legs(points[near], _feet(0.1 * k)) > 2 * NOISE_5SIGMA)
    assert off_at_end > 20  # a swinging leg moves 0.2 m in one revolution: the beam's time matters


def test_walking_into_the_robot_is_a_collision_when_the_path_says():
    start_x = -1.96  # the robot's centre at the paper's start
    person = {**PERSON, "start": (start_x, -1.5), "end": (start_x, 1.5), "start_time": 0.0}
    env = gym.make("CartDock-v0", scenario="SC", localizer=None, scenario_params={"people": [person]})
    env.reset(seed=0, options={"start_offset": (0.0, 0.0)})
    times = np.arange(0.0, 3.0, 0.001)
    # first time a leg (both within the body's length) comes within R of the robot's right side
    lead = np.array([_feet(t, start=(start_x, -1.5), t0=0.0)[:, 1].max() for t in times])
    contact = times[np.argmax(lead >= -0.175 - R)]
    for _ in range(40):
        _, _, terminated, _, info = env.step(np.zeros(2))
        if terminated:
            break
    assert terminated and info["collision"] and not info["is_success"]
    assert env.unwrapped.world.contact_kinds == {"person"}
    assert contact <= info["time"] < contact + 0.1 + 1e-9  # the first step that ends after the contact


def test_a_person_is_deterministic():
    def rollout():
        env = _env()
        env.reset(seed=3)
        return [env.step(np.array([0.5, 0.1]))[0].tobytes() + env.unwrapped.scan.points.tobytes() for _ in range(20)]
    assert rollout() == rollout()


@pytest.mark.parametrize("person, key", [
    ({"start": (0, 2)}, r"people\[0\].end"),
    ({"start": (0, 2), "end": (0, 2)}, r"people\[0\].end"),
    ({"start": (0, 2), "end": (1, 2), "speed": 0}, r"people\[0\].speed"),
    ({"start": (0, 2), "end": (1, 2), "start_time": -1}, r"people\[0\].start_time"),
    ({"start": (0, 2), "end": (1, 2), "leg_radius": -0.05}, r"people\[0\].leg_radius"),
    ({"start": (0, 2), "end": (1, 2), "step_length": math.inf}, r"people\[0\].step_length"),
    ({"start": (0, 2, 3), "end": (1, 2)}, r"people\[0\].start"),
    ({"start": (0, 2), "end": (1, 2), "hat": True}, r"people\[0\].*hat"),
    ({"start": (-1.96, -0.3), "end": (-1.96, 2.0)}, r"people\[0\] stands on the robot's start"),
])
def test_bad_people_name_the_key(person, key):
    with pytest.raises(ValueError, match=key):
        gym.make("CartDock-v0", scenario="SC", scenario_params={"people": [person]}).reset(
            seed=0, options={"start_offset": (0.0, 0.0)})
