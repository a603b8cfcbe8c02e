"""CartDock: a pymunk docking simulator and the Gymnasium env ``CartDock-v2`` (and its earlier versions).

``import dock_env`` registers the env, so ``gym.make("CartDock-v2")`` (and the earlier
``"CartDock-v0"`` and ``"CartDock-v1"``) works afterwards; ``gym.make("dock_env:CartDock-v2")``
imports and registers in one go.

Episode length: the env truncates after ``TaskSpec.max_steps`` steps (400, 40 s) itself, and the
registration gives ``max_episode_steps = TaskSpec().max_steps`` too, so ``gym.make`` wraps it in a
``TimeLimit`` of 400 steps that agrees (``env.spec.max_episode_steps == 400``). ``gym.make`` applies
that limit whatever the env's own task says, so with a custom ``TaskSpec(max_steps=N)`` pass the
same number to it: ``gym.make("CartDock-v0", task=TaskSpec(max_steps=N), max_episode_steps=N)``
(a smaller N ends episodes at N even without it, but the spec then still says 400).
"""

from gymnasium.envs.registration import register, registry

from dock_env.geometry import IDENTITY, Pose2D, compose, inverse, relative, wrap_angle
from dock_env.localization import (
    CartEstimate,
    Localizer,
    OracleLocalizer,
    PosePrior,
    localizer_names,
    make_localizer,
    register_localizer,
)
from dock_env.localization_stage import LocalizationStage
from dock_env.scenarios import PAPER_SCENARIOS, PAPER_START_OFFSETS, SCENARIOS
from dock_env.specs import CartSpec, LidarSpec, RobotSpec, TaskSpec

ENV_ID_V0 = "CartDock-v0"  # the first release's observation (7 floats)
ENV_ID_V1 = "CartDock-v1"  # v0 plus est_age in the estimate vector
ENV_ID = "CartDock-v2"  # the current version: v1 with the v2 reward (dock_env.env, version history)
for _id, _entry in ((ENV_ID_V0, "dock_env.env:make_env"), (ENV_ID_V1, "dock_env.env:make_env_v1"),
                    (ENV_ID, "dock_env.env:make_env_v2")):
    if _id not in registry:
        register(id=_id, entry_point=_entry, max_episode_steps=TaskSpec().max_steps)

__all__ = ["ENV_ID", "ENV_ID_V0", "ENV_ID_V1", "IDENTITY", "PAPER_SCENARIOS", "PAPER_START_OFFSETS", "SCENARIOS",
           "CartEstimate", "CartSpec", "LidarSpec", "LocalizationStage", "Localizer", "OracleLocalizer", "Pose2D",
           "PosePrior", "RobotSpec", "TaskSpec", "compose", "inverse", "localizer_names", "make_localizer",
           "register_localizer",
           "relative", "wrap_angle"]
