"""Atomic result files (`write_atomic`, `write_json`) and the run manifest (seed, git commit, package versions)."""

from __future__ import annotations

import json
import os
import platform
import subprocess
from importlib import metadata
from pathlib import Path

from dock_env.atomic_files import write_atomic

PACKAGES = ("cartdock", "gymnasium", "pymunk", "numpy", "opencv-python-headless", "scikit-learn", "scipy",
            "statsmodels", "filterpy", "stable-baselines3", "torch", "matplotlib", "rosbags", "ray")


def write_json(path: str | os.PathLike, obj) -> Path:
    return write_atomic(path, json.dumps(obj, indent=2, sort_keys=True, default=str) + "\n")


def read_mapping_file(path: str | os.PathLike, what: str = "grid") -> dict:
    """The mapping in a ``.json`` file, or a ``.yaml``/``.yml`` one (needs PyYAML); ValueError naming
    the file for another suffix, a parse error or a top level that is not a mapping."""
    path = Path(path)
    text = path.read_text()
    if path.suffix in (".yaml", ".yml"):
        try:
            import yaml
        except ImportError:
            raise ValueError(f"{path}: YAML {what}s need PyYAML (pip install pyyaml), or give the {what} as JSON") \
                from None
        try:
            data = yaml.safe_load(text)
        except yaml.YAMLError as error:
            raise ValueError(f"{path} is not valid YAML: {error}") from None
    elif path.suffix == ".json":
        try:
            data = json.loads(text)
        except json.JSONDecodeError as error:
            raise ValueError(f"{path} is not valid JSON: {error}") from None
    else:
        raise ValueError(f"{path}: a {what} file ends in .json, .yaml or .yml")
    if not isinstance(data, dict):
        raise ValueError(f"{path}: a {what} file holds a mapping of keys to values, got {type(data).__name__}")
    return data


def git_commit() -> str:
    """The commit of the source tree, with '+dirty' if it has uncommitted changes; 'unknown' outside git."""
    root = Path(__file__).resolve().parent.parent
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True,
                                check=True, timeout=10).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=root,
                               capture_output=True, text=True, check=True, timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return commit + ("+dirty" if dirty else "")


def package_versions() -> dict[str, str]:
    versions = {"python": platform.python_version()}
    for name in PACKAGES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = "not installed"
    return versions


def manifest(**fields) -> dict:
    """A record of how a result was produced: the given fields plus commit, versions and machine."""
    return {**fields, "git_commit": git_commit(), "versions": package_versions(),
            "machine": {"platform": platform.platform(), "cpus": os.cpu_count()}}


# The files a study writes into its results folder DIR: (name or glob pattern, what it holds). The
# runner writes them under these names, the CLI's closing message lists those on disk,
# `clear_results` deletes exactly these, and the README's list follows this table.
MANIFEST_JSON, TRIALS_DIR, TRIALS_CSV, TRAJECTORIES_CSV = "manifest.json", "trials", "trials.csv", "trajectories.csv"
REALISM_CSV = "realism.csv"
SENSITIVITY_CSV, SENSITIVITY_MD, SENSITIVITY_JSON = "sensitivity.csv", "sensitivity.md", "sensitivity.json"
OUTPUTS = (
    (MANIFEST_JSON, "seeds, configuration, trial list, git commit, versions, every run"),
    (f"{TRIALS_DIR}/*.json", "one file per finished trial: what a re-run resumes from"),
    (TRIALS_CSV, "one row per trial: success, stop errors, timing"),
    (TRAJECTORIES_CSV, "true and estimated pose in the stop frame, every step"),
    ("summary*.json", "success rates, error statistics, ANOVA, wall times"),
    ("figures*/*.png", "trajectories, error box plots, success rates"),
    ("report.html", "every table and figure in one self-contained page"),
    ("report.md", "the same report in Markdown"),
    ("filters.csv", "cartdock filters: raw vs EKF vs UKF per localizer"),
    ("learned.json", "cartdock learned: the learned policy against PID"),
    ("learned.md", "cartdock learned: the same table in Markdown"),
    ("learned.csv", "cartdock learned: the same table, one row per set, localizer and controller"),
    (REALISM_CSV, "cartdock realism: success and stop errors per profile, localizer, controller, de-skew"),
    (SENSITIVITY_CSV, "cartdock sensitivity: success (Wilson 95 %) and stop errors per setting and method"),
    (SENSITIVITY_MD, "cartdock sensitivity: that table and the paper's claims per setting, in Markdown"),
    (SENSITIVITY_JSON, "cartdock sensitivity: settings, claims per setting, the paper region, wall times"),
    ("envelope.json", "cartdock sweep: the docking envelope per method (rates, Wilson intervals, region)"),
    ("envelope.md", "cartdock sweep: the same table in Markdown"),
    ("tune.json", "cartdock train --tune: the search space, base config, metric, best trial, wall time"),
    ("tune_trials.csv", "cartdock train --tune: one row per trial: its values, last metrics, rank"),
    ("best_policy.*", "cartdock train --tune: the best trial's policy (zip, JSON, VecNormalize pickle)"),
    ("tune", "cartdock train --tune: Ray Tune's experiment (trial results, checkpoints; what a re-run restores)"),
    ("robustness.json", "cartdock robustness: per family x method success (Wilson 95 %), outcomes, stop errors, "
                        "targets"),
    ("robustness.md", "cartdock robustness: the same tables in Markdown"),
    ("robustness_failures.csv", "cartdock robustness: every failed trial, what it drew, its outcome and likely cause"),
)


def written_outputs(out: str | Path) -> list[str]:
    """The names of OUTPUTS present in ``out``, in table order (folders as ``name/``)."""
    out, names = Path(out), []
    for pattern, _ in OUTPUTS:
        for path in sorted(out.glob(pattern)):
            name = path.relative_to(out).parts[0] + ("/" if path.parent != out else "")
            if name not in names:
                names.append(name)
    return names


def clear_results(out: str | Path) -> int:
    """Delete the files of OUTPUTS in ``out`` and the temporary files `write_atomic` may have left
    beside them (nothing else; folders left empty go too); returns how many. ``cartdock ... --force``
    calls it to start a study over."""
    out, removed = Path(out), 0
    patterns = [p for p, _ in OUTPUTS]
    patterns += sorted({str(Path(p).parent / ".*.tmp") for p in patterns})
    for pattern in patterns:
        for path in out.glob(pattern):
            if path.is_file():
                path.unlink()
                removed += 1
                if path.parent != out and not any(path.parent.iterdir()):
                    path.parent.rmdir()
    return removed
