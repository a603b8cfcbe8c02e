"""The code's layout: no import circle anywhere in the four packages, dependencies flow one way
(experiments -> controllers, localizers -> dock_env), and the command line's table, every
command's help and its argument errors read no simulator module."""

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("dock_env", "localizers", "controllers", "experiments")
#: Who may import whom, by package (a package always may import itself).
ALLOWED = {"dock_env": set(), "localizers": {"dock_env"}, "controllers": {"dock_env"},
           "experiments": {"dock_env", "localizers", "controllers"}}


def _modules() -> dict[str, Path]:
    found = {}
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            parts = path.relative_to(ROOT).with_suffix("").parts
            found[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return found


def _imports(name: str, path: Path, modules: dict[str, Path]) -> set[str]:
    """Every project module ``name`` imports, at any depth of its code (a function's too)."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(parts + ([base] if base else []))
            targets = [f"{base}.{alias.name}" if f"{base}.{alias.name}" in modules else base for alias in node.names]
        else:
            continue
        for target in targets:
            while target and target not in modules:
                target = target.rpartition(".")[0]
            if target and target != name:
                out.add(target)
    return out


def _graph() -> dict[str, set[str]]:
    modules = _modules()
    return {name: _imports(name, path, modules) for name, path in modules.items()}


def test_the_import_walk_sees_the_imports_it_should():
    graph = _graph()
    assert "experiments.runner.spec" in graph["experiments.runner.conditions"]  # a module-level import
    assert "experiments.reporting.report" in graph["experiments.studies"]  # an import inside a function
    assert "dock_env.factories" in graph["experiments.studies"]


def test_no_module_imports_itself_through_others():
    graph = _graph()
    index, low, on_stack, stack, circles = {}, {}, set(), [], []

    def visit(node: str) -> None:  # Tarjan's strongly connected components
        index[node] = low[node] = len(index)
        stack.append(node)
        on_stack.add(node)
        for other in graph[node]:
            if other not in index:
                visit(other)
                low[node] = min(low[node], low[other])
            elif other in on_stack:
                low[node] = min(low[node], index[other])
        if low[node] == index[node]:
            component = []
            while True:
                member = stack.pop()
                on_stack.discard(member)
                component.append(member)
                if member == node:
                    break
            if len(component) > 1:
                circles.append(sorted(component))

    sys.setrecursionlimit(10_000)
    for node in graph:
        if node not in index:
            visit(node)
    assert circles == []


def test_dependencies_flow_one_way_between_packages():
    wrong = sorted((name, other) for name, targets in _graph().items() for other in targets
                   if other.split(".")[0] != name.split(".")[0]
                   and other.split(".")[0] not in ALLOWED[name.split(".")[0]])
    assert wrong == []


#: The modules that a command's table, help or argument error must not read.
HEAVY = ("dock_env", "localizers", "controllers", "numpy", "gymnasium", "pandas", "torch", "matplotlib")
#: Tools whose options come from the simulator's tables: ``train``'s from the training configuration
#: (`experiments.training`: algorithms, observations, curricula, env settings).
READS_THE_SIMULATOR = ("train",)


def _heavy_modules_read(argv: list[str]) -> list[str]:
    """The modules of `HEAVY` that ``cartdock ARGV`` has imported when it exits, in a fresh interpreter."""
    code = (f"import sys\nfrom experiments import cli\ntry:\n    cli.main({argv!r})\nexcept SystemExit:\n    pass\n"
            f"print(sorted(m for m in sys.modules if m.split('.')[0] in {HEAVY!r}))\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert done.stdout.strip(), done.stderr
    return ast.literal_eval(done.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("argv", [["--help"], ["no-such-command"]])
def test_the_command_table_imports_no_simulator_module(argv):
    assert _heavy_modules_read(argv) == []


def _commands() -> list[list[str]]:
    """Every command's ``--help`` (but `READS_THE_SIMULATOR`'s) and every study's unknown option (a
    tool's would check its string defaults, e.g. ``--localizer oracle``, against the simulator's tables)."""
    from experiments import cli, studies

    tools = [name for name in cli.TOOLS if name not in READS_THE_SIMULATOR]
    return [*([name, "--help"] for name in (*studies.catalog(), *tools)),
            *([name, "--no-such-option"] for name in studies.catalog())]


@pytest.mark.parametrize("argv", _commands(), ids=" ".join)
def test_a_commands_help_and_argument_errors_import_no_simulator_module(argv):
    assert _heavy_modules_read(argv) == []
