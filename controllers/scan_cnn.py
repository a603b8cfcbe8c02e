"""`ScanCNN`: a small 1-D CNN feature extractor (stable-baselines3) for `dock_env.scan_observation.ScanObservation`.

Input: the Dict of `dock_env.scan_observation` (ranges (U, n) of U lidar units, odometry (2,),
command (2,)). The ranges go through a fixed map and a circular 1-D convolution over the beam
angle, one input channel per unit; odometry and command (normalised beforehand by VecNormalize,
or raw) are appended to the CNN's output unchanged:

    z_uk = log(clip(r_uk, r_min, r_max) / r_min) / log(r_max / r_min)      in [0, 1]

(log range: a millimetre matters near the rails, not at 10 m; "no return" = r_max maps to 1).

Trunk for the default U = 2 units x n = 800 beams (0.45 deg), ``channels=(8, 16, 16, 8)``:

| layer | op                                          | output (C x L) | parameters          |
|-------|---------------------------------------------|----------------|---------------------|
| conv1 | Conv1d(2, 8, kernel 8, stride 4, pad 2), ReLU | 8 x 200      | 2*8*8 + 8 = 136     |
| conv2 | Conv1d(8, 16, kernel 4, stride 2, pad 1), ReLU | 16 x 100    | 8*16*4 + 16 = 528   |
| conv3 | Conv1d(16, 16, kernel 4, stride 2, pad 1), ReLU | 16 x 50    | 16*16*4 + 16 = 1,040 |
| conv4 | Conv1d(16, 8, kernel 4, stride 2, pad 1), ReLU | 8 x 25      | 16*8*4 + 8 = 520    |
| fc    | flatten, Linear(200, 64), ReLU               | 64            | 200*64 + 64 = 12,864 |
| out   | concat [fc, odometry, command]               | 68            | 0                   |

15,088 parameters in all (`cnn_parameter_count` gives the closed form for any sizes). The
output length of a layer is L' = (L + 2p - k) / s + 1; with k = 2 s and p = s / 2 each layer
divides L by its stride s exactly, so n must be a multiple of the total stride 4 * 2 * 2 * 2 = 32
(800 = 32 * 25). Padding is circular when the units see a full circle (`LidarSpec.field_of_view`
= 2 pi: beam n - 1 neighbours beam 0), zeros otherwise. With circular padding the trunk is
translation-equivariant: rolling every unit's ranges by 32 m beams rolls the conv4 features by m
positions (each layer's output i reads inputs s i - p ... s i - p + k - 1, so a shift of s inputs
is a shift of one output). The flatten and ``fc`` then keep where a feature is, which a docking
policy needs (the cart ahead and the cart behind are different situations). Actor and critic
share this extractor (SB3's default for PPO); their heads are ``net_arch``.
"""

from __future__ import annotations

import math

import torch
from gymnasium import spaces
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn

DEFAULT_CHANNELS = (8, 16, 16, 8)
FIRST_STRIDE = 4  # conv1: kernel 8, stride 4; every later layer: kernel 4, stride 2
LATER_STRIDE = 2
DEFAULT_HIDDEN = 64
SIDE_KEYS = ("odometry", "command")


def layer_shapes(channels: tuple[int, ...]) -> list[tuple[int, int]]:
    """(stride, kernel) of each conv layer: the first (4, 8), every later one (2, 4)."""
    return [(FIRST_STRIDE, 2 * FIRST_STRIDE)] + [(LATER_STRIDE, 2 * LATER_STRIDE)] * (len(channels) - 1)


def total_stride(channels: tuple[int, ...]) -> int:
    return math.prod(s for s, _ in layer_shapes(channels))


def cnn_parameter_count(n_units: int, n_beams: int, channels: tuple[int, ...] = DEFAULT_CHANNELS,
                        hidden: int = DEFAULT_HIDDEN) -> int:
    """Weights and biases of the trunk and ``fc``: sum_i (c_{i-1} k_i + 1) c_i + (c_last L_out + 1) hidden."""
    count, previous = 0, n_units
    for c, (_, k) in zip(channels, layer_shapes(channels), strict=True):
        count += (previous * k + 1) * c
        previous = c
    return count + (previous * (n_beams // total_stride(channels)) + 1) * hidden


class ScanCNN(BaseFeaturesExtractor):
    """The extractor of the module docstring. Keywords (recorded in the policy JSON, see
    `extractor_kwargs`): ``range_min``, ``range_max`` (m, the lidar's), ``circular`` (full-circle
    units), ``channels``, ``hidden``."""

    def __init__(self, observation_space: spaces.Dict, range_min: float, range_max: float, circular: bool,
                 channels: tuple[int, ...] = DEFAULT_CHANNELS, hidden: int = DEFAULT_HIDDEN):
        ranges = observation_space["ranges"]
        if ranges.shape is None or len(ranges.shape) != 2:
            raise ValueError(f"ScanCNN needs 'ranges' of shape (n_units, n_beams), got {ranges.shape}")
        n_units, n_beams = ranges.shape
        channels = tuple(int(c) for c in channels)
        if not channels or any(c < 1 for c in channels) or int(hidden) < 1:
            raise ValueError(f"ScanCNN channels and hidden must be positive ints, got {channels}, {hidden}")
        stride = total_stride(channels)
        if n_beams % stride:
            raise ValueError(f"ScanCNN needs n_beams divisible by its total stride {stride}, got {n_beams}")
        if not 0 < range_min < range_max:
            raise ValueError(f"ScanCNN needs 0 < range_min < range_max, got {range_min}, {range_max}")
        side = sum(math.prod(observation_space[k].shape or ()) for k in SIDE_KEYS)
        super().__init__(observation_space, features_dim=int(hidden) + side)
        layers: list[nn.Module] = []
        previous = n_units
        for c, (s, k) in zip(channels, layer_shapes(channels), strict=True):
            layers += [nn.Conv1d(previous, c, k, stride=s, padding=s // 2,
                                 padding_mode="circular" if circular else "zeros"), nn.ReLU()]
            previous = c
        self.conv = nn.Sequential(*layers)
        self.fc = nn.Sequential(nn.Flatten(), nn.Linear(previous * (n_beams // stride), int(hidden)), nn.ReLU())
        self.log_min, self.log_span = math.log(range_min), math.log(range_max / range_min)
        self.range_min, self.range_max = float(range_min), float(range_max)

    def scaled(self, ranges: torch.Tensor) -> torch.Tensor:
        """z = log(clip(r, r_min, r_max) / r_min) / log(r_max / r_min)."""
        return (torch.log(ranges.clamp(self.range_min, self.range_max)) - self.log_min) / self.log_span

    def forward(self, observations: dict) -> torch.Tensor:
        trunk = self.conv(self.scaled(observations["ranges"]))
        side = [observations[k].reshape(len(trunk), -1) for k in SIDE_KEYS]
        return torch.cat([self.fc(trunk), *side], dim=1)


def extractor_kwargs(lidar_spec, channels: tuple[int, ...] = DEFAULT_CHANNELS, hidden: int = DEFAULT_HIDDEN) -> dict:
    """ScanCNN's keywords for an env with this `LidarSpec` (JSON-ready)."""
    return {"range_min": float(lidar_spec.range_min), "range_max": float(lidar_spec.range_max),
            "circular": bool(lidar_spec.full_circle), "channels": list(channels), "hidden": int(hidden)}


def extractor_record(lidar_spec, net_arch, log_std_init: float, channels: tuple[int, ...] = DEFAULT_CHANNELS,
                     hidden: int = DEFAULT_HIDDEN) -> dict:
    """What the policy JSON records (``features_extractor``) to rebuild the policy network: the
    extractor's keywords, the scan shape, the heads and the initial log std (PPO, tanh heads)."""
    n_units, n_beams = len(lidar_spec.mounts), int(lidar_spec.n_beams)
    return {"name": "cnn1d", "kwargs": extractor_kwargs(lidar_spec, channels, hidden),
            "scan_shape": [n_units, n_beams], "parameters": cnn_parameter_count(n_units, n_beams, channels, hidden),
            "net_arch": [int(n) for n in net_arch], "log_std_init": float(log_std_init)}


def policy_kwargs(record: dict) -> dict:
    """SB3 ``policy_kwargs`` (MultiInputPolicy) from an `extractor_record`: training and loading use
    this one function, so a saved policy is rebuilt exactly as it was trained."""
    if record.get("name") != "cnn1d":
        raise ValueError(f"unknown features extractor {record.get('name')!r}; valid: cnn1d")
    kwargs = dict(record["kwargs"])
    kwargs["channels"] = tuple(kwargs["channels"])
    arch = list(record["net_arch"])
    return {"features_extractor_class": ScanCNN, "features_extractor_kwargs": kwargs,
            "net_arch": {"pi": arch, "vf": arch}, "activation_fn": nn.Tanh, "log_std_init": record["log_std_init"]}
