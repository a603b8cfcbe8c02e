"""mkdocs hook: the environment page is generated from the env module's docstring.

``docs/environment.md`` holds the marker ``<!-- env-docstring -->``; at build time it is replaced by
the docstring of ``dock_env/env.py`` (read with ``ast``, so the build imports no simulator), as
Gymnasium's ``docs/_scripts/gen_mds.py`` writes its env pages from the env classes' docstrings.
"""

from __future__ import annotations

import ast
from pathlib import Path

MARKER = "<!-- env-docstring -->"
ENV_MODULE = Path(__file__).resolve().parent.parent / "dock_env" / "env.py"


def env_docstring(path: Path = ENV_MODULE) -> str:
    """The module docstring of ``path``, its first line left out (the page has its own title)."""
    doc = ast.get_docstring(ast.parse(path.read_text(encoding="utf-8"))) or ""
    return doc.split("\n", 1)[1].strip() if "\n" in doc else doc


def on_page_markdown(markdown: str, page, config, files) -> str:
    if MARKER in markdown:
        return markdown.replace(MARKER, env_docstring())
    return markdown
