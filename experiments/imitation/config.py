"""`ImitateConfig`: the options of one imitation run (``cartdock imitate``), checked on construction.

Light on purpose (no numpy, no simulator): ``cartdock imitate --help`` reads it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

EXPERT = "gr/pid"  # the studies' label of the expert: GR's estimates (with the navigation prior), PID's commands
DEMO_SETS = ("paper", "hard", "robustness")
DEFAULT_DATASET_ID = "cartdock/gr-pid/scan-v0"


@dataclass(frozen=True)
class ImitateConfig:
    """One imitation run; every field is a ``cartdock imitate`` option (``--demo-episodes`` ...). The
    defaults are the run measured in docs/training.md (13.6 min here, 106,795 transitions)."""

    sets: tuple[str, ...] = DEMO_SETS
    demo_episodes: int = 220
    dagger_iterations: int = 12
    dagger_episodes: int = 100
    dagger_beta: float = 0.3
    check_episodes: int = 60
    bc_epochs: int = 15
    dagger_epochs: int = 6
    batch_size: int = 256
    learning_rate: float = 1e-3
    lr_decay: float = 0.85
    validation_share: float = 0.1
    deadzone: float = 0.1
    net_arch: tuple[int, ...] = (128, 128)
    cnn_channels: tuple[int, ...] = (8, 16, 16, 8)
    cnn_hidden: int = 128
    seed: int = 0
    torch_threads: int = 1
    dataset_id: str = DEFAULT_DATASET_ID

    def __post_init__(self) -> None:
        def positive_int(name: str, minimum: int = 1) -> None:
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
                raise ValueError(f"ImitateConfig.{name} must be an int >= {minimum}, got {value!r}")

        for name in ("demo_episodes", "dagger_episodes", "bc_epochs", "batch_size", "cnn_hidden", "torch_threads"):
            positive_int(name)
        for name in ("dagger_iterations", "dagger_epochs", "check_episodes", "seed"):
            positive_int(name, 0)
        for name, low, high, open_high in (("dagger_beta", 0.0, 1.0, False), ("validation_share", 0.0, 0.5, True),
                                           ("deadzone", 0.0, 0.5, True), ("lr_decay", 0.0, 1.0, False)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value) \
                    or value < low or value > high or (open_high and value == high):
                raise ValueError(f"ImitateConfig.{name} must be a number in [{low}, {high}{')' if open_high else ']'}, "
                                 f"got {value!r}")
        if not (isinstance(self.learning_rate, int | float) and math.isfinite(self.learning_rate)
                and self.learning_rate > 0):
            raise ValueError(f"ImitateConfig.learning_rate must be a positive number, got {self.learning_rate!r}")
        for name in ("net_arch", "cnn_channels"):
            value = getattr(self, name)
            if not value or any(isinstance(n, bool) or not isinstance(n, int) or n < 1 for n in value):
                raise ValueError(f"ImitateConfig.{name} must be positive ints, got {value!r}")
        if not self.sets or any(s not in DEMO_SETS for s in self.sets):
            raise ValueError(f"ImitateConfig.sets must name demonstration sets among {', '.join(DEMO_SETS)}, "
                             f"got {self.sets!r}")
        parts = str(self.dataset_id).split("/")
        if not 2 <= len(parts) <= 3 or "-v" not in parts[-1] or not parts[-1].rsplit("-v", 1)[1].isdigit():
            raise ValueError(f"ImitateConfig.dataset_id must be Minari's [NAMESPACE/]NAME-vVERSION, e.g. "
                             f"{DEFAULT_DATASET_ID}, got {self.dataset_id!r}")
