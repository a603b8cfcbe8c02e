"""The docs' code: every Python block of README.md and docs/ runs (pytest-markdown-docs), the plugin
example runs as a script, and the docs tables are written from results folders."""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import pytest

from experiments.reporting import docs_tables

ROOT = Path(__file__).resolve().parents[2]
MARKDOWN = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]


@pytest.mark.skipif(importlib.util.find_spec("pytest_markdown_docs") is None,
                    reason="needs the docs extra (pytest-markdown-docs)")
def test_markdown_code_blocks_run():
    """Python fences run in order within each page (shell fences are not collected)."""
    run = subprocess.run([sys.executable, "-m", "pytest", "--markdown-docs", "-m", "markdown-docs", "-q",
                          "-p", "no:cacheprovider", "-o", "addopts=", *map(str, MARKDOWN)],
                         cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stdout[-4000:] + run.stderr[-2000:]
    assert " passed" in run.stdout


def test_plugin_example_runs():
    example = ROOT / "docs" / "examples" / "my_localizer.py"
    if not example.is_file():
        pytest.skip("docs/examples/my_localizer.py is not there yet")
    run = subprocess.run([sys.executable, str(example)], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr[-2000:]


def test_env_page_comes_from_the_env_docstring():
    sys.path.insert(0, str(ROOT / "docs"))
    try:
        import hooks
    finally:
        sys.path.pop(0)
    page = hooks.on_page_markdown("# The environment\n\n<!-- env-docstring -->\n", None, None, None)
    assert "## Observation space" in page and "## Version history" in page and hooks.MARKER not in page


def _paper_folder(tmp_path: Path) -> Path:
    folder = tmp_path / "paper"
    folder.mkdir()
    rates = {"gr": {s: 1.0 for s in ("SC", "SW", "DC", "TW")}, "cl": {"SC": 1.0, "SW": 0.0, "DC": 0.0, "TW": 0.0}}
    errors = {e: {"by_method": {m: {s: {"mean_abs": 1.0, "max_abs": 2.0} for s in rates[m]} for m in rates}}
              for e in ("y_err_mm", "x_err_mm", "yaw_err_deg")}
    summary = {
        "methods": ["gr", "cl"], "scenarios": ["SC", "SW", "DC", "TW"], "success_rate": rates,
        "success_counts": {m: {s: {"success": int(9 * r), "n": 9} for s, r in v.items()} for m, v in rates.items()},
        "errors": errors,
        "accuracy": {"gr": {"all": {"max_abs_x_err_mm": 8.07, "max_abs_y_err_mm": 0.18, "max_abs_yaw_err_deg": 0.42}}},
        "error_reduction": {"method": "gr", "baseline": "cl",
                            **{k: {"mean_over_scenarios": 0.5} for k in ("y_err_mm", "x_err_mm", "yaw_err_deg",
                                                                         "overall")}},
        "timing": {"gr": {"median_ms": 0.7}, "cl": {"median_ms": 1.4}},
        "paper": {"success_rate": {"GR": rates["gr"], "CL": {"SC": 0.56, "SW": 0.0, "DC": 0.0, "TW": 0.0}},
                  "accuracy_gr": {"position_mm": 5.06, "yaw_deg": 1.11},
                  "error_reduction": {"y_err_mm": 0.746, "x_err_mm": 0.735, "yaw_err_deg": 0.62, "overall": 0.7},
                  "timing_ms": {"GR": 155.0, "CL": 30.0}},
    }
    (folder / "summary.json").write_text(json.dumps(summary))
    (folder / "manifest.json").write_text(json.dumps({
        "study": "paper", "git_commit": "0123456789abcdef", "config": {"reps": 3, "quick": False},
        "runs": [{"git_commit": "0123456789abcdef", "started": "2026-12-20T10:00:00+00:00"}]}))
    return folder


def test_update_docs_fills_marked_blocks_and_stamps_them(tmp_path):
    docs = tmp_path / "docs"
    (docs / "studies").mkdir(parents=True)
    page = docs / "studies" / "paper.md"
    page.write_text("# Paper\n\n<!-- table:paper -->\nold\n<!-- /table:paper -->\n\n"
                    "<!-- table:robustness -->\nkept\n<!-- /table:robustness -->\n")
    (tmp_path / "README.md").write_text("<!-- table:paper-scenarios -->\n<!-- /table:paper-scenarios -->\n")
    changed = docs_tables.update_docs({"paper": _paper_folder(tmp_path)}, docs)
    assert sorted(p.name for p in changed) == ["README.md", "paper.md"]
    text = page.read_text()
    assert "old" not in text and "kept" in text  # a study not given is left alone
    assert "commit `0123456`" in text and "cartdock paper" in text and "2026-12-20" in text
    assert "| CL success, SC / SW / DC / TW | 100 / 0 / 0 / 0 % | 56 / 0 / 0 / 0 % |" in text
    assert "8.1 mm / 0.18 mm / 0.42°" in text
    assert "| gr | SC | 9/9 |" in (tmp_path / "README.md").read_text()
    assert docs_tables.update_docs({"paper": tmp_path / "paper"}, docs) == []  # idempotent


def test_a_block_named_alone_fills_that_block_and_not_its_studys_others(tmp_path):
    """``cartdock docs paper=DIR`` (``blocks``) rewrites the block named paper and leaves
    paper-scenarios, which a study folder given as ``results`` would fill too."""
    docs = tmp_path / "docs"
    docs.mkdir()
    page = docs / "page.md"
    page.write_text("<!-- table:paper -->\nold\n<!-- /table:paper -->\n"
                    "<!-- table:paper-scenarios -->\nkept\n<!-- /table:paper-scenarios -->\n")
    assert docs_tables.update_docs({}, docs, blocks={"paper": _paper_folder(tmp_path)}) == [page]
    text = page.read_text()
    assert "old" not in text and "kept" in text
    with pytest.raises(ValueError, match="no docs table for paper-nosuch"):
        docs_tables.update_docs({}, docs, blocks={"paper-nosuch": tmp_path})


def test_update_docs_refuses_unknown_studies(tmp_path):
    with pytest.raises(ValueError, match="no docs table for nosuch"):
        docs_tables.update_docs({"nosuch": tmp_path}, tmp_path)


def _shell_commands() -> list[tuple[str, str]]:
    """(page, command line) of every ``cartdock ...`` line in a bash fence of README.md and docs/."""
    import re
    import shlex

    found = []
    for page in MARKDOWN:
        for block in re.findall(r"```bash\n(.*?)```", page.read_text(encoding="utf-8"), re.S):
            for line in block.replace("\\\n", " ").splitlines():
                words = shlex.split(line, comments=True)
                while words and "=" in words[0]:  # VAR=value before the command
                    words = words[1:]
                if words and Path(words[0]).name == "cartdock":
                    found.append((page.name, " ".join(words[1:])))
    return found


@pytest.mark.parametrize("page, command", _shell_commands())
def test_every_cartdock_line_of_the_docs_is_a_valid_command(page, command, monkeypatch):
    """The shell examples are not run (some take minutes), but each parses: its command and its
    options exist and take the values given (a renamed option cannot rot an example)."""
    import shlex

    from dock_env.localization import LOCALIZERS
    from experiments import cli

    argv = shlex.split(command)
    monkeypatch.syspath_prepend(str(ROOT / "docs" / "examples"))  # the plugin example's module
    before = set(LOCALIZERS.names())
    try:
        cli.build_parser(cli._chosen(argv)).parse_args(argv)
    except SystemExit as stop:
        assert stop.code == 0, f"{page}: cartdock {command}"  # 0: --help
    finally:  # a plugin label parsed here registers itself: leave the table as it was for other tests
        for name in set(LOCALIZERS.names()) - before:
            LOCALIZERS.unregister(name)
        sys.modules.pop("my_localizer", None)


def test_the_bench_table_puts_each_policys_predict_beside_the_reference_loop(tmp_path):
    import json

    bench = {"env_steps_per_s": {"reference": {}},
             "policy_predict_ms": {"ppo_period": {"median_ms": 0.81, "p90_ms": 1.0, "calls": 300},
                                   "python loop (reference)": {"median_ms": 0.72, "p90_ms": 0.8, "calls": 600}}}
    (tmp_path / "bench.json").write_text(json.dumps(bench))
    lines = docs_tables.TABLES["bench"](tmp_path)
    assert "| ppo_period predict ms (one torch thread) | 0.81 | python loop 0.72 |" in lines
    assert not any(line.startswith("| python loop (reference) predict") for line in lines)
