"""The training configuration (`TrainConfig`): every field a ``cartdock train`` option, validated."""

from __future__ import annotations

import shlex
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import dock_env
from controllers.filter_registry import FILTERS
from controllers.learned import DEFAULT_DEADZONE, ResidualAction
from controllers.pid import PIDParams
from controllers.policy_io import ALGOS
from dock_env import LidarSpec
from dock_env.env import OBSERVATION_MODES, RewardSpec
from dock_env.validation import bounded, build, validate
from experiments.training.randomization import parse_ranges

ENV_IDS = (dock_env.ENV_ID_V0, dock_env.ENV_ID_V1, dock_env.ENV_ID)

FEATURE_NETWORKS = ("mlp", "cnn1d")


@dataclass(frozen=True)
class TrainConfig:
    algo: str = "ppo"
    observation: str = "estimate"
    env_id: str = dock_env.ENV_ID  # the CartDock version trained on (its reward)
    reward: tuple[str, ...] = ()  # RewardSpec overrides, "FIELD=VALUE" each
    randomize: tuple[str, ...] = ()  # per-episode ranges, "TARGET.FIELD=LOW:HIGH" each (training.randomization)
    belief: str = "raw"  # the belief stage the features come from: raw or a controllers.filters name
    residual: tuple[float, ...] = ()  # (b_v, b_omega): a residual policy on PID (controllers.learned); (): plain
    residual_base: tuple[str, ...] = ()  # PIDParams overrides "FIELD=VALUE" of the residual policy's PID
    timesteps: int = bounded(1_000_000, ge=1)
    seed: int = bounded(0)
    n_envs: int = bounded(8, ge=1)
    vec_env: str = "dummy"  # or "subproc"
    scenarios: tuple[str, ...] = ("SC", "SW", "DC", "TW", "random")
    eval_scenarios: tuple[str, ...] = dock_env.PAPER_SCENARIOS
    localizer: str = "oracle"
    oracle_sigma_xy: float = bounded(0.005, ge=0)  # m
    oracle_sigma_yaw_deg: float = bounded(0.5, ge=0)
    oracle_dropout: float = bounded(0.05, ge=0, lt=1)
    lidar_range_sigma: float = bounded(LidarSpec().range_sigma, ge=0)  # only matters for gr/cl
    lidar_dropout: float = bounded(LidarSpec().dropout, ge=0, lt=1)
    start_y_max: float = bounded(0.12, ge=0)  # m: full start-offset range (the harder set reaches 0.10 m, 20 deg)
    start_yaw_max_deg: float = bounded(24.0, ge=0)
    curriculum: bool = bounded(True)
    curriculum_fraction: float = bounded(0.3, gt=0, le=1)
    curriculum_start: float = bounded(0.25, gt=0, le=1)
    distance_start: float = bounded(0.2, gt=0)  # m: closest start (robot centre to the mouth) early in the curriculum
    tolerance_start: float = bounded(2.0, gt=0)  # success tolerance x this at the start of the curriculum ...
    tolerance_end: float = bounded(0.8, gt=0)  # ... and x this after curriculum_fraction (< 1: tighter than the test)
    her: bool = bounded(False)
    normalize: bool = bounded(True)
    deadzone: float = bounded(DEFAULT_DEADZONE, ge=0, lt=1)
    net_arch: tuple[int, ...] = (64, 64)
    features: str = "mlp"  # the policy's input network: "mlp" (SB3's default) or "cnn1d" (controllers.scan_cnn)
    cnn_channels: tuple[int, ...] = (8, 16, 16, 8)  # cnn1d: output channels of each conv layer
    cnn_hidden: int = bounded(64, ge=1)  # cnn1d: width of the layer after the convolutions
    learning_rate: float = bounded(3e-4, gt=0)
    lr_schedule: str = "linear"  # "linear": decays to 0 over training; or "constant"
    gamma: float = bounded(0.99, gt=0, le=1)
    # PPO
    n_steps: int = bounded(256, ge=1)
    batch_size: int = bounded(512, ge=1)
    n_epochs: int = bounded(5, ge=1)
    gae_lambda: float = bounded(0.95, gt=0, le=1)
    ent_coef: float = bounded(0.0, ge=0)
    clip_range: float = bounded(0.2, gt=0)
    log_std_init: float = bounded(-1.0)
    # SAC
    buffer_size: int = bounded(300_000, ge=1)
    learning_starts: int = bounded(5_000, ge=0)
    sac_batch_size: int = bounded(256, ge=1)
    train_freq: int = bounded(1, ge=1)
    gradient_steps: int = bounded(1, ge=1)
    # logging
    eval_freq: int | None = bounded(None, ge=0, kind=int, optional=True)  # 0: none; None: see eval_interval
    eval_episodes: int = bounded(24, ge=1)
    checkpoint_freq: int = bounded(250_000, ge=0)  # timesteps between checkpoints (0: none)
    torch_threads: int = bounded(1, ge=1)

    def __post_init__(self) -> None:
        validate(self)
        if self.algo not in ALGOS:
            raise ValueError(f"unknown algo {self.algo!r}; valid: {', '.join(ALGOS)}")
        if self.observation not in OBSERVATION_MODES:
            raise ValueError(f"unknown observation {self.observation!r}; valid: {', '.join(OBSERVATION_MODES)}")
        if self.her and (self.algo != "sac" or self.observation != "goal"):
            raise ValueError("TrainConfig.her needs algo='sac' and observation='goal'")
        if self.her and self.learning_starts < self.n_envs * dock_env.TaskSpec().max_steps:
            raise ValueError("TrainConfig.learning_starts must be >= n_envs * max_steps "
                             f"({self.n_envs * dock_env.TaskSpec().max_steps}) with her: HER samples only "
                             "from finished episodes")
        if self.lr_schedule not in ("linear", "constant"):
            raise ValueError(f"TrainConfig.lr_schedule must be 'linear' or 'constant', got {self.lr_schedule!r}")
        if self.vec_env not in ("dummy", "subproc"):
            raise ValueError(f"TrainConfig.vec_env must be 'dummy' or 'subproc', got {self.vec_env!r}")
        if self.localizer not in dock_env.localizer_names():
            raise ValueError(f"unknown localizer {self.localizer!r}; valid: {', '.join(dock_env.localizer_names())}")
        for names in (self.scenarios, self.eval_scenarios):
            if not names:
                raise ValueError("TrainConfig.scenarios and eval_scenarios must not be empty")
            bad = sorted(set(names) - set(dock_env.SCENARIOS))
            if bad:
                raise ValueError(f"unknown scenario(s) {bad}; valid: {', '.join(dock_env.SCENARIOS)}")
        if self.features not in FEATURE_NETWORKS:
            raise ValueError(f"unknown features {self.features!r}; valid: {', '.join(FEATURE_NETWORKS)}")
        if self.features == "cnn1d" and (self.observation != "scan" or self.algo != "ppo"):
            raise ValueError("TrainConfig.features='cnn1d' needs observation='scan' and algo='ppo'")
        if not self.cnn_channels or any(not isinstance(n, int) or n < 1 for n in self.cnn_channels):
            raise ValueError(f"TrainConfig.cnn_channels must be positive ints, got {self.cnn_channels!r}")
        if self.env_id not in ENV_IDS:
            raise ValueError(f"unknown TrainConfig.env_id {self.env_id!r}; valid: {', '.join(ENV_IDS)}")
        if self.belief not in ("raw", *FILTERS):
            raise ValueError(f"unknown TrainConfig.belief {self.belief!r}; valid: raw, {', '.join(FILTERS)}")
        if self.residual:
            ResidualAction(self.residual)  # validates the bound
            if self.observation != "estimate":
                raise ValueError("TrainConfig.residual needs observation='estimate'")
        if self.residual_base and not self.residual:
            raise ValueError("TrainConfig.residual_base needs residual (b_v,b_omega): it sets the residual's PID")
        residual_base(self)
        ranges = parse_ranges(self.randomize)
        if any(r.target == "task" for r in ranges) and self.observation == "scan":
            raise ValueError("TrainConfig.randomize task.control_dt needs observation 'estimate' or 'goal' (the "
                             "period is one of the estimate features)")
        reward_spec(self)
        if not self.net_arch or any(not isinstance(n, int) or n < 1 for n in self.net_arch):
            raise ValueError(f"TrainConfig.net_arch must be positive ints, got {self.net_arch!r}")

    @property
    def eval_interval(self) -> int:
        """Timesteps (env steps, all training envs together) between evaluations: ``eval_freq``, or
        by default (None) a tenth of ``timesteps`` (at least 1), so a run of any length evaluates
        about 10 times; 0: no evaluation."""
        return max(1, self.timesteps // 10) if self.eval_freq is None else self.eval_freq

    def command(self, out: str | Path, export: str | Path | None = None) -> str:
        """The ``cartdock train`` command line that reproduces this config (every non-default field)."""
        parts = ["cartdock", "train", "--algo", self.algo, "--obs", self.observation,
                 "--timesteps", str(self.timesteps), "--seed", str(self.seed), "--out", str(out)]
        default = TrainConfig(algo=self.algo, observation=self.observation, her=self.her)
        for f in fields(self):
            if f.name in ("algo", "observation", "timesteps", "seed"):
                continue
            value = getattr(self, f.name)
            if value == getattr(default, f.name):
                continue
            flag = "--" + f.name.replace("_", "-")
            if isinstance(value, bool):
                parts.append(flag if value else "--no-" + f.name.replace("_", "-"))
            elif isinstance(value, tuple):
                parts += [flag, ",".join(map(str, value))]
            else:
                parts += [flag, str(value)]
        if export is not None:
            parts += ["--export", str(export)]
        return shlex.join(parts)


def _overrides(items: tuple[str, ...], field: str) -> dict[str, float]:
    """``("FIELD=NUMBER", ...)`` -> {FIELD: NUMBER}; ``field`` names the TrainConfig field in errors."""
    overrides = {}
    for item in items:
        name, eq, value = str(item).partition("=")
        try:
            overrides[name.strip()] = float(value)
        except ValueError:
            raise ValueError(f"TrainConfig.{field} entry {item!r} must read FIELD=NUMBER") from None
        if not eq:
            raise ValueError(f"TrainConfig.{field} entry {item!r} must read FIELD=NUMBER")
    return overrides


def reward_spec(config: TrainConfig) -> RewardSpec:
    """The RewardSpec of ``config.reward`` ("FIELD=VALUE" overrides of the defaults)."""
    return build(RewardSpec, _overrides(config.reward, "reward"), owner="RewardSpec (TrainConfig.reward)")


def residual_base(config: TrainConfig) -> PIDParams:
    """The residual policy's PID parameters: ``config.residual_base`` ("FIELD=VALUE") over PID's defaults."""
    return build(PIDParams, _overrides(config.residual_base, "residual_base"),
                 owner="PIDParams (TrainConfig.residual_base)")


def train_config_record(config: TrainConfig) -> dict:
    """The config as JSON-ready values (tuples as lists)."""
    return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(config).items()}
