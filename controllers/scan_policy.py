"""A policy that docks from raw lidar ranges (`controllers.scan_cnn.ScanCNN`), with no localizer.

Observation: `dock_env.scan_observation.ScanObservation`'s Dict (ranges of every unit, measured odometry, the last
command), which the controller makes of any CartDock env it acts in: ``wrap_env(env)``, which
`controllers.run_trial` calls, so a study env built for the estimate-based controllers serves it
unchanged (its localizer, if any, still runs and is recorded, but the policy never reads it).
Odometry and the last command sit beside the ranges, in a Dict rather than one concatenated
vector, so that VecNormalize scales the odometry (``obs_normalization`` in the policy JSON) and
leaves the ranges, which the extractor maps itself, alone: per-beam statistics would break the
convolution's translation equivariance (the body-blocked beams, always ``range_max``, would also
get a zero variance).

Actions: the dead zone of `controllers.learned.apply_deadzone`, as for every learned policy. No
"wait for the first estimate" rule: there is no estimate; the policy sees the cart or not.

The policy JSON's ``features_extractor`` (`controllers.scan_cnn.extractor_record`) rebuilds the
network (`controllers.scan_cnn.policy_kwargs`); `controllers.make("ppo", path=...)` picks this
class for a JSON that has one.

Other lidars. A policy reads the scan shape and range it was trained on. By default an env with
another beam count or range is refused (ValueError naming the `LidarSpec` field). A policy whose
JSON says ``"scan_adapter": "resample"`` instead observes such an env through `ResampledScan`: each
unit's ranges taken at the nearest beam angle of the env's lidar (nearest, not interpolated: an
interpolated range between a rail and the wall behind it would be a return from neither), and any
beam at or beyond the env's ``range_max`` read as "no return", the trained ``range_max``. The
number of units and the field of view must still match.
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

from controllers import policy_io
from controllers.base import BatchedController, EnvBinding, checked_observation
from controllers.learned import DEFAULT_DEADZONE, apply_deadzone
from dock_env.scan_observation import SCAN_OBSERVATION_KEYS, ScanObservation


def is_scan_cnn_policy(algo: str, path=None) -> bool:
    """True if the saved ``algo`` policy at ``path`` (default: the shipped one) records a features extractor."""
    zip_path = policy_io.resolve_policy_path(algo, path)
    return "features_extractor" in policy_io.read_config(zip_path, algo)


class ResampledScan(ScanObservation):
    """A `ScanObservation` at a fixed ``scan_shape`` (units, beams) and ``range_max``, whatever the env's
    beam count and range (module docstring, Other lidars): beam j of N reads the env's beam
    floor(j (n - d) / (N - d) + 1/2) of n (d = 0 for a full circle, 1 otherwise), and a range that is not
    finite or at least the env's ``range_max`` reads ``range_max``. ``circular``: the units the
    policy was trained on saw a full circle."""

    def __init__(self, env, scan_shape, range_max: float, circular: bool):
        super().__init__(env)
        spec = self.sensing.lidar_spec
        units, beams = (int(n) for n in scan_shape)
        if len(spec.mounts) != units:
            raise ValueError(f"the policy was trained on {units} lidar units (LidarSpec.mounts), the env has "
                             f"{len(spec.mounts)}")
        if bool(spec.full_circle) != bool(circular):
            raise ValueError(f"the policy was trained on {'full-circle' if circular else 'partial'} lidars "
                             f"(LidarSpec.field_of_view), the env's are {'full' if spec.full_circle else 'partial'}")
        n, d = int(spec.n_beams), 0 if spec.full_circle else 1
        self._source_shape, self._source_max = (units, n), float(spec.range_max)
        self._index = np.floor(np.arange(beams) * (n - d) / max(beams - d, 1) + 0.5).astype(int) % n
        self.range_max, self.scan_shape = float(range_max), (units, beams)
        space = self.observation_space
        assert isinstance(space, spaces.Dict)  # ScanObservation's
        self.observation_space = spaces.Dict({**space.spaces,
                                              "ranges": spaces.Box(0.0, self.range_max, self.scan_shape, np.float32)})

    def _observe(self, info: dict) -> dict:
        obs = super()._observe(info)
        ranges = np.asarray(self.sensing.scan.ranges, np.float64).reshape(self._source_shape)
        seen = np.isfinite(ranges) & (ranges < self._source_max)
        ranges = np.minimum(np.where(seen, ranges, self.range_max), self.range_max)
        return {**obs, "ranges": ranges[:, self._index].astype(np.float32)}


class ScanPolicyController(BatchedController):
    """A saved scan-CNN policy behind the controllers' ``predict`` contract.

    ``predict(obs)`` takes a `ScanObservation` Dict, one (ranges (U, n)) or a batch (ranges
    (b, U, n)); the policy keeps no state between calls (the last command is in the observation).
    """

    observation_layout = "ScanObservation"

    def __init__(self, algo: str = "ppo", path=None, device: str = "cpu"):
        super().__init__()
        from controllers.scan_cnn import policy_kwargs

        self.path = policy_io.resolve_policy_path(algo, path)
        self.config = policy_io.read_config(self.path, algo)
        if "features_extractor" not in self.config:
            raise ValueError(f"{self.path} records no features_extractor: not a scan-CNN policy "
                             "(controllers.make loads it as a LearnedController)")
        self.algo, self.extractor = algo, self.config["features_extractor"]
        self.scan_shape = tuple(self.extractor["scan_shape"])
        self.observation_mode = "scan"
        self.deadzone = float(self.config.get("deadzone", DEFAULT_DEADZONE))
        self.model = policy_io.load_model(algo, self.path, device, policy_kwargs=policy_kwargs(self.extractor))
        self.normalizer = policy_io.load_normalizer(self.config, self.path) if self.config.get("normalize") else None

    def __repr__(self) -> str:
        return f"ScanPolicyController(algo={self.algo!r}, path={str(self.path)!r})"

    def wrap_env(self, env):
        """``env`` as this policy observes it: a `ScanObservation` of it (``env`` itself if it is one);
        ValueError if its lidars are not those the policy was trained with (with the JSON's
        ``scan_adapter`` "resample": a `ResampledScan` to the trained shape and range, ValueError if
        the number of units or the field of view differ)."""
        kwargs = self.extractor["kwargs"]
        if self.config.get("scan_adapter") == "resample":
            inner = env.env if isinstance(env, ScanObservation) else env
            return ResampledScan(inner, self.scan_shape, kwargs["range_max"], kwargs["circular"])
        wrapped = env if isinstance(env, ScanObservation) else ScanObservation(env)
        spec = wrapped.unwrapped.lidar_spec
        if wrapped.scan_shape != self.scan_shape:
            raise ValueError(f"{self.path.name} was trained on {self.scan_shape[0]} lidar units x "
                             f"{self.scan_shape[1]} beams (LidarSpec.mounts, LidarSpec.n_beams); the env has "
                             f"{wrapped.scan_shape[0]} x {wrapped.scan_shape[1]}")
        for field in ("range_min", "range_max"):
            if not np.isclose(getattr(spec, field), kwargs[field]):
                raise ValueError(f"{self.path.name} was trained with LidarSpec.{field} = {kwargs[field]}, the env "
                                 f"has {getattr(spec, field)}")
        return wrapped

    def _check_binding(self, binding: EnvBinding) -> None:
        policy_io.check_trained_specs(self.config, self.path, binding)

    def _observation_space(self, env) -> spaces.Dict:
        return self.wrap_env(env).observation_space

    def _batch(self, observation) -> tuple[dict, bool]:
        """Each key's float32 batch (`controllers.base.checked_observation` against its Box) and whether
        the Dict held one observation; every key must hold one, or a batch of the same length."""
        self.bound  # noqa: B018 (raises if unbound)
        if not isinstance(observation, dict) or set(observation) != set(SCAN_OBSERVATION_KEYS):
            keys = sorted(observation) if isinstance(observation, dict) else type(observation).__name__
            raise ValueError(f"observation must be a ScanObservation Dict with keys {list(SCAN_OBSERVATION_KEYS)}, "
                             f"got {keys} (wrap the env with controller.wrap_env(env); run_trial does)")
        space = self.observation_space
        assert isinstance(space, spaces.Dict)  # set by bind (`_observation_space`)
        checked: dict[str, tuple[np.ndarray, bool]] = {}
        for key in SCAN_OBSERVATION_KEYS:
            box = space[key]
            assert isinstance(box, spaces.Box)  # every key of a ScanObservation is a Box
            checked[key] = checked_observation(observation[key], box, f"observation[{key!r}]")
        ranges, single = checked["ranges"]
        for key, (batch, one) in checked.items():
            if one != single or len(batch) != len(ranges):
                raise ValueError(f"observation[{key!r}] has shape {np.shape(observation[key])}, observation['ranges'] "
                                 f"{np.shape(observation['ranges'])}: not the same number of observations")
        return {key: batch.astype(np.float32) for key, (batch, _) in checked.items()}, single

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        batch, single = self._batch(observation)
        x = self.normalizer(batch) if self.normalizer is not None else batch
        raw, _ = self.model.predict(x, deterministic=deterministic)
        raw = np.nan_to_num(np.asarray(raw, dtype=np.float64).reshape(-1, 2), nan=0.0, posinf=1.0, neginf=-1.0)
        actions = apply_deadzone(raw, self.deadzone).astype(np.float32)
        return (actions[0] if single else actions), state
