"""The saved-policy format: one module writes it (training) and reads it (`controllers.learned`).

A saved policy is up to three files sharing one stem (``controllers/policies/ppo_cartdock.*`` is
the one shipped with the package):

| file                      | what                                                              |
|---------------------------|-------------------------------------------------------------------|
| ``STEM.zip``              | the SB3 model (``PPO.save`` / ``SAC.save``)                       |
| ``STEM.json``             | the policy config: algo, observation mode, features version, dead |
|                           | zone, observation normalisation statistics (VecNormalize's), the |
|                           | specs of the env it was trained in (``task``, ``robot``), the    |
|                           | training env config and the command that trained it              |
| ``STEM.vecnormalize.pkl`` | SB3's VecNormalize pickle, to resume training (not needed to act) |

Every file is written atomically (temporary file, then ``os.replace``).
"""

from __future__ import annotations

import io
import json
import math
import pickle
from pathlib import Path

import numpy as np

from dock_env.atomic_files import write_atomic

ALGOS = ("ppo", "sac")
POLICY_DIR = Path(__file__).resolve().parent / "policies"
SHIPPED = {"ppo": POLICY_DIR / "ppo_cartdock.zip"}  # the policies that ship with the package
FEATURES_VERSION = 1


def config_path(zip_path: Path) -> Path:
    return zip_path.with_suffix(".json")


def vecnormalize_path(zip_path: Path) -> Path:
    return zip_path.with_suffix(".vecnormalize.pkl")


def resolve_policy_path(algo: str, path=None) -> Path:
    """The model zip of ``algo``: ``path`` (with or without '.zip') or the shipped one."""
    if algo not in ALGOS:
        raise ValueError(f"unknown learned algo {algo!r}; valid: {', '.join(ALGOS)}")
    if path is None:
        if algo not in SHIPPED:
            raise ValueError(f"no {algo} policy ships with CartDock (shipped: {', '.join(SHIPPED)}); train one "
                             f"with `cartdock train --algo {algo}` and pass path=...")
        zip_path = SHIPPED[algo]
        if not zip_path.is_file():
            raise FileNotFoundError(f"the shipped {algo} policy is missing at {zip_path}")
        return zip_path
    zip_path = Path(path)
    if zip_path.suffix != ".zip":
        zip_path = zip_path.with_name(zip_path.name + ".zip")
    if not zip_path.is_file():
        raise FileNotFoundError(f"policy model file not found: {zip_path}")
    return zip_path


def read_config(zip_path: Path, algo: str) -> dict:
    """The policy JSON beside ``zip_path``, checked to hold an ``algo`` policy of this features version."""
    cfg_file = config_path(zip_path)
    if not cfg_file.is_file():
        raise FileNotFoundError(f"policy config not found: {cfg_file} (it must sit beside {zip_path.name})")
    config = json.loads(cfg_file.read_text())
    if config.get("algo") != algo:
        raise ValueError(f"{zip_path} holds a {config.get('algo')!r} policy, not {algo!r}")
    if config.get("features_version", FEATURES_VERSION) != FEATURES_VERSION:
        raise ValueError(f"{cfg_file}: features_version {config.get('features_version')} is not "
                         f"{FEATURES_VERSION}; retrain the policy")
    for key in ("task", "robot"):
        if key not in config:
            raise ValueError(f"{cfg_file} does not record the {key!r} specs of the env it was trained in")
    return config


def check_trained_specs(config: dict, zip_path: Path, binding) -> None:
    """ValueError naming the field if ``binding`` (a `controllers.base.EnvBinding`) has another
    control period or drive limits than the env the policy in ``config`` was trained in. A policy
    trained across control periods records ``task.control_dt_range`` = [shortest, longest] (s) and
    binds to any period in it (1e-9 s of slack for rounding)."""
    trained = {"dt": config["task"]["control_dt"], "v_max": config["robot"]["v_max"],
               "omega_max": config["robot"]["omega_max"]}
    period_range = config["task"].get("control_dt_range")
    if period_range is not None:
        low, high = (float(v) for v in period_range)
        if not low - 1e-9 <= binding.dt <= high + 1e-9:
            raise ValueError(f"{zip_path.name} was trained with TaskSpec.control_dt from {low:g} to {high:g} s, "
                             f"the env has {binding.dt:g}; retrain the policy for this env (cartdock train "
                             "--randomize task.control_dt=LOW:HIGH)")
        del trained["dt"]
    for name, value in trained.items():
        if not math.isclose(getattr(binding, name), value, rel_tol=1e-9):
            field = {"dt": "TaskSpec.control_dt", "v_max": "RobotSpec.v_max", "omega_max": "RobotSpec.omega_max"}[name]
            raise ValueError(f"{zip_path.name} was trained with {field} = {value}, the env has "
                             f"{getattr(binding, name)}; retrain the policy for this env")


def model_bytes(model) -> bytes:
    buffer = io.BytesIO()
    model.save(buffer)
    return buffer.getvalue()


def write_policy(stem: str | Path, model, record: dict, venv=None, *, vecnormalize: bool = True) -> Path:
    """Write STEM.zip, STEM.json (``record`` plus, under VecNormalize ``venv``, its observation
    statistics) and, if ``vecnormalize``, STEM.vecnormalize.pkl; return the zip path.

    The JSON carries the observation statistics, so the zip and the JSON alone make a policy; the
    pickle only serves to resume training."""
    zip_path = Path(str(stem) + ".zip")
    write_atomic(zip_path, model_bytes(model))
    record = dict(record)
    if venv is not None:
        record["obs_normalization"] = ObsNormalizer.record(venv)
        if vecnormalize:
            write_atomic(vecnormalize_path(zip_path), pickle.dumps(venv))
    text = json.dumps(record, indent=2, sort_keys=True, default=str) + "\n"
    write_atomic(config_path(zip_path), text)
    return zip_path


class ObsNormalizer:
    """VecNormalize's observation transform, clip((x - mean) / sqrt(var + eps), -clip, clip), from
    statistics stored in the policy JSON (``obs_normalization``); per Dict key if keyed."""

    def __init__(self, record: dict):
        self.clip, self.epsilon = float(record["clip_obs"]), float(record["epsilon"])
        self.stats = {key: (np.asarray(v["mean"], np.float64), np.asarray(v["var"], np.float64))
                      for key, v in record["stats"].items()}

    @staticmethod
    def record(venv) -> dict:
        """The JSON record of a VecNormalize's observation statistics."""
        rms = venv.obs_rms if isinstance(venv.obs_rms, dict) else {"": venv.obs_rms}
        return {"clip_obs": float(venv.clip_obs), "epsilon": float(venv.epsilon),
                "stats": {key: {"mean": r.mean.tolist(), "var": r.var.tolist()} for key, r in rms.items()}}

    def _one(self, x, key: str):
        mean, var = self.stats[key]
        return np.clip((x - mean) / np.sqrt(var + self.epsilon), -self.clip, self.clip).astype(np.float32)

    def __call__(self, x):
        if isinstance(x, dict):
            return {k: self._one(v, k) if k in self.stats else v for k, v in x.items()}
        return self._one(x, "")


def load_normalizer(config: dict, zip_path: Path):
    """The JSON statistics if present, else the SB3 VecNormalize pickle beside the model."""
    if "obs_normalization" in config:
        return ObsNormalizer(config["obs_normalization"])
    vn_file = vecnormalize_path(zip_path)
    if not vn_file.is_file():
        raise FileNotFoundError(f"VecNormalize statistics not found: {vn_file} (the config beside "
                                f"{zip_path.name} says normalize=true)")
    with open(vn_file, "rb") as handle:
        normalizer = pickle.load(handle)
    normalizer.training = False
    return normalizer.normalize_obs


def _zero(_progress_remaining: float) -> float:
    return 0.0


def load_model(algo: str, zip_path: Path, device: str = "cpu", policy_kwargs: dict | None = None):
    """The SB3 model, loaded for acting only: neither the training schedules (which may be classes
    of the training code) nor, for SAC, a replay buffer (a HER buffer needs an env to be built).
    ``policy_kwargs``, if given, rebuild the network instead of those pickled in the zip."""
    from stable_baselines3 import PPO, SAC

    custom: dict = {"learning_rate": 0.0, "lr_schedule": _zero}
    if policy_kwargs is not None:
        custom["policy_kwargs"] = policy_kwargs
    if algo == "sac":
        custom.update(buffer_size=1, replay_buffer_class=None, replay_buffer_kwargs={})
        return SAC.load(zip_path, device=device, custom_objects=custom)
    return PPO.load(zip_path, device=device, custom_objects=custom)
