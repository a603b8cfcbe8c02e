"""The analysis the protocol studies share: split the trials into parts (by default their
condition), and write per part a summary (`experiments.analysis.stats.summarize`: success rates,
error statistics, ANOVA) and its figures.

Part "paper" (or "") writes ``summary.json`` and ``figures/``, part NAME ``summary_NAME.json`` and
``figures_NAME/`` (no figures with ``figures=False``): `experiments.studies.base.PART_OUTPUTS`.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pandas as pd

from experiments.analysis import stats
from experiments.reporting.figures import write_figures
from experiments.runner.outputs import TRAJECTORIES_CSV


def summarize_parts(trials: pd.DataFrame, out: Path, *, method: str, baseline: str, timing: dict,
                    split: Callable[[pd.DataFrame], dict[str, pd.DataFrame]] = stats.split_conditions,
                    figures: bool = True) -> dict[str, dict]:
    """Per part of ``split(trials)``: its summary (comparing ``method`` against ``baseline``, with
    the run's ``timing``) and, with ``figures``, its figures; returns the summaries by part."""
    trajectories = pd.read_csv(out / TRAJECTORIES_CSV) if figures else None
    summaries = {}
    for part, rows in split(trials).items():
        summary = stats.summarize(rows, method=method, baseline=baseline)
        summary.update(timing)
        suffix = "" if part in ("", "paper") else f"_{part}"
        stats.write_summary_json(summary, out / f"summary{suffix}.json")
        if trajectories is not None:
            traj = trajectories[trajectories["trial_id"].isin(rows["trial_id"])]
            write_figures(rows, out / f"figures{suffix}", summary=summary, trajectories=traj)
        summaries[part or "paper"] = summary
    return summaries
