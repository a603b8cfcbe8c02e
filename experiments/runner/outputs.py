"""The files of a results folder, by name: what the runner writes into every study's folder
(`TRIAL_OUTPUTS`), and `Output`, the entry each study lists its own files with."""

from __future__ import annotations

from dataclasses import dataclass

MANIFEST_JSON, TRIALS_DIR, TRIALS_CSV, TRAJECTORIES_CSV = "manifest.json", "trials", "trials.csv", "trajectories.csv"


@dataclass(frozen=True)
class Output:
    """A file a study writes into its results folder: ``pattern`` (a name or glob) and one line on what it holds."""

    pattern: str
    what: str


#: What every study's folder holds (its own files follow in its ``outputs``).
TRIAL_OUTPUTS = (
    Output(MANIFEST_JSON, "seeds, configuration, trial list, git commit, versions, every run"),
    Output(f"{TRIALS_DIR}/*.json", "one file per finished trial: what a re-run resumes from"),
    Output(TRIALS_CSV, "one row per trial: success, stop errors, timing"),
    Output(TRAJECTORIES_CSV, "true and estimated pose in the stop frame, every step"),
    Output("report.html", "every table and figure in one self-contained page"),
    Output("report.md", "the same report in Markdown"),
)
