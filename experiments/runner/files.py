"""Atomic result files: `write_atomic` (from `dock_env.atomic_files`), `write_json`, and
`read_mapping_file` for the JSON or YAML files a user hands a study (a sweep's grid)."""

from __future__ import annotations

import json
import os
from pathlib import Path

from dock_env.atomic_files import write_atomic

__all__ = ["read_mapping_file", "write_atomic", "write_json"]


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

