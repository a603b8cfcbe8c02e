"""How a result was produced: the source's git commit, the package versions and the machine,
recorded next to every result (`manifest`)."""

from __future__ import annotations

import os
import platform
import subprocess
from importlib import metadata
from pathlib import Path

PACKAGES = ("cartdock", "gymnasium", "pymunk", "numpy", "opencv-python-headless", "scikit-learn", "scipy",
            "statsmodels", "filterpy", "stable-baselines3", "torch", "matplotlib", "rosbags", "ray")



def git_commit() -> str:
    """The commit of the source tree, with '+dirty' if it has uncommitted changes; 'unknown' outside git."""
    root = Path(__file__).resolve().parents[2]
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
