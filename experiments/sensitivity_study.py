"""The sensitivity study (``cartdock sensitivity``): which assumption decides the paper's GR/CL results.

Every setting of `experiments.sensitivity_axes` (each assumption alone around the defaults, then
the joint grid of the two strongest) on the paper protocol, for `LOCALIZERS` x `CONTROLLERS`
(method labels ``localizer/controller``: ``gr/pid``, ``gr/pid+ekf``, ...). Per setting and method
(`sensitivity_table`): n trials, docked k, the success rate k/n with its Wilson 95 % interval,
and the largest and mean |x|, |y|, |yaw| at the stop over the docked trials. Per setting,
`experiments.paper_claims` checks the paper's published numbers; the settings where all of them
hold at once form the *paper region*.

Writes ``sensitivity.csv`` and ``sensitivity.md`` (the table), ``sensitivity.json`` (settings,
claims per setting, the region, timing), ``figures/sensitivity_*.png`` and the report, beside the
usual trials files (resumable, `experiments.paper.run_recorded`).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import pandas as pd

from experiments.io import TRIALS_CSV, write_atomic, write_json
from experiments.sensitivity_axes import (
    AXES,
    CONTROLLERS,
    GRID_AXES,
    GRID_VALUES,
    LOCALIZERS,
    QUICK_GRID_VALUES,
    check_axis,
    setting_trials,
    study_settings,
)

SENSITIVITY_CSV, SENSITIVITY_MD, SENSITIVITY_JSON = "sensitivity.csv", "sensitivity.md", "sensitivity.json"


def run_sensitivity(out: str | os.PathLike[str], reps: int = 3, jobs: int = 1, base_seed: int = 0,
                    quick: bool = False, progress: bool = True, backend: str = "local", address: str | None = None,
                    axes: Sequence[str] = ()) -> pd.DataFrame:
    """The study into ``out`` (resumable); ``axes`` limits it to these assumptions (default: all, and
    the joint grid); returns `sensitivity_table`."""
    from experiments.paper import run_recorded

    chosen = [check_axis(a).name for a in axes] or list(AXES)
    grid = not axes or all(a in chosen for a in GRID_AXES)
    settings = study_settings(chosen, quick=quick, grid=grid)
    config = {"reps": reps, "base_seed": base_seed, "quick": quick, "axes": chosen, "grid": grid,
              "grid_values": {k: list(v) for k, v in (QUICK_GRID_VALUES if quick else GRID_VALUES).items()},
              "localizers": list(LOCALIZERS), "controllers": list(CONTROLLERS)}
    trials, timing = run_recorded(setting_trials(settings, reps, base_seed, quick), out, jobs, name="sensitivity",
                                  config=config, progress=progress, backend=backend, address=address)
    out = Path(out)
    write_atomic(out / SENSITIVITY_CSV, trials.to_csv(index=False))
    write_json(out / SENSITIVITY_JSON, {"timing": timing})
    return pd.read_csv(out / TRIALS_CSV)
